"""The ftquad topic contract: every topic's name, message type, QoS, frame and units.

All types come from Jazzy's common_interfaces (nav_msgs, sensor_msgs, geometry_msgs,
diagnostic_msgs) plus rosgraph_msgs and std_srvs, so any ROS 2 tool (``ros2 topic echo``, rosbag2,
Foxglove) reads them without ftquad installed. Why each type:

* ``nav_msgs/Odometry`` for the measured vehicle state: the standard vehicle-state message, with
  the world frame (``header.frame_id`` = ``odom_ned``) for the pose and the body frame
  (``child_frame_id`` = ``base_link_frd``) for the twist, exactly as REP-105/REP-147 and the
  message's own comments require. The ground truth uses the same type (as simulators do).
  The quaternion costs a few ulp per conversion (measured: a 20 s paper run through Odometry
  differs from the headless run by 3e-15 m), far below the 1e-9 m lockstep target, so the
  controller reads Odometry like any ROS consumer and no private state topic is needed; yaw is
  unwrapped against the previous sample.
* ``sensor_msgs/JointState`` for per-rotor thrusts: the common_interfaces message that is
  stamped, names every entry (``m1``..``m4``) and carries float64 arrays without conversion.
  Thrusts go in ``effort`` (the field JointState reserves for actuator force/torque), N.
  ``std_msgs/Float64MultiArray`` was rejected: it has no stamp, which lockstep needs to pair a
  command with the state it answers, and no names.
* ``geometry_msgs/WrenchStamped`` for the commanded body wrench: force and torque in one stamped
  message, in the body frame ``base_link_frd``. Thrust acts along −z_body: force = (0, 0, −τf).
* ``diagnostic_msgs/DiagnosticArray`` (one ``DiagnosticStatus`` with key-values) for the fault
  status, the diagnoser's per-tick report, the injected rotor health, the controller status and
  the simulator status: stamped, a severity level, a human message and typed-by-convention
  key-values that any diagnostics tool shows. Floats are written with ``repr`` so they parse
  back bit-exactly.
* ``nav_msgs/Path`` for the desired path: what RViz/Foxglove draw as a path.
* ``rosgraph_msgs/Clock`` for ``/clock``: what ``use_sim_time`` nodes listen to.
* ``std_srvs/Trigger`` for on-demand fault injection and recovery: no arguments (the fault to
  inject is the fault manager's ``fault.*`` parameters), a success flag and a message back.

QoS choices: per-tick streams are RELIABLE, KEEP_LAST ``STREAM_DEPTH`` (lockstep needs every
sample; a recorder that lags a little loses nothing). Their publishers offer TRANSIENT_LOCAL, so
an observer (recorder, scenario runner, ``ros2 bag record``) whose subscription is matched a few
ticks late still gets the first ticks: DDS discovery is asymmetric, and a subscriber that already
sees a publisher may not yet be seen by it. The control loop's own subscriptions are VOLATILE
(``TopicSpec.live_qos``): a restarted node must not act on a backlog of old states. State that
late joiners need (fault status, path, simulator status) is RELIABLE + TRANSIENT_LOCAL depth 1
("latched"). ``/clock`` is RELIABLE depth 1 (compatible with the BEST_EFFORT subscription that
``use_sim_time`` creates).

Units: SI throughout (s, m, m/s, rad, rad/s, N, N·m). Frames: world NED ``odom_ned`` (z down),
body FRD ``base_link_frd`` (MISSION.md). Sim time stamps every message; lockstep pairs messages
by exact stamps (integer nanoseconds).
"""

from __future__ import annotations

from dataclasses import dataclass

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = [
    "WORLD_FRAME",
    "BODY_FRAME",
    "ROTOR_NAMES",
        "STREAM_DEPTH",
    "EVENT_DEPTH",
    "EVENT_LIVE_QOS",
    "STREAM_QOS",
    "STREAM_LIVE_QOS",
    "LATCHED_QOS",
    "CLOCK_QOS",
    "TopicSpec",
    "TOPICS",
    "VIEW_TOPICS",
    "VIEW_QOS",
    "topic",
    "markdown_table",
    "SERVICES",
]

#: World frame: north-east-down, REP-147 naming.
WORLD_FRAME = "odom_ned"
#: Body frame: forward-right-down.
BODY_FRAME = "base_link_frd"
#: Rotor names in the seed's numbering (eq. 2): M1, M3 spin one way, M2, M4 the other.
ROTOR_NAMES = ("m1", "m2", "m3", "m4")

#: History depth of the per-tick streams.
STREAM_DEPTH = 1000

#: What stream publishers offer, and what observers that want every tick request.
STREAM_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=STREAM_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: What the control loop's stream subscriptions request: only samples published after matching.
STREAM_LIVE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=STREAM_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: What a consumer of an event stream (paced health and diagnosis: published on change and
#: refreshed every 25 ticks, each in force from the tick it is stamped with) requests: the newest
#: few samples, also ones published before the subscription was matched (a consumer keeps each
#: until its tick: the newest is often for a tick not reached yet). A consumer matched a moment
#: after the first event (asymmetric discovery: the run can start before the writer sees the
#: reader) otherwise flies without it until a refresh.
EVENT_DEPTH = 32
EVENT_LIVE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=EVENT_DEPTH,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
CLOCK_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

#: Visualization streams: the newest few frames, no history for late joiners (a viewer wants now).
VIEW_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)

_QOS = {"stream": STREAM_QOS, "event": STREAM_QOS, "latched": LATCHED_QOS, "clock": CLOCK_QOS, "view": VIEW_QOS}
_QOS_TEXT = {
    "stream": f"reliable, keep last {STREAM_DEPTH}, transient local (control loop subscribes volatile)",
    "event": f"reliable, keep last {STREAM_DEPTH}, transient local (its consumer requests the newest {EVENT_DEPTH})",
    "latched": "reliable, keep last 1, transient local (latched)",
    "clock": "reliable, keep last 1, volatile",
    "view": "reliable, keep last 10, volatile",
}


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract.

    Attributes:
        key: short name used in code (``TOPICS[key]``).
        name: absolute topic name.
        type_name: ROS type, ``pkg/msg/Type``.
        qos_kind: "stream", "event" (published only when something happens, offered as a
            stream, consumed as :attr:`event_qos`), "latched", "clock" or "view".
        rate: when it is published.
        frame: header.frame_id (and child_frame_id) or "—".
        units: what the numbers mean.
        publisher: node that publishes it.
        subscribers: nodes that subscribe.
    """

    key: str
    name: str
    type_name: str
    qos_kind: str
    rate: str
    frame: str
    units: str
    publisher: str
    subscribers: str

    @property
    def qos(self) -> QoSProfile:
        """What the publisher offers (and what an observer wanting every sample requests)."""
        return _QOS[self.qos_kind]

    @property
    def live_qos(self) -> QoSProfile:
        """What a control-loop subscriber requests: streams without their history, events as
        :attr:`event_qos`."""
        if self.qos_kind == "event":
            return EVENT_LIVE_QOS
        return STREAM_LIVE_QOS if self.qos_kind == "stream" else _QOS[self.qos_kind]

    @property
    def event_qos(self) -> QoSProfile:
        """What a consumer of a stream published as events (paced health and diagnosis) requests
        (:data:`EVENT_LIVE_QOS`); other kinds as :attr:`live_qos`."""
        return EVENT_LIVE_QOS if self.qos_kind in ("stream", "event") else self.live_qos

    @property
    def qos_text(self) -> str:
        return _QOS_TEXT[self.qos_kind]

    @property
    def msg_type(self):
        """The Python message class (imported on demand)."""
        pkg, _, cls = self.type_name.split("/")
        module = __import__(f"{pkg}.msg", fromlist=[cls])
        return getattr(module, cls)


_TOPIC_LIST = (
    TopicSpec("clock", "/clock", "rosgraph_msgs/msg/Clock", "clock",
              "every control tick (right after the tick's odometry)",
              "—", "sim time, s", "plant_simulator",
              "the recorder, other use_sim_time nodes (the follower and the fault manager set their clocks "
              "from the stamps of the states they accept and do not read it)"),
    TopicSpec("odom", "/ftquad/odom", "nav_msgs/msg/Odometry", "stream", "every control tick",
              f"{WORLD_FRAME} → {BODY_FRAME}",
              "pose: position m, orientation unit quaternion (body FRD in world NED); "
              "twist in the body frame: linear m/s, angular (p, q, r) rad/s. Measured (noise included)",
              "plant_simulator", "path_follower, fault_manager, users"),
    TopicSpec("ground_truth", "/ftquad/ground_truth/odom", "nav_msgs/msg/Odometry", "stream",
              "every control tick", f"{WORLD_FRAME} → {BODY_FRAME}",
              "as /ftquad/odom, without sensor noise (simulation ground truth)",
              "plant_simulator", "scenario runner, recorder, users"),
    TopicSpec("rotor_cmd", "/ftquad/rotor_cmd", "sensor_msgs/msg/JointState", "stream",
              "once per state received (stamp = the state's stamp)", BODY_FRAME,
              "effort = commanded thrust of m1..m4, N", "path_follower", "plant_simulator, fault_manager"),
    TopicSpec("held_command", "/ftquad/held_rotor_cmd", "sensor_msgs/msg/JointState", "event",
              "paced: for every step taken without its tick's command (late), before the next odometry "
              "(stamp = the step's tick); never in lockstep", BODY_FRAME,
              "effort = the command of m1..m4 the plant held over that step instead, N (what the rotors' "
              "controllers were last told: no health in it)",
              "plant_simulator", "fault_manager (pairs each state with the command its step really applied)"),
    TopicSpec("rotor_thrust", "/ftquad/rotor_thrust", "sensor_msgs/msg/JointState", "stream",
              "every control tick", BODY_FRAME,
              "effort = thrust m1..m4 actually applied (health and motor lag included), N",
              "plant_simulator", "users (truth; the controller and diagnoser never read it)"),
    TopicSpec("wrench_cmd", "/ftquad/wrench_cmd", "geometry_msgs/msg/WrenchStamped", "stream",
              "with every rotor command", BODY_FRAME,
              "force = (0, 0, −τf) N (thrust along −z_body); torque = (τp, τq, τr) N·m",
              "path_follower", "users"),
    TopicSpec("rotor_health", "/ftquad/rotor_health", "diagnostic_msgs/msg/DiagnosticArray", "stream",
              "lockstep: every control tick (stamp = the tick it applies from); paced: on every change "
              "and at least every 25 ticks (an event: the paced plant applies the newest due at its tick)", "—",
              "values m1..m4 = injected health in [0, 1] (1 healthy, 0 total loss); simulation truth",
              "fault_manager", "plant_simulator"),
    TopicSpec("diagnosis", "/ftquad/diagnosis", "diagnostic_msgs/msg/DiagnosticArray", "stream",
              "lockstep: every control tick (before the health); paced: when the announced rotor or time, "
              "the best rotor or the persistence changes, and at least every 25 ticks (an event: the paced "
              "follower acts on the newest due at the state it answers)", "—",
              "announced_rotor (0 none), announced_time s, residual evidence: best_rotor, loss_estimate, "
              "match, significance; only what the vehicle can know",
              "fault_manager", "path_follower"),
    TopicSpec("fault_status", "/ftquad/fault_status", "diagnostic_msgs/msg/DiagnosticArray", "latched",
              "on every change (injection, detection, announcement, recovery)", "—",
              "injected rotor/health/time s, detected rotor/time s, latency s, announced rotor/time s, "
              "announce mode, evidence",
              "fault_manager", "users, scenario runner"),
    TopicSpec("controller_status", "/ftquad/controller_status", "diagnostic_msgs/msg/DiagnosticArray",
              "stream", "with every rotor command", "—",
              "mode (0 nominal, i three-rotor law for failed Mi), law_status flags, transversal_error m, "
              "speed m/s, arc_length m, lam (λ*), yaw_rate rad/s, det (det D), saturated m1..m4, "
              "holding + note (stale odometry, refused state, singularity)",
              "path_follower", "plant_simulator (run end), users"),
    TopicSpec("path", "/ftquad/path", "nav_msgs/msg/Path", "latched", "once at start", WORLD_FRAME,
              "desired path σ(λ) sampled, positions m (orientation identity)", "path_follower", "users"),
    TopicSpec("sim_status", "/ftquad/sim_status", "diagnostic_msgs/msg/DiagnosticArray", "latched",
              "at start, every ~1 s of wall time, at the end", "—",
              "state (waiting/running/ended), end reason, tick, sim_time s, real_time_factor, late_commands "
              "(paced: steps taken without their tick's command, the last one held), max_lag s (paced: the "
              "largest lag of a step behind the wall clock; absent in older bags, read as 0)",
              "plant_simulator", "scenario runner, path_follower (run end), users"),
)

#: Topic specs by key: what every run publishes.
TOPICS: dict[str, TopicSpec] = {t.key: t for t in _TOPIC_LIST}

_VIEW_TOPIC_LIST = (
    TopicSpec("markers", "/ftquad/markers", "visualization_msgs/msg/MarkerArray", "view",
              "at most markers.rate Hz of sim time (default 30), on ground-truth odometry", WORLD_FRAME,
              "body (sphere) and arms; rotors m1..m4 coloured by applied thrust / full scale (blue 0 → red 1); "
              "the failed rotor crossed out and labelled; commanded thrust vector (0.5 m at m g); desired path "
              "± markers.path_window m around the closest point, the closest point and the error segment; m",
              "markers (optional)", "RViz, Foxglove"),
)
#: Optional visualization topics, published only when the ``markers`` node runs (not in every run,
#: so not in :data:`TOPICS`, which the runner waits for).
VIEW_TOPICS: dict[str, TopicSpec] = {t.key: t for t in _VIEW_TOPIC_LIST}

#: Services: (name, type, what it does).
SERVICES = (
    ("/plant_simulator/start", "std_srvs/srv/Trigger",
     "start the run (with sim.autostart: false the plant waits for this call)"),
    ("/fault_manager/inject", "std_srvs/srv/Trigger",
     "inject the fault of the parameters fault.rotor / fault.health at the next tick"),
    ("/fault_manager/recover", "std_srvs/srv/Trigger",
     "restore every rotor's health to 1 at the next tick (announced as recovery)"),
)


def topic(key: str) -> TopicSpec:
    """The spec of topic ``key`` (in :data:`TOPICS` or :data:`VIEW_TOPICS`); KeyError names the known keys."""
    try:
        return TOPICS[key] if key in TOPICS else VIEW_TOPICS[key]
    except KeyError:
        raise KeyError(f"unknown topic key {key!r}; known: {', '.join([*TOPICS, *VIEW_TOPICS])}") from None


def markdown_table() -> str:
    """The contract as a markdown table (for the README)."""
    lines = [
        "| topic | type | QoS | published | frame | units / content | publisher → subscribers |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for t in _TOPIC_LIST + _VIEW_TOPIC_LIST:
        frame = t.frame if t.frame == "—" else f"`{t.frame}`"
        lines.append(
            f"| `{t.name}` | `{t.type_name}` | {t.qos_text} | {t.rate} | {frame} | {t.units} | "
            f"{t.publisher} → {t.subscribers} |"
        )
    lines += ["", "| service | type | effect |", "| --- | --- | --- |"]
    for name, type_name, what in SERVICES:
        lines.append(f"| `{name}` | `{type_name}` | {what} |")
    return "\n".join(lines)
