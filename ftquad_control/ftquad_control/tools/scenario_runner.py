"""``ftquad_run``: run the whole ROS 2 system on one params file and report its metrics.

    ftquad_run config/paper.yaml --json runs/ros_paper/metrics.json
    ftquad_run config/midflight_fault.yaml --set diagnoser.announce=diagnosed --in-process
    ftquad_run config/paper.yaml --set sim.duration=5 --compare-headless

The plant simulator, the fault manager and the path follower run as three separate processes,
started as a user would with ``ros2 run`` (``python -m <module> --ros-args --params-file FILE
-p use_sim_time:=true``, same interpreter and environment), or with ``--in-process`` as three
nodes in one executor. The runner's own node subscribes to the topics it needs, starts the plant
(``sim.autostart: false`` + the ``/plant_simulator/start`` service) once every publisher is
matched — so no sample is lost — waits for ``/ftquad/sim_status`` to say the run ended, prints
the metrics table of the headless runner (``ftquad_control.tools.metrics``), writes the same keys as
``ftquad_headless --json`` (plus ``ros_*`` keys) and exits 0 only if the run completed.

``--record DIR`` also records the run to an MCAP bag with ``ftquad_msgs_py.bag.recorder_node``'s
``BagRecorder``, a node of the runner's own process (started first; the plant starts once it is
subscribed to every ftquad topic and holds the latched topics' first samples).
``--compare-headless`` runs ``ftquad_control.headless.simulate`` on the same scenario and reports
the largest position difference and the headless diagnoser's detection time (and fails above 1e-9 m,
or on another detection, in lockstep: the headless loop runs the fault manager's diagnoser and
announces as it does, in either ``diagnoser.announce`` mode).

Exit status: 0 completed; 1 the run failed (diverged, non-finite, lockstep timeout, a node
crashed, samples lost, mismatch with the headless run); 2 bad arguments or parameters.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import importlib.util
import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np
from ftquad_msgs_py.bag.writer import BagWriterError
from ftquad_msgs_py.node_main import freeze_startup_objects, spin_slice
from ftquad_msgs_py.param_schema import RosParameterError
from ftquad_msgs_py.topics import TOPICS

from ftquad_control.headless import RunEnd, RunResult, true_distance
from ftquad_control.scenario import CONFIG_DIR, ScenarioError, effective_params_text, load_params_file, validate

from .cli_common import fail, parse_overrides
from .metrics import format_metrics_table, run_metrics
from .output_paths import OutputError, check_file, check_folder, write_text
from .run_report import expected_hover_yaw_rate

__all__ = ["main", "run_scenario", "RosRun", "ProcessControl", "NODE_MODULES", "RECORDER_MODULE",
           "EQUALITY_TOLERANCE"]

#: The three nodes: (node name, module run with ``python -m``).
NODE_MODULES = (
    ("plant_simulator", "ftquad_sim.nodes.plant_simulator_node"),
    ("fault_manager", "ftquad_sim.nodes.fault_manager_node"),
    ("path_follower", "ftquad_control.nodes.path_follower_node"),
)
#: The MCAP recorder started by ``--record`` (its ``output`` parameter is the bag directory).
RECORDER_MODULE = "ftquad_msgs_py.bag.recorder_node"
#: Positions of a lockstep ROS run and the headless run agree to this, m.
EQUALITY_TOLERANCE = 1e-9

_EXIT_LABELS = {e.label: e for e in RunEnd}


class RunnerError(RuntimeError):
    """The system could not be run (a node failed to start, a timeout); the message says why."""


@dataclass
class RosRun:
    """What a ROS run produced.

    Attributes:
        result: the histories as a headless :class:`RunResult` (state from the ground truth).
        metrics: the headless metrics plus ``ros_*`` keys.
        exit_status: the plant's end reason (``completed``, ``diverged``, ``non_finite``,
            ``lockstep_timeout``, ...) or ``runner_error``.
        fault_status: the last FaultStatusRecord (None if none arrived).
        problems: why the run counts as failed (empty if it succeeded).
        log_dir: where the node processes' output went (multi-process).
        events: what a supervisor did to the processes (:attr:`ProcessControl.events`).
    """

    result: RunResult | None
    metrics: dict[str, Any]
    exit_status: str
    fault_status: Any
    problems: list[str] = field(default_factory=list)
    log_dir: str | None = None
    events: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


# --- the runner's node ------------------------------------------------------------------------

#: Wall time between two batches of stream samples taken by the runner's collector, s.
DRAIN_PERIOD = 0.05


def _make_collector():
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node

    from ftquad_msgs_py import TOPICS, ControllerStatusRecord, FaultStatusRecord, SimStatusRecord, take_pending
    from ftquad_msgs_py import converters as cv

    class Collector(Node):
        """Subscribes to the run's topics and keeps every sample by stamp.

        The per-tick streams are taken raw (the CDR bytes, stamp read from the header's fixed
        offset) and decoded once the run is over (:meth:`finish`): during a lockstep run every
        callback anywhere delays the tick, and building a Python message (Odometry: a dozen
        nested objects) per sample is most of a callback. The rare status topics are decoded
        as they come (the runner acts on them)."""

        TOPIC_KEYS = ("ground_truth", "rotor_cmd", "rotor_thrust", "wrench_cmd", "controller_status",
                      "fault_status", "sim_status")
        RAW_KEYS = ("ground_truth", "rotor_cmd", "rotor_thrust", "wrench_cmd", "controller_status")
        CONTROLLER_KEYS = ("controller_status", "rotor_cmd", "wrench_cmd")  # what the follower writes per tick

        def __init__(self):
            super().__init__("ftquad_run", parameter_overrides=[], start_parameter_services=False)
            self.truth: dict[int, np.ndarray] = {}
            self.commands: dict[int, np.ndarray] = {}
            self.thrusts: dict[int, np.ndarray] = {}
            self.wrenches: dict[int, np.ndarray] = {}
            self.status: dict[int, ControllerStatusRecord] = {}
            self.fault_status: FaultStatusRecord | None = None
            self.sim_status: SimStatusRecord | None = None
            self.bad: list[str] = []
            self.latest_stamp = -1  # newest ground-truth stamp, ns
            # per controller stream (status, command, wrench): the newest stamp received, ns
            self.latest_controller_stamps = {key: -1 for key in self.CONTROLLER_KEYS}
            # raw samples: stamp → bytes (the newest for a stamp; controller status: every one, in order)
            self.raw: dict[str, dict[int, bytes | list[bytes]]] = {key: {} for key in self.RAW_KEYS}
            self._finished = False
            # The streams are subscribed on a second node that no executor spins: their samples wait
            # in the subscriptions' queues (depth 1000, 2 s of ticks) and are taken in batches
            # (drain(): every DRAIN_PERIOD of wall time and whenever the runner looks), one hot loop
            # instead of a Python callback (a wake-up of this process) per sample.
            self._streams = Node("ftquad_run_streams", parameter_overrides=[], start_parameter_services=False)
            self._drains = []
            for key in self.RAW_KEYS:
                spec = TOPICS[key]
                sub = self._streams.create_subscription(spec.msg_type, spec.name, lambda _: None, spec.qos, raw=True)
                self._drains.append((sub, self._raw_callback(key)))
            self._source = None  # a recorder that hands the streams over (take_streams_from)
            self._tap = None  # or this process's publishers (tap_streams)
            self._tapped_stores: dict[str, Callable[[bytes], None]] = {}
            self.create_timer(DRAIN_PERIOD, self.drain, clock=Clock(clock_type=ClockType.STEADY_TIME))
            for key, handler in (("fault_status", self._on_fault), ("sim_status", self._on_sim)):
                spec = TOPICS[key]
                self.create_subscription(spec.msg_type, spec.name, self._guard(key, handler), spec.qos)
            self.start_client = None

        def _raw_callback(self, key):
            store = self.raw[key]
            if key == "ground_truth":
                def callback(data):
                    stamp = cv.stamp_from_cdr(data)
                    store[stamp] = data
                    if stamp > self.latest_stamp:
                        self.latest_stamp = stamp
                return callback
            latest = self.latest_controller_stamps
            if key == "controller_status":
                def keep(data):
                    stamp = cv.stamp_from_cdr(data)
                    store.setdefault(stamp, []).append(data)
                    return stamp
            else:
                def keep(data):
                    stamp = cv.stamp_from_cdr(data)
                    store[stamp] = data
                    return stamp
            if key not in latest:
                return keep

            def callback(data):
                stamp = keep(data)
                if stamp > latest[key]:
                    latest[key] = stamp
            return callback

        def take_streams_from(self, recorder) -> None:
            """Take the per-tick streams from ``recorder`` (a BagRecorder of this process, which
            takes them anyway) instead of this node's own DDS readers: one reader per stream in
            this process, not two (each one more delivery from every publisher, every tick)."""
            for (sub, _), key in zip(self._drains, self.RAW_KEYS, strict=True):
                self._streams.destroy_subscription(sub)
                recorder.listen(TOPICS[key].name, self._raw_callback(key))
            self._drains = []
            self._source = recorder

        def tap_streams(self, nodes) -> None:
            """Take the per-tick streams from the publishers of ``nodes`` (nodes of this process) as
            they publish (:class:`ftquad_msgs_py.bag.publisher_tap.PublisherTap`) instead of through
            this node's DDS readers: rclpy has no intra-process delivery, so a reader here costs
            the publishers one more delivery each, every tick. :meth:`untap` gives them back."""
            from ftquad_msgs_py.bag.publisher_tap import PublisherTap

            tap = PublisherTap(sim_time=False)
            tapped = set(tap.install(nodes, [TOPICS[key].name for key in self.RAW_KEYS]))
            keep = []
            for (sub, store), key in zip(self._drains, self.RAW_KEYS, strict=True):
                if TOPICS[key].name in tapped:
                    self._streams.destroy_subscription(sub)
                    self._tapped_stores[TOPICS[key].name] = store
                else:
                    keep.append((sub, store))
            self._drains = keep
            self._tap = tap

        def untap(self) -> None:
            """The tapped publishers' own ``publish`` back (what was tapped stays to be drained)."""
            if self._tap is not None:
                self.drain()
                self._tap.uninstall()

        @property
        def latest_controller_stamp(self) -> int:
            """The newest stamp up to which every controller stream has a sample here, ns."""
            return min(self.latest_controller_stamps.values())

        def drain(self) -> None:
            """Take every stream sample waiting (raw) into ``raw``."""
            if self._source is not None:
                self._source.drain()
            if self._tap is not None:
                stores = self._tapped_stores
                for topic, data, _ in self._tap.take()[0]:
                    stores[topic](data)
            for sub, store in self._drains:
                for data in take_pending(sub):
                    store(data)

        def has_tick(self, stamp: int) -> bool:
            """Every per-tick stream has its sample for this stamp (raw). A reliable stream delivers
            in order, so a stream whose datagram was lost holds every later sample back until the
            writer's next heartbeat repairs it (seconds); waiting for only some streams lost such a
            tail of wrenches once (324 of 751, after a controller restart)."""
            self.drain()
            return all(stamp in self.raw[k] for k in self.RAW_KEYS)

        def destroy_node(self):
            self._streams.destroy_node()
            return super().destroy_node()

        def finish(self) -> None:
            """Decode the raw samples (once, after the run) into the arrays the metrics use."""
            if self._finished:
                return
            self.drain()
            self._finished = True
            from rclpy.serialization import deserialize_message

            def decode(key, data):
                try:
                    return deserialize_message(data, TOPICS[key].msg_type)
                except Exception as exc:  # noqa: BLE001 - undecodable bytes break the contract
                    self.bad.append(f"{TOPICS[key].name}: undecodable ({exc})")
                    return None

            def each(key, convert, target):
                for stamp in sorted(self.raw[key]):
                    msg = decode(key, self.raw[key][stamp])
                    if msg is None:
                        continue
                    try:
                        target[stamp] = convert(msg)
                    except cv.ConversionError as exc:
                        self.bad.append(f"{TOPICS[key].name}: {exc}")

            ref: list[float | None] = [None]

            def truth(msg):  # in tick order: unwrap yaw against the tick before
                state = cv.state_from_odometry(msg, ref[0])
                ref[0] = float(state[2])
                return state

            each("ground_truth", truth, self.truth)
            each("rotor_cmd", cv.rotors_from_message, self.commands)
            each("rotor_thrust", cv.rotors_from_message, self.thrusts)
            each("wrench_cmd", cv.wrench_from_message, self.wrenches)
            for stamp in sorted(self.raw["controller_status"]):
                for data in self.raw["controller_status"][stamp]:
                    msg = decode("controller_status", data)
                    if msg is None:
                        continue
                    try:
                        record = cv.record_from_message(msg, ControllerStatusRecord)
                    except cv.ConversionError as exc:
                        self.bad.append(f"{TOPICS['controller_status'].name}: {exc}")
                        continue
                    if not record.holding:
                        self.status[record.stamp_ns] = record
                        break

        def _guard(self, key, handler):
            def callback(msg):
                try:
                    handler(msg)
                except cv.ConversionError as exc:
                    self.bad.append(f"{TOPICS[key].name}: {exc}")
            return callback

        def _on_fault(self, msg):
            self.fault_status = cv.record_from_message(msg, FaultStatusRecord)

        def _on_sim(self, msg):
            record = cv.record_from_message(msg, SimStatusRecord)
            if self.sim_status is None or record.state == "ended" or self.sim_status.state != "ended":
                self.sim_status = record

        def publishers_matched(self) -> list[str]:
            """Topics the collector needs that have no publisher yet."""
            return [TOPICS[k].name for k in self.TOPIC_KEYS if self.count_publishers(TOPICS[k].name) == 0]


    return Collector()


# --- helpers ----------------------------------------------------------------------------------

def effective_params_file(params_file: str, overrides: dict, directory: str) -> str:
    """A params file with the overrides applied for every node, written so ROS reads the same values
    (``3e-1`` stays a double: see :func:`ftquad_control.scenario.effective_params_text`)."""
    forced = {"sim.autostart": False}
    out = FilePath(directory) / FilePath(params_file).name
    out.write_text(effective_params_text(params_file, {**overrides, **forced}))
    return str(out)


def _node_args(params_file: str, use_sim_time: bool) -> list[str]:
    return ["--ros-args", "--params-file", params_file, "-p", f"use_sim_time:={'true' if use_sim_time else 'false'}"]


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    env.setdefault("ROS_LOG_DIR", str(FilePath("runs/ros_logs").resolve()))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _stop_processes(procs: list[tuple[str, subprocess.Popen]], timeout: float = 10.0) -> dict[str, int | None]:
    """SIGINT each child (by its pid), then SIGTERM / SIGKILL the ones still running."""
    for _, proc in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    codes = {}
    for name, proc in procs:
        try:
            codes[name] = proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            if hasattr(signal, "SIGUSR1"):
                proc.send_signal(signal.SIGUSR1)  # the node dumps its stacks into its log
                time.sleep(0.5)
            proc.terminate()
            try:
                codes[name] = proc.wait(timeout=3.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                codes[name] = proc.wait()
    return codes


def _tail(path: FilePath, lines: int = 15) -> str:
    try:
        text = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join("    " + line for line in text[-lines:])


class ProcessControl:
    """What a ``supervisor`` callback of :func:`run_scenario` may do to the node processes of a
    multi-process run (process-fault drills and tests): signal one, and have it started again
    with its original command line after a delay. A process waiting for its restart does not count
    as crashed; one that is only signalled does, as any crash would (after ``report_after`` s, to
    watch what the others do meanwhile).

    Attributes:
        sim_time: the newest ground-truth stamp received, s (-1e-9 before the first).
        controller_time: the newest stamp for which the runner has received every output of the
            controller (its status, rotor command and wrench), s (-1e-9 before the first).
        controller_newest: the newest stamp of any of those outputs received, s. While the
            controller process is stopped (SIGSTOP) and what it sent has arrived,
            ``controller_time == controller_newest`` says it stopped between two ticks: a SIGKILL
            then loses no output (a SIGKILLed writer's undelivered samples die with it, and a
            tick half answered would stay so).
        events: what was done, in order ("t = 0.4 s: SIGKILL path_follower (pid 123)", ...).
    """

    def __init__(self, procs: list[tuple[str, subprocess.Popen]], commands: dict[str, list[str]],
                 logs: FilePath, env: dict[str, str]) -> None:
        self._procs = procs  # shared with the runner: a restart replaces the entry
        self._commands = commands
        self._logs = logs
        self._env = env
        self._restart_at: dict[str, float] = {}
        self._excused_until: dict[str, float] = {}
        self.sim_time = -1e-9
        self.controller_time = -1e-9
        self.controller_newest = -1e-9
        self.events: list[str] = []

    def process(self, name: str) -> subprocess.Popen:
        for n, proc in self._procs:
            if n == name:
                return proc
        raise KeyError(f"no process {name!r}; running: {', '.join(n for n, _ in self._procs)}")

    def send_signal(self, name: str, sig: int, restart_after: float | None = None,
                    report_after: float = 0.0) -> None:
        """Send ``sig`` to process ``name``. With ``restart_after`` (s of wall time) start it again
        that long after it has exited; without, its exit ends the run as a crash ``report_after`` s
        from now."""
        proc = self.process(name)
        proc.send_signal(sig)
        self.events.append(f"t = {self.sim_time:.3f} s: {signal.Signals(sig).name} {name} (pid {proc.pid})")
        if restart_after is not None:
            self._restart_at[name] = time.monotonic() + restart_after
        self._excused_until[name] = time.monotonic() + report_after

    def excused(self, name: str) -> bool:
        """Whether an exit of ``name`` is expected now (restart pending, or within ``report_after``)."""
        return name in self._restart_at or time.monotonic() < self._excused_until.get(name, 0.0)

    def poll(self) -> None:
        """Restart the processes whose delay has passed (called by the runner every spin)."""
        now = time.monotonic()
        for name, when in list(self._restart_at.items()):
            old = self.process(name)
            if now < when or old.poll() is None:
                continue
            with open(self._logs / f"{name}.log", "a") as out:
                out.write(f"--- exited with status {old.returncode}; restarted by the runner ---\n")
            out = open(self._logs / f"{name}.log", "a")  # noqa: SIM115 - closed with the process
            new = subprocess.Popen(self._commands[name], stdout=out, stderr=subprocess.STDOUT, env=self._env)
            self._procs[[n for n, _ in self._procs].index(name)] = (name, new)
            del self._restart_at[name]
            self.events.append(f"t = {self.sim_time:.3f} s: restarted {name} (pid {new.pid}; "
                               f"it had exited with status {old.returncode})")


# --- the run ----------------------------------------------------------------------------------

def run_scenario(params_file: str, overrides: dict | None = None, in_process: bool = False,
                 record: str | None = None, timeout: float | None = None, compare_headless: bool = False,
                 log_dir: str | None = None, progress=None, executor_kind: str | None = None,
                 supervisor: Callable[[ProcessControl], None] | None = None) -> RosRun:
    """Run the system once; see the module docstring. ``progress(text)`` gets status lines;
    ``supervisor(control)``, multi-process only, is called on every spin of the run with a
    :class:`ProcessControl` (process-fault drills)."""
    if supervisor is not None and in_process:
        raise RunnerError("a supervisor needs node processes: not with in_process=True")
    import rclpy

    overrides = dict(overrides or {})
    flat = load_params_file(params_file)
    flat.update(overrides)
    validated = validate(flat, name=FilePath(params_file).stem)
    scenario = validated.scenario
    steps = int(round(scenario.duration / scenario.control_period))
    if timeout is None:
        timeout = 120.0 + 0.05 * steps
    if record and importlib.util.find_spec(RECORDER_MODULE) is None:
        raise RunnerError(f"--record: {RECORDER_MODULE} is not installed")
    say = progress or (lambda text: None)

    tmp = tempfile.TemporaryDirectory(prefix="ftquad_run_")
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init(args=[])
    from ftquad_msgs_py import make_executor

    executor = make_executor(executor_kind)
    collector = _make_collector()
    try:
        return _run(in_process, record, timeout, compare_headless, log_dir, say, validated,
                    effective_params_file(params_file, overrides, tmp.name), executor, collector, executor_kind,
                    supervisor)
    finally:
        collector.destroy_node()
        executor.shutdown()
        if own_context:
            rclpy.try_shutdown()
        tmp.cleanup()


def _run(in_process, record, timeout, compare_headless, log_dir, say, validated, run_file, executor, collector,
         executor_kind, supervisor) -> RosRun:
    """The body of :func:`run_scenario` (which owns the context, the executor and the collector)."""
    scenario = validated.scenario
    period_ns = int(round(scenario.control_period * 1e9))
    from std_srvs.srv import Trigger

    start_client = collector.create_client(Trigger, "/plant_simulator/start")
    procs: list[tuple[str, subprocess.Popen]] = []
    nodes = []
    recorder = None
    problems: list[str] = []
    exit_status = "runner_error"
    wall_start = wall_end = None
    logs = None
    control: ProcessControl | None = None
    frozen = False
    executor.add_node(collector)
    try:
        if record:
            # The recorder is a node of this process in either mode, and the collector takes its
            # streams from the recorder's readers. As a process of its own it was a fifth process
            # on the machine's cores, a second reader of every stream, and (its rclpy /clock
            # subscription) woken every tick: with it, the runner and the recorder took 38 % of a
            # core in a recorded three-process run; together in this process, 25 % (issue 13,
            # README figure 5). The launch file still runs it as its own process, as
            # ``ros2 bag record`` would be.
            from ftquad_msgs_py.bag.recorder_node import BagRecorder
            from rclpy.parameter import Parameter

            # The effective params file goes into the bag, so the bag says which scenario it records.
            recorder = BagRecorder(parameter_overrides=[Parameter("output", value=str(record)),
                                                        Parameter("use_sim_time", value=True),
                                                        Parameter("params_files", value=[str(run_file)])])
            executor.add_node(recorder)
            collector.take_streams_from(recorder)
        if in_process:
            from ftquad_sim.nodes.fault_manager_node import FaultManagerNode
            from ftquad_sim.nodes.plant_simulator_node import PlantSimulatorNode

            from ftquad_control.nodes.path_follower_node import PathFollowerNode

            # One executor waits on every entity of every node at each spin: leave out the
            # parameter services (six per node; parameters are still validated and settable).
            lean = {"start_parameter_services": False}
            nodes = [
                PlantSimulatorNode(cli_args=_node_args(run_file, False), **lean),
                FaultManagerNode(cli_args=_node_args(run_file, True), **lean),
                PathFollowerNode(cli_args=_node_args(run_file, True), **lean),
            ]
            if recorder is not None:
                # The streams are recorded as the nodes publish them, not through DDS (rclpy has no
                # intra-process delivery: a DDS reader in this process cost a tenth of the speed).
                recorder.tap(nodes, [spec.name for spec in TOPICS.values() if spec.qos_kind in ("stream", "clock")])
            else:  # the recorder's tap hands the collector its streams (take_streams_from)
                collector.tap_streams(nodes)
            for node in nodes:
                executor.add_node(node)
            # The loop's process is this one: no full collection of the startup heap mid-run
            # (node_main.freeze_startup_objects); unfrozen after the run, so the caller's heap is
            # collected as before.
            freeze_startup_objects()
            frozen = True
        else:
            logs = FilePath(log_dir) if log_dir else FilePath(_child_env()["ROS_LOG_DIR"]) / "ftquad_run" / (
                f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}")
            logs.mkdir(parents=True, exist_ok=True)
            env = _child_env()
            launch = []
            exe = ["--executor", executor_kind] if executor_kind else []
            for name, module in NODE_MODULES:
                launch.append((name, [sys.executable, "-m", module, *exe,
                                      *_node_args(run_file, name != "plant_simulator")]))
            for name, cmd in launch:
                out = open(logs / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
                procs.append((name, subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env)))
            say(f"started {', '.join(f'{n} (pid {p.pid})' for n, p in procs)}; logs in {logs}")
            if supervisor is not None:
                control = ProcessControl(procs, dict(launch), logs, env)

        def crashed() -> list[str]:
            return [f"{n} exited with status {p.returncode} before the run ended" for n, p in procs
                    if p.poll() is not None and not (control is not None and control.excused(n))]

        # 1. wait until every publisher is matched (and the recorder subscribed), then start
        deadline = time.monotonic() + max(60.0, validated.settings.startup_timeout)
        while True:
            executor.spin_once(timeout_sec=0.05)
            if crashed():
                raise RunnerError("; ".join(crashed()))
            missing = collector.publishers_matched()
            if recorder is not None and not missing:
                # Every ftquad topic published and recorded (subscribed, or tapped in one process).
                covered = {*recorder.recorded_topics, *recorder.tapped_topics}
                missing = [spec.name for spec in TOPICS.values()
                           if spec.name not in covered or collector.count_publishers(spec.name) == 0]
                if not missing:
                    # The latched topics' first samples (published as the nodes start) must reach
                    # the recorder before the run replaces them (the plant's "waiting" status).
                    recorder.drain()
                    missing = [spec.name for spec in TOPICS.values() if spec.qos_kind == "latched"
                               and not recorder.received_by_topic.get(spec.name)]
            if not missing and start_client.service_is_ready():
                break
            if time.monotonic() > deadline:
                raise RunnerError(f"the nodes did not come up: still no {', '.join(missing) or 'start service'}")
        future = start_client.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        if not future.done() or not future.result().success:
            why = future.result().message if future.done() else "no reply"
            raise RunnerError(f"/plant_simulator/start failed: {why}")
        wall_start = time.monotonic()
        say(f"running {scenario.name!r}: {scenario.duration} s of sim time "
            f"({'in one process' if in_process else 'three processes'}, "
            f"{'lockstep' if validated.settings.lockstep else 'paced'})")
        # 2. wait for the end
        last_say = time.monotonic()
        while True:
            if control is None:
                spin_slice(executor, 0.05)
            else:  # the supervisor acts between callbacks (a process fault at a given tick)
                executor.spin_once(timeout_sec=0.05)
            if control is not None:
                collector.drain()
                control.sim_time = collector.latest_stamp * 1e-9
                control.controller_time = collector.latest_controller_stamp * 1e-9
                control.controller_newest = max(collector.latest_controller_stamps.values()) * 1e-9
                supervisor(control)
                control.poll()
            st = collector.sim_status
            if st is not None and st.state == "ended":
                break
            if crashed():
                raise RunnerError("; ".join(crashed()))
            now = time.monotonic()
            if now - wall_start > timeout:
                raise RunnerError(f"the run did not end within --timeout {timeout:.0f} s of wall time")
            if now - last_say > 5.0 and st is not None:
                last_say = now
                say(f"  t = {st.sim_time:.2f} s of {scenario.duration} s (real-time factor {st.real_time_factor:.2f})")
        wall_end = time.monotonic()
        st = collector.sim_status
        exit_status = st.reason
        # 3. let the last tick's messages arrive
        last = st.tick * period_ns
        grace = time.monotonic() + 5.0
        while time.monotonic() < grace and not (collector.has_tick(last) and collector.fault_status):
            executor.spin_once(timeout_sec=0.05)
        if record:
            # The streams reached the collector through the recorder; what the collector does not
            # wait for (the health and diagnosis set by the last state, rare topics) gets a second.
            grace = time.monotonic() + 1.0
            while time.monotonic() < grace:
                executor.spin_once(timeout_sec=0.05)
        if st.reason != "completed":
            problems.append(f"the run ended with {st.reason}: {st.detail}")
    except RunnerError as exc:
        problems.append(str(exc))
    except KeyboardInterrupt:
        problems.append("interrupted (Ctrl-C)")
    finally:
        # The nodes first, the recorder last.
        codes = _stop_processes(procs) if procs else {}
        if recorder is not None:
            recorder.close()
        collector.untap()
        for node in [*nodes, *([recorder] if recorder else [])]:
            executor.remove_node(node)
            node.destroy_node()
        if frozen:
            gc.unfreeze()
        for name, code in codes.items():
            if code not in (0, -signal.SIGINT, None) and exit_status != "runner_error":
                problems.append(f"{name} exited with status {code}")
        if logs is not None and problems:
            for name, _ in procs:
                tail = _tail(logs / f"{name}.log", lines=40 if codes.get(name) not in (0, None) else 15)
                if tail:
                    problems.append(f"{name} log ({logs / (name + '.log')}):\n{tail}")
    collector.finish()
    if collector.bad:
        problems.append(f"{len(collector.bad)} message(s) broke the contract, first: {collector.bad[0]}")
    result, metrics, more = _assemble(collector, scenario, validated, exit_status, period_ns)
    problems.extend(more)
    wall = (wall_end - wall_start) if (wall_start and wall_end) else None
    metrics["wall_time_s"] = wall
    metrics["real_time_factor"] = float(result.time[-1] / wall) if (wall and result is not None) else None
    metrics.update(_plant_pace(collector.sim_status, metrics["real_time_factor"]))
    metrics["ros_runner"] = "in-process" if in_process else "multi-process"
    metrics["ros_lockstep"] = validated.settings.lockstep
    metrics["ros_exit_status"] = exit_status
    if compare_headless and result is not None:
        problems.extend(_compare_headless(result, scenario, validated, metrics))
    return RosRun(result, metrics, exit_status, collector.fault_status, problems,
                  None if logs is None else str(logs), list(control.events) if control is not None else [])


def _plant_pace(st, runner_factor: float | None) -> dict[str, Any]:
    """What the plant says about its pace in its final ``/ftquad/sim_status``: ``real_time_factor``
    (sim time over the plant's wall time from its first tick to the end; the runner's own
    measurement, which adds its start and end latency, when the plant gave none),
    ``late_commands`` (plant steps taken without the command for their tick; 0 in lockstep) and
    ``late_command_fraction`` (of the steps taken) and ``max_lag_s`` (paced: the largest lag of a
    step behind the wall clock, s)."""
    if st is None or st.state != "ended":
        return {"late_commands": None, "late_command_fraction": None, "max_lag_s": None}
    return {
        "real_time_factor": float(st.real_time_factor) if st.wall_time > 0 else runner_factor,
        "late_commands": int(st.late_commands),
        "late_command_fraction": st.late_commands / st.tick if st.tick > 0 else 0.0,
        "max_lag_s": float(st.max_lag),
    }


def _assemble(collector, scenario, validated, exit_status: str, period_ns: int):
    """Histories by tick → RunResult + metrics; lists lost samples as problems."""
    problems: list[str] = []
    st = collector.sim_status
    if st is None or not collector.truth:
        return None, {"exit_status": exit_status}, ["no data received"]
    last = st.tick
    # Truncate at the first tick the follower reported beyond the divergence distance (headless does).
    end_label = exit_status
    for k in range(last + 1):
        rec = collector.status.get(k * period_ns)
        if rec is not None and rec.transversal_error > scenario.divergence_distance:
            last = k
            end_label = "diverged"
            break
    stamps = [k * period_ns for k in range(last + 1)]
    sources = {
        "/ftquad/ground_truth/odom": collector.truth,
        "/ftquad/rotor_cmd": collector.commands,
        "/ftquad/rotor_thrust": collector.thrusts,
        "/ftquad/wrench_cmd": collector.wrenches,
        "/ftquad/controller_status": collector.status,
    }
    unanswered = 0
    if not validated.settings.lockstep:
        # Paced: the follower answers the newest state and skips older ones; the plant holds the
        # last command meanwhile, so the controller-side histories hold their last value too.
        for store in (collector.commands, collector.wrenches, collector.status):
            unanswered = max(unanswered, sum(s not in store for s in stamps))
            held = store[min(store)] if store else None
            for s in stamps:
                if s in store:
                    held = store[s]
                elif held is not None:
                    store[s] = held
    if exit_status != "completed":
        # A run that stopped early (timeout, non-finite state, ...) ends at the last tick that
        # every topic has; the reason is reported already.
        complete = next((i for i, s in enumerate(stamps) if any(s not in store for store in sources.values())),
                        len(stamps))
        stamps = stamps[:max(complete, 1)]
        last = len(stamps) - 1
    for name, store in sources.items():
        lost = [s for s in stamps if s not in store]
        if lost:
            problems.append(f"{name}: {len(lost)} of {len(stamps)} samples missing (first at {lost[0] * 1e-9:.6g} s)")
    if problems:
        return None, {"exit_status": end_label}, problems
    status = [collector.status[s] for s in stamps]
    time_ = np.arange(last + 1) * scenario.control_period
    mode = np.array([r.mode for r in status], dtype=np.int64)
    fs = collector.fault_status
    fault_rotor = fs.injected_rotor if fs is not None else 0
    fault_time = fs.injected_time if (fs is not None and fs.injected_time is not None) else math.nan
    fault_health = fs.injected_health if fs is not None else 1.0
    switched = np.flatnonzero((mode != 0) & (np.concatenate([[0], mode[:-1]]) == 0))
    switch_time = float(time_[switched[0]]) if switched.size else math.nan
    end = _EXIT_LABELS.get(end_label, RunEnd.NON_FINITE)
    histories = dict(
        time=time_,
        state=np.array([collector.truth[s] for s in stamps])[:, None, :],
        rotor_command=np.array([collector.commands[s] for s in stamps])[:, None, :],
        rotor_thrust=np.array([collector.thrusts[s] for s in stamps])[:, None, :],
        wrench=np.array([collector.wrenches[s] for s in stamps])[:, None, :],
        mode=mode[:, None],
        status=np.array([r.law_status for r in status], dtype=np.int64)[:, None],
        distance=np.array([r.transversal_error for r in status])[:, None],
        speed=np.array([r.speed for r in status])[:, None],
        arc_length=np.array([r.arc_length for r in status])[:, None],
        yaw_rate=np.array([r.yaw_rate for r in status])[:, None],
        det=np.array([r.det for r in status])[:, None],
        saturated=np.array([r.saturated for r in status], dtype=bool)[:, None, :],
        fault_rotor=np.array([fault_rotor]),
        fault_time=np.array([fault_time if fault_rotor else math.nan]),
        fault_health=np.array([fault_health]),
        switch_time=np.array([switch_time]),
        detected_rotor=np.array([fs.detected_rotor if fs is not None else 0], dtype=np.int64),
        detection_time=np.array([fs.detected_time if (fs is not None and fs.detected_time is not None)
                                 else math.nan]),
        false_alarm=np.array([bool(fs is not None and fs.false_alarms)]),
        lam=np.array([r.lam for r in status])[:, None],
        end=[end],
        scenario=scenario,
    )
    # Histories the ROS topics do not carry (none today) are NaN rather than a crash.
    for f in dataclasses.fields(RunResult):
        if f.name not in histories:
            histories[f.name] = np.full((len(time_), 1), np.nan)
    result = RunResult(**{k: v for k, v in histories.items() if k in {f.name for f in dataclasses.fields(RunResult)}})
    result.true_distance = result.distance.copy()
    if scenario.noise.enabled:  # the follower measured a noisy state: the ground truth's own distance
        result.true_distance = true_distance(scenario.path, result.state[:, 0, 6:9], result.lam[:, 0].copy())[:, None]
    desired = scenario.speed.derivatives(result.arc_length[:, 0])[0]
    metrics = run_metrics(
        time=result.time,
        distance=result.distance[:, 0],
        speed=result.speed[:, 0],
        yaw_rate=result.yaw_rate[:, 0],
        rotor_thrust=result.rotor_thrust[:, 0],
        saturated=result.saturated[:, 0],
        desired_speed=desired,
        exit_status=end_label,
        fault_rotor=int(fault_rotor),
        fault_time=float(fault_time),
        switch_time=switch_time,
        expected_yaw_rate=expected_hover_yaw_rate(scenario),
        detected_rotor=int(result.detected_rotor[0]),
        detection_time=float(result.detection_time[0]),
        false_alarm=bool(result.false_alarm[0]),
        true_distance=result.true_distance[:, 0],
    )
    metrics["ros_unanswered_ticks"] = unanswered
    if fs is not None:
        metrics.update({
            "ros_announce_mode": fs.announce_mode,
            "ros_injected_rotor": fs.injected_rotor,
            "ros_detected_rotor": fs.detected_rotor,
            "ros_detected_time_s": fs.detected_time,
            "ros_diagnoser_latency_s": fs.detection_latency,
            "ros_false_alarms": fs.false_alarms,
            "ros_detection_latency_bound_s": validated.diagnoser.latency_bound(scenario.control_period),
        })
        if fs.false_alarms:
            problems.append(f"the diagnoser raised {fs.false_alarms} false alarm(s)")
    return result, metrics, problems


def _compare_headless(result: RunResult, scenario, validated, metrics: dict) -> list[str]:
    from ftquad_control.headless import simulate

    ref = simulate(scenario, duration=float(result.time[-1]))
    n = min(len(ref.time), len(result.time))
    diff = float(np.max(np.abs(ref.state[:n, 0, 6:9] - result.state[:n, 0, 6:9])))
    metrics["ros_max_position_difference_m"] = diff
    metrics["ros_compared_ticks"] = n
    metrics["ros_headless_detection_time_s"] = None if np.isnan(ref.detection_time[0]) else float(ref.detection_time[0])
    # Lockstep with the fault manager: the same ticks, the same diagnoser on the same measurements,
    # the same announcement tick (either announce mode), so the same run.
    same_timeline = validated.settings.lockstep and validated.settings.wait_for_fault_manager
    problems = []
    if same_timeline and (diff > EQUALITY_TOLERANCE or len(ref.time) != len(result.time)):
        problems.append(f"the ROS run differs from the headless run by {diff:.3g} m (> {EQUALITY_TOLERANCE} m) "
                        f"over {n} ticks ({len(result.time)} vs {len(ref.time)} ticks)")
    same_detection = (int(ref.detected_rotor[0]) == int(result.detected_rotor[0])
                      and np.array_equal(ref.detection_time[:1], result.detection_time[:1], equal_nan=True))
    if same_timeline and not same_detection:
        problems.append(f"the ROS diagnoser detected M{int(result.detected_rotor[0])} at {result.detection_time[0]} s, "
                        f"the headless one M{int(ref.detected_rotor[0])} at {ref.detection_time[0]} s")
    return problems


# --- command line -----------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="ftquad_run", description=__doc__.split("\n\n")[0])
    parser.add_argument("params", nargs="?", default=str(CONFIG_DIR / "paper.yaml"),
                        help="ROS 2 params file (default: config/paper.yaml)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="override a parameter, e.g. --set sim.duration=10 (repeatable)")
    parser.add_argument("--in-process", action="store_true", help="run the three nodes in one executor")
    parser.add_argument("--json", default=None, help="write the metrics as JSON to this file")
    parser.add_argument("--record", default=None, metavar="DIR", help="record the run to an MCAP bag in DIR")
    parser.add_argument("--compare-headless", action="store_true",
                        help="also run the headless simulation and report the position difference")
    parser.add_argument("--timeout", type=float, default=None, help="wall-time limit, s (default 120 + 50 ms/tick)")
    parser.add_argument("--log-dir", default=None, help="folder for the node processes' output")
    parser.add_argument("--executor", choices=("single", "events"), default=None,
                        help="rclpy executor of every node: events (EventsExecutor, the default, 2-3x faster) or "
                             "single (SingleThreadedExecutor); default $FTQUAD_EXECUTOR, else events")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")
    args = parser.parse_args(argv)
    try:
        overrides = parse_overrides(args.set)
    except ValueError as exc:
        return fail(str(exc))
    if args.record and FilePath(args.record).exists():
        return fail(f"--record: {args.record} exists; choose a new bag directory")
    # Outputs are checked before the run: a long run is not lost to a typo in a path.
    try:
        if args.record:
            check_folder(args.record, "bag directory")
        if args.json:
            check_file(args.json, "metrics file")
    except OutputError as exc:
        return fail(str(exc))
    progress = None if args.quiet else (lambda text: print(text, flush=True))
    try:
        run = run_scenario(args.params, overrides, in_process=args.in_process, record=args.record,
                           timeout=args.timeout, compare_headless=args.compare_headless, log_dir=args.log_dir,
                           progress=progress, executor_kind=args.executor)
    except (ScenarioError, RosParameterError) as exc:
        return fail(str(exc))
    except RunnerError as exc:
        return fail(str(exc), 1)
    except (OSError, BagWriterError) as exc:  # a log folder that cannot be made, the in-process recorder's
        return fail(str(exc), 1)
    m = run.metrics
    print(format_metrics_table(m, title=f"ftquad ROS run ({m.get('ros_runner')}): {args.params}"))
    extra = [("real_time_factor", m.get("real_time_factor")), ("wall_time_s", m.get("wall_time_s"))]
    if not m.get("ros_lockstep", True):
        extra += [("late_commands", m.get("late_commands")), ("late_command_fraction", m.get("late_command_fraction")),
                  ("max_lag_s", m.get("max_lag_s")), ("unanswered_ticks", m.get("ros_unanswered_ticks"))]
    if run.fault_status is not None and run.fault_status.injected_rotor:
        fs = run.fault_status
        extra += [("announce_mode", fs.announce_mode), ("injected", f"M{fs.injected_rotor} at {fs.injected_time} s"),
                  ("detected", f"M{fs.detected_rotor} at {fs.detected_time} s" if fs.detected_rotor else "—"),
                  ("diagnoser_latency_s", fs.detection_latency), ("false_alarms", fs.false_alarms)]
    if "ros_max_position_difference_m" in m:
        extra.append(("max_position_difference_vs_headless_m", m["ros_max_position_difference_m"]))
    for key, value in extra:
        text = f"{value:.6g}" if isinstance(value, float) else ("—" if value is None else str(value))
        print(f"  {key.ljust(38)}{text}")
    if args.record:
        print(f"  recorded to {args.record}")
    if args.json:
        try:
            write_text(args.json, json.dumps(m, indent=2) + "\n", "metrics file")
        except OutputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    if not run.ok:
        for problem in run.problems:
            print(f"error: {problem}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
