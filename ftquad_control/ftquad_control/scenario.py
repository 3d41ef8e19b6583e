"""Scenarios: the ROS 2 params files in ``config/`` read without ROS.

A params file is standard ROS 2 YAML (``<node or /**>: {ros__parameters: {...}}``), read here with
the rules of ROS 2 Jazzy's own parser (:mod:`ftquad_sim.params_yaml`: ``3e-1`` is a double, ``y`` a
bool, ``010`` the integer 8, nested keys joined with dots), so the same file means the same thing to
every node (``--ros-args --params-file``), ``ftquad_run``, ``ftquad_headless``, ``ftquad_sweep`` and
``ftquad_analyze``. Unknown keys and values of the wrong type are refused with the closest known key
(:func:`check_params`); ``--set KEY=VALUE`` is read as ``-p KEY:=VALUE`` is (:func:`parse_override`).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any

import numpy as np
from ftquad_sim.params_yaml import (
    ParamsFile,
    ParamsYamlError,
    dump_params,
    format_value,
    parse_value_text,
    read_params_file,
)
from ftquad_sim.plant import NoiseParams
from ftquad_sim.rotors import RotorParams
from ftquad_sim.vehicle import ParameterError, VehicleParams

from .coning import ConingSettings
from .gains import Gains
from .paths import Path, PathError, path_from_params
from .speed_profile import SpeedProfile, SpeedProfileError
from .transverse_feedback import SingularityLimits

__all__ = ["ScenarioError", "Scenario", "FaultSpec", "check_rotor_limits", "load_params_file", "flatten_params",
           "CONFIG_DIR", "read_params", "check_params", "node_view", "check_overrides", "parse_override",
           "effective_params_text"]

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


def read_params(path: str | FilePath) -> ParamsFile:
    """Parse a params file exactly as ROS 2 Jazzy does (:mod:`ftquad_sim.params_yaml`), without checks.

    Raises ScenarioError naming the file for a missing or unreadable file, malformed YAML, what
    ROS refuses (aliases, mixed-type arrays, ...) and the size limits.
    """
    path = FilePath(path)
    try:
        parsed = read_params_file(path)
    except FileNotFoundError:
        raise ScenarioError(f"params file {str(path)!r} does not exist") from None
    except OSError as exc:
        raise ScenarioError(f"params file {str(path)!r} cannot be read: {exc.strerror or exc}") from None
    except ParamsYamlError as exc:
        where = f"params file {str(path)!r}" + ("" if exc.line is None else f", line {exc.line}")
        raise ScenarioError(f"{where}: {exc.problem}") from None
    if not parsed.sections:
        raise ScenarioError(f"params file {str(path)!r}: no node section with ros__parameters "
                            "(expected /**: ros__parameters: ...)")
    return parsed


def check_params(parsed: ParamsFile) -> None:
    """Refuse sections that configure no ftquad node, unknown keys and values of the wrong type.

    A named section (``path_follower:``) is checked against that node's parameters, a wildcard one
    (``/**``) against those of every ftquad node it reaches. Raises ScenarioError naming the file,
    the line and the key, with the closest known key for a typo.
    """
    from .ros_params import CONTROL_NODES, FTQUAD_NODES, parameter_type_problem, unknown_parameter

    where = f"params file {parsed.source!r}"
    for section in parsed.sections:
        nodes = [n for n in FTQUAD_NODES if section.applies_to("/" + n)]
        if not nodes:
            close = difflib.get_close_matches(section.name.strip("/"), FTQUAD_NODES, n=1)
            hint = f"did you mean {close[0]}?" if close else f"ftquad nodes: {', '.join(FTQUAD_NODES)}, or /**"
            raise ScenarioError(f"{where}, line {section.line}: section {section.name!r} configures no ftquad node "
                                f"({hint})")
        for key, value in section.params.items():
            problem = unknown_parameter(key, nodes)
            if problem is None and any(n in CONTROL_NODES for n in nodes):
                problem = parameter_type_problem(key, value)
            if problem is not None:
                raise ScenarioError(f"{where}, line {section.lines[key]}: {problem}")


def node_view(parsed: ParamsFile, node_name: str | None = None) -> dict[str, Any]:
    """The flat parameters node ``node_name`` gets from ``parsed`` (not-set ones left out).

    ``node_name=None``: the scenario, i.e. what the three control nodes get, which must be the same
    for all three (one scenario is flown); otherwise ScenarioError names the first differing key.
    """
    from .ros_params import CONTROL_NODES

    if node_name is not None:
        view = parsed.for_node("/" + node_name.strip("/"))
    else:
        views = {n: parsed.for_node("/" + n) for n in CONTROL_NODES}
        view = views[CONTROL_NODES[0]]
        for other in CONTROL_NODES[1:]:
            if views[other] != view:
                keys = sorted(set(view) | set(views[other]))
                key = next(k for k in keys if view.get(k, _MISSING) is not views[other].get(k, _MISSING)
                           and view.get(k, _MISSING) != views[other].get(k, _MISSING))
                raise ScenarioError(
                    f"params file {parsed.source!r}: {key} is {_shown(view.get(key, _MISSING))} for "
                    f"{CONTROL_NODES[0]} but {_shown(views[other].get(key, _MISSING))} for {other}; the nodes fly "
                    "one scenario: set it once, under /**")
    return {k: v for k, v in view.items() if v is not None}


_MISSING = object()


def _shown(value: Any) -> str:
    return "not set" if value is _MISSING or value is None else format_value(value)


def load_params_file(path: str | FilePath, node_name: str | None = None) -> dict[str, Any]:
    """The flat parameters of a ROS 2 params file, read as ``--params-file`` reads them, checked.

    ``node_name``: what that node gets (its matching sections, wildcards included, later ones
    winning); None: the scenario the three control nodes share. Raises ScenarioError for anything
    :func:`read_params` or :func:`check_params` refuses.
    """
    parsed = read_params(path)
    check_params(parsed)
    return node_view(parsed, node_name)


def check_overrides(overrides: Mapping[str, Any], what: str = "--set") -> None:
    """Refuse override keys that are not scenario parameters (``--set``, ``Scenario.from_file``)."""
    from .ros_params import CONTROL_NODES, parameter_type_problem, unknown_parameter

    for key, value in overrides.items():
        problem = unknown_parameter(key, CONTROL_NODES) or parameter_type_problem(key, value)
        if problem is not None:
            raise ScenarioError(f"{what}: {problem}")


def parse_override(item: str) -> tuple[str, Any]:
    """``"sim.duration=1e6"`` → ``("sim.duration", 1000000.0)``: the value read as ``-p name:=value`` is.

    Raises ScenarioError for a malformed item, an unknown key (with the closest known one), a
    value ROS would refuse or one of the wrong type.
    """
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ScenarioError(f"--set {_short(item)}: expected KEY=VALUE, e.g. --set sim.duration=10")
    try:
        value = parse_value_text(text)
    except ParamsYamlError as exc:
        raise ScenarioError(f"--set {_short(key)}: {exc}") from None
    check_overrides({key: value})
    return key, value


def _short(text: str, limit: int = 100) -> str:
    return text if len(text) <= limit else text[:limit] + f"... ({len(text)} characters)"


def effective_params_text(path: str | FilePath, overrides: Mapping[str, Any]) -> str:
    """The params file ``path`` with ``overrides`` applied for every node, as text ROS reads identically.

    Each section is kept (in order, with flat keys); an overridden key is removed from every
    section and set once in the first ``/**`` section (added at the end if there is none), so it
    holds for every node whatever the section order. Values are written so that ROS's parser
    gives back the same types and values (:func:`ftquad_sim.params_yaml.format_value`).
    """
    parsed = read_params(path)
    check_params(parsed)
    check_overrides(overrides)
    sections = [(sec.name, {k: v for k, v in sec.params.items() if k not in overrides}) for sec in parsed.sections]
    names = [name for name, _ in sections]
    if "/**" not in names:
        sections.append(("/**", {}))
        names.append("/**")
    sections[names.index("/**")][1].update(overrides)
    header = f"{FilePath(path).name} as run, with overrides: {', '.join(overrides) or 'none'}"
    return dump_params(sections, header=header)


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
    lag_compensation: bool = False
    lag_lead_bandwidth: float = 100.0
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
        lag_compensation = params.get("controller.lag_compensation", False)
        if not isinstance(lag_compensation, bool):
            raise ScenarioError(f"controller.lag_compensation: expected true or false, got {lag_compensation!r}")
        lag_lead_bandwidth = _number(params, "controller.lag_lead_bandwidth", 100.0, 0.0, 1e4, lo_open=True)
        return cls(
            vehicle=vehicle,
            rotors=rotors,
            noise=noise,
            path=path,
            speed=speed,
            gains=gains,
            limits=limits,
            coning=coning,
            lag_compensation=lag_compensation,
            lag_lead_bandwidth=lag_lead_bandwidth,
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
            check_overrides(overrides, what="override")
            params.update(overrides)
        return cls.from_params(params, name=FilePath(path).stem)
