"""The parameter schema of the ftquad nodes: the params-file keys, declared with descriptors.

Every control node (plant simulator, fault manager, path follower) declares the same flat keys
(``vehicle.mass``, ``controller.period``, ...) that ``config/*.yaml`` holds and the headless runner
reads, so one params file configures every node (``--ros-args --params-file config/paper.yaml``).
This module is the contract: which keys exist, their types, ranges, defaults and meaning
(:data:`PARAMS`), how a node declares them and guards runtime changes (:class:`NodeParameters`),
and :class:`RosSettings` for the keys that only the ROS nodes read (lockstep, pacing, staleness).
What the values mean is validated by the package that reads them, through the ``validate``
function a node hands to :class:`NodeParameters`: ``ftquad_sim.world.validate`` (the simulated
world: vehicle, rotors, noise, initial state, fault, sim timing, diagnoser) for the plant and the
fault manager, ``ftquad_control.scenario.validate`` (all of it, path and laws too) for the follower.

* Scenario keys are declared *statically typed and without a default* unless the params file or
  ``-p`` sets them: the core's defaults apply (some depend on others, e.g. the path type), and
  each descriptor's description states them.
* An integer where a double is expected (``mass: 4``) is accepted as that double; any other type
  mismatch, an out-of-range value or an inconsistent set is a :class:`RosParameterError` naming
  the parameter and the accepted range: nodes log it and exit with status 2.
* Keys in the params file that no ftquad node knows are errors (typos), with the closest known
  key suggested; a value of the wrong type is an error naming the accepted type.
* At runtime, a change is validated the same way and rejected with
  ``SetParametersResult(successful=False, reason=...)``; keys a node reads only at startup are
  rejected with a reason saying so.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "ParamSpec",
    "PARAMS",
    "RosParameterError",
    "RosSettings",
    "NodeParameters",
    "declare_parameters",
    "Validated",
    "Validator",
    "ANNOUNCE_MODES",
    "CONTROL_NODES",
    "BAG_NODES",
    "VIEW_NODES",
    "MARKER_PARAMS",
    "FTQUAD_NODES",
    "node_parameter_names",
    "is_parameter_of",
    "unknown_parameter",
    "parameter_type_problem",
]

ANNOUNCE_MODES = ("injected", "diagnosed")


class RosParameterError(ValueError):
    """Invalid node parameters; the message names the parameter and the accepted values."""


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    Attributes:
        key: flat name (``section.field``).
        kind: "double", "integer", "bool", "string", "double_array" or "string_array".
        default: value when not set; None: not set (the core's default applies).
        description: meaning, unit, default.
        lo, hi: inclusive range for the descriptor (numbers only), or None.
        constraints: the accepted values in words (descriptor ``additional_constraints``).
    """

    key: str
    kind: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    constraints: str = ""


_D, _I, _B, _S, _DA, _SA = "double", "integer", "bool", "string", "double_array", "string_array"


def _p(key, kind, default, description, lo=None, hi=None, constraints=""):
    return ParamSpec(key, kind, default, description, lo, hi, constraints)


#: Every parameter an ftquad node accepts. Scenario keys (default None) are read by ftquad_sim.world
#: and ftquad_control.scenario; the others only by the ROS nodes.
PARAMS: tuple[ParamSpec, ...] = (
    _p("scenario.name", _S, None, "Scenario name used in reports (default: the params file's stem)."),
    # vehicle (ftquad_sim.vehicle.VehicleParams)
    _p("vehicle.mass", _D, None, "m, kg (default 4.493).", 0.0, None, "> 0"),
    _p("vehicle.inertia_x", _D, None, "I_x, kg·m² (default 0.177).", 0.0, None, "> 0; triangle inequality"),
    _p("vehicle.inertia_y", _D, None, "I_y, kg·m² (default 0.177).", 0.0, None, "> 0; triangle inequality"),
    _p("vehicle.inertia_z", _D, None, "I_z, kg·m² (default 0.344).", 0.0, None, "> 0; triangle inequality"),
    _p("vehicle.arm_length", _D, None, "l, centre of mass to rotor, m (default 0.1).", 0.0, None, "> 0"),
    _p("vehicle.gravity", _D, None, "g, m/s² (default 9.8).", 0.0, None, "> 0"),
    _p("vehicle.translational_drag", _D, None, "k_t, N·s/m (default 0.12).", 0.0, None, "≥ 0"),
    _p("vehicle.rotational_drag", _D, None, "k_r, N·m·s/rad (default 0.074).", 0.0, None, "≥ 0"),
    _p("vehicle.drag_thrust_ratio", _D, None, "d, rotor yaw torque per thrust, m (default 0.016).", 0.0, None, "> 0"),
    # rotors (ftquad_sim.rotors.RotorParams)
    _p("rotors.limited", _B, None, "Apply rotors.thrust_min/max (default true)."),
    _p("rotors.thrust_min", _D, None, "Lowest rotor thrust, N (default unbounded).", None, None, "< thrust_max"),
    _p("rotors.thrust_max", _D, None, "Highest rotor thrust, N (default unbounded).", None, None, "> thrust_min"),
    _p("rotors.time_constant", _D, None, "First-order motor lag, s (default 0: none).", 0.0, None, "≥ 0"),
    # plant model mismatch (read by the plant simulator and the headless runner, ignored by the controller and
    # the diagnoser, whose model stays vehicle.* / rotors.*): the plant's value of a vehicle.* or rotors.* key
    _p("plant.vehicle.mass", _D, None, "Plant's m, kg (default vehicle.mass).", 0.0, None, "> 0"),
    _p("plant.vehicle.inertia_x", _D, None, "Plant's I_x, kg·m² (default vehicle.inertia_x).", 0.0, None,
       "> 0; triangle inequality"),
    _p("plant.vehicle.inertia_y", _D, None, "Plant's I_y, kg·m² (default vehicle.inertia_y).", 0.0, None,
       "> 0; triangle inequality"),
    _p("plant.vehicle.inertia_z", _D, None, "Plant's I_z, kg·m² (default vehicle.inertia_z).", 0.0, None,
       "> 0; triangle inequality"),
    _p("plant.vehicle.arm_length", _D, None, "Plant's l, m (default vehicle.arm_length).", 0.0, None, "> 0"),
    _p("plant.vehicle.gravity", _D, None, "Plant's g, m/s² (default vehicle.gravity).", 0.0, None, "> 0"),
    _p("plant.vehicle.translational_drag", _D, None, "Plant's k_t, N·s/m (default vehicle.translational_drag).",
       0.0, None, "≥ 0"),
    _p("plant.vehicle.rotational_drag", _D, None, "Plant's k_r, N·m·s/rad (default vehicle.rotational_drag).",
       0.0, None, "≥ 0"),
    _p("plant.vehicle.drag_thrust_ratio", _D, None, "Plant's d, m (default vehicle.drag_thrust_ratio).", 0.0,
       None, "> 0"),
    _p("plant.rotors.thrust_min", _D, None, "Plant's lowest rotor thrust, N (default rotors.thrust_min).", None,
       None, "< thrust_max"),
    _p("plant.rotors.thrust_max", _D, None, "Plant's highest rotor thrust, N (default rotors.thrust_max).", None,
       None, "> thrust_min"),
    _p("plant.rotors.time_constant", _D, None, "Plant's motor lag, s (default rotors.time_constant).", 0.0, None,
       "≥ 0"),
    # sensor noise (ftquad_sim.plant.NoiseParams)
    _p("noise.attitude", _D, None, "Std of measured Euler angles, rad (default 0).", 0.0, None, "≥ 0"),
    _p("noise.body_rate", _D, None, "Std of measured body rates, rad/s (default 0).", 0.0, None, "≥ 0"),
    _p("noise.position", _D, None, "Std of measured position, m (default 0).", 0.0, None, "≥ 0"),
    _p("noise.velocity", _D, None, "Std of measured velocity, m/s (default 0).", 0.0, None, "≥ 0"),
    _p("noise.seed", _I, None, "Noise generator seed (default 0).", 0, 2**31 - 1, "≥ 0"),
    # path (ftquad_control.geometry.paths.path_from_params)
    _p("path.type", _S, None, "paper_curve, line, circle, helix or expression (default paper_curve).",
       constraints="one of paper_curve, line, circle, helix, expression"),
    _p("path.lambda_min", _D, None, "Lowest path parameter λ searched (default −100)."),
    _p("path.lambda_max", _D, None, "Highest path parameter λ searched (default 100)."),
    _p("path.point", _DA, None, "line: a point on it, m (default [0, 0, 0]).", constraints="3 numbers"),
    _p("path.direction", _DA, None, "line: direction (default [1, 0, 0]).", constraints="3 numbers, non-zero"),
    _p("path.center", _DA, None, "circle/helix: centre, m (circle default [0, 0, −2], helix [0, 0, 0]).",
       constraints="3 numbers"),
    _p("path.radius", _D, None, "circle/helix: radius, m (default 2).", 0.0, None, "> 0"),
    _p("path.climb", _D, None, "helix: m of z per rad (default −0.2).", constraints="non-zero"),
    _p("path.sigma", _SA, None, "expression: σ(lam) as 3 expressions.", constraints="3 expressions of lam"),
    _p("path.s", _SA, None, "expression: s(y1, y2, y3) as 2 expressions (default: derived).",
       constraints="2 expressions of y1, y2, y3"),
    _p("path.closed", _B, None, "expression: the curve is closed (default false)."),
    _p("path.period", _D, None, "expression, closed: λ-period.", 0.0, None, "> 0"),
    _p("path.reference_axis", _DA, None, "expression: axis fixing the normal frame (default [0, 0, 1]).",
       constraints="3 numbers"),
    # speed (ftquad_control.geometry.speed_profile)
    _p("speed.profile", _S, None, "constant or expression (default constant).", constraints="constant, expression"),
    _p("speed.value", _D, None, "constant profile: speed along the path, m/s (default 0.3)."),
    _p("speed.expression", _S, None, "expression profile: speed as a function of arc length s."),
    # initial state
    _p("initial.position", _DA, None, "x, y, z in world NED, m (default [0, 0.9, 0]).", constraints="3 numbers"),
    _p("initial.attitude", _DA, None, "φ, θ, ψ, rad (default [0, 0, 0]).", constraints="3 numbers"),
    _p("initial.velocity", _DA, None, "ẋ, ẏ, ż in world NED, m/s (default [0, 0, 0]).", constraints="3 numbers"),
    _p("initial.body_rates", _DA, None, "p, q, r, rad/s (default [0, 0, 0]).", constraints="3 numbers"),
    _p("initial.thrust_ratio", _D, None, "τf(0) / (m g) (default 1).", 0.0, 10.0, "in (0, 10]"),
    # fault schedule
    _p("fault.rotor", _I, None, "Rotor that fails, 1..4; 0 no fault (default 0).", 0, 4, "0..4"),
    _p("fault.time", _D, None, "Injection time, s (default 0).", 0.0, None, "≥ 0"),
    _p("fault.health", _D, None, "Remaining effectiveness after the fault, 0 total loss (default 0).", 0.0, 1.0,
       "[0, 1]"),
    _p("fault.detection_delay", _D, None,
       "announce: injected — delay from injection to announcement, s (default 0).", 0.0, None, "≥ 0"),
    _p("fault.recovery_time", _D, -1.0, "Time the failed rotor recovers (health 1), s; < 0 never (ROS only).",
       constraints="< 0 (never) or > fault.time"),
    # diagnoser (ftquad_sim.diagnosis)
    _p("diagnoser.announce", _S, "injected",
       "injected: announce at injection + fault.detection_delay (the seed's assumption); "
       "diagnosed: announce what the residual detector finds.", constraints="injected, diagnosed"),
    _p("diagnoser.window", _I, None, "W, control periods in the residual window (default 10).", 1, 100000, "≥ 1"),
    _p("diagnoser.persistence", _I, None, "P, consecutive ticks the test must hold (default 3).", 1, 100000, "≥ 1"),
    _p("diagnoser.min_loss", _D, None, "Lowest lost thrust fraction announced (default 0.45).", 0.0, 1.0, "(0, 1]"),
    _p("diagnoser.min_match", _D, None, "Lowest explained residual fraction (default 0.8).", 0.0, 1.0, "[0, 1]"),
    _p("diagnoser.min_significance", _D, None, "Lowest significance, noise stds (default 8).", 0.0, None, "≥ 0"),
    _p("diagnoser.body_rate_noise", _D, None, "σ of measured body rates assumed, rad/s (default noise.body_rate).",
       0.0, None, "≥ 0"),
    _p("diagnoser.residual_floor", _D, None, "Model-error allowance per period, rad/s (default 1e-4).", 0.0, None,
       "> 0"),
    _p("diagnoser.substeps", _I, None, "RK4 steps per period of the prediction (default 2).", 1, 1000, "≥ 1"),
    # controller
    _p("controller.law", _S, None, "fault_tolerant or nominal_only (default fault_tolerant).",
       constraints="fault_tolerant, nominal_only"),
    _p("controller.period", _D, None, "Control period T, s (default 0.002).", 0.0, 1.0,
       "(0, 1], a whole multiple of sim.step, a whole number of ns"),
    _p("controller.transversal_poles", _DA, None, "Poles of each transversal chain, 1/s (4 negative numbers)."),
    _p("controller.tangential_poles", _DA, None, "Poles of the speed chain, 1/s (3 negative numbers)."),
    _p("controller.fault_transversal_poles", _DA, None, "Poles of each transversal chain after a failure (the "
       "three-rotor laws), 1/s (4 negative numbers; default: transversal_poles, as the seed)."),
    _p("controller.fault_tangential_poles", _DA, None, "Poles of the speed chain after a failure (the three-rotor "
       "laws), 1/s (3 negative numbers; default: tangential_poles, as the seed)."),
    _p("controller.yaw_poles", _DA, None, "Poles of the yaw chain (nominal law), 1/s (2 negative numbers)."),
    _p("controller.yaw_reference", _D, None, "ψ reference of the nominal law, rad (default 0)."),
    _p("controller.coning_bias", _D, None, "Thrust the rotor opposite the failed one holds on average (coning "
       "reference of the three-rotor law), N (default 0: the seed's law exactly).", 0.0, 10.0, "in [0, 10]"),
    _p("controller.coning_spin", _D, None, "|r| above which the full coning bias is used, rad/s (default 4).", 0.1,
       100.0, "in [0.1, 100]"),
    _p("controller.lag_compensation", _B, None, "Lead the rotor commands by the motor lag rotors.time_constant "
       "(default false)."),
    _p("controller.lag_lead_bandwidth", _D, None, "Low-pass of the lag lead's thrust step, rad/s (default 100).",
       0.0, 1e4, "in (0, 10000]"),
    _p("controller.allocation", _S, None, "How wanted rotor thrusts become commands within the rotor limits: "
       "priority (three-rotor modes: keep the total thrust, then the two-sided torque) or clip (each rotor on its "
       "own). Equal where no limit binds (default priority).", constraints="priority, clip"),
    _p("controller.position_filter_bandwidth", _D, None, "Bandwidth of the complementary filter (measured "
       "velocity carried, measured position correcting) whose position the laws see, rad/s (default 0: the "
       "measured position, the seed's law).", 0.0, 100.0, "in [0, 100]"),
    _p("controller.recovery_duration", _D, None, "How long after an announced failure the recovery controller "
       "(receding-horizon optimal commands, laws/recovery_mpc.py) flies before the three-rotor law takes over, s "
       "(default 0: the three-rotor law at once, as the seed; numpy engine only).", 0.0, 60.0, "in [0, 60]"),
    _p("controller.recovery_horizon", _D, None, "The recovery controller's planning horizon, s (default 1.2).",
       1e-3, 10.0, "in [0.001, 10], at least recovery_interval"),
    _p("controller.recovery_interval", _D, None, "Its re-plan interval and command hold, s (default 0.03; a whole "
       "multiple of controller.period).", 1e-3, 1.0, "in [0.001, 1]"),
    _p("controller.recovery_substep", _D, None, "RK4 step of its prediction model, s (default 0.01).", 1e-4, 0.1,
       "in [0.0001, 0.1]"),
    _p("controller.recovery_distance_weight", _D, None, "Its weight on the squared distance to the path, "
       "1/(m² s) (default 300).", 0.0, 1e9, "in [0, 1e9]"),
    _p("controller.recovery_velocity_weight", _D, None, "Its weight on the squared velocity error from the speed "
       "profile along the tangent, s/m² (default 0.3).", 0.0, 1e9, "in [0, 1e9]"),
    _p("controller.recovery_rate_weight", _D, None, "Its weight on the squared roll and pitch rates, s/rad² "
       "(default 0.1).", 0.0, 1e9, "in [0, 1e9]"),
    _p("controller.recovery_slew_weight", _D, None, "Its weight on the squared command change per interval, "
       "1/N² (default 1e-4).", 0.0, 1e9, "in [0, 1e9]"),
    _p("controller.recovery_tilt_weight", _D, None, "Its weight on the squared tilt term 1 − cos φ cos θ, 1/s "
       "(default 0: off).", 0.0, 1e9, "in [0, 1e9]"),
    _p("controller.recovery_distance_scale", _D, None, "Beyond this distance to the path its distance cost grows "
       "linearly instead of quadratically (Huber), m (default 1e9: quadratic).", 1e-3, 1e9, "in [0.001, 1e9]"),
    _p("controller.recovery_step_limit", _D, None, "Its trust region: no command moves more than this per re-plan, "
       "N (default 1e9: none).", 1e-3, 1e9, "in [0.001, 1e9]"),
    _p("controller.min_thrust_fraction", _D, None, "LOW_THRUST below τf/(m g) (default 0.05).", 0.0, 1.0),
    _p("controller.min_cos", _D, None, "ATTITUDE_SINGULAR below |cos θ|, |cos φ| (default 0.05).", 0.0, 1.0),
    _p("controller.min_tube_margin", _D, None, "OUTSIDE_TUBE below this margin (default 0.1).", 0.0, 1.0),
    _p("controller.min_normalized_det", _D, None, "DECOUPLING_SINGULAR below this normalized det D (default 1e-9).",
       0.0, 1.0),
    _p("controller.stale_timeout", _D, 0.5,
       "Wall time without a new state after which the follower reports stale odometry, s (ROS only; "
       "in lockstep at least two lockstep.resend_period).",
       0.0, None, "> 0"),
    # simulation
    _p("sim.step", _D, None, "Plant RK4 step, s (default 0.001).", 0.0, 0.1, "(0, 0.1]"),
    _p("sim.duration", _D, None, "Scenario length, s (default 60).", 0.0, 1e6, "(0, 1e6]"),
    _p("sim.divergence_distance", _D, None, "Run ends as diverged beyond this transversal error, m (default 50).",
       0.0, None, "> 0"),
    _p("sim.max_body_rate", _D, None, "Run ends as tumbling beyond this body rate, rad/s (default 100).",
       0.0, None, "> 0"),
    _p("sim.engine", _S, None, "Engine of the law, plant and diagnoser: compiled (numba kernels, default "
       "when numba imports) or numpy (the reference code); both give the same commands.",
       constraints="compiled, numpy"),
    _p("sim.lockstep", _B, True, "true: the plant advances when every peer answered the latest tick; "
       "false: paced by sim.real_time_factor."),
    _p("sim.real_time_factor", _D, 1.0, "Paced mode: sim seconds per wall second.", 0.0, 1000.0, "(0, 1000]"),
    _p("sim.autostart", _B, True, "The plant starts as soon as its peers are up; false: it waits for a call of "
       "its ~/start service (std_srvs/Trigger), e.g. until a recorder is subscribed."),
    _p("sim.exit_on_end", _B, False, "The plant node exits (status 0 completed, 1 otherwise) when the run ends."),
    # lockstep
    _p("lockstep.wait_for_fault_manager", _B, True,
       "Lockstep: the plant waits for the fault manager's rotor health and the follower for its diagnosis "
       "every tick (false: run without a fault manager)."),
    _p("lockstep.timeout", _D, 10.0, "Lockstep: wall time to wait for a tick's answers before ending the run, s.",
       0.0, None, "> 0"),
    _p("lockstep.startup_timeout", _D, 60.0, "Lockstep: wall time to wait for the peers' first answers, s.",
       0.0, None, "> 0"),
    _p("lockstep.resend_period", _D, 0.5, "Lockstep: a tick not answered within this wall time is sent again, s.",
       0.0, None, "> 0"),
)

PARAM_BY_KEY: dict[str, ParamSpec] = {p.key: p for p in PARAMS}

#: The nodes that declare :data:`PARAMS` (every scenario key).
CONTROL_NODES = ("plant_simulator", "fault_manager", "path_follower")
#: The bag tools (``ftquad_msgs_py.bag``): their parameters are the fields of RecorderConfig / PlayerConfig.
BAG_NODES = ("bag_recorder", "bag_player")
#: The visualization node (``ftquad_control markers``): it declares :data:`PARAMS` and :data:`MARKER_PARAMS`.
VIEW_NODES = ("markers",)
#: Every ftquad node a params file can configure, by node name (fully qualified: ``/`` + name).
FTQUAD_NODES = CONTROL_NODES + BAG_NODES + VIEW_NODES

#: The visualization node's own keys (besides the scenario's, which it reads for the vehicle and path).
MARKER_PARAMS: tuple[ParamSpec, ...] = (
    _p("markers.rate", _D, 30.0, "Highest rate of /ftquad/markers, Hz of sim time (one MarkerArray per "
       "1/rate s of stamps at most).", 0.0, 1000.0, "in (0, 1000]"),
    _p("markers.path_window", _D, 1.5, "Arc length of the desired path drawn ahead of and behind the "
       "vehicle's closest point, m.", 0.0, 1000.0, "in (0, 1000]"),
)
MARKER_PARAM_BY_KEY: dict[str, ParamSpec] = {p.key: p for p in MARKER_PARAMS}
#: Parameters rclpy itself declares on (or accepts for) every node.
ROS_BUILTIN_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})
ROS_BUILTIN_PREFIXES = ("qos_overrides.",)

_KIND_WORDS = {_D: "a double", _I: "an integer", _B: "a bool (true or false)", _S: "a string",
               _DA: "a list of doubles", _SA: "a list of strings"}


def node_parameter_names(node: str) -> frozenset[str]:
    """The parameters ftquad node ``node`` (one of :data:`FTQUAD_NODES`) declares, rclpy's own included.

    The single source: :data:`PARAMS` for the control nodes, the config dataclasses of the bag tools
    (imported only when asked, since they import rclpy).
    """
    if node in CONTROL_NODES:
        return frozenset(PARAM_BY_KEY) | ROS_BUILTIN_PARAMETERS
    if node in VIEW_NODES:
        return frozenset(PARAM_BY_KEY) | frozenset(MARKER_PARAM_BY_KEY) | ROS_BUILTIN_PARAMETERS
    if node in BAG_NODES:
        import dataclasses

        try:
            if node == "bag_recorder":
                from .bag.recorder_node import RecorderConfig as config
            else:
                from .bag.player_node import PlayerConfig as config
        except ImportError:  # no rclpy: the bag tools cannot run here, nothing to check against
            return ROS_BUILTIN_PARAMETERS
        return frozenset(f.name for f in dataclasses.fields(config)) | ROS_BUILTIN_PARAMETERS
    raise KeyError(f"not an ftquad node: {node!r}")


def is_parameter_of(key: str, node: str) -> bool:
    """Whether ``node`` accepts parameter ``key``."""
    return key in node_parameter_names(node) or key.startswith(ROS_BUILTIN_PREFIXES)


def unknown_parameter(key: str, nodes: Iterable[str]) -> str | None:
    """None if one of ``nodes`` accepts ``key``; else the message, with the closest known key.

    ``unknown parameter controller.perod (did you mean controller.period?)``
    """
    import difflib

    nodes = tuple(nodes)
    if any(is_parameter_of(key, n) for n in nodes):
        return None
    shown = key if len(key) <= 100 else key[:100] + "..."
    elsewhere = [n for n in FTQUAD_NODES if n not in nodes and is_parameter_of(key, n)]
    if elsewhere:
        return (f"unknown parameter {shown} for {', '.join(nodes)} (a parameter of {' and '.join(elsewhere)}: "
                f"put it in a {elsewhere[0]}: section)")
    names = sorted(set().union(*(node_parameter_names(n) for n in nodes))) if nodes else []
    # difflib is quadratic in the lengths: no suggestion for a key far longer than any known one.
    close = difflib.get_close_matches(key, names, n=1, cutoff=0.6) if len(key) <= 200 else []
    if close:
        return f"unknown parameter {shown} (did you mean {close[0]}?)"
    return f"unknown parameter {shown} (not a parameter of {', '.join(nodes) or 'any ftquad node'})"


def parameter_type_problem(key: str, value: Any) -> str | None:
    """None if ``value`` (as ROS parsed it) has the type ``key``'s descriptor accepts, else the message.

    An integer is accepted for a double (and an integer list for a double list), as the nodes accept
    it (``mass: 4``). Unknown keys and None (not set) are not checked here.
    """
    from .params_yaml import format_value, ros_type_name

    spec = PARAM_BY_KEY.get(key) or MARKER_PARAM_BY_KEY.get(key)
    if spec is None or value is None:
        return None
    number = (int, float)
    if isinstance(value, (list, tuple)):
        items = list(value)
        ok = {
            _DA: all(isinstance(v, number) and not isinstance(v, bool) for v in items),
            _SA: all(isinstance(v, str) for v in items),
        }.get(spec.kind, False)
    else:
        ok = {
            _D: isinstance(value, number) and not isinstance(value, bool),
            _I: isinstance(value, int) and not isinstance(value, bool),
            _B: isinstance(value, bool),
            _S: isinstance(value, str),
        }.get(spec.kind, False)
    if ok:
        return None
    try:
        given = format_value(list(value) if isinstance(value, tuple) else value)
    except ValueError:
        given = repr(value)
    if len(given) > 80:
        given = given[:80] + "..."
    hint = ""
    if spec.kind == _I and isinstance(value, float) and math.isfinite(value) and value == int(value):
        hint = f" (write {int(value)})"
    elif isinstance(value, str) and spec.kind in (_D, _I, _B):
        hint = (" (ROS reads it as a string: it is quoted, or not a number ROS reads, e.g. beyond the double "
                "range ±1.8e308)")
    constraints = spec.constraints
    accepted = "" if not constraints else f" in {constraints}" if constraints[0] in "([" else f" ({constraints})"
    return f"{key}: expected {_KIND_WORDS[spec.kind]}{accepted}, got the {ros_type_name(value)} {given}{hint}"



@dataclass(frozen=True)
class RosSettings:
    """The keys only the ROS nodes read, validated."""

    announce: str = "injected"
    recovery_time: float = -1.0
    lockstep: bool = True
    real_time_factor: float = 1.0
    exit_on_end: bool = False
    autostart: bool = True
    wait_for_fault_manager: bool = True
    lockstep_timeout: float = 10.0
    startup_timeout: float = 60.0
    resend_period: float = 0.5
    stale_timeout: float = 0.5

    @classmethod
    def from_params(cls, params: Mapping[str, Any], scenario: Any) -> RosSettings:
        """The settings of ``params``, checked against ``scenario`` (anything with ``fault.active``,
        ``fault.time`` and ``control_period``: a validated world or scenario)."""
        def get(key):
            value = params.get(key)
            return PARAM_BY_KEY[key].default if value is None else value

        announce = get("diagnoser.announce")
        if announce not in ANNOUNCE_MODES:
            raise RosParameterError(
                f"diagnoser.announce: unknown mode {announce!r}; accepted: {', '.join(ANNOUNCE_MODES)}")
        settings = cls(
            announce=announce,
            recovery_time=float(get("fault.recovery_time")),
            lockstep=bool(get("sim.lockstep")),
            real_time_factor=float(get("sim.real_time_factor")),
            exit_on_end=bool(get("sim.exit_on_end")),
            autostart=bool(get("sim.autostart")),
            wait_for_fault_manager=bool(get("lockstep.wait_for_fault_manager")),
            lockstep_timeout=float(get("lockstep.timeout")),
            startup_timeout=float(get("lockstep.startup_timeout")),
            resend_period=float(get("lockstep.resend_period")),
            stale_timeout=float(get("controller.stale_timeout")),
        )
        positive = {
            "sim.real_time_factor": settings.real_time_factor,
            "lockstep.timeout": settings.lockstep_timeout,
            "lockstep.startup_timeout": settings.startup_timeout,
            "lockstep.resend_period": settings.resend_period,
            "controller.stale_timeout": settings.stale_timeout,
        }
        for key, value in positive.items():
            if not (math.isfinite(value) and value > 0):
                raise RosParameterError(f"{key}: must be a finite number > 0, got {value!r}")
        if settings.real_time_factor > 1000:
            raise RosParameterError(f"sim.real_time_factor: must be in (0, 1000], got {settings.real_time_factor!r}")
        if not math.isfinite(settings.recovery_time):
            raise RosParameterError(f"fault.recovery_time: must be finite, got {settings.recovery_time!r}")
        if settings.recovery_time >= 0 and scenario.fault.active and settings.recovery_time <= scenario.fault.time:
            raise RosParameterError(
                f"fault.recovery_time: must be < 0 (never) or > fault.time = {scenario.fault.time} s, "
                f"got {settings.recovery_time}"
            )
        period_ns = scenario.control_period * 1e9
        if abs(period_ns - round(period_ns)) > 1e-6 * max(1.0, period_ns):
            raise RosParameterError(
                f"controller.period: must be a whole number of nanoseconds (sim time is stamped in ns), "
                f"got {scenario.control_period!r} s"
            )
        return settings


@dataclass
class Validated:
    """The result of validating a flat parameter set.

    Attributes:
        scenario: what the node flies (``ftquad_sim.world.World`` or ``ftquad_control.scenario.Scenario``).
        diagnoser: ``ftquad_sim.diagnosis.DiagnoserParams``.
        settings: the ROS-only keys.
        params: the flat set that was validated (not-set keys left out).
    """

    scenario: Any
    diagnoser: Any
    settings: RosSettings
    params: dict[str, Any]


#: ``validate(params, name=...) -> Validated``; raises RosParameterError naming the parameter.
Validator = Callable[..., Validated]


def _descriptor(spec: ParamSpec):
    from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType

    types = {
        _D: ParameterType.PARAMETER_DOUBLE,
        _I: ParameterType.PARAMETER_INTEGER,
        _B: ParameterType.PARAMETER_BOOL,
        _S: ParameterType.PARAMETER_STRING,
        _DA: ParameterType.PARAMETER_DOUBLE_ARRAY,
        _SA: ParameterType.PARAMETER_STRING_ARRAY,
    }
    d = ParameterDescriptor(name=spec.key, type=types[spec.kind], description=spec.description,
                            additional_constraints=spec.constraints)
    if spec.kind == _D and (spec.lo is not None or spec.hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(-math.inf if spec.lo is None else spec.lo),
            to_value=float(math.inf if spec.hi is None else spec.hi), step=0.0)]
    elif spec.kind == _I and spec.lo is not None and spec.hi is not None:
        d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
    return d


def _ros_type(spec: ParamSpec):
    from rclpy.parameter import Parameter

    return {
        _D: Parameter.Type.DOUBLE,
        _I: Parameter.Type.INTEGER,
        _B: Parameter.Type.BOOL,
        _S: Parameter.Type.STRING,
        _DA: Parameter.Type.DOUBLE_ARRAY,
        _SA: Parameter.Type.STRING_ARRAY,
    }[spec.kind]


def _coerce(spec: ParamSpec, value):
    """An integer (list) given for a double (list) parameter, as that double (list); else unchanged."""
    if spec.kind == _D and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if spec.kind == _DA and isinstance(value, (list, tuple)) and all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]
    return value


def _value(param) -> Any:
    from rclpy.parameter import Parameter

    if param.type_ == Parameter.Type.NOT_SET:
        return None
    value = param.value
    if isinstance(value, (list, tuple)) or hasattr(value, "tolist"):
        value = list(value.tolist() if hasattr(value, "tolist") else value)
    return value


class NodeParameters:
    """Declares every ftquad parameter on a node, validates them, and guards runtime changes.

    Args:
        node: the rclpy node.
        validate: the node's :data:`Validator` (what it reads, checked by the package that reads it).
        live_keys: keys the node applies while running; a change to any other key is rejected.
        on_change: called with (changed {key: value}, Validated) after an accepted change.

    Attributes:
        validated: the current :class:`Validated` set.
    Raises RosParameterError at construction for invalid parameters.
    """

    def __init__(self, node, validate: Validator, live_keys: Iterable[str] = (),
                 on_change: Callable[[dict[str, Any], Validated], None] | None = None):
        self.node = node
        self.validate = validate
        self.live_keys = frozenset(live_keys)
        self.on_change = on_change
        flat = declare_parameters(node)
        self.validated = validate(flat, name=flat.get("scenario.name") or "scenario")
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)
        self._pending: tuple[dict[str, Any], Validated] | None = None

    @property
    def scenario(self) -> Any:
        return self.validated.scenario

    @property
    def settings(self) -> RosSettings:
        return self.validated.settings

    @property
    def diagnoser(self) -> Any:
        return self.validated.diagnoser

    def _on_set(self, parameters):
        from rcl_interfaces.msg import SetParametersResult

        changed = {}
        for param in parameters:
            if param.name not in PARAM_BY_KEY:
                continue  # use_sim_time and other rclpy parameters
            if param.name not in self.live_keys:
                return SetParametersResult(
                    successful=False,
                    reason=f"{param.name}: read at startup only by {self.node.get_name()}; restart the node "
                           f"(with --params-file / -p) to change it",
                )
            changed[param.name] = _coerce(PARAM_BY_KEY[param.name], _value(param))
        if not changed:
            return SetParametersResult(successful=True)
        candidate = dict(self.validated.params)
        for key, value in changed.items():
            if value is None:
                candidate.pop(key, None)
            else:
                candidate[key] = value
        try:
            validated = self.validate(candidate, name=self.validated.scenario.name)
        except RosParameterError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (changed, validated)
        return SetParametersResult(successful=True)

    def _post_set(self, parameters):
        if self._pending is None:
            return
        changed, validated = self._pending
        self._pending = None
        self.validated = validated
        if self.on_change is not None:
            self.on_change(changed, validated)


def declare_parameters(node, specs: Iterable[ParamSpec] = PARAMS) -> dict[str, Any]:
    """Declare every key of ``specs`` (default :data:`PARAMS`) on ``node``; return the flat dict of the set ones.

    Raises RosParameterError for a key no ftquad node knows (with the closest known key), a value
    of the wrong type, or one out of the descriptor's range.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.parameter import Parameter

    overrides = getattr(node, "_parameter_overrides", {})
    # The node cannot tell which section of a params file a key came from, and /** sections may
    # carry the bag tools' keys: a key is refused when no ftquad node has it (the file readers of
    # the command-line tools check each section against the nodes it names, see params_file.py).
    for key in sorted(overrides):
        problem = unknown_parameter(key, FTQUAD_NODES)
        if problem is not None:
            raise RosParameterError(problem)
    specs = tuple(specs)
    for key in sorted(k for k in overrides if k in PARAM_BY_KEY or k in MARKER_PARAM_BY_KEY):
        problem = parameter_type_problem(key, _value(overrides[key]))
        if problem is not None:
            raise RosParameterError(problem)
    flat: dict[str, Any] = {}
    for spec in specs:
        if spec.key in overrides:
            ov = overrides[spec.key]
            coerced = _coerce(spec, ov.value)
            if coerced is not ov.value:
                overrides[spec.key] = Parameter(spec.key, value=coerced)
        try:
            if spec.default is None:
                param = node.declare_parameter(spec.key, _ros_type(spec), _descriptor(spec))
            else:
                param = node.declare_parameter(spec.key, spec.default, _descriptor(spec))
        except InvalidParameterTypeException as exc:
            raise RosParameterError(f"{spec.key}: expected a {spec.kind.replace('_', ' ')}: {exc}") from None
        except InvalidParameterValueException:
            given = overrides[spec.key].value if spec.key in overrides else spec.default
            lo = "-inf" if spec.lo is None else spec.lo
            hi = "inf" if spec.hi is None else spec.hi
            raise RosParameterError(
                f"{spec.key}: {given!r} is out of range [{lo}, {hi}]"
                + (f" ({spec.constraints})" if spec.constraints else "")) from None
        value = _value(param)
        if value is not None:
            flat[spec.key] = value
    return flat
