"""Scenarios: a params file read as everything a closed-loop run needs, world and controller.

The params file is read by :mod:`ftquad_msgs_py.params_file` (as ROS 2 Jazzy reads it, unknown keys
and wrong types refused); the simulated world's keys are validated by :mod:`ftquad_sim.world`, and
the controller's (path, speed profile, gains, singularity limits, coning, lag lead) here.
:func:`validate` is the path follower's parameter validator and what the runners check a scenario
with. The params-file functions are re-exported here for the tools and tests.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np
from ftquad_msgs_py.param_schema import RosParameterError, RosSettings, Validated
from ftquad_msgs_py.params_file import (
    ScenarioError,
    check_overrides,
    check_params,
    effective_params_text,
    flatten_params,
    load_params_file,
    node_view,
    parse_override,
    read_number,
    read_params,
)
from ftquad_sim.diagnosis import DiagnoserParams
from ftquad_sim.engine import EngineError, resolve_engine
from ftquad_sim.plant import NoiseParams
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams
from ftquad_sim.world import (
    LAWS,
    PLANT_KEYS,
    PLANT_PREFIX,
    FaultSpec,
    World,
    check_rotor_limits,
    per_vehicle_plant_models,
    plant_model,
)

from ftquad_control.geometry.paths import Path, PathError, path_from_params
from ftquad_control.geometry.speed_profile import SpeedProfile, SpeedProfileError
from ftquad_control.laws.allocation import check_allocation
from ftquad_control.laws.coning import ConingSettings
from ftquad_control.laws.gains import Gains
from ftquad_control.laws.recovery_mpc import RECOVERY_KEYS, RecoverySettings
from ftquad_control.laws.transverse_feedback import SingularityLimits

__all__ = ["ScenarioError", "Scenario", "FaultSpec", "check_rotor_limits", "load_params_file", "flatten_params",
           "CONFIG_DIR", "read_params", "check_params", "node_view", "check_overrides", "parse_override",
           "effective_params_text", "validate", "LAWS", "plant_model", "per_vehicle_plant_models", "PLANT_PREFIX",
           "PLANT_KEYS"]

def _config_dir() -> FilePath:
    """The repository's config/ (source or editable install), else the installed share/ftquad_control/config."""
    source = FilePath(__file__).resolve().parents[2] / "config"
    if (source / "paper.yaml").is_file():
        return source
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:
        return source
    try:
        return FilePath(get_package_share_directory("ftquad_control")) / "config"
    except PackageNotFoundError:
        return source


#: The scenario params files: the repository's config/ or, in a colcon install, share/ftquad_control/config.
CONFIG_DIR = _config_dir()




#: Thrust margin above the three-rotor equilibrium (m g / 2 per adjacent rotor), N, below which the recovery
#: phase as tuned recovers fewer vehicles than the three-rotor law alone (docs/feasible_control.md §6c).
RECOVERY_MARGIN = 3.0


def _warn_tight_recovery(vehicle: VehicleParams, rotors: RotorParams, fault: FaultSpec, law: str) -> None:
    """Warn when the recovery phase would fly the scenario's failure with less than RECOVERY_MARGIN to spare
    (as check_rotor_limits: a bounded rotor, a fault, the fault-tolerant law)."""
    if not rotors.bounded or not fault.active or law != "fault_tolerant":
        return
    margin = rotors.thrust_max - vehicle.hover_thrust / 2
    if margin < RECOVERY_MARGIN:
        warnings.warn(
            f"controller.recovery_duration: the recovery phase flies rotors with {margin:.3g} N above the "
            f"three-rotor equilibrium's m g / 2 = {vehicle.hover_thrust / 2:.4g} N (rotors.thrust_max "
            f"{rotors.thrust_max:g} N); below {RECOVERY_MARGIN:g} N it recovers fewer vehicles than the law alone "
            f"(realistic.yaml's Monte Carlo at 25 / 23 N: 96.1 / 57.8 % against 98.0 / 90.2 %): consider "
            f"controller.recovery_duration: 0", stacklevel=3)


@dataclass
class Scenario:
    """Everything a closed-loop run needs, validated: the simulated world's fields
    (:class:`ftquad_sim.world.World`, same names) and the controller's."""

    vehicle: VehicleParams
    rotors: RotorParams
    noise: NoiseParams
    path: Path
    speed: SpeedProfile
    gains: Gains
    limits: SingularityLimits
    initial_state: np.ndarray
    initial_thrust: float
    fault: FaultSpec
    coning: ConingSettings = field(default_factory=ConingSettings)
    lag_compensation: bool = False
    lag_lead_bandwidth: float = 100.0
    allocation: str = "priority"
    position_filter_bandwidth: float = 0.0
    recovery: RecoverySettings = field(default_factory=RecoverySettings)
    law: str = "fault_tolerant"
    plant_step: float = 0.001
    control_period: float = 0.002
    duration: float = 60.0
    divergence_distance: float = 50.0
    max_body_rate: float = 100.0
    name: str = "scenario"
    params: dict[str, Any] = field(default_factory=dict)
    #: The simulated vehicle and rotors (``plant.vehicle.*``, ``plant.rotors.*`` over ``vehicle.*``,
    #: ``rotors.*``: ftquad_sim.world.plant_model); None: the controller's model (``vehicle``, ``rotors``).
    plant_vehicle: VehicleParams | None = None
    plant_rotors: RotorParams | None = None

    def __post_init__(self):
        if self.plant_vehicle is None:
            self.plant_vehicle = self.vehicle
        if self.plant_rotors is None:
            self.plant_rotors = self.rotors

    @classmethod
    def from_params(cls, params: Mapping, name: str = "scenario") -> Scenario:
        """The world (:meth:`ftquad_sim.world.World.from_params`), then the controller's keys.
        Raises ScenarioError naming the parameter and its accepted range."""
        world = World.from_params(params, name=name)
        try:
            path = path_from_params(params)
            speed = SpeedProfile.from_params(params)
            gains = Gains.from_params(params)
        except (ParameterError, PathError, SpeedProfileError) as exc:
            raise ScenarioError(str(exc)) from None
        limits = SingularityLimits(
            min_thrust_fraction=read_number(params, "controller.min_thrust_fraction", 0.05, 0.0, 1.0),
            min_cos=read_number(params, "controller.min_cos", 0.05, 0.0, 1.0),
            min_tube_margin=read_number(params, "controller.min_tube_margin", 0.1, 0.0, 1.0),
            min_normalized_det=read_number(params, "controller.min_normalized_det", 1e-9, 0.0, 1.0),
        )
        try:
            coning = ConingSettings(
                bias=read_number(params, "controller.coning_bias", 0.0, 0.0, 10.0),
                full_spin=read_number(params, "controller.coning_spin", 4.0, 0.1, 100.0),
            )
        except ParameterError as exc:
            raise ScenarioError(str(exc)) from None
        lag_compensation = params.get("controller.lag_compensation", False)
        if not isinstance(lag_compensation, bool):
            raise ScenarioError(f"controller.lag_compensation: expected true or false, got {lag_compensation!r}")
        lag_lead_bandwidth = read_number(params, "controller.lag_lead_bandwidth", 100.0, 0.0, 1e4, lo_open=True)
        try:
            allocation = check_allocation(params.get("controller.allocation", "priority"))
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
        position_filter_bandwidth = read_number(params, "controller.position_filter_bandwidth", 0.0, 0.0, 100.0)
        try:
            recovery = RecoverySettings(**{name: params[key] for name, key in RECOVERY_KEYS.items() if key in params})
        except ParameterError as exc:
            raise ScenarioError(str(exc)) from None
        if recovery.enabled:
            periods = recovery.interval / world.control_period
            if abs(periods - round(periods)) > 1e-9 * periods:
                raise ScenarioError(f"controller.recovery_interval: must be a whole multiple of controller.period "
                                    f"({world.control_period:g} s), got {recovery.interval:g} s")
            _warn_tight_recovery(world.vehicle, world.rotors, world.fault, world.law)
        return cls(
            vehicle=world.vehicle,
            rotors=world.rotors,
            noise=world.noise,
            path=path,
            speed=speed,
            gains=gains,
            limits=limits,
            coning=coning,
            lag_compensation=lag_compensation,
            lag_lead_bandwidth=lag_lead_bandwidth,
            allocation=allocation,
            position_filter_bandwidth=position_filter_bandwidth,
            recovery=recovery,
            initial_state=world.initial_state,
            initial_thrust=world.initial_thrust,
            fault=world.fault,
            law=world.law,
            plant_step=world.plant_step,
            control_period=world.control_period,
            duration=world.duration,
            divergence_distance=world.divergence_distance,
            max_body_rate=world.max_body_rate,
            name=world.name,
            params=world.params,
            plant_vehicle=world.plant_vehicle,
            plant_rotors=world.plant_rotors,
        )

    @classmethod
    def from_file(cls, path: str | FilePath, overrides: Mapping | None = None) -> Scenario:
        params = load_params_file(path)
        if overrides:
            check_overrides(overrides, what="override")
            params.update(overrides)
        return cls.from_params(params, name=FilePath(path).stem)


def validate(params: Mapping[str, Any], name: str = "scenario") -> Validated:
    """Validate a flat parameter dict as the path follower does (the whole scenario, the diagnoser,
    the engine and the ROS-only keys); RosParameterError names the problem."""
    flat = {k: v for k, v in params.items() if v is not None}
    try:
        scenario = Scenario.from_params(flat, name=name)
        diagnoser = DiagnoserParams.from_params(flat)
        resolve_engine(flat.get("sim.engine"))
    except (ScenarioError, ParameterError, EngineError) as exc:
        raise RosParameterError(str(exc)) from None
    settings = RosSettings.from_params(flat, scenario)
    return Validated(scenario, diagnoser, settings, flat)
