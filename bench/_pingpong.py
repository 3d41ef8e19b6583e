"""A plain rclpy ping-pong with the ftquad pipeline's message flow: the messaging limit of figure 4.

Same nodes (plant, fault manager, path follower, plus the runner's collector), same topics, QoS
and message types, same per-tick dependencies as the lockstep pipeline, with realistic payloads
(built once with the project's converters and only re-stamped): per tick the plant publishes
/clock, the ground truth, the odometry and the applied rotor thrusts; the fault manager answers the
odometry with the rotor health and the diagnosis of the next tick (tick k's state sets tick k+1's:
the fault manager is off the tick's critical path, as the nodes' since session 9; its first answer
also sets its own tick's); the follower answers the odometry, once the diagnosis of its tick is in,
with its status, the rotor command and the wrench; the plant waits for the command and the health
of the tick before the next one; the collector takes what the runner's does, as it does (from an
inbox every 50 ms, or in one process from the publishers: ``PublisherTap``); the follower
and the fault manager read no /clock (as the nodes since session 13). Each class takes the set of
parts of the tick to leave out (``REMOVABLE``; bench/bench_protocol.py).
No computation: what it measures is what rclpy and the middleware cost for this traffic; with the
part ``KERNELS`` (bench_protocol.py's bare rows) the nodes' compiled kernels run on the tick in closed
loop (:class:`TickKernels`), and no other Python of the nodes'. It spins as the nodes do
(``spin_slice``).

Run in one process (``run_in_process``) or as separate processes (``python bench/_pingpong.py
--role plant|fault|follower``), like ``ftquad_run`` and ``ftquad_run --in-process``. ``NullRecorder``
(in the runner's process, as ``ftquad_run --record`` has it; ``--role recorder`` for a process of
its own) adds what recording costs the messaging: every topic taken as the recorder takes it, dropped.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np
from ftquad_msgs_py.bag.publisher_tap import PublisherTap
from ftquad_msgs_py.cdr import odometry_view, restamped, rotor_bytes, rotor_command
from ftquad_msgs_py.node_main import spin_slice
from ftquad_msgs_py.records import ControllerStatusRecord, DiagnosisRecord, FaultStatusRecord, RotorHealthRecord
from ftquad_msgs_py.sim_clock import StampClock
from ftquad_sim.nodes._inbox import inbox_node, poll
from rclpy.node import Node
from rclpy.parameter import Parameter

from ftquad_msgs_py import TOPICS, make_executor, take_pending
from ftquad_msgs_py import converters as cv

PERIOD_NS = 2_000_000  # the 2 ms control period
#: What the plant publishes per tick, in the node's order (the odometry the peers answer first).
PLANT_KEYS = ("odom", "clock", "ground_truth", "rotor_thrust")
#: Parts of the tick the ping-pong can leave out, in the order bench/bench_protocol.py removes them:
#: the /clock readers of the follower and the fault manager; /clock on all but every 10th tick; the
#: observers' applied thrusts and wrench; the plant's read of the status; the ground truth, the
#: status and the collector (what is left is session 13's "deterministic floor"); the diagnosis; the health.
REMOVABLE = ("clock_unread", "clock10", "no_observers", "no_status_read", "floor", "no_diagnosis", "no_health")
#: Further parts, removed only in bench/bench_protocol.py's proposal rows: the collector takes no
#: per-tick stream (only the latched statuses: a run measured by the plant's own figures).
#: the fault manager a tick further ahead (tick k's state sets tick k+2's outputs, so the loop
#: rarely waits for them).
#: /clock not published (nobody subscribes to it in these runs: a volatile topic, so skipping it then is
#: not observable).
PROPOSAL_PARTS = ("no_collector", "fm_ahead", "clock_unsubscribed")
#: Not a part removed but one added (bench_protocol.py's bare rows): each node also does on the tick
#: the computation any implementation of it has to do there, on the nodes' wire (:class:`TickKernels`).
KERNELS = "kernels"
#: Today's tick: the follower and the fault manager read no /clock (ftquad_msgs_py.sim_clock).
TODAY = frozenset({"clock_unread"})


def _messages() -> dict:
    state = np.array([0.01, -0.02, 1.3, 0.1, -0.05, 9.5, 1.2, 0.4, 3.9, 0.3, -0.1, 0.05])
    return {
        "clock": cv.clock_message(0),
        "ground_truth": cv.odometry_from_state(state, 0),
        "odom": cv.odometry_from_state(state, 0),
        "rotor_thrust": cv.rotor_message([10.9, 0.0, 12.3, 9.8], 0),
        "rotor_health": cv.record_message(RotorHealthRecord(0, (1.0, 0.0, 1.0, 1.0))),
        "diagnosis": cv.record_message(DiagnosisRecord(0, 2, 0.0, "injected", 2, 0.98, 0.99, 42.0, 12)),
        "rotor_cmd": cv.rotor_message([10.9, 0.0, 12.3, 9.8], 0),
        "wrench_cmd": cv.wrench_message([44.03, 0.12, -0.03, 0.2], 0),
        "controller_status": cv.record_message(ControllerStatusRecord(0, 2, 0, 0.0123, 0.2999, 12.3456, 8.73,
                                                                      9.49, -0.0123, (False,) * 4)),
        "fault_status": cv.record_message(FaultStatusRecord(0, "injected", 2, 0.0, 0.0, 0, None, None, 2, 0.0)),
    }


def _scenario():
    from _common import ROOT
    from ftquad_control.scenario import Scenario

    return Scenario.from_file(ROOT / "config" / "paper.yaml")


class TickKernels:
    """The computation on the tick that no implementation of the nodes can leave out (``KERNELS``):
    paper.yaml's compiled plant, path follower and residual diagnoser (the nodes' own engines), in
    closed loop, with the conversions of the messages they read and write on the nodes' wire.

    * plant: reads the command's thrusts (``cdr.rotor_command``), steps the plant over the tick
      (``sim.plant_step`` substeps) and writes the odometry of the measured state and the ground
      truth as the node does (``plant_simulator_node.odometry_and_truth``);
    * follower: reads the odometry (``cdr.odometry_view``, ``converters.state_from_odometry``), steps
      the path follower and writes the thrusts it computed (``cdr.rotor_bytes``);
    * fault manager: reads the state's body rates and the newest command and steps the diagnoser.

    paper.yaml's fault (M2 lost at 0 s, announced) is in force from the first tick, so the follower
    runs the three-rotor law as in the pipeline. Everything else the nodes do per tick (checks,
    records, logs, watchdogs, traces) is not here: a ping-pong with these kernels bounds any
    deterministic pipeline built on them. One role's kernel is built per process (``role``)."""

    def __init__(self, role: str):
        sc = _scenario()
        self.role = role
        self.yaw: float | None = None
        self.command: np.ndarray | None = None  # the newest thrusts read (plant, fault manager), N
        self.steps = 0  # kernel steps taken
        fault = sc.fault if sc.fault.rotor and sc.fault.time == 0.0 else None
        if role == "plant":
            from ftquad_sim.compiled_plant import CompiledPlant

            self.plant = CompiledPlant(sc.plant_vehicle, sc.plant_rotors, sc.initial_state, sc.noise)
            if fault:
                health = np.ones(4)
                health[fault.rotor - 1] = fault.health
                self.plant.set_health(health)
            self.substeps, self.plant_step = round(sc.control_period / sc.plant_step), sc.plant_step
        elif role == "follower":
            from ftquad_control.headless import build_follower

            self.follower = build_follower(sc, size=1)
            if fault and sc.law == "fault_tolerant":
                self.follower.announce_fault(fault.rotor)
        else:
            from ftquad_control.headless import diagnoser_params
            from ftquad_sim.compiled_diagnosis import CompiledResidualDiagnoser

            self.diagnoser = CompiledResidualDiagnoser(sc.vehicle, sc.rotors, sc.control_period,
                                                       diagnoser_params(sc),
                                                       initial_thrust=sc.vehicle.hover_thrust / 4.0)

    # plant
    def read_command(self, msg) -> None:
        self.command = rotor_command(msg)[1]

    def step_plant(self) -> None:
        for _ in range(self.substeps):
            self.plant.step(self.command, self.plant_step)
        self.steps += 1

    def odometry(self, ns: int) -> tuple[bytes, bytes]:
        """The tick's (odometry, ground truth) bytes, as the plant node writes them."""
        from ftquad_sim.nodes.plant_simulator_node import odometry_and_truth

        return odometry_and_truth(self.plant, ns)

    # follower
    def answer(self, msg, ns: int) -> bytes:
        state = cv.state_from_odometry(odometry_view(msg), self.yaw)
        self.yaw = float(state[2])
        command = self.follower.step(state[None, :])
        self.steps += 1
        return rotor_bytes(command.rotor_thrusts[0], ns)

    # fault manager
    def read_commands(self, commands: list) -> None:
        for data in commands:
            self.read_command(data)

    def diagnose(self, msg) -> None:
        rate = odometry_view(msg).twist.twist.angular
        self.diagnoser.update(np.array([rate.x, rate.y, rate.z]), self.command)
        self.steps += 1


def _stamp(msg, ns: int):
    t = cv.time_from_ns(ns)
    if hasattr(msg, "clock"):
        msg.clock = t
    elif hasattr(msg, "header"):
        msg.header.stamp = t
    return msg


#: The wire: raw CDR bytes both ways (each message serialized once and re-stamped, the stamp read
#: from the bytes), as the nodes' hot messages are (``ftquad_msgs_py.cdr``) and the cheapest rclpy
#: does (about 1.8× the typed exchange's rate here, session 14); or, with ``--typed`` in a role's
#: process, typed messages (rclpy serializes each publish and builds a message per delivery), the
#: wire of every ping-pong before session 14.
RAW = True


def stamp_of(msg) -> int:
    """The header (or /clock) stamp of a message as received, ns."""
    return cv.stamp_from_cdr(msg) if msg.__class__ is bytes else cv.ns_from_time(msg.header.stamp)


class _Base(Node):
    def __init__(self, name: str, sim_time: bool, lean: bool):
        overrides = [Parameter("use_sim_time", value=True)] if sim_time else []
        super().__init__(name, parameter_overrides=overrides, start_parameter_services=not lean)
        self.raw = RAW
        self.msgs = _messages()
        if self.raw:
            from rclpy.serialization import serialize_message

            self.msgs = {key: serialize_message(msg) for key, msg in self.msgs.items()}
        self.pub = {}
        self.sent: dict[str, int] = {}  # key → messages published
        self.last_sent: dict[str, int] = {}  # key → the stamp of the newest one, ns
        self.taken = 0  # samples taken from drained subscriptions and the tap (dropped)
        self.drained: list = []  # subscriptions of the inbox that drain() empties
        self.tap = None  # a PublisherTap that drain() empties

    def publisher(self, key: str):
        spec = TOPICS[key]
        self.pub[key] = self.create_publisher(spec.msg_type, spec.name, spec.qos)

    def subscribe(self, key: str, callback):
        spec = TOPICS[key]  # as the nodes do: the loop subscribes without the streams' history
        self.create_subscription(spec.msg_type, spec.name, callback, spec.live_qos, raw=self.raw)

    def inbox_subscribe(self, key: str, qos=None, raw: bool | None = None):
        """A subscription the node drains itself (no callback, no wake-up), on the nodes' kind of
        inbox (``ftquad_sim.nodes._inbox.inbox_node``: a second node no executor spins)."""
        if not hasattr(self, "_inbox"):
            self._inbox = inbox_node(self)
        spec = TOPICS[key]
        return self._inbox.create_subscription(spec.msg_type, spec.name, lambda _: None, qos or spec.live_qos,
                                               raw=self.raw if raw is None else raw)

    def drain(self) -> None:
        """Take (and drop) what waits in ``drained`` and the tap."""
        for sub in self.drained:
            self.taken += len(take_pending(sub))
        if self.tap is not None:
            self.taken += len(self.tap.take()[0])

    def destroy_node(self):
        if self.tap is not None:
            self.tap.uninstall()
        if hasattr(self, "_inbox"):
            self._inbox.destroy_node()
        return super().destroy_node()

    def payload(self, key: str, ns: int):
        """What ``send`` publishes for ``key`` at ``ns``: the realistic payload, re-stamped."""
        msg = self.msgs[key]
        return restamped(msg, ns) if self.raw else _stamp(msg, ns)

    def kernels(self, role: str, removed: frozenset[str]) -> TickKernels | None:
        """This role's :class:`TickKernels` if ``removed`` adds them (raw wire only), else None."""
        if KERNELS not in removed:
            return None
        if not self.raw:
            raise ValueError("the kernels read and write the nodes' raw wire: not with --typed")
        return TickKernels(role)

    def send(self, key: str, ns: int) -> None:
        self.pub[key].publish(self.payload(key, ns))
        self.sent[key] = self.sent.get(key, 0) + 1
        self.last_sent[key] = ns


class PingPlant(_Base):
    """Publishes a tick, waits for the command and the health with its stamp, publishes the next."""

    def __init__(self, ticks: int, lean: bool = True, removed: frozenset[str] = TODAY):
        super().__init__("plant_simulator", sim_time=False, lean=lean)
        self.removed = removed
        self.keys = [k for k in PLANT_KEYS if not (k == "rotor_thrust" and "no_observers" in removed
                                                   or k == "ground_truth" and "floor" in removed)]
        for key in self.keys:
            self.publisher(key)
        self.subscribe("rotor_cmd", self._on_cmd)
        # as the plant node: the health and the status wait in an inbox, taken with the command
        self.inbox = []
        if "no_health" not in removed:
            self.inbox.append((self.inbox_subscribe("rotor_health"), self._on_health))
        if "no_status_read" not in removed:
            self.inbox.append((self.inbox_subscribe("controller_status"), lambda msg: None))
        self.ticks, self.tick = ticks, -1
        self.cmd = self.health = -1
        self.start = self.end = None
        self.kernel = self.kernels("plant", removed)
        self._odometry: tuple[bytes, bytes] | None = None  # with the kernels: the tick's odometry, ground truth

    def payload(self, key: str, ns: int):
        if self.kernel is not None and key in ("odom", "ground_truth"):
            if key == "odom":  # published first (PLANT_KEYS): the tick's pair is written with it
                self._odometry = self.kernel.odometry(ns)
            return self._odometry[key == "ground_truth"]
        return super().payload(key, ns)

    def ready(self) -> bool:
        """Both peers read the odometry, someone every other stream (or taps it), the peers' answers
        are published."""
        answers = ["rotor_cmd"] + ["rotor_health"] * ("no_health" not in self.removed) \
            + ["controller_status"] * ("no_status_read" not in self.removed)
        return (self.count_subscribers(TOPICS["odom"].name) >= 2
                and ("no_collector" in self.removed
                     or all(self.count_subscribers(TOPICS[k].name) or PublisherTap.tapped(self.pub[k])
                            for k in self.keys if k not in ("odom", "clock")))
                and all(self.count_publishers(TOPICS[k].name) for k in answers))

    def begin(self) -> None:
        self._publish(0)

    def resend_first(self) -> None:
        """Tick 0 again (see :func:`_run_plant`)."""
        self._publish(0)

    def _publish(self, tick: int) -> None:
        self.tick = tick
        if tick == 1:
            self.start = time.perf_counter()  # the clock runs from tick 0's answer (_run_plant)
        ns = tick * PERIOD_NS
        for key in self.keys:
            if key == "clock" and ("clock10" in self.removed and tick % 10 or "clock_unsubscribed" in self.removed):
                continue
            self.send(key, ns)

    def _on_cmd(self, msg) -> None:
        self.cmd = stamp_of(msg)
        if self.kernel is not None and self.cmd == self.tick * PERIOD_NS:
            self.kernel.read_command(msg)
        # the health was sent before the command, by another process: polled for as the plant does
        poll(self._take_inbox, lambda: not self._waiting_for_health())
        self._advance()

    def _take_inbox(self) -> None:
        for sub, handle in self.inbox:
            for msg in take_pending(sub):
                handle(msg)

    def _waiting_for_health(self) -> bool:
        return "no_health" not in self.removed and self.health < self.tick * PERIOD_NS

    def _on_health(self, msg) -> None:
        self.health = max(self.health, stamp_of(msg))

    def _advance(self) -> None:
        ns = self.tick * PERIOD_NS
        if self.cmd == ns and (self.health >= ns or "no_health" in self.removed):
            if self.tick + 1 >= self.ticks:
                if self.end is None:
                    self.end = time.perf_counter()
                return
            if self.kernel is not None:
                self.kernel.step_plant()
            self._publish(self.tick + 1)

    @property
    def done(self) -> bool:
        return self.end is not None


def _clock_unread(node: _Base, removed: frozenset[str]) -> None:
    """As the nodes do since session 13: no rclpy ``/clock`` reader (``clock_unread`` removed)."""
    if "clock_unread" in removed:
        StampClock(node)


class PingFault(_Base):
    """Answers tick k's odometry with the diagnosis and the health of tick k + 1 (the first one
    also with its own tick's), the diagnosis first, as the fault manager node does."""

    def __init__(self, lean: bool = True, removed: frozenset[str] = TODAY):
        super().__init__("fault_manager", sim_time=True, lean=lean)
        self.removed = removed
        for key in ("rotor_health", "diagnosis", "fault_status"):
            self.publisher(key)
        self.subscribe("odom", self._on_odom)
        self.commands = self.inbox_subscribe("rotor_cmd")  # as the node: taken with each state
        _clock_unread(self, removed)
        self.send("fault_status", 0)
        self.answered = -1
        self.kernel = self.kernels("fault", removed)

    def _on_odom(self, msg) -> None:
        commands = take_pending(self.commands)
        if self.kernel is not None:
            self.kernel.read_commands(commands)  # (a resent or older state too: the command stands)
        ns = stamp_of(msg)
        if ns < self.answered:
            return
        if self.kernel is not None and ns > self.answered:
            self.kernel.diagnose(msg)
        first = self.answered < 0 or ns == self.answered == 0  # (tick 0 sent again: its answer too)
        ahead = 2 if "fm_ahead" in self.removed else 1
        ticks = tuple(ns + i * PERIOD_NS for i in range(ahead)) if first else ()
        for tick in ticks + (ns + ahead * PERIOD_NS,):
            self.answer(tick)
        self.answered = ns

    def answer(self, ns: int) -> None:
        """The outputs in force at the tick of ``ns``."""
        if "no_diagnosis" not in self.removed:
            self.send("diagnosis", ns)
        if "no_health" not in self.removed:
            self.send("rotor_health", ns)


class PingFollower(_Base):
    """Answers the odometry once the diagnosis of its tick is there (lockstep with the fault
    manager, which sent it a tick ahead) with the command, the wrench and the status."""

    def __init__(self, lean: bool = True, removed: frozenset[str] = TODAY):
        super().__init__("path_follower", sim_time=True, lean=lean)
        self.removed = removed
        for key in ("rotor_cmd", "wrench_cmd", "controller_status"):
            self.publisher(key)
        # the lockstep node's order: status, command, wrench
        self.answers = [k for k in ("controller_status", "rotor_cmd", "wrench_cmd")
                        if not (k == "wrench_cmd" and "no_observers" in removed
                                or k == "controller_status" and "floor" in removed)]
        self.subscribe("odom", self._on_odom)
        self.subscribe("diagnosis", self._on_diagnosis)
        self.subscribe("sim_status", lambda msg: None)
        _clock_unread(self, removed)
        self.odom = self.diagnosis = -1
        self.answered = -1
        self.kernel = self.kernels("follower", removed)
        self.odom_msg = self.command = None

    def payload(self, key: str, ns: int):
        if self.kernel is not None and key == "rotor_cmd":
            return self.command
        return super().payload(key, ns)

    def _on_odom(self, msg) -> None:
        self.odom = stamp_of(msg)
        self.odom_msg = msg
        if self.odom == self.answered:  # sent again: its answer was lost
            for key in self.answers:
                self.send(key, self.odom)
            return
        self._try()

    def _on_diagnosis(self, msg) -> None:
        self.diagnosis = max(self.diagnosis, stamp_of(msg))
        self._try()

    def _try(self) -> None:
        if (self.diagnosis >= self.odom or "no_diagnosis" in self.removed) and self.odom > self.answered:
            self.answered = ns = self.odom
            if self.kernel is not None:
                self.command = self.kernel.answer(self.odom_msg, ns)
            for key in self.answers:
                self.send(key, ns)


class MinPlant(_Base):
    """The cheapest lockstep exchange (figure 4's limit): one odometry out per tick, the next tick
    once the rotor command with its stamp is back. Nothing else on the wire."""

    def __init__(self, ticks: int, lean: bool = True):
        super().__init__("plant_simulator", sim_time=False, lean=lean)
        self.publisher("odom")
        self.subscribe("rotor_cmd", self._on_cmd)
        self.ticks, self.tick = ticks, -1
        self.start = self.end = None

    def ready(self) -> bool:
        return bool(self.count_subscribers(TOPICS["odom"].name) and self.count_publishers(TOPICS["rotor_cmd"].name))

    def begin(self) -> None:
        self.tick = 0
        self.send("odom", 0)

    def resend_first(self) -> None:
        """Tick 0 again (see :func:`_run_plant`)."""
        self.send("odom", 0)

    def _on_cmd(self, msg) -> None:
        if stamp_of(msg) != self.tick * PERIOD_NS:
            return
        if self.tick + 1 >= self.ticks:
            if self.end is None:
                self.end = time.perf_counter()
            return
        self.tick += 1
        if self.tick == 1:
            self.start = time.perf_counter()  # the clock runs from tick 0's answer (_run_plant)
        self.send("odom", self.tick * PERIOD_NS)

    @property
    def done(self) -> bool:
        return self.end is not None


class MinFollower(_Base):
    """Answers each odometry with a rotor command of its stamp."""

    def __init__(self, lean: bool = True):
        super().__init__("path_follower", sim_time=False, lean=lean)
        self.publisher("rotor_cmd")
        self.subscribe("odom", lambda msg: self.send("rotor_cmd", stamp_of(msg)))


class PingCollector(_Base):
    """Subscribes to the topics the runner's collector does and, as it, takes the per-tick streams
    from an inbox every 50 ms of wall time (``scenario_runner.DRAIN_PERIOD``; the latched statuses by
    callback); keeps nothing."""

    KEYS = ("ground_truth", "rotor_cmd", "rotor_thrust", "wrench_cmd", "controller_status", "fault_status",
            "sim_status")

    def __init__(self, removed: frozenset[str] = TODAY, tap_nodes: list | None = None):

        super().__init__("ftquad_run", sim_time=False, lean=True)
        self.latched = 0  # latched statuses received (by callback)
        self.tap = PublisherTap(sim_time=False) if tap_nodes else None
        latched = ("fault_status", "sim_status")
        for key in self.KEYS if "floor" not in removed else ():
            if not ("no_observers" in removed and key in ("rotor_thrust", "wrench_cmd")
                    or "no_collector" in removed and key not in latched):
                if key in latched:
                    self.subscribe(key, self._on_msg)
                elif self.tap is None or TOPICS[key].name not in self.tap.install(tap_nodes, [TOPICS[key].name]):
                    self.drained.append(self.inbox_subscribe(key, TOPICS[key].qos))  # as the runner's
        from ftquad_control.tools.scenario_runner import DRAIN_PERIOD

        self.create_timer(DRAIN_PERIOD, self.drain)  # the runner's collector's batches

    def _on_msg(self, msg) -> None:
        self.latched += 1


class NullRecorder(_Base):
    """What the MCAP recorder costs the messaging alone, taking what it takes as it does and dropping
    the bytes: every ftquad topic with its QoS, raw, from the queues of a node no executor spins,
    drained every 20 ms (``recorder_node.DRAIN_PERIOD``); with ``tap_nodes`` (nodes of this process,
    as ``ftquad_run --in-process`` composes them) the stream and ``/clock`` topics from their
    publishers as they publish (``PublisherTap``), as the recorder's tap does."""

    def __init__(self, lean: bool = True, tap_nodes: list | None = None):
        from ftquad_msgs_py.bag.recorder_node import DRAIN_PERIOD

        # No use_sim_time: rclpy would add a /clock reader with a Python callback per tick, which the
        # recorder has not had since session 12 (its clock follows the /clock samples it records).
        super().__init__("bag_recorder", sim_time=False, lean=lean)
        tapped: set[str] = set()
        if tap_nodes:
            self.tap = PublisherTap(sim_time=True)
            tapped = set(self.tap.install(tap_nodes, [spec.name for spec in TOPICS.values()
                                                      if spec.qos_kind in ("stream", "clock")]))
        self.drained = [self.inbox_subscribe(key, spec.qos, raw=True)
                        for key, spec in TOPICS.items() if spec.name not in tapped]
        self.create_timer(DRAIN_PERIOD, self.drain)


#: Tick 0 is sent again after this long unanswered, s of wall time.
FIRST_RESEND = 0.1


def _run_plant(plant, executor, ticks: int) -> float:
    """Run the ping-pong from ``plant`` (PingPlant or MinPlant, its peers found); ticks per second.

    Seeing a peer's reader does not mean the peer's writer has matched this plant's reader yet
    (discovery is asymmetric), and a lost answer would stop a ping-pong that never resends. So, as
    the plant node does, tick 0 is sent again every FIRST_RESEND s until it is answered (the peers
    answer a repeat), and the clock runs from tick 1 on: the rate of ticks 1..N-1."""
    plant.begin()
    sent = time.monotonic()
    while not plant.done:
        spin_slice(executor, 0.05)  # as the nodes spin (the EventsExecutor's loop in C++)
        if plant.start is None and time.monotonic() - sent > FIRST_RESEND:
            plant.resend_first()
            sent = time.monotonic()
    return (ticks - 2) / (plant.end - plant.start)


def run_in_process(ticks: int, executor_kind: str | None = None, recorder: bool = False,
                   removed: frozenset[str] = TODAY, keep: list | None = None) -> float:
    """Ticks per second of the ping-pong with all four nodes (and the null recorder) in one executor,
    ``removed`` parts of the tick left out; ``keep`` (a list) gets the nodes, drained, once the run
    is over (test/test_bench_pingpong.py reads what each sent and took)."""
    executor = make_executor(executor_kind)
    loop = [PingPlant(ticks, removed=removed), PingFault(removed=removed), PingFollower(removed=removed)]
    # As ftquad_run in one process: the collector, or the recorder that hands it the streams, taps
    # the loop's publishers instead of subscribing.
    if recorder:
        nodes = [PingCollector(removed | {"no_collector"}), *loop, NullRecorder(tap_nodes=loop)]
    else:
        nodes = [PingCollector(removed, tap_nodes=loop), *loop]
    plant = loop[0]
    for node in nodes:
        executor.add_node(node)
    try:
        deadline = time.monotonic() + 30.0
        while not plant.ready():
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                raise RuntimeError("ping-pong: the nodes did not discover each other")
        return _run_plant(plant, executor, ticks)
    finally:
        for node in nodes:
            node.drain()
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        if keep is not None:
            keep.extend(nodes)


def _role_main(argv: list[str]) -> int:
    import rclpy

    parser = argparse.ArgumentParser()
    parser.add_argument("--role", choices=("plant", "fault", "follower", "recorder", "min-plant", "min-follower"),
                        required=True)
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--out", default=None, help="plant: write {'ticks_per_s': ...} here")
    parser.add_argument("--executor", default=None)
    parser.add_argument("--typed", action="store_true", help="typed messages on the wire, not raw bytes (see RAW)")
    args = parser.parse_args(argv)
    global RAW
    RAW = not args.typed
    rclpy.init(args=[])
    executor = make_executor(args.executor)
    # Separate processes keep their parameter services, as the real nodes run by ftquad_run do.
    node = {"plant": lambda: PingPlant(args.ticks, lean=False), "fault": lambda: PingFault(lean=False),
            "follower": lambda: PingFollower(lean=False), "recorder": lambda: NullRecorder(lean=False),
            "min-plant": lambda: MinPlant(args.ticks, lean=False),
            "min-follower": lambda: MinFollower(lean=False)}[args.role]()
    return serve(node, executor, args.role in ("plant", "min-plant"), args.ticks, args.out)


def serve(node, executor, plant: bool, ticks: int, out: str | None) -> int:
    """A role's process: a plant waits for its peers, runs ``ticks`` ticks and writes
    ``{'ticks_per_s': ...}`` to ``out``; any other role answers until SIGINT. Shuts rclpy down."""
    import rclpy

    executor.add_node(node)
    try:
        if plant:
            deadline = time.monotonic() + 60.0
            while not node.ready():
                executor.spin_once(timeout_sec=0.05)
                if time.monotonic() > deadline:
                    print("ping-pong plant: peers not found", file=sys.stderr)
                    return 1
            time.sleep(0.5)  # let the collector's discovery settle too
            for _ in range(20):
                executor.spin_once(timeout_sec=0.01)
            rate = _run_plant(node, executor, ticks)
            if out:
                with open(out, "w") as fh:
                    json.dump({"ticks_per_s": rate}, fh)
            return 0
        while True:
            spin_slice(executor, 1.0)
    except KeyboardInterrupt:
        return 0
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(_role_main(sys.argv[1:]))
