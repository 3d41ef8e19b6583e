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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from ftquad_msgs_py.param_schema import RosParameterError, RosSettings, Validated
from ftquad_msgs_py.params_file import ScenarioError, read_number, read_vector3

from .diagnosis import DiagnoserParams
from .engine import EngineError, resolve_engine
from .plant import NoiseParams
from .rotors import RotorParams
from .vehicle import ParameterError, VehicleParams

__all__ = ["World", "FaultSpec", "LAWS", "check_rotor_limits", "validate"]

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


@dataclass
class World:
    """The simulated world of a scenario, validated.

    Attributes:
        vehicle, rotors, noise: the plant's parameters.
        initial_state: (12,) x(0), seed's order.
        initial_thrust: τf(0), N.
        fault: the scheduled fault.
        law: controller.law (the rotor limits are checked against the flight it asks for).
        plant_step: RK4 step, s. control_period: T, s (a whole multiple of plant_step).
        duration: run length, s. divergence_distance: m. max_body_rate: rad/s.
        name: scenario name. params: the flat parameters it was read from.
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

    @classmethod
    def from_params(cls, params: Mapping, name: str = "scenario") -> World:
        """Raises ScenarioError naming the parameter and its accepted range."""
        try:
            vehicle = VehicleParams.from_params(params)
            rotors = RotorParams.from_params(params)
            if not params.get("rotors.limited", True):
                rotors = RotorParams(time_constant=rotors.time_constant)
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
