"""Params files: the ROS 2 YAML in ``config/`` read without ROS, as every node and tool reads it.

A params file is standard ROS 2 YAML (``<node or /**>: {ros__parameters: {...}}``), read here with
the rules of ROS 2 Jazzy's own parser (:mod:`.params_yaml`: ``3e-1`` is a double, ``y`` a bool,
``010`` the integer 8, nested keys joined with dots), so the same file means the same thing to every
node (``--ros-args --params-file``), ``ftquad_run``, ``ftquad_headless``, ``ftquad_sweep`` and
``ftquad_analyze``. Unknown keys and values of the wrong type are refused with the closest known key
(:func:`check_params`, against :mod:`.param_schema`); ``--set KEY=VALUE`` is read as
``-p KEY:=VALUE`` is (:func:`parse_override`).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping
from pathlib import Path as FilePath
from typing import Any

import numpy as np

from .param_schema import CONTROL_NODES, FTQUAD_NODES, parameter_type_problem, unknown_parameter
from .params_yaml import (
    ParamsFile,
    ParamsYamlError,
    dump_params,
    format_value,
    parse_value_text,
    read_params_file,
)

__all__ = ["ScenarioError", "flatten_params", "read_params", "check_params", "node_view", "load_params_file",
           "check_overrides", "parse_override", "effective_params_text", "read_number", "read_vector3"]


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
    """Parse a params file exactly as ROS 2 Jazzy does (:mod:`.params_yaml`), without checks.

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
    gives back the same types and values (:func:`.params_yaml.format_value`).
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


def read_number(params: Mapping, key: str, default: float, lo: float = -math.inf, hi: float = math.inf,
            lo_open: bool = False) -> float:
    """``params[key]`` (``default`` when not set) as a finite float in [lo, hi] (``(lo, hi]`` with
    ``lo_open``); ScenarioError names the key and the range otherwise."""
    value = params.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(f"{key}: expected a number in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < lo or value > hi or (lo_open and value == lo):
        raise ScenarioError(f"{key}: must be in {'(' if lo_open else '['}{lo}, {hi}], got {value!r}")
    return value


def read_vector3(params: Mapping, key: str, default) -> np.ndarray:
    """``params[key]`` (``default`` when not set) as 3 finite floats; ScenarioError names the key otherwise."""
    value = params.get(key, default)
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ScenarioError(f"{key}: expected a list of 3 finite numbers, got {value!r}") from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ScenarioError(f"{key}: expected a list of 3 finite numbers, got {value!r}")
    return arr
