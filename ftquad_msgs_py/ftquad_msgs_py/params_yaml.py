"""ROS 2 params files read and written exactly as ROS 2 Jazzy reads them, with bounded cost.

``--ros-args --params-file FILE`` is parsed by rcl_yaml_param_parser (rcl 9.2, ``src/parse.c``)
and filtered per node by rclpy (``_populate_node_parameters_from_rcl_params``). This module gives
the same parameters, with the same types and values, without ROS, so the command-line tools and
the nodes read one file one way. What ROS does, and what is reproduced here:

* Scalars, in this order (quoted scalars and ``!!str`` are always strings): the booleans
  ``y Y yes Yes YES true True TRUE on On ON`` and ``n N no No NO false False FALSE off Off OFF``;
  an integer if C ``strtoll(text, base 0)`` takes the whole text without overflow (``010`` is 8,
  ``0x1F`` 31, ``08`` is not one); ``.nan .NaN .NAN`` and ``±.inf .Inf .INF``; a double if C
  ``strtod`` takes the whole text without a range error (``3e-1``, ``1e6``, ``.5``, ``1.``, ``08``,
  ``inf``, ``nan``, hex ``0x1p3``; ``1e400`` and ``1e-400`` are range errors); anything else is a
  string (``~``, ``null``, ``1_000``, ``0o17``, ``1:20``). This is not YAML 1.1 (PyYAML's
  ``safe_load`` reads ``3e-1`` as a string and ``y`` as a string) nor YAML 1.2.
* Arrays: a sequence of scalars of one type (bool, integer, double or string); mixing ``1`` and
  ``2.5`` is an error in ROS, and an empty sequence leaves the parameter not set (``None`` here).
* Node sections: the mapping keys above ``ros__parameters`` (any key *starting* with it) are joined
  with ``/`` into a node name; ``/*`` matches one name token and ``/**`` any number, and a node's
  parameters are those of every matching section, in the order the sections first appear in the
  file (later ones win). Nested keys below ``ros__parameters`` are joined with ``.``.
* Aliases (``*name``) are refused, as ROS refuses them; anchors and tags on collections are
  ignored; several YAML documents in one file are one parameter set.

Refused here although ROS accepts it (each refusal names the key and line): a parameter set twice
in one section (ROS keeps an unpredictable mix of both values), ``{}`` as a value, a node-name
mapping holding both ``ros__parameters`` and nested node names (ROS fails or misreads it).

Bounded cost: the text is parsed as a stream of YAML events (libyaml through PyYAML), never
composed into objects, with the limits below; any input is accepted or refused in time linear in
its size (at most :data:`MAX_FILE_BYTES`) and memory of the same order.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    "MAX_FILE_BYTES",
    "MAX_DEPTH",
    "MAX_SCALAR_CHARS",
    "MAX_PARAMETERS",
    "MAX_ARRAY_LENGTH",
    "MAX_SECTIONS",
    "ParamsYamlError",
    "Section",
    "ParamsFile",
    "Value",
    "parse_params",
    "read_params_file",
    "parse_value_text",
    "scalar_value",
    "ros_type_name",
    "format_value",
    "dump_params",
]

#: Largest params file read, bytes (the shipped ones are ~4 kB).
MAX_FILE_BYTES = 1 << 20
#: Deepest nesting of mappings and sequences (node names + parameter namespaces; the shipped files use 4).
MAX_DEPTH = 32
#: Longest scalar (a key or a value), characters.
MAX_SCALAR_CHARS = 1 << 16
#: Most parameters in one file (over all sections).
MAX_PARAMETERS = 10_000
#: Most elements in one array.
MAX_ARRAY_LENGTH = 10_000
#: Most node sections in one file.
MAX_SECTIONS = 1_000

#: A parameter value as ROS gives it: bool, int (int64), float, str, a list of one of those, or
#: None (not set: ``[]``).
Value = bool | int | float | str | list | None

_STR_TAG = "tag:yaml.org,2002:str"
_PARAMS_KEY = "ros__parameters"
_C_SPACE = " \t\n\v\f\r"  # C isspace() in the "C" locale
_TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
_FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
_SPECIAL_FLOATS = {
    **dict.fromkeys((".nan", ".NaN", ".NAN"), math.nan),
    **dict.fromkeys((".inf", ".Inf", ".INF", "+.inf", "+.Inf", "+.INF"), math.inf),
    **dict.fromkeys(("-.inf", "-.Inf", "-.INF"), -math.inf),
}
_INT64 = (-(1 << 63), (1 << 63) - 1)
_MIN_NORMAL = 2.2250738585072014e-308
_DECIMAL = re.compile(r"(?:([0-9]+)(?:\.([0-9]*))?|\.([0-9]+))(?:[eE]([+-]?[0-9]+))?", re.ASCII)
_HEXFLOAT = re.compile(
    r"0[xX](?:([0-9a-fA-F]+)(?:\.([0-9a-fA-F]*))?|\.([0-9a-fA-F]+))(?:[pP]([+-]?[0-9]+))?", re.ASCII)
_INF_NAN = re.compile(r"(inf|infinity)|nan(?:\([0-9A-Za-z_]*\))?", re.ASCII | re.IGNORECASE)
_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*", re.ASCII)
_MAX_NAME = 255  # rmw's node name limit


class ParamsYamlError(ValueError):
    """A params file or value that ROS would refuse, or that exceeds a limit; the message says where and why.

    Attributes:
        line: 1-based line of the problem, or None.
        problem: the message without the line.
    """

    def __init__(self, message: str, line: int | None = None):
        super().__init__(message if line is None else f"line {line}: {message}")
        self.line = line
        self.problem = message


def _short(text: str, limit: int = 80) -> str:
    """``text`` for a one-line message: repr, cut to ``limit`` characters."""
    return repr(text) if len(text) <= limit else repr(text[:limit]) + f"... ({len(text)} characters)"


# --- scalars: rcl_yaml_param_parser's get_value ------------------------------------------------------


def _strtoll(text: str) -> int | None:
    """C ``strtoll(text, &end, 0)`` if it consumes all of ``text`` without overflow, else None."""
    s = text.lstrip(_C_SPACE)
    sign = -1 if s[:1] == "-" else 1
    if s[:1] in ("+", "-"):
        s = s[1:]
    if s[:2] in ("0x", "0X") and len(s) > 2 and s[2] in "0123456789abcdefABCDEF":
        base, digits, allowed = 16, s[2:], "0123456789abcdefABCDEF"
    elif s[:1] == "0":
        base, digits, allowed = 8, s, "01234567"
    else:
        base, digits, allowed = 10, s, "0123456789"
    if not digits or digits.strip(allowed):
        return None
    digits = digits.lstrip("0") or "0"
    if len(digits) > 25:  # beyond int64 in any of the three bases: ERANGE
        return None
    value = sign * int(digits, base)
    return value if _INT64[0] <= value <= _INT64[1] else None


def _exponent(text: str | None) -> int:
    """A decimal exponent, saturated at ±10⁹ (beyond every double's range; avoids big-int parsing)."""
    if not text:
        return 0
    sign = -1 if text[0] == "-" else 1
    digits = text.lstrip("+-").lstrip("0") or "0"
    return sign * (10**9 if len(digits) > 9 else int(digits))


def _underflow_inexact(result: float, exact: Fraction | None) -> bool:
    """glibc's ERANGE on underflow: a subnormal or zero result that is not the exact value."""
    if result != 0.0 and abs(result) >= _MIN_NORMAL:
        return False
    return exact is None or Fraction(result) != exact


def _strtod(text: str) -> float | None:
    """C (glibc) ``strtod(text, &end)`` if it consumes all of ``text`` with errno 0, else None."""
    s = text.lstrip(_C_SPACE)
    negative = s[:1] == "-"
    if s[:1] in ("+", "-"):
        s = s[1:]
    sign = -1.0 if negative else 1.0
    m = _INF_NAN.fullmatch(s)
    if m:
        return sign * (math.inf if m.group(1) else math.nan)
    m = _HEXFLOAT.fullmatch(s)
    if m:
        whole, frac, frac_only, exp = m.groups()
        mantissa = ((whole or "") + (frac or frac_only or "")).lstrip("0")
        exp2 = _exponent(exp) - 4 * len(frac or frac_only or "")
        if not mantissa:
            return sign * 0.0
        top = exp2 + 4 * len(mantissa)  # 2**top > |value| >= 2**(top - 4)
        if top > 1030:
            return None  # overflow
        if top < -1200:
            return None  # underflows to 0: inexact
        result = float.fromhex(("-" if negative else "") + "0x" + s[2:])
        if math.isinf(result):
            return None
        value = Fraction(int(mantissa, 16)) * Fraction(2) ** exp2
        return None if _underflow_inexact(result, -value if negative else value) else result
    m = _DECIMAL.fullmatch(s)
    if m:
        whole, frac, frac_only, exp = m.groups()
        fraction = frac or frac_only or ""
        digits = (whole or "") + fraction
        significant = digits.lstrip("0")
        exp10 = _exponent(exp) - len(fraction)
        if not significant:
            return sign * 0.0
        stripped = significant.rstrip("0")
        exp10 += len(significant) - len(stripped)
        magnitude = exp10 + len(stripped)  # 10**magnitude > |value| >= 10**(magnitude - 1)
        if magnitude > 310:
            return None  # overflow
        if magnitude < -330:
            return None  # underflows to 0: inexact
        result = float(("-" if negative else "") + s)
        if math.isinf(result):
            return None
        exact = None
        if (result == 0.0 or abs(result) < _MIN_NORMAL) and len(stripped) <= 800:
            # An exact subnormal has at most ~750 significant digits: longer ones are inexact.
            exact = Fraction(int(stripped)) * Fraction(10) ** exp10 * (-1 if negative else 1)
        return None if _underflow_inexact(result, exact) else result
    return None


def scalar_value(text: str, quoted: bool = False, tag: str | None = None, line: int | None = None) -> Value:
    """The value ROS gives a YAML scalar (see the module docstring for the rules).

    Args:
        text: the scalar's content as the YAML parser gives it.
        quoted: it was written '...' or "..." (always a string).
        tag: its explicit tag, if any (only ``!!str`` matters).
        line: for messages.
    Raises ParamsYamlError for an empty unquoted value (ROS: "No value").
    """
    if not quoted and text == "":
        raise ParamsYamlError("no value (write \"\" for an empty string)", line)
    if len(text) > MAX_SCALAR_CHARS:
        raise ParamsYamlError(f"a value of {len(text)} characters exceeds the limit of {MAX_SCALAR_CHARS}", line)
    text = text.split("\x00", 1)[0]  # rcl copies it as a C string
    if tag == _STR_TAG or quoted:
        return text
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    as_int = _strtoll(text)
    if as_int is not None:
        return as_int
    if text in _SPECIAL_FLOATS:
        return _SPECIAL_FLOATS[text]
    as_double = _strtod(text)
    if as_double is not None:
        return as_double
    return text


def ros_type_name(value: Value) -> str:
    """The ROS parameter type of a value: "bool", "integer", "double", "string", "<t> array", "not set"."""
    if value is None:
        return "not set"
    if isinstance(value, list):
        return f"{ros_type_name(value[0])} array" if value else "not set"
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "double"
    return "string"


# --- the event walk: rcl_yaml_param_parser's parse_file_events -----------------------------------------


class _Events:
    """The YAML event stream of a text, refusing aliases and excessive nesting as it goes."""

    def __init__(self, data: str | bytes):
        loader = getattr(yaml, "CSafeLoader", None) or yaml.SafeLoader
        self._it: Iterator[yaml.Event] = yaml.parse(data, Loader=loader)
        self.depth = 0

    def next(self) -> yaml.Event:
        try:
            event = next(self._it)
        except StopIteration:
            raise ParamsYamlError("unexpected end of the YAML stream") from None
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ParamsYamlError(f"malformed YAML: {problem}", None if mark is None else mark.line + 1) from None
        except (UnicodeDecodeError, ValueError) as exc:
            raise ParamsYamlError(f"malformed YAML: {exc}") from None
        if isinstance(event, yaml.AliasEvent):
            raise ParamsYamlError(f"alias *{event.anchor} is not supported (ROS 2 refuses aliases: "
                                  "write the value out)", _line(event))
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            self.depth += 1
            if self.depth > MAX_DEPTH:
                raise ParamsYamlError(f"nesting deeper than {MAX_DEPTH} levels (limit)", _line(event))
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            self.depth -= 1
        return event


def _line(event: yaml.Event) -> int | None:
    mark = getattr(event, "start_mark", None)
    return None if mark is None else mark.line + 1


def _quoted(event: yaml.ScalarEvent) -> bool:
    return event.style in ("'", '"')


@dataclass
class Section:
    """One node section of a params file.

    Attributes:
        name: the node name as ROS stores it (the keys above ``ros__parameters`` joined by ``/``).
        line: where it first appears.
        params: parameter name → value, in file order.
        lines: parameter name → line.
    """

    name: str
    line: int | None
    params: dict[str, Value] = field(default_factory=dict)
    lines: dict[str, int | None] = field(default_factory=dict)

    @property
    def pattern(self) -> str:
        """The node-name pattern rclpy matches (leading ``/`` added)."""
        return self.name if self.name.startswith("/") else "/" + self.name

    @property
    def is_wildcard(self) -> bool:
        return "*" in self.name

    def applies_to(self, fqn: str) -> bool:
        """Whether a node with fully qualified name ``fqn`` (``/path_follower``) takes this section."""
        # rclpy: "/*" → "(/\w+)" (so "/**" → "(/\w+)*"), then a full regex match of the node's FQN.
        regex = self.pattern.replace("/*", r"(/\w+)")
        return re.fullmatch(regex, fqn, flags=re.ASCII) is not None


@dataclass
class ParamsFile:
    """A parsed params file: its node sections in the order they first appear."""

    sections: list[Section]
    source: str = "<text>"

    def for_node(self, fqn: str) -> dict[str, Value]:
        """The parameters a node named ``fqn`` gets from this file (rclpy's merge: later sections win)."""
        out: dict[str, Value] = {}
        for section in self.sections:
            if section.applies_to(fqn):
                out.update(section.params)
        return out


def _check_node_name(name: str, line: int | None) -> None:
    """rcl's ``_validate_name``: node and namespace tokens valid, or the wildcards ``*`` and ``**``."""
    if name in ("/**", "/*"):
        return
    head, sep, node = name.rpartition("/")
    problem = None
    if len(node) > _MAX_NAME or not (node in ("*", "**") or _NAME_TOKEN.fullmatch(node)):
        problem = f"node name {node!r}"
    elif sep:
        tokens = head.split("/")
        if head.startswith("/"):
            tokens = tokens[1:]
        for token in tokens:
            if not (token in ("*", "**") or _NAME_TOKEN.fullmatch(token)):
                problem = "an empty namespace token (repeated /)" if not token else f"namespace token {token!r}"
                break
    if problem:
        raise ParamsYamlError(f"node section {_short(name)}: {problem} is not valid (letters, digits and _, "
                              "not starting with a digit; or the wildcards * and **)", line)


def _array(events: _Events, name: str, with_lines: bool = True) -> list | None:
    """The elements of a sequence whose start event was just read (ROS: scalars of one type)."""
    values: list = []
    kind = None
    what = f"{name}: " if name else ""
    while True:
        event = events.next()
        line = _line(event) if with_lines else None
        if isinstance(event, yaml.SequenceEndEvent):
            return values or None  # [] leaves the parameter not set
        if not isinstance(event, yaml.ScalarEvent):
            raise ParamsYamlError(f"{what}an array holds scalars only (no nested lists or mappings)", line)
        if len(values) >= MAX_ARRAY_LENGTH:
            raise ParamsYamlError(f"{what}more than {MAX_ARRAY_LENGTH} elements (limit)", line)
        value = scalar_value(event.value, _quoted(event), event.tag, line)
        this = ros_type_name(value)
        if kind is None:
            kind = this
        elif this != kind:
            hint = "; write every element as a double (e.g. 2.0)" if {kind, this} == {"integer", "double"} else ""
            raise ParamsYamlError(f"{what}array mixes {kind} and {this} elements (ROS refuses it){hint}", line)
        values.append(value)


class _Parser:
    """parse_file_events with the structure made explicit (one method per map level)."""

    def __init__(self, data: str | bytes, source: str):
        self.events = _Events(data)
        self.source = source
        self.sections: dict[str, Section] = {}
        self.count = 0

    def run(self) -> ParamsFile:
        event = self.events.next()
        if not isinstance(event, yaml.StreamStartEvent):
            raise ParamsYamlError("malformed YAML stream")
        while True:
            event = self.events.next()
            if isinstance(event, yaml.StreamEndEvent):
                break
            if not isinstance(event, yaml.DocumentStartEvent):
                raise ParamsYamlError("malformed YAML stream", _line(event))
            event = self.events.next()
            if not isinstance(event, yaml.MappingStartEvent):
                raise ParamsYamlError("expected a mapping of node names to ros__parameters at the top", _line(event))
            self._node_level([], event)
            event = self.events.next()
            if not isinstance(event, yaml.DocumentEndEvent):
                raise ParamsYamlError("malformed YAML document", _line(event))
        return ParamsFile(list(self.sections.values()), self.source)

    def _key(self, event: yaml.Event, what: str) -> str:
        if not isinstance(event, yaml.ScalarEvent):
            kind = "list" if isinstance(event, yaml.SequenceStartEvent) else "mapping"
            raise ParamsYamlError(f"{what} must be a plain name, not a {kind}", _line(event))
        if event.value == "":
            raise ParamsYamlError(f"empty {what}", _line(event))
        if len(event.value) > MAX_SCALAR_CHARS:
            raise ParamsYamlError(f"a {what} of {len(event.value)} characters exceeds the limit of {MAX_SCALAR_CHARS}",
                                  _line(event))
        return event.value.split("\x00", 1)[0]

    def _node_level(self, path: list[str], start: yaml.Event) -> None:
        """Keys above ``ros__parameters``: node names and namespaces."""
        has_params = has_names = False
        while True:
            event = self.events.next()
            if isinstance(event, yaml.MappingEndEvent):
                return
            key = self._key(event, "node name")
            line = _line(event)
            value = self.events.next()
            if key.startswith(_PARAMS_KEY):
                has_params = True
                if not path:
                    raise ParamsYamlError(f"{key} needs a node name above it (e.g. /**:)", line)
                if not isinstance(value, yaml.MappingStartEvent):
                    raise ParamsYamlError(f"{'/'.join(path)}: {key} must be a mapping of parameters", _line(value))
                name = ""
                for part in path:  # rcl's add_name_to_ns: one "/" between names
                    name = part if not name else (name + part if name.endswith("/") else f"{name}/{part}")
                _check_node_name(name, line)
                section = self.sections.get(name)
                if section is None:
                    if len(self.sections) >= MAX_SECTIONS:
                        raise ParamsYamlError(f"more than {MAX_SECTIONS} node sections (limit)", line)
                    section = self.sections[name] = Section(name, line)
                self._params_level(section, "", value)
            else:
                has_names = True
                if not isinstance(value, yaml.MappingStartEvent):
                    kind = "a list" if isinstance(value, yaml.SequenceStartEvent) else "a value"
                    raise ParamsYamlError(
                        f"{_short(key)} holds {kind}; above ros__parameters only node names are allowed "
                        f"({'/'.join(path + [key])}: ros__parameters: ...)", _line(value))
                self._node_level(path + [key], value)
            if has_params and has_names:
                raise ParamsYamlError(f"node section {'/'.join(path)!r} holds both ros__parameters and nested "
                                      "node names; give each node its own section", line)

    def _params_level(self, section: Section, prefix: str, start: yaml.Event) -> None:
        """Keys below ``ros__parameters``: parameter names and their namespaces (joined by '.')."""
        empty = True
        while True:
            event = self.events.next()
            if isinstance(event, yaml.MappingEndEvent):
                break
            empty = False
            name = prefix + self._key(event, "parameter name")
            line = _line(event)
            value_event = self.events.next()
            if isinstance(value_event, yaml.MappingStartEvent):
                self._params_level(section, name + ".", value_event)
                continue
            if isinstance(value_event, yaml.SequenceStartEvent):
                value: Value = _array(self.events, name)
            else:
                value = scalar_value(value_event.value, _quoted(value_event), value_event.tag, _line(value_event))
            self._store(section, name, value, line)
        if empty and prefix:
            raise ParamsYamlError(f"{section.name}: {prefix[:-1]}: an empty mapping {{}} is not a value "
                                  "(ROS makes it a parameter without a value); remove it", _line(start))

    def _store(self, section: Section, name: str, value: Value, line: int | None) -> None:
        if name in section.params:
            raise ParamsYamlError(f"{name} is set twice in section {section.name} (lines {section.lines[name]} and "
                                  f"{line}); keep one", line)
        self.count += 1
        if self.count > MAX_PARAMETERS:
            raise ParamsYamlError(f"more than {MAX_PARAMETERS} parameters (limit)", line)
        section.params[name] = value
        section.lines[name] = line


def parse_params(data: str | bytes, source: str = "<text>") -> ParamsFile:
    """Parse the text of a params file; raises ParamsYamlError (with the line) for what ROS or a limit refuses."""
    if len(data) > MAX_FILE_BYTES:
        raise ParamsYamlError(f"{len(data)} bytes exceeds the limit of {MAX_FILE_BYTES} bytes for a params file")
    # Syntax first (a whole pass of the event stream, nothing kept), so an unclosed bracket is reported
    # as malformed YAML rather than as whatever the half-read structure looks like.
    events = _Events(data)
    while not isinstance(events.next(), yaml.StreamEndEvent):
        pass
    return _Parser(data, source).run()


def read_params_file(path: str | Path) -> ParamsFile:
    """Read and parse a params file (at most :data:`MAX_FILE_BYTES` are read).

    Raises ParamsYamlError for what the parser refuses, OSError for a file that cannot be read.
    """
    with open(path, "rb") as f:
        data = f.read(MAX_FILE_BYTES + 1)
    if len(data) > MAX_FILE_BYTES:
        raise ParamsYamlError(f"larger than the limit of {MAX_FILE_BYTES} bytes for a params file")
    return parse_params(data, str(path))


def parse_value_text(text: str) -> Value:
    """A value written as for ``-p name:=VALUE`` (rcl's ``rcl_parse_yaml_value``): a scalar or a flow list.

    Raises ParamsYamlError for an empty value, a mapping, nested lists, mixed array types, or a
    text longer than :data:`MAX_SCALAR_CHARS`.
    """
    if len(text) > MAX_SCALAR_CHARS:
        raise ParamsYamlError(f"a value of {len(text)} characters exceeds the limit of {MAX_SCALAR_CHARS}")
    try:
        return _one_value(_Events(text))
    except ParamsYamlError as exc:  # a one-line value: the line number says nothing
        raise ParamsYamlError(exc.problem) from None


def _one_value(events: _Events) -> Value:
    """The single scalar or flow list of a value's event stream (rcl's parse_value_events)."""
    value: Any = ...  # sentinel: nothing read yet
    while True:
        event = events.next()
        if isinstance(event, yaml.StreamEndEvent):
            break
        if isinstance(event, (yaml.StreamStartEvent, yaml.DocumentStartEvent, yaml.DocumentEndEvent)):
            continue
        if value is not ...:
            raise ParamsYamlError("expected one value")
        if isinstance(event, yaml.ScalarEvent):
            value = scalar_value(event.value, _quoted(event), event.tag)
        elif isinstance(event, yaml.SequenceStartEvent):
            value = _array(events, "", with_lines=False)
        else:
            raise ParamsYamlError("expected a value or a [list], not a mapping")
    if value is ...:
        raise ParamsYamlError("no value (write \"\" for an empty string)")
    return value


# --- writing: text that ROS reads back as the same values ---------------------------------------------

_PRINTABLE = re.compile("[\t\n\r\x20-\x7e\x85\xa0-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def _quote(text: str) -> str:
    """A double-quoted YAML scalar for ``text`` (non-printable characters escaped)."""
    out = ['"']
    for ch in text:
        if ch == '"' or ch == "\\":
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif ch == "\t":
            out.append("\\t")
        elif ch == "\r":
            out.append("\\r")
        elif _PRINTABLE.fullmatch(ch) and ch not in "\x85\ufeff":
            out.append(ch)
        else:
            code = ord(ch)
            out.append(f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}")
    out.append('"')
    return "".join(out)


def format_value(value: Value) -> str:
    """``value`` as YAML text that ROS (and :func:`parse_value_text`) read back as the same type and value."""
    if value is None:
        return "[]"
    if isinstance(value, (list, tuple)):
        if not value:
            return "[]"
        return "[" + ", ".join(format_value(v) for v in value) + "]"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        if not _INT64[0] <= value <= _INT64[1]:
            raise ParamsYamlError(f"integer {value} is outside int64")
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return ".nan"
        if math.isinf(value):
            return ".inf" if value > 0 else "-.inf"
        if value != 0.0 and abs(value) < _MIN_NORMAL:
            return value.hex()  # exact: a decimal subnormal is a range error for strtod
        text = repr(value)
        return text if any(c in text for c in ".en") else text + ".0"
    if isinstance(value, str):
        return _quote(value)
    raise ParamsYamlError(f"cannot write a {type(value).__name__} as a parameter value")


def dump_params(sections: Iterable[tuple[str, Mapping[str, Any]]], header: str = "") -> str:
    """A params file with one ``name: ros__parameters:`` section per item, flat parameter names.

    ``header`` lines are written as comments first. Names are quoted when needed.
    """
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    for name, params in sections:
        lines.append(f"{_key(name)}:")
        lines.append(f"  {_PARAMS_KEY}:")
        if not params:
            lines[-1] += " {}"
        for key, value in params.items():
            lines.append(f"    {_key(key)}: {format_value(value)}")
    return "\n".join(lines) + "\n"


def _key(name: str) -> str:
    return name if re.fullmatch(r"[/A-Za-z_][A-Za-z0-9_./*]*", name, flags=re.ASCII) and name != "/" else _quote(name)
