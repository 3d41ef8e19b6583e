"""``fault_manager``: rotor fault injector and diagnoser as one ROS 2 node.

Injector (simulation truth, to the plant): at every tick it publishes ``/ftquad/rotor_health``,
the health the plant applies from that tick on. Faults come from

* the schedule in the parameters: ``fault.rotor`` (1..4) loses effectiveness to ``fault.health``
  (0: total loss) at ``fault.time``; ``fault.recovery_time`` ≥ 0 restores it;
* on demand: the services ``~/inject`` (the fault of the current ``fault.rotor`` / ``fault.health``
  parameters, at the next tick) and ``~/recover`` (health 1 for every rotor), or a runtime change
  of ``fault.*`` (re-arms the schedule; a time already past injects at the next tick).

Diagnoser (what the vehicle knows, to the path follower): it reads only the odometry and the
rotor commands (paced, also the commands the plant held over late steps) — never the injected
truth — and runs :class:`ftquad_sim.diagnosis.ResidualDiagnoser`
(its compiled twin :class:`ftquad_sim.compiled_diagnosis.CompiledResidualDiagnoser` with ``sim.engine:
compiled``, the default with numba: the headless runner's compiled loop runs the same kernel).
It publishes ``/ftquad/diagnosis`` every tick with the rotor the controller must treat as failed:

* ``diagnoser.announce: injected`` (the seed's assumption): the injected rotor, announced at the
  first tick with t ≥ injection time + ``fault.detection_delay`` (as the headless runner does);
  the detector still runs and its result is recorded;
* ``diagnoser.announce: diagnosed``: the rotor the residual detector isolates, when it does.

``/ftquad/fault_status`` (latched) records the injected and the detected rotor and time, the
latency and the evidence, on every change.

Tick k's state sets tick k+1's outputs: the health the plant applies from tick k+1 on (the
schedule's injection at t ≥ fault time, as the headless runner's), and the diagnosis the follower
acts on at tick k+1 (tick k's detection, announced from tick k+1; the injected announcement at the
first tick with t ≥ injection time + delay, as before). So the fault manager works while the follower
answers tick k and is off the tick's critical path (issue 13): the lockstep round is plant →
follower → plant, and the fault manager's outputs for a tick are normally in before that tick's
odometry goes out. The first state also sets its own tick's outputs (nothing came before it).

In lockstep the outputs wait for tick k's odometry and tick k−1's command (matched by
stamps), so runs are deterministic; a command still missing when the plant sends the tick again
is treated as a gap (the residual window restarts).

Health and diagnosis are per-tick streams where someone waits for them: in lockstep with
``lockstep.wait_for_fault_manager`` (the default) the plant waits for tick k's health and the
follower for tick k's diagnosis, so both go out every tick (the diagnosis first). Otherwise (paced,
where the plant takes the newest health and the follower the newest diagnosis) they are events
(issue 13): the health when it changes, the diagnosis when the announcement or a detection's
evidence (best rotor, persistence) changes, both refreshed every ``EVENT_REFRESH_TICKS`` ticks
for observers. That takes two messages per tick, and their wake-ups in the plant, the follower
and the recorder, off a loaded machine.

The rotor commands wait in an inbox (a node no executor spins) and are taken with each state: they
wake nobody (issue 13). Tick k−1's command is normally in before tick k's state (the plant stepped on
it first); in lockstep, a state that comes first has the inbox polled for it (every 0.1 ms for up to
20 ms, then by the watchdog and at the plant's resend of the tick).

Paced (``sim.lockstep: false``) nobody waits for it: the odometry waits in the inbox too, and a timer
takes it in batches every ``PACED_BATCH_PERIOD`` (4 ms of wall time: one wake-up per two ticks, not
one per tick, off the follower's and the plant's cores), processing the states in order with the
commands in by then. Each state is paired with the command that acted over the step into it: tick
k−1's, or, for a step the plant took without it (a late command), the one the plant says it held
(``/ftquad/held_rotor_cmd``, taken from the inbox with the commands). A backlog longer than
``PACED_BATCH_MAX`` states is stale work (only the newest are processed, the rest counted in
``skipped_states``). A state that does not follow the last
one processed by exactly one tick is a gap for the diagnoser (its residual window restarts: its
one-period prediction from the last rates does not span a gap). The health and the diagnosis
thus go out up to 4 ms later than a callback per state would send them.

Watchdog: no odometry at all (not even a resend) for ``controller.stale_timeout`` (at least two
``lockstep.resend_period``) of wall time while the run has not ended means the plant is silent:
one warning, diagnosis paused, and one line when odometry is back.

    ros2 run ftquad_sim fault_manager --ros-args --params-file config/paper.yaml
"""

from __future__ import annotations

import struct
import sys
import time
from typing import TYPE_CHECKING

import numpy as np
from ftquad_msgs_py.param_schema import NodeParameters, RosParameterError
from ftquad_msgs_py.sim_clock import StampClock
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import Trigger

from ftquad_msgs_py import (
    TOPICS,
    DiagnosisRecord,
    FaultStatusRecord,
    RotorHealthRecord,
    SimStatusRecord,
    cdr,
    run_node,
    take_pending,
)
from ftquad_msgs_py import converters as cv
from ftquad_sim.diagnosis import ResidualDiagnoser
from ftquad_sim.engine import resolve_engine
from ftquad_sim.nodes._inbox import inbox_node, poll
from ftquad_sim.world import validate

if TYPE_CHECKING:  # numba is imported only with the compiled engine
    from ftquad_sim.compiled_diagnosis import CompiledResidualDiagnoser

__all__ = ["FaultManagerNode", "main"]

#: Paced: health and diagnosis are published on change and at least this often (ticks; 50 ms
#: at 2 ms ticks), so observers and a restarted plant or follower see them.
EVENT_REFRESH_TICKS = 25

#: Paced: the states are taken from the inbox every this many s of wall time (two 2 ms ticks), and
#: at most PACED_BATCH_MAX of them (the newest) per batch. The health and diagnosis it publishes go
#: out up to this much later than with a callback per state.
PACED_BATCH_PERIOD = 0.004
PACED_BATCH_MAX = 10

LIVE_KEYS = {"fault.rotor", "fault.time", "fault.health", "fault.detection_delay", "fault.recovery_time",
             "diagnoser.announce"}


class FaultManagerNode(Node):
    """Fault injector + diagnoser. Raises RosParameterError for invalid parameters."""

    def __init__(self, **kwargs):
        super().__init__("fault_manager", **kwargs)
        self.params = NodeParameters(self, validate, live_keys=LIVE_KEYS, on_change=self._on_params)
        sc = self.params.scenario
        self.scenario = sc
        self.settings = self.params.settings
        self.period = sc.control_period
        self.period_ns = int(round(sc.control_period * 1e9))
        self.lockstep = self.settings.lockstep
        self.diagnoser = self._make_diagnoser()

        self._pub = {key: self.create_publisher(TOPICS[key].msg_type, TOPICS[key].name, TOPICS[key].qos)
                     for key in ("rotor_health", "diagnosis", "fault_status")}
        # The commands wait in an inbox (a node no executor spins) and are taken with each state:
        # no callback, no wake-up of their own (issue 13). Tick k-1's command normally came before
        # tick k's state (the plant steps on it first); in lockstep one that did not is polled for.
        self._inbox = inbox_node(self)
        # Raw: the odometry is read from its CDR bytes (ftquad_msgs_py.cdr), no message objects built.
        # Lockstep: a callback per state (the tick waits for its diagnosis). Paced (nobody waits for
        # it): the states wait in the inbox and a timer takes them in batches, every
        # PACED_BATCH_PERIOD s of wall time: one wake-up per batch instead of one per tick.
        self._odom_sub = (self if self.lockstep else self._inbox).create_subscription(
            TOPICS["odom"].msg_type, TOPICS["odom"].name, self._on_odom if self.lockstep else (lambda _: None),
            TOPICS["odom"].live_qos, raw=True)
        if not self.lockstep:
            self.create_timer(PACED_BATCH_PERIOD, self._on_paced_batch, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._command_sub = self._inbox.create_subscription(TOPICS["rotor_cmd"].msg_type, TOPICS["rotor_cmd"].name,
                                                            lambda _: None, TOPICS["rotor_cmd"].live_qos, raw=True)
        # Paced: the command a late step held instead of its tick's own (the plant says which).
        held = TOPICS["held_command"]
        self._held_sub = None if self.lockstep else self._inbox.create_subscription(
            held.msg_type, held.name, lambda _: None, held.event_qos, raw=True)
        self._held: dict[int, np.ndarray] = {}  # paced: stamp of a late step's tick → the command held
        self.held_commands = 0  # paced: states paired with the command their step held (not their tick's)
        self.command_polls = 0  # lockstep: states that came before the previous tick's command
        self.create_subscription(TOPICS["sim_status"].msg_type, TOPICS["sim_status"].name, self._on_sim_status,
                                 TOPICS["sim_status"].live_qos)
        # In sim time the node's clock follows the stamps of the states it accepts (the plant's
        # /clock carries the same ones): one reader and one callback fewer per tick.
        self._sim_clock = StampClock(self)
        self.create_service(Trigger, "~/inject", self._srv_inject)
        self.create_service(Trigger, "~/recover", self._srv_recover)

        self.health = np.ones(4)
        self._arm_schedule()
        self.injected_rotor = 0
        self.injected_health = 1.0
        self.injected_time: float | None = None
        self.recovered_time: float | None = None
        self.announced_rotor = 0
        self.announced_time: float | None = None
        self.detected_rotor = 0
        self.detected_time: float | None = None
        self.evidence = None
        self.false_alarms = 0
        self._pending_inject: tuple[int, float] | None = None
        self._pending_recover = False

        self._odoms: dict[int, np.ndarray] = {}  # stamp → measured body rates
        self._odom_seen: dict[int, int] = {}  # stamp → times received (resends)
        self._commands: dict[int, np.ndarray] = {}
        self._last_stamp = -1
        self._outputs: list[tuple] = []  # what the last state processed set: (tick, (health, DiagnosisRecord))
        self._resend: list[tuple] = []  # what the state before it set (the last state's own tick)
        # Health and diagnosis every tick only where someone waits for them (lockstep with
        # lockstep.wait_for_fault_manager); else as events (see _publish_events).
        self.per_tick = self.lockstep and self.settings.wait_for_fault_manager
        self._events_tick = -EVENT_REFRESH_TICKS  # tick of the last refresh
        self._events_health: tuple | None = None
        self._events_key: tuple | None = None
        self._status_dirty = True
        self.processed = 0
        self.skipped_states = 0  # paced: states never processed because a newer one was waiting (stale)
        self.dropped = 0  # malformed odometry / rotor commands ignored
        self.run_ended = False
        self._last_odom_wall: float | None = None
        self._silence_reported = False
        self.create_timer(0.1, self._on_watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._publish_status(0)
        self.get_logger().info(
            f"announce: {self.settings.announce}; schedule: "
            + (f"M{sc.fault.rotor} health {sc.fault.health} at {sc.fault.time} s" if sc.fault.active else "no fault")
            + f"; detection latency bound {self.params.diagnoser.latency_bound(self.period) * 1e3:.3g} ms")

    # --- parameters and services --------------------------------------------------------------

    def _arm_schedule(self) -> None:
        self.schedule = self.scenario.fault
        self._schedule_done = not self.schedule.active
        self._recovery_done = self.settings.recovery_time < 0

    def _on_params(self, changed, validated) -> None:
        self.scenario = validated.scenario
        self.settings = validated.settings
        if any(k.startswith("fault.") for k in changed):
            self._arm_schedule()
            self.get_logger().info(f"fault schedule re-armed: {self.schedule}, "
                                   f"recovery {self.settings.recovery_time} s")
        if "diagnoser.announce" in changed:
            self.get_logger().info(f"announce mode: {self.settings.announce}")
            self._status_dirty = True

    def _srv_inject(self, request, response):
        rotor, health = self.scenario.fault.rotor, self.scenario.fault.health
        if rotor == 0:
            response.success = False
            response.message = "fault.rotor is 0 (no fault): set it to 1..4 (and fault.health) first"
            return response
        self._pending_inject = (rotor, health)
        response.success = True
        response.message = f"M{rotor} health {health} will be injected at the next tick"
        return response

    def _srv_recover(self, request, response):
        self._pending_recover = True
        response.success = True
        response.message = "every rotor's health will be restored to 1 at the next tick"
        return response

    # --- inputs -------------------------------------------------------------------------------

    def destroy_node(self):
        if self._inbox is not None:
            self._inbox.destroy_node()
            self._inbox = None
        return super().destroy_node()

    def _take_commands(self) -> None:
        """Every rotor command waiting in the inbox (cheap: each is stored by stamp), and, paced,
        every command the plant held over a late step."""
        for m in take_pending(self._command_sub):
            self._receive_command(m, process=False)
        if self._held_sub is not None:
            for m in take_pending(self._held_sub):
                self._receive_command(m, process=False, store=self._held)

    def _take_and_process(self) -> None:
        self._take_commands()
        self._try_process()

    def _receive_command(self, msg, process: bool = True, store: dict | None = None) -> None:
        """Store one valid rotor command by stamp in ``store`` (the commands answered; or the held
        ones), and process what it completes, if ``process``."""
        try:  # raw bytes (cdr.rotor_command), or a message
            stamp, thrusts = cdr.rotor_command(msg)
        except cv.ConversionError as exc:
            self.dropped += 1
            self.get_logger().warning(f"ignoring a rotor command: {exc}", throttle_duration_sec=1.0)
            return
        if not cv.all_finite(thrusts):
            self.dropped += 1
            self.get_logger().warning(f"ignoring a rotor command with non-finite effort {thrusts.tolist()}",
                                      throttle_duration_sec=1.0)
            return
        if stamp >= self._last_stamp - self.period_ns:
            (self._commands if store is None else store)[stamp] = thrusts
        if process:
            self._try_process()

    def _on_sim_status(self, msg) -> None:
        try:
            record = cv.record_from_message(msg, SimStatusRecord)
        except cv.ConversionError:
            return
        ended = record.state == "ended"
        if ended and not self.run_ended and self.command_polls:
            self.get_logger().info(f"the run ended: {self.command_polls} of {self.processed} states came before the "
                                   f"previous tick's command (waited for it)")
        self.run_ended = ended

    def _on_watchdog(self) -> None:
        if self.lockstep and self._odoms:
            self._take_and_process()  # a state still waiting for the previous tick's command
        if self._last_odom_wall is None or self._silence_reported or self.run_ended:
            return
        limit = max(self.settings.stale_timeout, 2.0 * self.settings.resend_period)
        age = time.monotonic() - self._last_odom_wall
        if age > limit:
            self._silence_reported = True
            self.get_logger().warning(f"no odometry for {age:.3g} s (limit {limit:.3g} s): the plant is silent; "
                                      f"diagnosis paused at {self._last_stamp * 1e-9:.6g} s")

    def _make_diagnoser(self) -> ResidualDiagnoser | CompiledResidualDiagnoser:
        """The residual diagnoser; its compiled twin (same test, same float operations in the same order)
        with ``sim.engine: compiled``, as the headless runner's compiled loop uses, so a lockstep run's
        detections are the headless run's bit for bit (the numpy reference agrees but for a test value
        within rounding of its threshold), at ~5 instead of ~55 µs per tick. Warmed up here."""
        sc = self.scenario
        args = (sc.vehicle, sc.rotors, sc.control_period, self.params.diagnoser)
        hover = sc.vehicle.hover_thrust / 4.0
        if resolve_engine(sc.params.get("sim.engine")) == "compiled":
            from ftquad_sim.compiled_diagnosis import CompiledResidualDiagnoser

            CompiledResidualDiagnoser(*args, initial_thrust=hover).update(np.zeros(3), None)
            return CompiledResidualDiagnoser(*args, initial_thrust=hover)
        return ResidualDiagnoser(*args, initial_thrust=hover)

    def _odom_view(self, data: bytes):
        """The odometry of a raw sample (a view with the message's fields), or None (dropped)."""
        msg = cdr.odometry_or_warn(data, self.get_logger())
        if msg is None:
            self.dropped += 1
        return msg

    def _on_odom(self, data: bytes) -> None:
        """Lockstep: one state (with the commands that came before it)."""
        msg = self._odom_view(data)
        if msg is None:
            return
        self._take_commands()  # the commands that came before this state
        self._receive_odom(msg)
        if self._odoms:  # tick k-1's command is not in yet: poll the inbox (then watchdog, resend)
            self.command_polls += 1
            poll(self._take_and_process, lambda: not self._odoms)

    def _on_paced_batch(self) -> None:
        """Paced: the states that came since the last batch, in order (consecutive ticks: no gap for
        the diagnoser), each with the commands in by now; more than PACED_BATCH_MAX is a backlog,
        only the newest PACED_BATCH_MAX are processed (the others counted in skipped_states)."""
        batch = take_pending(self._odom_sub, convert=self._odom_view)
        if not batch:
            return
        self._take_commands()
        if len(batch) > PACED_BATCH_MAX:
            self.skipped_states += len(batch) - PACED_BATCH_MAX
            batch = batch[-PACED_BATCH_MAX:]
        for msg in batch:
            self._receive_odom(msg)

    def _receive_odom(self, msg) -> bool:
        """Handle one odometry message; True if it was taken (processed or answered from the cache)."""
        self._last_odom_wall = time.monotonic()
        if self._silence_reported:
            self._silence_reported = False
            self.get_logger().info("odometry is back")
        stamp = cv.ns_from_time(msg.header.stamp)
        if stamp < self._last_stamp:
            return False
        if stamp == self._last_stamp:
            self._republish()
            return True
        try:
            cv.check_odometry(msg)  # the body rates are all it reads of the state
        except cv.ConversionError as exc:
            # Refused before it can claim its stamp: the plant's valid state for it still counts.
            self.dropped += 1
            self.get_logger().warning(f"ignoring odometry at {stamp * 1e-9:.6g} s: {exc}", throttle_duration_sec=1.0)
            return False
        rates = msg.twist.twist.angular
        omega = np.array([rates.x, rates.y, rates.z])
        self._sim_clock.advance(stamp)
        self._odoms[stamp] = omega
        self._odom_seen[stamp] = self._odom_seen.get(stamp, 0) + 1
        self._try_process()
        return True

    def _try_process(self) -> None:
        while self._odoms:
            stamp = min(self._odoms)
            previous = stamp - self.period_ns
            have_command = previous in self._commands
            if self.lockstep and stamp > 0 and not have_command and self._odom_seen[stamp] < 2:
                return  # wait for tick k−1's command (a resend of the tick means it was lost)
            if not self.lockstep and len(self._odoms) > 1:
                # paced: only the newest state matters; older ones are gaps
                del self._odoms[stamp]
                self._odom_seen.pop(stamp, None)
                continue
            omega = self._odoms.pop(stamp)
            self._odom_seen.pop(stamp, None)
            command = self._commands.get(previous) if stamp > 0 else None
            if not self.lockstep:
                held = self._held.pop(previous, None)
                if self._last_stamp >= 0 and previous != self._last_stamp:
                    command = None  # a gap since the last state processed restarts the window
                elif held is not None:  # the step from tick k-1 held an older command: that one acted
                    command = held
                    self.held_commands += 1
            if self.lockstep and stamp > 0 and command is None:
                self.get_logger().warning(f"no rotor command for t = {previous * 1e-9:.6g} s: residual window restarts")
            self._process(stamp, omega, command)
            for store in (self._commands, self._held):
                for old in [k for k in store if k < stamp]:
                    del store[old]

    # --- one tick -----------------------------------------------------------------------------

    def _process(self, stamp: int, omega: np.ndarray, previous_command: np.ndarray | None) -> None:
        """Tick k's state (its stamp, measured ω, tick k−1's command): the diagnosis of tick k, then
        the health and diagnosis in force at tick k + 1 (and, for the first state, tick k's own)."""
        k = int(round(stamp / self.period_ns))
        t = k * self.period
        first = self.processed == 0
        self._last_stamp = stamp
        self.processed += 1
        # (tick, its outputs) this state sets; the previous state's set this tick's (a resend needs them)
        self._resend = self._outputs[-1:]
        self._outputs = [(k, self._tick_outputs(k, None))] if first else []  # nothing before it set tick k's
        # diagnosis (no truth) of tick k's state
        step = self.diagnoser.update(omega, previous_command)
        if step.detected_now:
            self.detected_rotor = self.diagnoser.detected_rotor
            self.detected_time = t
            self.evidence = step
            if self.injected_rotor != self.detected_rotor or self.recovered_time is not None:
                self.false_alarms += 1
                self.get_logger().error(f"diagnoser: M{self.detected_rotor} detected at {t:.6g} s but "
                                        f"{'no rotor' if not self.injected_rotor else f'M{self.injected_rotor}'} "
                                        f"was injected (false alarm)")
            else:
                latency = t - self.injected_time
                self.get_logger().info(f"diagnoser: M{self.detected_rotor} failure detected at {t:.6g} s "
                                       f"({latency * 1e3:.3g} ms after injection; loss {step.loss_estimate:.2f}, "
                                       f"match {step.match:.3f}, {step.significance:.1f} σ)")
            self._status_dirty = True
        self._outputs.append((k + 1, self._tick_outputs(k + 1, step)))
        if self.per_tick:
            self._publish_outputs(self._outputs)
        else:
            for j, (health, diagnosis) in self._outputs:
                self._publish_events(j, j * self.period_ns, health, diagnosis)
        if self._status_dirty:
            self._publish_status((k + 1) * self.period_ns)

    def _tick_outputs(self, k: int, step) -> tuple[tuple, DiagnosisRecord]:
        """Tick k's health (the injection's truth) and diagnosis. ``step``: the diagnoser's step of
        tick k − 1's state (None: before any), whose detection is announced from tick k on."""
        t = k * self.period
        eps = 1e-9 * self.period
        stamp = k * self.period_ns
        # injection (truth)
        if not self._schedule_done and t + eps >= self.schedule.time:
            self._schedule_done = True
            # On time: the scheduled time itself (as the headless runner reports it); a schedule
            # re-armed with a time already past injects now.
            when = self.schedule.time if t - self.schedule.time < self.period else t
            self._inject(self.schedule.rotor, self.schedule.health, when, "schedule")
        if self._pending_inject is not None:
            rotor, health = self._pending_inject
            self._pending_inject = None
            self._inject(rotor, health, t, "service")
        if not self._recovery_done and self.injected_rotor and t + eps >= self.settings.recovery_time:
            self._recovery_done = True
            self._recover(t)
        if self._pending_recover:
            self._pending_recover = False
            self._recover(t)
        health = tuple(self.health.tolist())  # Python floats (the health array is float64)
        # announcement
        delay = self.scenario.fault.detection_delay
        if self.settings.announce == "injected":
            if (self.injected_rotor and self.recovered_time is None and self.announced_rotor != self.injected_rotor
                    and t + eps >= self.injected_time + delay):
                self._announce(self.injected_rotor, t)
            elif self.recovered_time is not None and self.announced_rotor and t + eps >= self.recovered_time + delay:
                self._announce(0, t)
        elif step is not None and step.detected_now and self.announced_rotor == 0:
            self._announce(self.detected_rotor, t)
        diagnosis = DiagnosisRecord(
            stamp_ns=stamp,
            announced_rotor=self.announced_rotor,
            announced_time=self.announced_time,
            announce_mode=self.settings.announce,
            **({} if step is None else dict(best_rotor=step.best_rotor, loss_estimate=step.loss_estimate,
                                            match=step.match, significance=step.significance,
                                            persistence=step.persistence)),
        )
        return health, diagnosis

    def _publish_events(self, k: int, stamp: int, health: tuple, diagnosis: DiagnosisRecord) -> None:
        """Paced (nobody waits for these per tick): the health when it changes, the diagnosis when
        what the follower acts on or a detection's evidence changes (announced rotor and time,
        best rotor, persistence), both at least every ``EVENT_REFRESH_TICKS`` ticks."""
        refresh = k - self._events_tick >= EVENT_REFRESH_TICKS
        if refresh or health != self._events_health:
            self._pub["rotor_health"].publish(_health_bytes(stamp, health))
        key = (diagnosis.announced_rotor, diagnosis.announced_time, diagnosis.best_rotor, diagnosis.persistence)
        if refresh or key != self._events_key:
            self._pub["diagnosis"].publish(cdr.record_bytes(diagnosis))
        if refresh:
            self._events_tick = k
        self._events_health, self._events_key = health, key

    def _publish_outputs(self, outputs: list[tuple]) -> None:
        """Lockstep: each tick's diagnosis, then its health (the follower waits for the diagnosis, and
        the plant waits for the follower's command after it anyway)."""
        for k, (health, diagnosis) in outputs:
            self._pub["diagnosis"].publish(cdr.record_bytes(diagnosis))
            self._pub["rotor_health"].publish(_health_bytes(k * self.period_ns, health))

    def _republish(self) -> None:
        """A resent state (lockstep): its own tick's health and diagnosis (which the state before set:
        a follower restarted since, or a lost message, needs them) and the next tick's, again."""
        if self.per_tick:
            self._publish_outputs(self._resend + self._outputs)

    def _inject(self, rotor: int, health: float, when: float, source: str) -> None:
        self.health = np.ones(4)
        self.health[rotor - 1] = health
        self.injected_rotor, self.injected_health, self.injected_time = rotor, float(health), float(when)
        self.recovered_time = None
        self._status_dirty = True
        self.get_logger().warning(f"injecting ({source}): M{rotor} health {health} at {when:.6g} s")

    def _recover(self, when: float) -> None:
        self.health = np.ones(4)
        self.recovered_time = float(when)
        self._status_dirty = True
        self.get_logger().warning(f"recovery: every rotor healthy from {when:.6g} s")

    def _announce(self, rotor: int, when: float) -> None:
        self.announced_rotor, self.announced_time = rotor, float(when)
        if rotor == 0:
            self.diagnoser.clear_detection()
        self._status_dirty = True
        what = f"M{rotor} failed" if rotor else "recovery (four rotors)"
        self.get_logger().warning(f"announcing {what} at {when:.6g} s ({self.settings.announce})")

    def status_record(self, stamp: int) -> FaultStatusRecord:
        ev = self.evidence
        latency = None
        if self.detected_time is not None and self.injected_time is not None and not self.false_alarms:
            latency = self.detected_time - self.injected_time
        return FaultStatusRecord(
            stamp_ns=stamp,
            announce_mode=self.settings.announce,
            injected_rotor=self.injected_rotor,
            injected_health=self.injected_health,
            injected_time=self.injected_time,
            detected_rotor=self.detected_rotor,
            detected_time=self.detected_time,
            detection_latency=latency,
            announced_rotor=self.announced_rotor,
            announced_time=self.announced_time,
            recovered_time=self.recovered_time,
            evidence_loss=None if ev is None else ev.loss_estimate,
            evidence_match=None if ev is None else ev.match,
            evidence_significance=None if ev is None else ev.significance,
            evidence_residual=() if ev is None else ev.residual,
            false_alarms=self.false_alarms,
        )

    def _publish_status(self, stamp: int) -> None:
        self._pub["fault_status"].publish(cv.record_message(self.status_record(stamp)))
        self._status_dirty = False


# health (its four doubles' bytes: -0.0 is not 0.0 in the message) → its message's bytes at any
# stamp: a health holds for runs of ticks
_HEALTH_BYTES: dict[bytes, bytes] = {}
_FOUR_DOUBLES = struct.Struct("<4d")


def _health_bytes(stamp: int, health: tuple) -> bytes:
    """/ftquad/rotor_health's message for the tick stamped ``stamp`` (ns), as CDR bytes."""
    key = _FOUR_DOUBLES.pack(*health)
    data = _HEALTH_BYTES.get(key)
    if data is None:
        if len(_HEALTH_BYTES) >= 64:  # a health that varies (a fault ramp) is not kept forever
            _HEALTH_BYTES.clear()
        data = _HEALTH_BYTES[key] = cdr.record_bytes(RotorHealthRecord(stamp_ns=0, health=health))
    return cdr.restamped(data, stamp)


def main(args: list[str] | None = None) -> int:
    return run_node("fault_manager", FaultManagerNode, RosParameterError, args)


if __name__ == "__main__":
    sys.exit(main())
