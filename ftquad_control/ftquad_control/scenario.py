"""Scenarios: the ROS 2 params files in ``config/`` read without ROS.

A params file is standard ROS 2 YAML (``<node or /**>: {ros__parameters: {...}}``). Nested keys are
flattened with dots exactly as ROS does (``vehicle: {mass: 4.4}`` is parameter ``vehicle.mass``), so
the same file configures every node (``--ros-args --params-file``) and the headless runner.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np
import yaml
from ftquad_sim.plant import NoiseParams
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams

from .coning import ConingSettings
from .gains import Gains
from .paths import Path, PathError, path_from_params
from .speed_profile import SpeedProfile, SpeedProfileError
from .transverse_feedback import SingularityLimits

__all__ = ["ScenarioError", "Scenario", "FaultSpec", "check_rotor_limits", "load_params_file", "flatten_params",
           "CONFIG_DIR"]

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

LAWS = ("fault_tolerant", "nominal_only")


class ScenarioError(ValueError):
    """A params file or parameter that cannot describe a scenario; the message names it."""


def flatten_params(tree: Mapping, prefix: str = "") -> dict[str, Any]:
    """Flatten nested dicts into ROS parameter names joined by dots."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten_params(value, name + "."))
        else:
            flat[name] = value
    return flat


def load_params_file(path: str | FilePath, node_name: str | None = None) -> dict[str, Any]:
    """Parameters of a ROS 2 params file, flattened; ``/**`` sections first, then ``node_name``'s.

    Raises ScenarioError for a missing file, malformed YAML, or a file without ``ros__parameters``.
    """
    path = FilePath(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ScenarioError(f"params file {str(path)!r} does not exist") from None
    except OSError as exc:
        raise ScenarioError(f"params file {str(path)!r} cannot be read: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", exc)
        raise ScenarioError(f"params file {str(path)!r}: malformed YAML{where}: {problem}") from None
    if not isinstance(data, Mapping):
        raise ScenarioError(f"params file {str(path)!r}: expected a mapping of node names to ros__parameters")
    params: dict[str, Any] = {}
    sections = [k for k in data if k in ("/**", "**")] + [k for k in data if node_name and k.strip("/") == node_name]
    if not sections:
        sections = list(data)
    for key in sections:
        body = data[key]
        if not isinstance(body, Mapping) or "ros__parameters" not in body:
            raise ScenarioError(f"params file {str(path)!r}: section {key!r} has no 'ros__parameters' mapping")
        if not isinstance(body["ros__parameters"], Mapping):
            raise ScenarioError(f"params file {str(path)!r}: {key}.ros__parameters must be a mapping")
        params.update(flatten_params(body["ros__parameters"]))
    return params


def _number(params: Mapping, key: str, default: float, lo: float = -math.inf, hi: float = math.inf,
            lo_open: bool = False) -> float:
    value = params.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key}: expected a number in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
        raise ScenarioError(f"{key}: must be in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}")
    return value


def _vector3(params: Mapping, key: str, default) -> np.ndarray:
    value = params.get(key, default)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{key}: expected a list of 3 finite numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{key}: expected a list of 3 finite numbers, got {value!r}")
    return arr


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
    coning.py), so it needs thrust_max ≥ m g / 2 and thrust_min ≤ 0. Raises ScenarioError naming the
    parameters and the thrust that would be needed.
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
class Scenario:
    """Everything a closed-loop run needs, validated."""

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
    law: str = "fault_tolerant"
    plant_step: float = 0.001
    control_period: float = 0.002
    duration: float = 60.0
    divergence_distance: float = 50.0
    max_body_rate: float = 100.0
    name: str = "scenario"
    params: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_params(cls, params: Mapping, name: str = "scenario") -> Scenario:
        try:
            vehicle = VehicleParams.from_params(params)
            rotors = RotorParams.from_params(params)
            if not params.get("rotors.limited", True):
                rotors = RotorParams(time_constant=rotors.time_constant)
            noise = NoiseParams.from_params(params)
            path = path_from_params(params)
            speed = SpeedProfile.from_params(params)
            gains = Gains.from_params(params)
        except (ParameterError, PathError, SpeedProfileError) as exc:
            raise ScenarioError(str(exc)) from None
        x0 = np.zeros(12)
        x0[0:3] = _vector3(params, "initial.attitude", [0.0, 0.0, 0.0])
        x0[3:6] = _vector3(params, "initial.body_rates", [0.0, 0.0, 0.0])
        x0[6:9] = _vector3(params, "initial.position", [0.0, 0.9, 0.0])
        x0[9:12] = _vector3(params, "initial.velocity", [0.0, 0.0, 0.0])
        thrust_ratio = _number(params, "initial.thrust_ratio", 1.0, 0.0, 10.0, lo_open=True)
        rotor = params.get("fault.rotor", 0)
        if isinstance(rotor, bool) or rotor not in (0, 1, 2, 3, 4):
            raise ScenarioError(f"fault.rotor: expected 0 (no fault) or a rotor 1..4, got {rotor!r}")
        fault = FaultSpec(
            rotor=int(rotor),
            time=_number(params, "fault.time", 0.0, 0.0),
            health=_number(params, "fault.health", 0.0, 0.0, 1.0),
            detection_delay=_number(params, "fault.detection_delay", 0.0, 0.0),
        )
        law = params.get("controller.law", "fault_tolerant")
        if law not in LAWS:
            raise ScenarioError(f"controller.law: unknown law {law!r}; accepted: {', '.join(LAWS)}")
        plant_step = _number(params, "sim.step", 0.001, 0.0, 0.1, lo_open=True)
        control_period = _number(params, "controller.period", 0.002, 0.0, 1.0, lo_open=True)
        ratio = control_period / plant_step
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ScenarioError(
                f"controller.period: must be a whole multiple (≥ 1) of sim.step = {plant_step} s, "
                f"got {control_period} s"
            )
        limits = SingularityLimits(
            min_thrust_fraction=_number(params, "controller.min_thrust_fraction", 0.05, 0.0, 1.0),
            min_cos=_number(params, "controller.min_cos", 0.05, 0.0, 1.0),
            min_tube_margin=_number(params, "controller.min_tube_margin", 0.1, 0.0, 1.0),
            min_normalized_det=_number(params, "controller.min_normalized_det", 1e-9, 0.0, 1.0),
        )
        check_rotor_limits(vehicle, rotors, fault, law)
        try:
            coning = ConingSettings(
                bias=_number(params, "controller.coning_bias", 0.0, 0.0, 10.0),
                full_spin=_number(params, "controller.coning_spin", 4.0, 0.1, 100.0),
            )
        except ParameterError as exc:
            raise ScenarioError(str(exc)) from None
        return cls(
            vehicle=vehicle,
            rotors=rotors,
            noise=noise,
            path=path,
            speed=speed,
            gains=gains,
            limits=limits,
            coning=coning,
            initial_state=x0,
            initial_thrust=thrust_ratio * vehicle.hover_thrust,
            fault=fault,
            law=law,
            plant_step=plant_step,
            control_period=control_period,
            duration=_number(params, "sim.duration", 60.0, 0.0, 1e6, lo_open=True),
            divergence_distance=_number(params, "sim.divergence_distance", 50.0, 0.0, lo_open=True),
            max_body_rate=_number(params, "sim.max_body_rate", 100.0, 0.0, lo_open=True),
            name=str(params.get("scenario.name", name)),
            params=dict(params),
        )

    @classmethod
    def from_file(cls, path: str | FilePath, overrides: Mapping | None = None) -> Scenario:
        params = load_params_file(path)
        if overrides:
            params.update(overrides)
        return cls.from_params(params, name=FilePath(path).stem)
