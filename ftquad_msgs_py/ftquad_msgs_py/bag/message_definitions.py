"""Message definitions and type hashes for MCAP schemas, as rosbag2 (Jazzy) builds them.

A schema's data is the root ``.msg`` text verbatim, then every dependency once, depth first,
each dependency's own dependencies visited in sorted order, each preceded by a newline, 80 ``=``,
a newline and ``MSG: <pkg>/<Type>`` (rosbag2_cpp ``LocalMessageDefinitionSource``). A type with
no ``.msg`` falls back to its ``.idl`` (encoding ``ros2idl``, ``IDL: <pkg>/msg/<Type>``
headers). Type hashes (``RIHS01_...``) come from the ``share/<pkg>/msg/<Type>.json`` type
descriptions that rosidl installs next to the ``.msg``.

The ``.msg`` files are looked up under ``<prefix>/share/<pkg>/`` for each ament prefix: the
``AMENT_PREFIX_PATH`` entries, then the running interpreter's prefix (a venv with the ROS wheels
is an ament prefix), then the prefix the package's Python module was imported from.

No rclpy import: usable from plain scripts and tests.
"""

from __future__ import annotations

import functools
import importlib.util
import json
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "MessageDefinition",
    "MessageDefinitionError",
    "DELIMITER",
    "split_type_name",
    "normalize_type_name",
    "find_interface_file",
    "message_definition",
    "full_message_definition",
    "type_description_hash",
]

#: The separator line between definitions (80 '=').
DELIMITER = "=" * 80

# rosbag2_cpp local_message_definition_source.cpp: a field type at the start of a line.
_MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_IDL_INCLUDE = re.compile(r"(?:^|\n)#include\s+(?:\"|<)([a-zA-Z0-9_/]+)\.idl(?:\"|>)")
# rosbag2 lists these; wstring is added here (rosbag2 would look for a type named 'wstring').
_PRIMITIVES = frozenset({
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
})
_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_2 = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})$")
_TYPE_3 = re.compile(rf"^({_ROS_NAME})/({_ROS_NAME})/({_ROS_NAME})$")
_MAX_DEPTH = 50


class MessageDefinitionError(LookupError):
    """A message type's definition or type description could not be found or understood."""


@dataclass(frozen=True)
class MessageDefinition:
    """What a bag stores about a message type.

    :param type_name: full type name, e.g. ``nav_msgs/msg/Odometry``
    :param encoding: schema encoding, ``ros2msg`` (or ``ros2idl`` for IDL-only types)
    :param text: the concatenated definition (schema data)
    :param type_hash: ``RIHS01_<sha256 hex>``, or ``""`` if no type description is installed
    """

    type_name: str
    encoding: str
    text: str
    type_hash: str


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Type`` or ``pkg/Type`` -> ``(pkg, "msg", Type)``."""
    m = _TYPE_3.match(type_name)
    if m:
        return m.group(1), m.group(2), m.group(3)
    m = _TYPE_2.match(type_name)
    if m:
        return m.group(1), "msg", m.group(2)
    raise MessageDefinitionError(
        f"message type name {type_name!r} not understood: expected 'pkg/msg/Type' or 'pkg/Type'")


def normalize_type_name(type_name: str) -> str:
    """The full ``pkg/msg/Type`` form of a type name."""
    pkg, ns, name = split_type_name(type_name)
    return f"{pkg}/{ns}/{name}"


def _ament_prefixes(package: str) -> list[Path]:
    prefixes: list[Path] = []
    for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if entry:
            prefixes.append(Path(entry))
    prefixes.append(Path(sys.prefix))
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        spec = None
    if spec is not None and spec.origin:
        # <prefix>/lib/pythonX.Y/site-packages/<pkg>/__init__.py (also .../dist-packages/...)
        origin = Path(spec.origin).resolve()
        prefixes.extend(origin.parents[i] for i in (3, 4) if len(origin.parents) > i)
    seen: set[Path] = set()
    unique = []
    for p in prefixes:
        if p not in seen:
            seen.add(p)
            unique.append(p)
    return unique


def find_interface_file(package: str, namespace: str, name: str, extension: str) -> Path:
    """``<prefix>/share/<package>/<namespace>/<name>.<extension>`` of the first prefix that has it.

    :raises MessageDefinitionError: if no prefix has the file; the message names the places looked.
    """
    prefixes = _ament_prefixes(package)
    for prefix in prefixes:
        path = prefix / "share" / package / namespace / f"{name}.{extension}"
        if path.is_file():
            return path
    looked = ", ".join(str(p / "share" / package / namespace) for p in prefixes)
    raise MessageDefinitionError(
        f"no {name}.{extension} for {package}/{namespace}/{name} (looked in: {looked}); "
        f"is the message package installed and its prefix on AMENT_PREFIX_PATH?")


def _msg_dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for m in _MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in _PRIMITIVES:
            continue
        deps.add(t if "/" in t else f"{package}/{t}")
    return sorted(deps)


def _idl_dependencies(text: str) -> list[str]:
    return sorted({m.group(1) for m in _IDL_INCLUDE.finditer(text)})


@functools.cache
def _read_spec(type_name: str, extension: str) -> tuple[str, tuple[str, ...]]:
    pkg, ns, name = split_type_name(type_name)
    path = find_interface_file(pkg, ns, name, extension)
    text = path.read_text(encoding="utf-8")
    deps = _msg_dependencies(text, pkg) if extension == "msg" else _idl_dependencies(text)
    return text, tuple(deps)


def _concatenate(root: str, extension: str) -> str:
    seen: set[str] = set()
    tag = "MSG" if extension == "msg" else "IDL"

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f"definition of {root} nests too deep (cycle?)")
        text, deps = _read_spec(type_name, extension)
        out = [text]
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                out.append(f"\n{DELIMITER}\n{tag}: {dep}\n")
                out.append(append(dep, depth - 1))
        return "".join(out)

    if extension == "msg":
        return append(root, _MAX_DEPTH)
    return f"{DELIMITER}\n{tag}: {root}\n" + append(root, _MAX_DEPTH)


def full_message_definition(type_name: str) -> tuple[str, str]:
    """``(encoding, text)`` of a message type's schema, as rosbag2 writes it.

    :param type_name: ``pkg/msg/Type`` (or ``pkg/Type``)
    :raises MessageDefinitionError: if neither a ``.msg`` nor an ``.idl`` is installed.
    """
    pkg, ns, name = split_type_name(type_name)
    try:
        return "ros2msg", _concatenate(f"{pkg}/{name}" if ns == "msg" else type_name, "msg")
    except MessageDefinitionError as msg_error:
        try:
            return "ros2idl", _concatenate(f"{pkg}/{ns}/{name}", "idl")
        except MessageDefinitionError:
            raise msg_error from None


def type_description_hash(type_name: str) -> str:
    """The ``RIHS01_...`` hash of a type, from its installed ``.json`` type description.

    :raises MessageDefinitionError: if the description is missing or has no hash for the type.
    """
    pkg, ns, name = split_type_name(type_name)
    full = f"{pkg}/{ns}/{name}"
    path = find_interface_file(pkg, ns, name, "json")
    try:
        description = json.loads(path.read_text(encoding="utf-8"))
        for entry in description["type_hashes"]:
            if entry["type_name"] == full:
                return str(entry["hash_string"])
    except (ValueError, KeyError, TypeError) as exc:
        raise MessageDefinitionError(f"{path}: not a rosidl type description ({exc})") from None
    raise MessageDefinitionError(f"{path}: no type hash for {full}")


@functools.cache
def message_definition(type_name: str) -> MessageDefinition:
    """Schema encoding, text and type hash of a message type (cached).

    A missing type description leaves ``type_hash`` empty (rosbag2 does the same for types it
    cannot hash); a missing definition raises :class:`MessageDefinitionError`.
    """
    full = normalize_type_name(type_name)
    encoding, text = full_message_definition(full)
    try:
        type_hash = type_description_hash(full)
    except MessageDefinitionError:
        type_hash = ""
    return MessageDefinition(type_name=full, encoding=encoding, text=text, type_hash=type_hash)
