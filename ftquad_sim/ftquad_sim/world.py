"""The simulated world of a scenario: what the plant simulator and the fault manager fly.

The part of a params file (:mod:`ftquad_msgs_py.params_file`) that the simulated world reads:
vehicle, rotors, sensor noise, initial state, the fault schedule, the plant step and control period,
the run's length and end conditions, and the residual diagnoser. :class:`World` is validated here,
without anything of the controller; ``ftquad_control.scenario.Scenario`` adds the path, speed
profile, gains and law settings on top of it. :func:`validate` is the plant simulator's and the
fault manager's parameter validator (:class:`ftquad_msgs_py.param_schema.NodeParameters`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np
from ftquad_msgs_py.param_schema import RosParameterError, RosSettings, Validated
from ftquad_msgs_py.params_file import ScenarioError, read_number, read_vector3

from .diagnosis import DiagnoserParams
from .engine import EngineError, resolve_engine
from .plant import NoiseParams
from .rotors import RotorParams
from .vehicle import ParameterError, VehicleParams

__all__ = ["World", "FaultSpec", "LAWS", "check_rotor_limits", "validate", "plant_model", "per_vehicle_plant_models",
           "PLANT_PREFIX", "PLANT_KEYS"]

#: controller.law values (the plant checks the rotor limits against the flight the law asks for).
LAWS = ("fault_tolerant", "nominal_only")


@dataclass(frozen=True)
class FaultSpec:
    """A scheduled rotor fault.

    Attributes:
        rotor: 1..4, or 0 for no fault.
        time: injection time, s.
        health: remaining effectiveness in [0, 1) (0: total loss, the seed's case).
        detection_delay: time from injection to the announcement the controller acts on, s
            (headless runner; the ROS diagnoser measures its own).
    """

    rotor: int = 0
    time: float = 0.0
    health: float = 0.0
    detection_delay: float = 0.0

    @property
    def active(self) -> bool:
        return self.rotor != 0


def check_rotor_limits(vehicle: VehicleParams, rotors: RotorParams, fault: FaultSpec, law: str) -> None:
    """Refuse rotor limits that cannot hold the vehicle up in the flight the scenario asks for.

    Four rotors hover at m g / 4 each. After a failure the three-rotor law flies the seed's spinning
    equilibrium, where the two rotors adjacent to the failed one carry m g / 2 each and the opposite
    rotor sits at 0 N (on the path-following manifold the law commands exactly 0 N there: see
    ftquad_control.laws.coning), so it needs thrust_max ≥ m g / 2 and thrust_min ≤ 0. Raises
    ScenarioError naming the parameters and the thrust that would be needed.
    """
    if not rotors.bounded:
        return
    weight = vehicle.hover_thrust
    limits = f"[{rotors.thrust_min:g}, {rotors.thrust_max:g}] N"
    if not rotors.thrust_min <= weight / 4 <= rotors.thrust_max:
        raise ScenarioError(
            f"rotors.thrust_min/thrust_max: {limits} cannot hover the vehicle on four rotors: each must give "
            f"m g / 4 = {weight / 4:.4g} N (m = {vehicle.mass:g} kg, g = {vehicle.gravity:g} m/s²)"
        )
    if fault.active and law == "fault_tolerant":
        if rotors.thrust_max < weight / 2:
            raise ScenarioError(
                f"rotors.thrust_max: {rotors.thrust_max:g} N cannot hold the vehicle after M{fault.rotor} fails: the "
                f"three-rotor equilibrium needs m g / 2 = {weight / 2:.4g} N on each rotor adjacent to it"
            )
        if rotors.thrust_min > 0.0:
            raise ScenarioError(
                f"rotors.thrust_min: {rotors.thrust_min:g} N > 0 makes the three-rotor equilibrium infeasible: it "
                f"holds the rotor opposite M{fault.rotor} at 0 N"
            )


#: Prefix of the plant's own model keys: ``plant.vehicle.mass`` is the simulated vehicle's ``vehicle.mass``.
PLANT_PREFIX = "plant."
#: The plant keys that can differ between the vehicles of one run (headless.simulate's ``plant_values``).
PLANT_VEHICLE_KEYS = tuple(f"plant.vehicle.{f.name}" for f in fields(VehicleParams))
PLANT_ROTOR_KEYS = ("plant.rotors.thrust_min", "plant.rotors.thrust_max", "plant.rotors.time_constant")
PLANT_KEYS = PLANT_VEHICLE_KEYS + PLANT_ROTOR_KEYS


def _plant_message(exc: ParameterError) -> str:
    text = str(exc)
    return PLANT_PREFIX + text if text.startswith(("vehicle.", "rotors.")) else text


def plant_model(params: Mapping, vehicle: VehicleParams, rotors: RotorParams) -> tuple[VehicleParams, RotorParams]:
    """The plant's vehicle and rotors: ``plant.vehicle.*`` / ``plant.rotors.*`` over the controller's model.

    Model mismatch: the simulated vehicle differs from the model the controller (and the diagnoser)
    use, ``vehicle.*`` / ``rotors.*``. With no ``plant.*`` key the controller's own objects are
    returned (no mismatch, nothing rebuilt). ``rotors.limited: false`` applies to the plant's rotors
    too. Raises ParameterError naming the ``plant.*`` key and its accepted range.
    """
    own = {k[len(PLANT_PREFIX):]: v for k, v in params.items() if k.startswith(PLANT_PREFIX) and v is not None}
    if not own:
        return vehicle, rotors
    merged = {**params, **own}
    try:
        plant_vehicle = VehicleParams.from_params(merged) if any(k.startswith("vehicle.") for k in own) else vehicle
        plant_rotors = rotors
        if any(k.startswith("rotors.") for k in own):
            plant_rotors = RotorParams.from_params(merged)
            if not params.get("rotors.limited", True):
                plant_rotors = RotorParams(time_constant=plant_rotors.time_constant)
    except ParameterError as exc:
        raise ParameterError(_plant_message(exc)) from None
    return plant_vehicle, plant_rotors


def per_vehicle_plant_models(world, values: Mapping[str, Any], size: int) -> tuple[list[VehicleParams],
                                                                                  list[RotorParams]]:
    """Each vehicle's plant model: the world's plant (``world.plant_vehicle``, ``world.plant_rotors``) with
    ``values`` (key of :data:`PLANT_KEYS` → scalar or (size,) array) applied, validated as the params
    file's ``plant.*`` keys are.

    Raises ScenarioError naming the key, the vehicle and the accepted range for a value that makes a
    plant model invalid (e.g. plant.vehicle.mass ≤ 0).
    """
    unknown = [k for k in values if k not in PLANT_KEYS]
    if unknown:
        raise ScenarioError(f"{unknown[0]}: not a plant model key; accepted: {', '.join(PLANT_KEYS)}")
    limited = world.params.get("rotors.limited", True)
    columns = {k: np.broadcast_to(np.asarray(v, dtype=float), (size,)) for k, v in values.items()}
    vehicles: list[VehicleParams] = []
    rotors: list[RotorParams] = []
    for i in range(size):
        own = {k.rsplit(".", 1)[1]: float(c[i]) for k, c in columns.items() if k.startswith("plant.vehicle.")}
        own_rotors = {k.rsplit(".", 1)[1]: float(c[i]) for k, c in columns.items()
                      if k.startswith("plant.rotors.") and (limited or k.endswith("time_constant"))}
        try:
            vehicles.append(replace(world.plant_vehicle, **own) if own else world.plant_vehicle)
            rotors.append(replace(world.plant_rotors, **own_rotors) if own_rotors else world.plant_rotors)
        except ParameterError as exc:
            drawn = ", ".join(f"{k}={float(c[i]):g}" for k, c in columns.items())
            raise ScenarioError(f"{_plant_message(exc)} (vehicle {i}: {drawn})") from None
    return vehicles, rotors


@dataclass
class World:
    """The simulated world of a scenario, validated.

    Attributes:
        vehicle, rotors: the vehicle model (``vehicle.*``, ``rotors.*``), what the controller and the
            diagnoser know; the plant flies ``plant_vehicle``, ``plant_rotors`` (the same without a
            ``plant.*`` key). noise: the sensor noise.
        initial_state: (12,) x(0), seed's order.
        initial_thrust: τf(0), N.
        fault: the scheduled fault.
        law: controller.law (the rotor limits are checked against the flight it asks for).
        plant_step: RK4 step, s. control_period: T, s (a whole multiple of plant_step).
        duration: run length, s. divergence_distance: m. max_body_rate: rad/s.
        name: scenario name. params: the flat parameters it was read from.
        plant_vehicle, plant_rotors: the simulated vehicle and rotors (``plant.*`` over ``vehicle.*``,
            ``rotors.*``: :func:`plant_model`); None: the controller's model, no mismatch.
    """

    vehicle: VehicleParams
    rotors: RotorParams
    noise: NoiseParams
    initial_state: np.ndarray
    initial_thrust: float
    fault: FaultSpec
    law: str = "fault_tolerant"
    plant_step: float = 0.001
    control_period: float = 0.002
    duration: float = 60.0
    divergence_distance: float = 50.0
    max_body_rate: float = 100.0
    name: str = "scenario"
    params: dict[str, Any] = field(default_factory=dict)
    plant_vehicle: VehicleParams | None = None
    plant_rotors: RotorParams | None = None

    def __post_init__(self):
        if self.plant_vehicle is None:
            self.plant_vehicle = self.vehicle
        if self.plant_rotors is None:
            self.plant_rotors = self.rotors

    @classmethod
    def from_params(cls, params: Mapping, name: str = "scenario") -> World:
        """Raises ScenarioError naming the parameter and its accepted range."""
        try:
            vehicle = VehicleParams.from_params(params)
            rotors = RotorParams.from_params(params)
            if not params.get("rotors.limited", True):
                rotors = RotorParams(time_constant=rotors.time_constant)
            plant_vehicle, plant_rotors = plant_model(params, vehicle, rotors)
            noise = NoiseParams.from_params(params)
        except ParameterError as exc:
            raise ScenarioError(str(exc)) from None
        x0 = np.zeros(12)
        x0[0:3] = read_vector3(params, "initial.attitude", [0.0, 0.0, 0.0])
        x0[3:6] = read_vector3(params, "initial.body_rates", [0.0, 0.0, 0.0])
        x0[6:9] = read_vector3(params, "initial.position", [0.0, 0.9, 0.0])
        x0[9:12] = read_vector3(params, "initial.velocity", [0.0, 0.0, 0.0])
        thrust_ratio = read_number(params, "initial.thrust_ratio", 1.0, 0.0, 10.0, lo_open=True)
        rotor = params.get("fault.rotor", 0)
        if isinstance(rotor, bool) or rotor not in (0, 1, 2, 3, 4):
            raise ScenarioError(f"fault.rotor: expected 0 (no fault) or a rotor 1..4, got {rotor!r}")
        fault = FaultSpec(
            rotor=int(rotor),
            time=read_number(params, "fault.time", 0.0, 0.0),
            health=read_number(params, "fault.health", 0.0, 0.0, 1.0),
            detection_delay=read_number(params, "fault.detection_delay", 0.0, 0.0),
        )
        law = params.get("controller.law", "fault_tolerant")
        if law not in LAWS:
            raise ScenarioError(f"controller.law: unknown law {law!r}; accepted: {', '.join(LAWS)}")
        plant_step = read_number(params, "sim.step", 0.001, 0.0, 0.1, lo_open=True)
        control_period = read_number(params, "controller.period", 0.002, 0.0, 1.0, lo_open=True)
        ratio = control_period / plant_step
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ScenarioError(
                f"controller.period: must be a whole multiple (≥ 1) of sim.step = {plant_step} s, "
                f"got {control_period} s"
            )
        check_rotor_limits(vehicle, rotors, fault, law)
        return cls(
            vehicle=vehicle,
            rotors=rotors,
            noise=noise,
            initial_state=x0,
            initial_thrust=thrust_ratio * vehicle.hover_thrust,
            fault=fault,
            law=law,
            plant_step=plant_step,
            control_period=control_period,
            duration=read_number(params, "sim.duration", 60.0, 0.0, 1e6, lo_open=True),
            divergence_distance=read_number(params, "sim.divergence_distance", 50.0, 0.0, lo_open=True),
            max_body_rate=read_number(params, "sim.max_body_rate", 100.0, 0.0, lo_open=True),
            name=str(params.get("scenario.name", name)),
            params=dict(params),
            plant_vehicle=plant_vehicle,
            plant_rotors=plant_rotors,
        )


def validate(params: Mapping[str, Any], name: str = "scenario") -> Validated:
    """Validate a flat parameter set as the plant simulator and the fault manager read it: the world,
    the diagnoser, the engine and the ROS-only keys. RosParameterError names the problem."""
    flat = {k: v for k, v in params.items() if v is not None}
    try:
        world = World.from_params(flat, name=name)
        diagnoser = DiagnoserParams.from_params(flat)
        resolve_engine(flat.get("sim.engine"))
    except (ScenarioError, ParameterError, EngineError) as exc:
        raise RosParameterError(str(exc)) from None
    settings = RosSettings.from_params(flat, world)
    return Validated(world, diagnoser, settings, flat)
