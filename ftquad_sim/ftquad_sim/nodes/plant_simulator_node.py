"""``plant_simulator``: the quadrotor plant as a ROS 2 node; it owns sim time and publishes /clock.

A thin adapter around :class:`ftquad_sim.plant.Plant`. At control tick k (t = k·T) it publishes
the measured odometry, /clock, the ground truth; it then applies the rotor commands answered for
that tick (and the rotor health the fault manager set for it) over T in ``sim.step`` RK4 steps,
the same sequence as ``ftquad_control.headless.simulate``.

Modes (``sim.lockstep``):

* lockstep (default): tick k+1 is computed as soon as the path follower's ``/ftquad/rotor_cmd``
  and (``lockstep.wait_for_fault_manager``) the fault manager's ``/ftquad/rotor_health`` with
  tick k's stamp have arrived: deterministic and as fast as the nodes answer. A tick not answered
  within ``lockstep.resend_period`` is published again (peers answer a repeated stamp from their
  cache); after ``lockstep.timeout`` (``lockstep.startup_timeout`` for the first tick) the run
  ends with reason ``lockstep_timeout`` and the log says which answers were missing.
* paced: a real-time loop on the wall clock. Tick k's odometry goes out when the wall clock
  reaches tick k (k·T / ``sim.real_time_factor`` after the start) and tick k's step is due at
  tick k + 1. It is taken with tick k's command as soon as that command is in (on its arrival, or
  at the due time if it came earlier); without it the plant waits, at most ``MAX_LAG`` (10 ms)
  behind the wall clock, and then steps with the newest command received (never one older than the
  last applied), counting the step in ``late_commands`` (``/ftquad/sim_status``, the runner's
  metrics; ``max_lag`` there is the largest lag of a step) and telling the fault manager which
  command it held (``/ftquad/held_rotor_cmd``, stamped with the step's tick, before the next
  odometry: the diagnoser pairs the next state with it). Sim time thus never runs ahead of the
  wall clock and never falls more than ``MAX_LAG`` (plus a period) behind it for long: a plant
  that was descheduled or slow steps every overdue tick (up to ``MAX_CATCH_UP`` per callback).
  Commands and health that piled up while the plant was busy are taken at once and only the
  newest is kept (:func:`ftquad_msgs_py.take_pending`): a backlog is stale work, and working
  through it one message per executor wait would delay every later command by its length.

Start-up (both modes): the first tick goes out once the path follower's command publisher (and,
lockstep, the fault manager's health publisher) is seen; with none after ``lockstep.startup_timeout``
a lockstep run ends (``lockstep_timeout``, saying which is missing) and a paced one starts anyway. A
path follower still being built says so: while numba compiles its kernels (a cold cache, the first
run of an install: a minute or more) it publishes a holding ``/ftquad/controller_status`` every
second, and the plant keeps waiting for it, the timeout counting from the last of these, with a
line every 10 s (``waiting for /path_follower: compiling numba kernels (first run), 42 s``).

Per tick the plant wakes for the command only: the follower's status and (lockstep) the fault
manager's health of the tick wait in an inbox, a node no executor spins, and are read when the command
arrives (both were sent before it). A command that came before its tick's health has the inbox
polled for it, every 0.1 ms for up to 20 ms, then by the watchdog (counted; the run's end line
says how often).

The run ends at ``sim.duration`` (``completed``), when the path follower reports a transversal
error beyond ``sim.divergence_distance`` (``diverged``), when a body rate exceeds
``sim.max_body_rate`` (``tumbling``, checked at every tick as the headless runner does), on a
non-finite state (``non_finite``; the non-finite state is never published) or a command that
cannot be applied (``invalid_command``); ``/ftquad/sim_status`` (latched) says
which. ``sim.exit_on_end: true`` makes the node exit then (status 0 if completed). With
``sim.autostart: false`` the plant waits for a call of its ``~/start`` service (std_srvs/Trigger)
before the first tick (the scenario runner uses this to start once every subscriber is up).

A controller status that cannot be trusted (undecodable, a key missing or repeated, a non-finite
number, a negative error, a mode outside 0..4, or stamped for no tick sent: before the run, ahead
of the current tick, off the tick grid) is dropped with a throttled warning and never ends the
run. A report of an older tick is honoured: a genuine one can arrive late.

    ros2 run ftquad_sim plant_simulator --ros-args --params-file config/paper.yaml
"""

from __future__ import annotations

import sys
import time

import numpy as np
from ftquad_msgs_py.param_schema import NodeParameters, RosParameterError
from ftquad_msgs_py.trace import tracer
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_srvs.srv import Trigger

from ftquad_msgs_py import (
    TOPICS,
    ControllerStatusRecord,
    RotorHealthRecord,
    SimStatusRecord,
    cdr,
    pop_due,
    run_node,
    take_pending,
)
from ftquad_msgs_py import converters as cv
from ftquad_sim.engine import resolve_engine
from ftquad_sim.nodes._inbox import inbox_node, poll
from ftquad_sim.plant import Plant
from ftquad_sim.world import validate

__all__ = ["PlantSimulatorNode", "main", "odometry_and_truth"]

STATUS_PERIOD = 1.0  # s of wall time between /ftquad/sim_status updates while running
WATCHDOG_PERIOD = 0.05  # s of wall time
#: Paced: at most this many overdue ticks are stepped in one timer callback (the rest at the next
#: ones), so a stalled process catches up without starving its own subscriptions for long.
MAX_CATCH_UP = 10
#: Paced: how far behind the wall clock (s, wall time) a tick may wait for its own command before
#: the plant steps it with the newest command held (a late command). Sim time then lags the wall
#: clock by at most this (plus a period: the timer's resolution); the run's largest lag is reported
#: (``max_lag``, ``/ftquad/sim_status``). 10 ms: five 2 ms ticks, invisible to a live viewer, and
#: it absorbs a descheduled process on a loaded machine without holding a command.
MAX_LAG = 0.010
#: While a path follower says it is still starting (compiling its kernels), one log line this often (s).
STARTING_LOG_PERIOD = 10.0


class PlantSimulatorNode(Node):
    """The plant simulator. Raises RosParameterError for invalid parameters."""

    def __init__(self, **kwargs):
        super().__init__("plant_simulator", **kwargs)
        self.params = NodeParameters(self, validate, live_keys={"sim.real_time_factor"}, on_change=self._on_params)
        if self.get_parameter("use_sim_time").value:
            self.get_logger().info("the plant owns sim time: use_sim_time is ignored (set to false)")
            self.set_parameters([Parameter("use_sim_time", value=False)])
        sc = self.params.scenario
        st = self.params.settings
        self.scenario = sc
        self.settings = st
        self.plant = self._make_plant()
        self.period_ns = int(round(sc.control_period * 1e9))
        self.substeps = int(round(sc.control_period / sc.plant_step))
        self.steps = int(round(sc.duration / sc.control_period))
        self.lockstep = st.lockstep
        self.wait_health = st.lockstep and st.wait_for_fault_manager

        self._pub = {key: self.create_publisher(TOPICS[key].msg_type, TOPICS[key].name, TOPICS[key].qos)
                     for key in ("clock", "odom", "ground_truth", "rotor_thrust", "sim_status", "held_command")}
        # Raw: the commands are read from their CDR bytes (cdr.rotor_command), no message objects built.
        self._command_sub = self.create_subscription(TOPICS["rotor_cmd"].msg_type, TOPICS["rotor_cmd"].name,
                                                     self._on_command, TOPICS["rotor_cmd"].live_qos, raw=True)
        # Per-tick inputs that the plant needs only when the tick's command is in wait in an inbox
        # (a node no executor spins) and are read then, in order: no callback, no wake-up of their
        # own (issue 13). The follower's status (published before its command: a divergence ends
        # the run first), and in lockstep the fault manager's health of the tick (sent before the
        # follower even has the diagnosis). Also read by the pace timer and the watchdog.
        # Raw: the status records are read from their CDR bytes (ftquad_msgs_py.cdr).
        self._inbox = inbox_node(self)
        self._status_sub = self._inbox.create_subscription(
            TOPICS["controller_status"].msg_type, TOPICS["controller_status"].name, lambda _: None,
            TOPICS["controller_status"].live_qos, raw=True)
        health_owner = self._inbox if self.wait_health else self
        # Waited for by stamp in lockstep (a stream); otherwise events, the newest in force (also
        # one sent before this subscription was matched: topics.EVENT_LIVE_QOS).
        health = TOPICS["rotor_health"]
        self._health_sub = health_owner.create_subscription(
            health.msg_type, health.name, (lambda _: None) if self.wait_health else self._on_health,
            health.live_qos if self.wait_health else health.event_qos, raw=True)
        self.health_polls = 0  # lockstep: ticks whose command came before their health (polled for it)

        self._trace = tracer("plant_simulator")
        self.tick = 0
        self.state = "waiting"
        self.reason = ""
        self.detail = ""
        self._commands: dict[int, np.ndarray] = {}
        self._healths: dict[int, np.ndarray] = {}  # stamp of the tick it applies from, ns → health
        self._latest_command: np.ndarray | None = None
        self._latest_command_stamp = -1  # paced: stamp of the state _latest_command answers, ns
        self._latest_health: np.ndarray | None = None
        self._latest_health_stamp = -1  # paced: stamp of the tick _latest_health applies from, ns
        self.late_commands = 0  # paced: steps taken without the command for their tick (held one instead)
        self.max_lag = 0.0  # paced: largest lag of a step behind its due time on the wall clock, s
        self._tick_msgs: tuple | None = None  # the current tick's messages, for resending
        self._sent_at = 0.0  # wall time of the last (re)send of the current tick
        self._tick_started = 0.0  # wall time the current tick was first sent
        self._wall_start: float | None = None
        self._last_status = 0.0
        self.warned_bad_messages = 0
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._start_requested = st.autostart
        self.create_service(Trigger, "~/start", self._srv_start)
        self._watchdog = self.create_timer(WATCHDOG_PERIOD, self._on_watchdog, clock=steady)
        self._pace_timer = None
        self._pace_origin = (0.0, 0)  # paced: (wall time, tick) the pace counts from
        self._awaiting_first_answer = False  # paced: tick 0 sent, the pace not started (_start)
        self._first_answer_needs_health = False
        self.resent_ticks = 0  # ticks sent again, unanswered (lockstep; paced: tick 0 only)
        self._created = time.monotonic()
        self._follower_heard = 0.0  # wall time of the follower's last startup heartbeat (0: none)
        self._follower_note = ""
        self._starting_logged = float("-inf")
        self._publish_status()
        mode = "lockstep" if self.lockstep else f"paced at {st.real_time_factor}× real time"
        self.get_logger().info(
            f"scenario {sc.name!r}: {self.steps} ticks of {sc.control_period} s ({sc.duration} s), {mode}")

    def _make_plant(self) -> Plant:
        """The core's Plant; its compiled twin (same model, same RK4) with ``sim.engine: compiled``,
        warmed up here so the first tick does not wait for the compiler."""

        sc = self.scenario
        cls = Plant
        if resolve_engine(sc.params.get("sim.engine")) == "compiled":
            from ftquad_sim.compiled_plant import CompiledPlant

            cls = CompiledPlant
            scratch = CompiledPlant(sc.plant_vehicle, sc.plant_rotors, sc.initial_state)
            scratch.step(scratch.applied_thrusts(), sc.plant_step)
        return cls(sc.plant_vehicle, sc.plant_rotors, sc.initial_state, sc.noise)

    # --- properties used by tests and the scenario runner ------------------------------------

    @property
    def done(self) -> bool:
        return self.state == "ended"

    @property
    def sim_time(self) -> float:
        return self.tick * self.scenario.control_period

    def stamp(self, tick: int) -> int:
        return tick * self.period_ns

    # --- callbacks ----------------------------------------------------------------------------

    def _on_params(self, changed, validated):
        if "sim.real_time_factor" in changed:
            self.settings = validated.settings
            if self._pace_timer is not None:
                self._pace_timer.cancel()
                self.destroy_timer(self._pace_timer)
                self._pace_timer = self._make_pace_timer()

    def _bad_message(self, what: str, exc: Exception | str) -> None:
        self.warned_bad_messages += 1
        self.get_logger().warning(f"ignoring a {what} message that breaks the contract: {exc}",
                                  throttle_duration_sec=1.0)

    def _valid_command(self, msg) -> tuple[int, np.ndarray] | None:
        """(stamp ns, thrusts N) of a rotor command (raw bytes or a message), or None (dropped with a
        throttled warning)."""
        try:
            stamp, thrusts = cdr.rotor_command(msg)
        except cv.ConversionError as exc:
            self._bad_message(TOPICS["rotor_cmd"].name, exc)
            return None
        if not cv.all_finite(thrusts):
            self._bad_message(TOPICS["rotor_cmd"].name, f"non-finite effort {thrusts.tolist()}")
            return None
        return stamp, thrusts

    def _on_command(self, msg) -> None:
        self._take_inbox()  # published before the command: a divergence ends the run first
        if not self.lockstep:
            self._take_commands(msg)
            if self._awaiting_first_answer:
                self._try_start_pace()
                return
            self._pace_steps()  # the tick waiting for this command steps now (if its time has come)
            return
        valid = self._valid_command(msg)
        if valid is None:
            return
        stamp, thrusts = valid
        # Only tick k's odometry is out: a command can answer nothing else (older ticks are
        # done, later ones not sent yet, an off-grid stamp is no tick at all).
        if self.state != "running" or stamp != self.stamp(self.tick):
            if self.state == "running" and stamp > self.stamp(self.tick):
                self._bad_message(TOPICS["rotor_cmd"].name,
                                  f"stamp {stamp * 1e-9:.9g} s answers no pending tick "
                                  f"(current tick t = {self.sim_time:.9g} s)")
            elif self.state == "running" and stamp < self.stamp(self.tick) - self.period_ns:
                self._bad_message(TOPICS["rotor_cmd"].name,
                                  f"stamp {stamp * 1e-9:.9g} s is older than the last tick answered")
            return
        self._commands[stamp] = thrusts
        self._try_advance()
        if self.wait_health and self._waiting_for_health():
            # The command came before its tick's health: poll the inbox for it (the watchdog reads
            # it too, should it take longer than the poll's budget).
            self.health_polls += 1
            poll(self._take_inbox, lambda: not self._waiting_for_health())

    def _take_commands(self, first=None) -> None:
        """Paced: ``first`` and every command still queued; keep the newest valid one.

        Every message is checked (a bad one is warned about, never applied). A command for a tick
        the plant has not sent (ahead of the current tick, or off the tick grid) answers no state
        and is dropped; one older than the command held is stale and dropped silently."""
        now = self.stamp(self.tick)
        for msg in ([first] if first is not None else []) + take_pending(self._command_sub):
            valid = self._valid_command(msg)
            if valid is None:
                continue
            stamp, thrusts = valid
            if stamp > now or stamp % self.period_ns:
                self._bad_message(TOPICS["rotor_cmd"].name, f"stamp {stamp * 1e-9:.9g} s answers no tick sent "
                                                            f"(current tick t = {self.sim_time:.9g} s)")
                continue
            self._trace("cmd_in", stamp)
            if stamp >= self._latest_command_stamp:
                self._latest_command, self._latest_command_stamp = thrusts, stamp

    def _valid_health(self, msg: bytes) -> tuple[RotorHealthRecord, np.ndarray] | None:
        """The record and health vector (4 values in [0, 1]) of a rotor health message, or None."""
        try:
            record = cdr.read_record(msg, RotorHealthRecord)
            # in Python floats: np.all on four values cost more than the rest of the check
            if len(record.health) != 4 or not all(0.0 <= h <= 1.0 for h in record.health):
                raise cv.ConversionError(f"health: expected 4 values in [0, 1], got {record.health}")
            health = np.array(record.health, dtype=float)
        except cv.ConversionError as exc:
            self._bad_message(TOPICS["rotor_health"].name, exc)
            return None
        return record, health

    def _on_health(self, msg) -> None:
        if not self.lockstep:
            self._take_healths(msg)
            if self._awaiting_first_answer:
                self._try_start_pace()
            return
        valid = self._valid_health(msg)
        if valid is None:
            return
        record, health = valid
        # The fault manager sets tick k+1's health from tick k's state (it is off the tick's critical
        # path): the current tick's or the next one's, nothing further ahead.
        current = self.stamp(self.tick)
        if self.state == "running" and record.stamp_ns > current + self.period_ns:
            self._bad_message(TOPICS["rotor_health"].name, f"stamp {record.stamp_ns * 1e-9:.9g} s answers no "
                                                           f"pending tick (current t = {self.sim_time:.9g} s)")
            return
        if record.stamp_ns <= current:
            self._latest_health = health  # used when the plant does not wait for the fault manager
        if self.state == "running" and record.stamp_ns >= current:
            self._healths[record.stamp_ns] = health
            self._try_advance()

    def _take_healths(self, first=None) -> None:
        """Paced: ``first`` and every health message still queued, kept by stamp until their tick
        (:meth:`_paced_health`; the fault manager sends tick k+1's once tick k's state is in)."""
        for msg in ([first] if first is not None else []) + take_pending(self._health_sub):
            valid = self._valid_health(msg)
            if valid is not None and valid[0].stamp_ns >= self._latest_health_stamp:
                self._healths[valid[0].stamp_ns] = valid[1]

    def _paced_health(self, stamp: int) -> np.ndarray | None:
        """Paced: the newest health that applies at tick ``stamp`` (ns); later ones keep waiting."""
        due = pop_due(self._healths, stamp)
        if due is not None and due[0] >= self._latest_health_stamp:
            self._latest_health_stamp, self._latest_health = due
        return self._latest_health

    def destroy_node(self):
        if self._inbox is not None:
            self._inbox.destroy_node()
            self._inbox = None
        return super().destroy_node()

    def _take_inbox(self) -> None:
        """Everything waiting in the inbox: the follower's statuses, then (lockstep) the healths."""
        self._take_statuses()
        if self.wait_health:
            for data in take_pending(self._health_sub):
                self._on_health(data)

    def _waiting_for_health(self) -> bool:
        """Lockstep: the current tick's command is in, its health not yet."""
        s = self.stamp(self.tick)
        return self.state == "running" and s in self._commands and s not in self._healths

    def _take_statuses(self) -> None:
        """The follower's statuses waiting in the inbox, in order (each as its own callback did)."""
        for data in take_pending(self._status_sub):
            self._on_controller_status(data)

    def _on_controller_status(self, data: bytes) -> None:
        if self.done:
            return
        try:
            # raw bytes from the subscription (a message object handed in directly is taken too);
            # λ*, speed and yaw rate are NaN by contract when the projection failed: only what
            # ends the run must be finite.
            record, problem = cdr.decode_record(data, ControllerStatusRecord, finite=("transversal_error", "mode"))
        except cv.ConversionError as exc:
            self._bad_message(TOPICS["controller_status"].name, exc)
            return
        if not problem and self.state == "waiting" and record.holding:
            self._on_follower_starting(record.note)  # a follower still being built: alive, keep waiting
            return
        problem = problem or self._status_problem(record)
        if problem:
            self._bad_message(TOPICS["controller_status"].name, problem)
            return
        if record.transversal_error > self.scenario.divergence_distance:
            self._end("diverged", f"the path follower reports a transversal error of {record.transversal_error:.3g} m "
                                  f"> sim.divergence_distance = {self.scenario.divergence_distance} m "
                                  f"at {record.stamp_ns * 1e-9:.4g} s")

    def _on_follower_starting(self, note: str) -> None:
        """Before the run: the path follower says it is still starting (its startup heartbeat,
        e.g. numba compiling its kernels on a cold cache). The startup timeout counts from here."""
        now = time.monotonic()
        self._follower_heard = now
        self._follower_note = note
        if now - self._starting_logged >= STARTING_LOG_PERIOD:
            self._starting_logged = now
            self.get_logger().info(f"waiting for /path_follower: {note}")

    def _status_problem(self, record: ControllerStatusRecord) -> str:
        if record.mode not in (0, 1, 2, 3, 4) or len(record.saturated) != 4 or record.transversal_error < 0:
            return f"expected mode 0..4, 4 saturation flags and an error ≥ 0, got mode {record.mode}, " \
                   f"saturated {record.saturated}, transversal_error {record.transversal_error}"
        stamp, now = record.stamp_ns, self.stamp(self.tick)
        if self.state != "running":
            return f"stamp {stamp * 1e-9:.9g} s answers no tick: the run is {self.state}"
        # The follower answers ticks sent. An older tick is no sign of garbage: a paced plant runs
        # ahead, and a busy executor (or process) can take several commands before a status.
        if stamp > now or stamp % self.period_ns:
            return f"stamp {stamp * 1e-9:.9g} s answers no tick sent (current tick t = {self.sim_time:.9g} s)"
        return ""

    def _on_watchdog(self) -> None:
        self._take_inbox()  # a follower starting up, or one that refuses states (no command)
        now = time.monotonic()
        if self.state == "waiting":
            if not self._start_requested:
                self._created = now  # the startup timeout counts from the start request
                return
            if self._peers_ready():
                self._start()
            # A follower still starting (heartbeat) is waited for: the timeout counts from its last word.
            elif now - max(self._created, self._follower_heard) > self.settings.startup_timeout:
                heard = "" if not self._follower_heard else (
                    f" (the path follower last said {self._follower_note!r}, "
                    f"{now - self._follower_heard:.3g} s ago)")
                if self.lockstep:
                    self._end("lockstep_timeout", f"no peers within lockstep.startup_timeout = "
                                                  f"{self.settings.startup_timeout} s: no publisher of "
                                                  f"{' and none of '.join(self._missing_peers())}{heard}")
                else:
                    self.get_logger().warning("no path follower found; starting the paced run anyway")
                    self._start()
            return
        if self.state != "running":
            return
        if now - self._last_status >= STATUS_PERIOD:
            self._publish_status()
        if self._awaiting_first_answer:
            if now - self._wall_start > self.settings.startup_timeout:
                self.get_logger().warning(f"tick 0 not answered within lockstep.startup_timeout = "
                                          f"{self.settings.startup_timeout} s; pacing the run anyway")
                self._start_pace()
            elif now - self._sent_at >= min(self.settings.resend_period, 0.1):
                self._send_tick(resend=True)
            return
        if not self.lockstep:
            return
        waited = now - self._tick_started
        limit = self.settings.startup_timeout if self.tick == 0 else self.settings.lockstep_timeout
        if waited > limit:
            missing = self._missing_answers()
            self._end("lockstep_timeout",
                      f"tick {self.tick} (t = {self.sim_time:.6g} s) not answered within {limit} s of wall time: "
                      f"no {' and no '.join(missing)}")
            return
        # Right after start the peers' subscriptions may not have matched yet: resend sooner.
        resend = min(self.settings.resend_period, 0.1) if self.tick == 0 else self.settings.resend_period
        if now - self._sent_at >= resend:
            self._send_tick(resend=True)

    def _srv_start(self, request, response):
        if self.state != "waiting":
            response.success = False
            response.message = f"the run is already {self.state}"
        else:
            self._start_requested = True
            response.success = True
            response.message = "starting as soon as the path follower" + (
                " and the fault manager are" if self.wait_health else " is") + " up"
        return response

    def _missing_peers(self) -> list[str]:
        missing = []
        if self.count_publishers(TOPICS["rotor_cmd"].name) == 0:
            missing.append(f"{TOPICS['rotor_cmd'].name} (path_follower)")
        if self.wait_health and self.count_publishers(TOPICS["rotor_health"].name) == 0:
            missing.append(f"{TOPICS['rotor_health'].name} (fault_manager)")
        return missing

    def _peers_ready(self) -> bool:
        return not self._missing_peers()

    def _missing_answers(self) -> list[str]:
        s = self.stamp(self.tick)
        missing = []
        if s not in self._commands:
            missing.append(f"{TOPICS['rotor_cmd'].name} (path_follower)")
        if self.wait_health and s not in self._healths:
            missing.append(f"{TOPICS['rotor_health'].name} (fault_manager)")
        return missing

    # --- the loop -----------------------------------------------------------------------------

    def _start(self) -> None:
        self.state = "running"
        self._wall_start = time.monotonic()
        self._send_tick()
        self._publish_status()
        # Paced, the pace starts once tick 0 is answered (sent again meanwhile, as in lockstep):
        # seeing the follower's publisher does not mean its reader has matched the odometry writer
        # (discovery is asymmetric). Started at once, 3 of 4 paced three-process runs of 5 s lost
        # about their first 0.1 s of states: 49-62 late commands at the start, the vehicle flying
        # unanswered. The fault manager's answer too, if there is one: it announces nothing
        # (paper.yaml: M2 failed from t = 0) before its first state.
        self._awaiting_first_answer = not self.lockstep
        self._first_answer_needs_health = self.count_publishers(TOPICS["rotor_health"].name) > 0

    def _try_start_pace(self) -> None:
        """Paced, before the pace: start it once tick 0 has its command (and health, see _start)."""
        self._take_healths()
        if self._latest_command is not None and (not self._first_answer_needs_health or 0 in self._healths):
            self._start_pace()

    def _start_pace(self) -> None:
        """Paced: the pace counts from now (tick 0 answered, or no answer within the startup timeout)."""
        self._awaiting_first_answer = False
        self._wall_start = time.monotonic()
        self._pace_timer = self._make_pace_timer()

    def _make_pace_timer(self):
        # The pace counts from here: tick k + n is due n·T/real_time_factor after now.
        self._pace_origin = (time.monotonic(), self.tick)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        period = self.scenario.control_period / self.settings.real_time_factor
        return self.create_timer(period, self._on_pace, clock=steady)

    def _send_tick(self, resend: bool = False) -> None:
        """Publish /clock, odometry and ground truth of the current tick (cached for resends)."""
        s = self.stamp(self.tick)
        if resend:
            self.resent_ticks += 1
        if not resend or self._tick_msgs is None:
            self._tick_msgs = (cdr.clock_bytes(s), *odometry_and_truth(self.plant, s))
            self._tick_started = time.monotonic()
        else:
            # At tick 0 the peers' subscriptions may still be matching: expected, not worth a line.
            log = self.get_logger().debug if self.tick == 0 else self.get_logger().info
            log(f"tick {self.tick} (t = {self.sim_time:.6g} s) unanswered "
                f"(missing {', '.join(self._missing_answers())}); sending it again")
        clock, odom, truth = self._tick_msgs
        # The odometry is what the peers answer: out first (a peer woken by /clock would take a
        # second wake-up for it), then /clock and the observers' ground truth.
        self._pub["odom"].publish(odom)
        self._trace("odom_sent", s)
        self._pub["clock"].publish(clock)
        self._pub["ground_truth"].publish(truth)
        self._sent_at = time.monotonic()

    def _try_advance(self) -> None:
        """Lockstep: advance while the current tick's answers are all in."""
        while self.state == "running":
            s = self.stamp(self.tick)
            if s not in self._commands or (self.wait_health and s not in self._healths):
                return
            command = self._commands.pop(s)
            health = self._healths.pop(s, None) if self.wait_health else self._latest_health
            self._advance(command, health)
            for store in (self._commands, self._healths):
                for old in [k for k in store if k <= s]:
                    del store[old]

    def _on_pace(self) -> None:
        """Paced: the timer, once per period of wall time."""
        self._take_statuses()
        self._pace_steps()

    def _pace_steps(self) -> None:
        """Paced: step every tick whose time has come. Tick k's step is due when the wall clock
        reaches tick k + 1 (sim time never runs ahead of it). It is taken with tick k's command as
        soon as that command is in; without it the plant waits, at most ``MAX_LAG`` s behind the
        wall clock, and then steps with the newest command held (counted in ``late_commands``).
        Called by the timer and by every command's arrival, so a command that comes after its
        tick's due time but within the lag is applied at once, to its own tick."""
        wall0, tick0 = self._pace_origin
        rate = self.settings.real_time_factor / self.scenario.control_period  # ticks per wall second
        now = time.monotonic()
        # (a call a hair before a due time still counts it: 1 % of a period of slack)
        due = tick0 + int((now - wall0) * rate + 0.01)  # ticks whose step is due: tick < due
        overdue = tick0 + int((now - wall0 - MAX_LAG) * rate + 0.01)  # ticks that cannot wait longer
        for _ in range(MAX_CATCH_UP):
            if self.state != "running" or self.tick >= due:
                return
            # What arrived counts even if the executor has not delivered it yet (it runs timers
            # before subscriptions within one wait).
            self._take_commands()
            self._take_healths()
            late = self._latest_command_stamp != self.stamp(self.tick)
            if late and self.tick >= overdue:
                return  # wait for this tick's command (its arrival, or a later timer, steps it)
            self._trace("late" if late else "deadline", self.stamp(self.tick))
            lag = time.monotonic() - wall0 - (self.tick + 1 - tick0) / rate
            if lag > self.max_lag:
                self.max_lag = lag
            command = self._latest_command if self._latest_command is not None else self.plant.applied_thrusts()[0]
            self._advance(command, self._paced_health(self.stamp(self.tick)), late=late)

    def _advance(self, command: np.ndarray, health: np.ndarray | None, late: bool = False) -> None:
        """Apply tick k's health and command over one period; publish tick k+1. ``late``: the
        command is not the one answered for tick k (paced; counted in late_commands)."""
        s = self.stamp(self.tick)
        if health is not None and health.tolist() != self.plant.health[0].tolist():
            self.plant.set_health(health)
            self.get_logger().info(f"rotor health from t = {self.sim_time:.6g} s: {health.tolist()}")
        # Tick k's applied thrusts, published once tick k+1 is out (an observers' topic: it need
        # not delay the next state), or before the run ends.
        thrust_msg = cdr.rotor_bytes(self.plant.applied_thrusts()[0], s)
        rate = max(map(abs, self.plant.state[0, 3:6].tolist()))  # finite: checked after the last step
        if rate > self.scenario.max_body_rate:
            self._pub["rotor_thrust"].publish(thrust_msg)
            self._end("tumbling", f"a body rate of {rate:.4g} rad/s exceeds sim.max_body_rate = "
                                  f"{self.scenario.max_body_rate} rad/s at t = {self.sim_time:.6g} s")
            return
        if self.tick >= self.steps:
            self._pub["rotor_thrust"].publish(thrust_msg)
            self._end("completed", f"ran the whole scenario ({self.scenario.duration} s)")
            return
        if late:
            self.late_commands += 1
            # Which command the rotors really got over this step, for the diagnoser: it pairs the
            # next state with tick k's command otherwise, one the rotors never saw. Sent before
            # that state goes out, so it is normally in by the time the state is diagnosed.
            self._pub["held_command"].publish(cdr.rotor_bytes(command, s))
        try:
            for _ in range(self.substeps):
                self.plant.step(command, self.scenario.plant_step)
        except ValueError as exc:
            self._pub["rotor_thrust"].publish(thrust_msg)
            self._end("invalid_command", f"at t = {self.sim_time:.6g} s: {exc}")
            return
        self.tick += 1
        if not cv.all_finite(self.plant.state):
            self._pub["rotor_thrust"].publish(thrust_msg)
            self._end("non_finite", f"the plant state became non-finite at t = {self.sim_time:.6g} s")
            return
        self._send_tick()
        self._pub["rotor_thrust"].publish(thrust_msg)

    def _end(self, reason: str, detail: str) -> None:
        if self.done:
            return
        self.state = "ended"
        self.reason = reason
        self.detail = detail
        if self._pace_timer is not None:
            self._pace_timer.cancel()
        log = self.get_logger().info if reason == "completed" else self.get_logger().error
        wall = time.monotonic() - (self._wall_start or time.monotonic())
        paced = "" if self.lockstep else (f"; {self.late_commands} of {self.tick} steps without their tick's "
                                           f"command (late, the last one held)")
        if self.health_polls:
            paced += f"; {self.health_polls} commands came before their tick's health"
        log(f"run ended ({reason}): {detail}; {self.sim_time:.6g} s of sim time in {wall:.3g} s of wall time{paced}")
        self._publish_status()

    def _publish_status(self) -> None:
        wall = 0.0 if self._wall_start is None else time.monotonic() - self._wall_start
        record = SimStatusRecord(
            stamp_ns=self.stamp(self.tick),
            state=self.state,
            reason=self.reason,
            detail=self.detail,
            tick=self.tick,
            sim_time=self.sim_time,
            wall_time=wall,
            real_time_factor=self.sim_time / wall if wall > 0 else 0.0,
            lockstep=self.lockstep,
            late_commands=self.late_commands,
            max_lag=self.max_lag,
        )
        self._pub["sim_status"].publish(cv.record_message(record))
        self._last_status = time.monotonic()


def odometry_and_truth(plant: Plant, stamp_ns: int) -> tuple[bytes, bytes]:
    """A tick's odometry (the plant's measured state) and ground truth (its true state) as CDR bytes
    written directly (``ftquad_msgs_py.cdr``: the same messages, no Python objects). Without sensor
    noise the measured state is the true one, and both are the same bytes, written once."""
    measured, state = plant.measure()[0], plant.state[0]
    odom = cdr.odometry_bytes(measured, stamp_ns)
    return odom, odom if measured.tobytes() == state.tobytes() else cdr.odometry_bytes(state, stamp_ns)


def main(args: list[str] | None = None) -> int:
    return run_node("plant_simulator", PlantSimulatorNode, RosParameterError, args,
                    done=lambda node: node.done and node.settings.exit_on_end,
                    exit_code=lambda node: 0 if node.reason == "completed" else 1)


if __name__ == "__main__":
    sys.exit(main())
