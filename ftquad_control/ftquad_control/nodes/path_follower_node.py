"""``path_follower``: the path-following controller as a ROS 2 node.

A thin adapter around :class:`ftquad_control.follower.path_follower.PathFollower`: one ``step`` per
odometry message received, answered with ``/ftquad/rotor_cmd`` (stamped with the odometry's
stamp, which is how the lockstep plant pairs them), ``/ftquad/wrench_cmd`` and
``/ftquad/controller_status``. It runs the nominal law until ``/ftquad/diagnosis`` announces a
failed rotor, then the three-rotor law for that rotor; the switch is bumpless because both laws
share the follower's thrust compensator (τf, τ̇f). A recovery announcement (rotor 0) switches back.
A follower (re)started after an announcement takes the announced rotor from the latched
``/ftquad/fault_status`` before its first step, so even its first command is the right law; the
per-tick diagnosis rules from then on.

In lockstep (``sim.lockstep`` and ``lockstep.wait_for_fault_manager``) the state of tick k is
answered once the diagnosis of tick k has arrived, so the switch happens at the same tick as in
the headless runner. While that diagnosis is on its way the follower already steps the law on
the state with the law in force (in parallel with the fault manager, off the tick's critical
path) and keeps its state from before the step; when the diagnosis keeps the law (every tick but a
switch) its arrival only has the command sent, otherwise the step is undone and taken again with
the announced law: the same command bit for bit. A repeated state stamp (the plant resending a
tick) is answered from the cache, never stepped twice.

Paced (``sim.lockstep: false``) it is a real-time consumer: the states (and diagnoses) that piled
up while a step ran are taken at once and only the newest is answered, the older ones are stale
work (counted in ``skipped_states``); answering them in turn would make every later command as
late as the backlog is long, and the closed loop goes unstable with that delay. The thrust
compensator (τf, τ̇f) then integrates the last u_d over the sim time that really passed between
the states answered (PathFollower.step advances it by one period T; the rest of the interval is
added before the next step), so the controller's state follows sim time, not the number of
messages answered. The projection's warm start λ* needs nothing: it is the last answered state's
closest point, a starting guess, not a quantity integrated in time.

Status records it cannot trust (undecodable, a key missing or repeated, a non-finite number, a
rotor outside 0..4, an unknown state; a diagnosis or simulator status stamped before the last
state answered, or ahead of any state the plant can have sent) are dropped with a throttled
warning and never acted on.

Start-up: the command publisher is created only once the follower is built and warmed up (the
plant starts the run when it sees it). Before that, while numba compiles the kernels on a cold cache
(the first run of an install, a minute or more), a thread publishes a holding
``/ftquad/controller_status`` (stamp 0, note ``compiling numba kernels (first run), N s``) every
second from 2 s on, so the plant knows the follower is alive and keeps waiting for it.

It never publishes NaN: a state that is non-finite or breaks the contract is not answered (the
status says why); a singular linearization is reported in the status (law status flags and a
note) and the follower's command stays finite and within the rotor limits. No new odometry for
``controller.stale_timeout`` s of wall time (in lockstep at least two ``lockstep.resend_period``:
the plant resends an unanswered tick) is reported as stale (unless ``/ftquad/sim_status`` says the
run has ended).

    ros2 run ftquad_control path_follower --ros-args --params-file config/paper.yaml
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time

import numpy as np
from ftquad_msgs_py.param_schema import NodeParameters, RosParameterError
from ftquad_msgs_py.sim_clock import StampClock
from ftquad_msgs_py.trace import tracer
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from ftquad_control.compiled import EngineError
from ftquad_control.headless import build_follower, scenario_engine
from ftquad_control.laws.transverse_feedback import LawStatus
from ftquad_control.scenario import validate
from ftquad_msgs_py import (
    TOPICS,
    ControllerStatusRecord,
    DiagnosisRecord,
    FaultStatusRecord,
    SimStatusRecord,
    cdr,
    handle_newest,
    pop_due,
    run_node,
    take_pending,
)
from ftquad_msgs_py import converters as cv

__all__ = ["PathFollowerNode", "main", "PATH_SAMPLES"]

#: Points of the /ftquad/path message.
PATH_SAMPLES = 2000
#: Odometry stamped more than this after the last state answered is refused (sim time, ns): a
#: plant sends consecutive ticks, and one bogus far-future stamp would otherwise make every later
#: state look "older than the last one answered".
MAX_STAMP_JUMP_NS = 1_000_000_000
#: Paced: diagnoses kept waiting for a state of their tick at most (one is sent per change or per
#: 25 ticks; the newest due at a step is the one in force, so dropping the oldest loses none).
MAX_DUE_DIAGNOSES = 256
ROTORS = (0, 1, 2, 3, 4)  # 0: none
ANNOUNCE_MODES = ("injected", "diagnosed")
SIM_STATES = ("waiting", "running", "ended")
#: While the follower is being built (the compiled engine compiling its kernels on a cold cache):
#: a holding status every this many s of wall time (see _startup_heartbeat), from STARTUP_GRACE s on.
STARTUP_HEARTBEAT = 1.0
STARTUP_GRACE = 2.0


#: Lockstep: the order a tick's answer goes out in (and is resent in): the status, which the plant
#: checks for divergence before it steps; the command, which releases the next tick; the wrench.
_ANSWER_ORDER = ("controller_status", "rotor_cmd", "wrench_cmd")


class PathFollowerNode(Node):
    """The path follower. Raises RosParameterError for invalid parameters."""

    def __init__(self, **kwargs):
        super().__init__("path_follower", **kwargs)
        self.params = NodeParameters(self, validate, live_keys={"controller.stale_timeout"}, on_change=self._on_params)
        sc = self.params.scenario
        self.scenario = sc
        self.settings = self.params.settings
        # The status first: while the engine is built (numba compiles its kernels on a cold cache,
        # a minute or more) the plant hears that this follower is alive and keeps waiting for it.
        self._pub = {"controller_status": self.create_publisher(
            TOPICS["controller_status"].msg_type, TOPICS["controller_status"].name, TOPICS["controller_status"].qos)}
        start = time.perf_counter()
        with self._startup_heartbeat():
            self.follower = build_follower(sc, size=1)
            self._warm_up()
        self.get_logger().info(f"{self.follower.engine} engine ready in {time.perf_counter() - start:.2g} s")
        self.wait_diagnosis = self.settings.lockstep and self.settings.wait_for_fault_manager

        # The command publisher only now: the plant starts the run once it sees it.
        self._pub.update({key: self.create_publisher(TOPICS[key].msg_type, TOPICS[key].name, TOPICS[key].qos)
                          for key in ("rotor_cmd", "wrench_cmd", "path")})
        self.paced = not self.settings.lockstep
        # Raw: the odometry is read from its CDR bytes (ftquad_msgs_py.cdr), no message objects built.
        self._odom_sub = self.create_subscription(TOPICS["odom"].msg_type, TOPICS["odom"].name, self._on_odom,
                                                  TOPICS["odom"].live_qos, raw=True)
        # Waited for by stamp in lockstep (a stream); otherwise events, the newest in force (also
        # one sent before this subscription was matched: topics.EVENT_LIVE_QOS).
        diagnosis_qos = TOPICS["diagnosis"].live_qos if self.wait_diagnosis else TOPICS["diagnosis"].event_qos
        self._diagnosis_sub = self.create_subscription(TOPICS["diagnosis"].msg_type, TOPICS["diagnosis"].name,
                                                       self._on_diagnosis, diagnosis_qos, raw=True)
        self.create_subscription(TOPICS["sim_status"].msg_type, TOPICS["sim_status"].name, self._on_sim_status,
                                 TOPICS["sim_status"].live_qos)
        # In sim time the node's clock follows the stamps of the states it accepts (the plant's
        # /clock carries the same ones): one reader and one callback fewer per tick.
        self._sim_clock = StampClock(self)
        # Only until the first step (see _on_fault_status): one entity fewer for the executor after.
        self._fault_status_sub = self.create_subscription(
            TOPICS["fault_status"].msg_type, TOPICS["fault_status"].name, self._on_fault_status,
            TOPICS["fault_status"].live_qos)
        self._diagnosis_seen = False
        self.run_ended = False
        self._trace = tracer("path_follower")

        self._yaw_reference = float(sc.initial_state[2])
        self._pending: dict[int, np.ndarray] = {}  # stamp → state of the odometry (checked, finite)
        self._diagnoses: dict[int, DiagnosisRecord] = {}
        # lockstep: (stamp, law mode, command, step time, follower arrays before) of a step taken
        # while the tick's diagnosis was on its way (_speculate)
        self._speculation: tuple | None = None
        self._latest_diagnosis: DiagnosisRecord | None = None  # paced: the newest received
        # paced: the diagnoses received, kept by stamp until a state of their tick is stepped (the
        # newest one due then is in force; later ones keep waiting)
        self._due_diagnoses: dict[int, DiagnosisRecord] = {}
        self._last_stamp = -1
        self._cache: tuple | None = None
        self._last_odom_wall: float | None = None
        self._stale_reported = False
        self._last_flags = 0
        self.steps = 0
        self.skipped_states = 0  # paced: states never answered because a newer one was waiting (stale)
        self._stepped_stamp = -1  # stamp of the last state the follower stepped (advanced ζ for), ns
        self._last_u_d: np.ndarray | None = None  # u_d of that step, N/s² (held until the next step)
        self.refused = 0  # odometry messages dropped (contract, non-finite, past or far-future stamp)
        self.ignored = 0  # diagnosis and sim_status messages dropped (malformed, past or future stamp)
        self._period_ns = int(round(sc.control_period * 1e9))
        self.step_time = 0.0  # wall time spent in PathFollower.step, s
        self.switches: list[tuple[float, int]] = []  # (sim time, new mode)
        self._publish_path()
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.1, self._on_watchdog, clock=steady)
        self.get_logger().info(
            f"path {sc.path.name}, law {sc.law}, T = {sc.control_period} s; "
            + ("lockstep with the fault manager" if self.wait_diagnosis else "answering every state at once"))

    # --- setup --------------------------------------------------------------------------------

    @contextlib.contextmanager
    def _startup_heartbeat(self):
        """While the body runs (building the follower: numba compiles or loads its kernels), a
        thread publishes a holding ``/ftquad/controller_status`` every ``STARTUP_HEARTBEAT`` s,
        from ``STARTUP_GRACE`` s on (a cached start is over before), saying what the follower is
        doing and for how long: the plant keeps waiting for a follower it hears from (its
        ``lockstep.startup_timeout`` counts from the last of these), and says why in its log."""
        try:
            compiling = scenario_engine(self.scenario) == "compiled"
        except EngineError:
            compiling = False  # build_follower says why
        what = "compiling numba kernels (first run)" if compiling else "building the follower"
        stop = threading.Event()
        start = time.monotonic()
        publisher = self._pub["controller_status"]

        def beat():
            if stop.wait(STARTUP_GRACE):
                return
            self.get_logger().info(f"{what}: the kernels are cached for later runs" if compiling else what)
            while True:
                note = f"{what}, {time.monotonic() - start:.0f} s"
                publisher.publish(cv.record_message(ControllerStatusRecord(stamp_ns=0, holding=True, note=note)))
                if stop.wait(STARTUP_HEARTBEAT):
                    return

        thread = threading.Thread(target=beat, name="path_follower startup heartbeat", daemon=True)
        thread.start()
        try:
            yield
        finally:
            stop.set()
            thread.join()

    def _warm_up(self) -> None:
        """Step a throwaway follower once in every mode before any topic exists, so that the first
        real step (and the first switch) does not stall the loop while the compiled engine
        compiles (a few seconds, once per process)."""
        scratch = build_follower(self.scenario, size=1)
        for rotor in (0, 1, 2, 3, 4):
            scratch.announce_fault(rotor)
            scratch.step(self.scenario.initial_state[None, :])

    def _on_params(self, changed, validated) -> None:
        self.settings = validated.settings

    def _publish_path(self) -> None:
        path = self.scenario.path
        lo, hi = path.lambda_range
        points = np.asarray(path.sample(np.linspace(lo, hi, PATH_SAMPLES)), dtype=float)
        points = points[np.all(np.isfinite(points), axis=1)]
        self._pub["path"].publish(cv.path_message(points, 0))

    # --- inputs -------------------------------------------------------------------------------

    def _ignore(self, topic: str, why: str) -> None:
        self.ignored += 1
        self.get_logger().warning(f"ignoring a {topic} message: {why}", throttle_duration_sec=1.0)

    def _decode(self, msg, cls, finite: tuple[str, ...] | None = None):
        """The record of a status message, or None (dropped with a warning) if it is not trusted
        (``finite``: the float fields that must be finite, default all)."""
        topic = TOPICS[{DiagnosisRecord: "diagnosis", FaultStatusRecord: "fault_status"}.get(cls, "sim_status")].name
        try:  # raw bytes (the diagnosis) or a message
            record, problem = cdr.decode_record(msg, cls, finite)
        except cv.ConversionError as exc:
            self._ignore(topic, str(exc))
            return None
        if problem:
            self._ignore(topic, problem)
            return None
        return record

    def _diagnosis_problem(self, record: DiagnosisRecord) -> str:
        if record.announced_rotor not in ROTORS or record.best_rotor not in ROTORS:
            return f"rotors are 0..4, got announced_rotor {record.announced_rotor}, best_rotor {record.best_rotor}"
        if record.announce_mode not in ANNOUNCE_MODES:
            return f"announce_mode {record.announce_mode!r} is not one of {', '.join(ANNOUNCE_MODES)}"
        stamp, last = record.stamp_ns, self._last_stamp
        if self.wait_diagnosis:
            # In lockstep the plant sends tick k+1 only once tick k is answered, and the fault manager
            # sets tick k+2's diagnosis from tick k+1's state.
            if stamp < last:
                return f"stamped {stamp * 1e-9:.6g} s, before the last state answered ({last * 1e-9:.6g} s)"
            if last >= 0 and stamp > last + 2 * self._period_ns:
                return f"stamped {stamp * 1e-9:.6g} s, ahead of any state the plant can have sent " \
                       f"(last answered {last * 1e-9:.6g} s)"
            return ""
        latest = self._latest_diagnosis
        if latest is not None and stamp < latest.stamp_ns:
            return f"stamped {stamp * 1e-9:.6g} s, before the latest diagnosis ({latest.stamp_ns * 1e-9:.6g} s)"
        if last >= 0 and stamp - last > MAX_STAMP_JUMP_NS:
            return f"stamped {stamp * 1e-9:.6g} s, far ahead of the last state answered ({last * 1e-9:.6g} s)"
        return ""

    def _on_fault_status(self, msg) -> None:
        if self.steps or self._diagnosis_seen:
            return  # only a (re)start needs it: the per-tick diagnosis is the authority
        record = self._decode(msg, FaultStatusRecord, finite=())  # only the announced rotor is used
        if record is None or record.announced_rotor not in ROTORS:
            return
        if record.announced_rotor and self.scenario.law == "fault_tolerant" and \
                record.announced_rotor != int(self.follower.mode[0]):
            self.follower.announce_fault(record.announced_rotor)
            self.switches.append((record.stamp_ns * 1e-9, record.announced_rotor))
            self.get_logger().warning(f"resuming with the three-rotor law for failed M{record.announced_rotor} "
                                      f"(latched fault status: announced at {record.announced_time} s)")

    def _on_diagnosis(self, msg) -> None:
        if not self.paced:
            self._receive_diagnosis(msg)
            return
        # Paced: every one waiting, oldest first (events: a few). Each waits for a state of the
        # tick it is in force at (_diagnosis_in_force): the newest may be for a tick not stepped yet.
        for m in [msg, *take_pending(self._diagnosis_sub)]:
            self._receive_diagnosis(m)

    def _receive_diagnosis(self, msg) -> bool:
        """Act on one diagnosis; False if it was dropped (untrusted)."""
        record = self._decode(msg, DiagnosisRecord)
        if record is None:
            return False
        problem = self._diagnosis_problem(record)
        if problem:
            self._ignore(TOPICS["diagnosis"].name, problem)
            return False
        self._diagnosis_seen = True
        if not self.wait_diagnosis:
            due = self._due_diagnoses
            self._latest_diagnosis = due[record.stamp_ns] = record
            if len(due) > MAX_DUE_DIAGNOSES:  # no state for a while: the oldest can never be in force
                del due[min(due)]
        elif record.stamp_ns > self._last_stamp:
            self._diagnoses[record.stamp_ns] = record
            self._try_step()
        return True

    def _check_odometry(self, msg) -> tuple[np.ndarray | None, str]:
        """The state of an odometry message and "", or None and why it cannot be stepped. Decoded
        once per message: the state is what _step uses."""
        try:
            state = cv.state_from_odometry(msg, self._yaw_reference)
        except cv.ConversionError as exc:
            return None, f"odometry breaks the contract: {exc}"
        if not cv.all_finite(state):
            return None, "non-finite odometry"
        return state, ""

    def _odom_view(self, data: bytes):
        """The odometry of a raw sample (a view with the message's fields), or None (refused)."""
        msg = cdr.odometry_or_warn(data, self.get_logger())
        if msg is None:
            self.refused += 1
        return msg

    def _on_odom(self, data: bytes) -> None:
        msg = self._odom_view(data)
        if msg is None:
            return
        self._trace("odom_in", cv.ns_from_time(msg.header.stamp))
        if not self.paced:
            self._receive_odom(msg)
            return
        # Paced: answer the newest state waiting; the older ones are stale work (a newest state that
        # cannot be answered falls back on the one before it).
        self.skipped_states += handle_newest(msg, self._odom_sub, self._receive_odom, convert=self._odom_view)

    def _receive_odom(self, msg) -> bool:
        """Handle one odometry message; True if it was answered (stepped, or from the cache)."""
        stamp = cv.ns_from_time(msg.header.stamp)
        # A bad message is refused before it can claim its stamp: a valid state with the same
        # stamp (the plant's own, or its resend) is still answered.
        state, problem = self._check_odometry(msg)
        if problem:
            self.refused += 1
            self._refuse(stamp, problem)
            return False
        if self._last_stamp >= 0 and stamp - self._last_stamp > MAX_STAMP_JUMP_NS:
            self.refused += 1
            self.get_logger().warning(f"ignoring odometry from the far future ({stamp * 1e-9:.6g} s, more than "
                                      f"{MAX_STAMP_JUMP_NS * 1e-9:g} s after the last one answered at "
                                      f"{self._last_stamp * 1e-9:.6g} s)", throttle_duration_sec=1.0)
            return False
        self._last_odom_wall = time.monotonic()
        if self._stale_reported:
            self._stale_reported = False
            self.get_logger().info("odometry is back")
        if stamp == self._last_stamp and self._cache is not None:
            for key, out in zip(_ANSWER_ORDER, self._cache, strict=True):
                self._pub[key].publish(out)
            return True
        if stamp < self._last_stamp:
            self.refused += 1
            self.get_logger().warning(f"ignoring odometry older than the last one answered "
                                      f"({stamp * 1e-9:.6g} s < {self._last_stamp * 1e-9:.6g} s)",
                                      throttle_duration_sec=1.0)
            return False
        self._pending[stamp] = state
        self._sim_clock.advance(stamp)
        self._try_step()
        return True

    def _on_sim_status(self, msg) -> None:
        record = self._decode(msg, SimStatusRecord)
        if record is None:
            return
        stamp, last = record.stamp_ns, self._last_stamp
        problem = ""
        if record.state not in SIM_STATES:
            problem = f"state {record.state!r} is not one of {', '.join(SIM_STATES)}"
        elif record.state == "ended" and not record.reason:
            problem = "the run ended without a reason"
        elif record.tick < 0:
            problem = f"tick {record.tick} < 0"
        elif stamp < last and record.state == "running" and last - stamp <= MAX_STAMP_JUMP_NS:
            # The plant's periodic status and the states it sends next travel on different topics,
            # and the follower may take the next state first (paced, or in lockstep when both wait
            # in one executor spin: the odometry callback runs first). A stale "running" is nothing
            # to act on and no anomaly: dropped without a warning (issue 10: healthy runs warned).
            return
        elif stamp < last:  # the plant's tick is never behind a state it sent
            problem = f"stamped {stamp * 1e-9:.6g} s, before the last state answered ({last * 1e-9:.6g} s)"
        elif last >= 0 and stamp - last > MAX_STAMP_JUMP_NS:
            problem = f"stamped {stamp * 1e-9:.6g} s, far ahead of the last state answered ({last * 1e-9:.6g} s)"
        if problem:
            self._ignore(TOPICS["sim_status"].name, problem)
            return
        if record.state == "ended" and not self.run_ended:
            self.run_ended = True  # no new odometry is expected: not stale
            self.get_logger().info(f"the plant ended the run ({record.reason}) at {record.sim_time:.6g} s; "
                                   f"{self.steps} commands sent")
        elif record.state != "ended":
            self.run_ended = False

    def _on_watchdog(self) -> None:
        if self._last_odom_wall is None or self._stale_reported or self.run_ended:
            return
        age = time.monotonic() - self._last_odom_wall
        limit = self.settings.stale_timeout
        if not self.paced:
            # A lockstep plant sends an unanswered tick again after lockstep.resend_period: one lost
            # message (a start whose writers were not matched yet) is a gap of a resend period, not
            # a silent plant. The fault manager's watchdog has the same floor.
            limit = max(limit, 2.0 * self.settings.resend_period)
        if age > limit:
            self._stale_reported = True
            note = f"stale odometry: no new state for {age:.3g} s (limit {limit:.3g} s: controller.stale_timeout, " \
                   f"in lockstep at least two lockstep.resend_period); no command sent until it resumes"
            self.get_logger().warning(note)
            self._publish_status_only(self._last_stamp if self._last_stamp >= 0 else 0, note)

    # --- stepping -----------------------------------------------------------------------------

    def _try_step(self) -> None:
        while self._pending:
            if not self.wait_diagnosis:
                stamp = max(self._pending)  # answer the newest state; older ones are stale
                state = self._pending[stamp]
                self._pending.clear()
                self._step(stamp, state, self._diagnosis_in_force(stamp))
                return
            stamp = min(self._pending)
            diagnosis = self._diagnoses.get(stamp)
            if diagnosis is None:
                # Wait for the fault manager's word on this tick, stepping the law meanwhile.
                if self._speculation is not None and self._speculation[0] != stamp:
                    self._roll_back()
                if self._speculation is None and self.steps > 0:
                    self._speculate(stamp, self._pending[stamp])
                return
            state = self._pending.pop(stamp)
            self._step(stamp, state, diagnosis, self._take_speculation(stamp, diagnosis))
            # Done with, or (received before the first state) ahead of any state the plant can send.
            for old in [k for k in self._diagnoses if k <= stamp or k > stamp + 2 * self._period_ns]:
                del self._diagnoses[old]

    def _would_switch(self, diagnosis: DiagnosisRecord | None) -> bool:
        """Whether _apply_announcement would change the law for this diagnosis."""
        if diagnosis is None or not self.scenario.law == "fault_tolerant" and diagnosis.announced_rotor:
            return False
        return diagnosis.announced_rotor != int(self.follower.mode[0])

    def _speculate(self, stamp: int, state: np.ndarray) -> None:
        """Lockstep, while tick k's diagnosis is on its way: step the law on tick k's state with the
        current law now, in parallel with the fault manager, keeping the follower's state from
        before the step. The diagnosis almost always keeps the law (it changes at a switch only):
        then its arrival only has the command sent (:meth:`_take_speculation`); otherwise the state
        is rolled back and the tick stepped again with the announced law, so the command is the
        same bit for bit either way."""
        f = self.follower
        snapshot = {name: value.copy() for name, value in vars(f).items() if isinstance(value, np.ndarray)}
        mode = int(f.mode[0])
        self._trace("step_start", stamp)
        start = time.perf_counter()
        cmd = f.step(state[None, :])
        self._speculation = (stamp, mode, cmd, time.perf_counter() - start, snapshot)

    def _roll_back(self) -> None:
        """Undo a speculative step (the follower's arrays as they were before it)."""
        spec, self._speculation = self._speculation, None
        if spec is not None:
            for name, value in spec[4].items():
                setattr(self.follower, name, value)

    def _take_speculation(self, stamp: int, diagnosis: DiagnosisRecord | None):
        """(command, step time) of the speculative step of ``stamp`` if ``diagnosis`` keeps its law;
        else None, the step undone."""
        spec = self._speculation
        if spec is None:
            return None
        if spec[0] == stamp and spec[1] == int(self.follower.mode[0]) and not self._would_switch(diagnosis):
            self._speculation = None
            return spec[2], spec[3]
        self._roll_back()
        return None

    def _diagnosis_in_force(self, stamp: int) -> DiagnosisRecord | None:
        """Paced: the newest diagnosis received that is in force at tick ``stamp`` (ns), None if
        none came since the last step. One in force from a later tick (the fault manager sets tick
        k+1's from tick k's state) keeps waiting for a state of its tick, while newer ones arrive:
        taking only the newest received, a follower one tick behind the fault manager never acted
        on a stream of diagnoses each stamped a tick ahead of it (persistence changes every tick
        while a detection builds up): a paced paper.yaml run switched laws 0.3-0.7 s late."""
        due = self._due_diagnoses
        if not due:
            return None
        if max(due) - stamp > MAX_STAMP_JUMP_NS:
            # They came before any state (so they could not be checked): never act on them.
            self._ignore(TOPICS["diagnosis"].name, f"stamped {max(due) * 1e-9:.6g} s, far ahead of "
                                                   f"the state answered ({stamp * 1e-9:.6g} s)")
            due.clear()
            self._latest_diagnosis = None
            return None
        in_force = pop_due(due, stamp)
        return None if in_force is None else in_force[1]

    def _apply_announcement(self, diagnosis: DiagnosisRecord | None, stamp: int) -> None:
        if diagnosis is None or not self.scenario.law == "fault_tolerant" and diagnosis.announced_rotor:
            return
        rotor = diagnosis.announced_rotor
        if rotor != int(self.follower.mode[0]):
            self.follower.announce_fault(rotor)
            self.switches.append((stamp * 1e-9, rotor))
            what = f"three-rotor law for failed M{rotor}" if rotor else "nominal law (recovery announced)"
            self.get_logger().warning(f"switching to the {what} at t = {stamp * 1e-9:.6g} s")

    def _step(self, stamp: int, state: np.ndarray, diagnosis: DiagnosisRecord | None, precomputed=None) -> None:
        """Step the follower on ``state`` (decoded and checked finite by _receive_odom);
        ``precomputed``: (command, step time) of a speculative step of this very state and law."""
        self._last_stamp = stamp
        if self._fault_status_sub is not None:
            self.destroy_subscription(self._fault_status_sub)
            self._fault_status_sub = None
        if precomputed is not None:
            cmd, elapsed = precomputed
            self.step_time += elapsed
        else:
            self._apply_announcement(diagnosis, stamp)
            self._trace("step_start", stamp)
            start = time.perf_counter()
            if self.paced:
                self._catch_up(stamp)
            cmd = self.follower.step(state[None, :])
            self.step_time += time.perf_counter() - start
        self.steps += 1
        self._stepped_stamp = stamp
        self._last_u_d = np.array(cmd.inputs[:, 0], dtype=float)
        self._yaw_reference = float(state[2])
        thrusts = cmd.rotor_thrusts[0]
        flags = int(cmd.status[0])
        note = ""
        if flags:
            note = f"law status: {LawStatus(flags).describe()}"
            if flags != self._last_flags:
                self.get_logger().warning(f"t = {stamp * 1e-9:.6g} s: {note}")
        elif self._last_flags:
            self.get_logger().info(f"t = {stamp * 1e-9:.6g} s: linearization regular again")
        self._last_flags = flags
        if not cv.all_finite(thrusts):  # the follower already guarantees this; never send NaN
            self._refuse(stamp, "the law produced a non-finite command")
            return
        numbers = [cmd.distance[0], cmd.speed[0], cmd.arc_length[0], self.follower.lam[0], cmd.yaw_rate[0]]
        if not cv.all_finite(numbers):
            # Unboundedly far from the path: report the largest finite error so the plant ends
            # the run as diverged (never Inf on the wire).
            self._refuse(stamp, "the law's path coordinates are non-finite (state unboundedly far from the path)",
                         transversal_error=float(np.finfo(float).max))
            return
        command = cdr.rotor_bytes(thrusts, stamp)
        if self.paced:
            # The command first, before the status and wrench are even built: the plant's deadline
            # is running (they are for observers and the divergence check, which a paced plant
            # makes a tick later anyway).
            self._pub["rotor_cmd"].publish(command)
            self._trace("cmd_sent", stamp)
        wrench = cv.finite_or_zero(cmd.wrench[0])
        record = ControllerStatusRecord(
            stamp_ns=stamp,
            mode=int(cmd.mode[0]),
            law_status=flags,
            transversal_error=float(cmd.distance[0]),
            speed=float(cmd.speed[0]),
            arc_length=float(cmd.arc_length[0]),
            lam=float(self.follower.lam[0]),
            yaw_rate=float(cmd.yaw_rate[0]),
            det=cv.finite_or_zero(cmd.det[:1])[0],
            saturated=tuple(bool(s) for s in cmd.saturated[0].tolist()),
            holding=False,
            note=note,
        )
        status = cdr.record_bytes(record)
        if self.paced:
            self._cache = (status, command, cdr.wrench_bytes(wrench, stamp))
            self._pub["controller_status"].publish(status)
            self._pub["wrench_cmd"].publish(self._cache[2])
            return
        # Lockstep: the status first (the plant checks divergence on it), then the command, which
        # releases the next tick; the wrench (observers only) after it, off the tick's critical path.
        self._pub["controller_status"].publish(status)
        self._pub["rotor_cmd"].publish(command)
        self._cache = (status, command, cdr.wrench_bytes(wrench, stamp))
        self._pub["wrench_cmd"].publish(self._cache[2])

    def _catch_up(self, stamp: int) -> None:
        """Paced: integrate the compensator over the part of the interval since the last stepped
        state that its step did not cover (that step advanced it by one period T).

        τ̈f = u_d is held at the last step's u_d (the zero-order hold of the law), so the
        compensator ends exactly where one step over the whole interval Δ would have put it:
        τf + τ̇f Δ + u_d Δ²/2 and τ̇f + u_d Δ. Lockstep never gets here (Δ is always T there)."""
        if self._stepped_stamp < 0 or self._last_u_d is None:
            return
        extra = (stamp - self._stepped_stamp - self._period_ns) * 1e-9  # s
        if extra <= 0.0:
            return
        f = self.follower
        u_d = self._last_u_d
        # In place: the compiled engine works on these very arrays.
        f.thrust += f.thrust_rate * extra + 0.5 * u_d * extra * extra
        f.thrust_rate += u_d * extra

    def _refuse(self, stamp: int, note: str, transversal_error: float = 0.0) -> None:
        self.get_logger().warning(f"t = {stamp * 1e-9:.6g} s: {note}; no command sent", throttle_duration_sec=1.0)
        self._publish_status_only(stamp, note, transversal_error)

    def _publish_status_only(self, stamp: int, note: str, transversal_error: float = 0.0) -> None:
        record = ControllerStatusRecord(stamp_ns=max(stamp, 0), mode=int(self.follower.mode[0]), holding=True,
                                        transversal_error=transversal_error, note=note)
        self._pub["controller_status"].publish(cv.record_message(record))


def main(args: list[str] | None = None) -> int:
    return run_node("path_follower", PathFollowerNode, RosParameterError, args)


if __name__ == "__main__":
    sys.exit(main())
