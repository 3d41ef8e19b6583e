"""One params file, one meaning: ftquad's reader gives exactly what ROS 2 Jazzy's parser gives.

Each table is fed both to a real rclpy node (``--ros-args --params-file`` / ``-p``, the values read
back through the node's parameter services) and to :mod:`ftquad_msgs_py.params_yaml`, and the types
and values must be equal. The entry points themselves are tested in test_params_entry_points.py.
"""

from __future__ import annotations

import math

import _ros_support as rs
import pytest
import rclpy
from ftquad_msgs_py.params_yaml import (
    ParamsYamlError,
    dump_params,
    format_value,
    parse_params,
    parse_value_text,
)
from hypothesis import given, settings
from hypothesis import strategies as st
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rcl_interfaces.srv import GetParameters, ListParameters
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

#: Scalar forms ROS accepts: the node gives them a type and a value.
SCALARS = [
    # doubles in every notation strtod takes
    "3e-1", "1e6", ".5", "1.", "-.5e-3", "1.5E+3", "+.5", "08", "0x1p3", "0x.8", "0X1P+2", "1e308",
    "2.2250738585072014e-308", "0x1p-1074", "99999999999999999999", "9223372036854775808", "-0.0",
    "inf", "-inf", "infinity", "nan", "NaN", "nan(123)", ".inf", "-.Inf", "+.inf", ".NaN",
    # integers (strtoll, base 0)
    "0", "42", "+5", "-0", "010", "0x1F", "9223372036854775807", "-9223372036854775808",
    # booleans (rcl's list, wider than YAML 1.2's)
    "true", "True", "TRUE", "false", "y", "Y", "n", "N", "yes", "No", "on", "Off",
    # strings: what strtod/strtoll do not take whole, range errors, quoted and tagged scalars
    "tRuE", "~", "null", "1_000", "0o17", "0b101", "1:20", "1e", "1e+", "0x", "1e400", "1e-400", "1e-310",
    "4.9e-324", "+.nan", "sin(lam)", '""', '"1"', "'true'", '"0x10"', "!!str 5", '!!str "x"', "'a b'",
    # other tags are ignored
    "!!float 1", "!!int 2.5", "!!bool yes",
    # block scalars keep their newline: strings
    "|\n      5", ">\n      5\n      6", "|-\n      5",
    # arrays of one type
    "[1, 2]", "[1.0, 2.5]", "[.5, 1e3]", "[true, off]", '["a", b]', "[3e-1, -1e-3, 0.0]", "[a, '1']",
]

#: Forms ROS refuses: the node cannot even be created, and the reader refuses them too.
REFUSED = ["", "[1.0, 2]", "[a, 1]", "[[1], [2]]", "&x 1\n    k2: *x"]

#: ``-p name:=VALUE`` texts (what ``--set KEY=VALUE`` must read the same way).
VALUES = ["3e-1", "1e6", "5", "010", "0x10", "true", "y", "off", "~", "abc", "'5'", '"1e6"', "[1, 2]",
          "[0.1, 2e-3]", "[a, b]", "nan", ".inf", "1e400", "-0.0", "0x1p-2"]


@pytest.fixture
def ros():
    rs.fresh_context()
    executor = SingleThreadedExecutor()
    reader = Node("parity_reader")
    executor.add_node(reader)
    yield executor, reader
    executor.shutdown()
    reader.destroy_node()
    rclpy.try_shutdown()


def _python(value) -> object:
    """A ParameterValue message as the Python value ros_type/params_yaml use (None: not set)."""
    t = value.type
    return {
        ParameterType.PARAMETER_NOT_SET: lambda: None,
        ParameterType.PARAMETER_BOOL: lambda: value.bool_value,
        ParameterType.PARAMETER_INTEGER: lambda: value.integer_value,
        ParameterType.PARAMETER_DOUBLE: lambda: value.double_value,
        ParameterType.PARAMETER_STRING: lambda: value.string_value,
        ParameterType.PARAMETER_BOOL_ARRAY: lambda: list(value.bool_array_value),
        ParameterType.PARAMETER_INTEGER_ARRAY: lambda: list(value.integer_array_value),
        ParameterType.PARAMETER_DOUBLE_ARRAY: lambda: list(value.double_array_value),
        ParameterType.PARAMETER_STRING_ARRAY: lambda: list(value.string_array_value),
    }[t]()


def _call(ros, service_type, name, request):
    executor, reader = ros
    client = reader.create_client(service_type, name)
    try:
        assert rs.spin_until(executor, client.service_is_ready, timeout=10.0), f"{name} not available"
        future = client.call_async(request)
        executor.spin_until_future_complete(future, timeout_sec=10.0)
        assert future.done(), f"{name} did not answer"
        return future.result()
    finally:
        reader.destroy_client(client)


def ros_parameters(ros, node: Node, names: list[str] | None = None) -> dict[str, object]:
    """The node's parameters read back through its ~/list_parameters and ~/get_parameters services."""
    executor, _ = ros
    executor.add_node(node)
    fqn = node.get_fully_qualified_name()
    if names is None:
        listed = _call(ros, ListParameters, f"{fqn}/list_parameters", ListParameters.Request())
        names = [n for n in listed.result.names if n not in ("use_sim_time", "start_type_description_service")]
    got = _call(ros, GetParameters, f"{fqn}/get_parameters", GetParameters.Request(names=names))
    executor.remove_node(node)
    return dict(zip(names, (_python(v) for v in got.values), strict=True))


def same(a, b) -> bool:
    """Equal types and values (NaN equals NaN, -0.0 differs from 0.0, True differs from 1)."""
    if isinstance(a, list) or isinstance(b, list):
        return isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and all(map(same, a, b))
    if type(a) is not type(b):
        return False
    if isinstance(a, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1, a) == math.copysign(1, b))
    return a == b


def _file(scalars: list[str]) -> str:
    lines = ["/**:", "  ros__parameters:"]
    lines += [f"    k{i}: {form}" for i, form in enumerate(scalars)]
    return "\n".join(lines) + "\n"


def test_scalar_forms_have_ros_types_and_values(ros, tmp_path):
    text = _file(SCALARS)
    path = tmp_path / "forms.yaml"
    path.write_text(text)
    node = Node("parity_probe", cli_args=["--ros-args", "--params-file", str(path)],
                automatically_declare_parameters_from_overrides=True)
    try:
        from_ros = ros_parameters(ros, node)
    finally:
        node.destroy_node()
    ours = parse_params(text).for_node("/parity_probe")
    assert set(from_ros) == set(ours) == {f"k{i}" for i in range(len(SCALARS))}
    wrong = {SCALARS[int(k[1:])]: (from_ros[k], ours[k]) for k in from_ros if not same(from_ros[k], ours[k])}
    assert not wrong, f"form: (ROS, ours) {wrong}"
    # the cases of the issue, spelled out
    assert ours["k0"] == 0.3 and ours["k1"] == 1e6 and isinstance(ours["k1"], float)


def test_empty_array_is_not_set_for_both(ros, tmp_path):
    path = tmp_path / "empty.yaml"
    path.write_text("/**:\n  ros__parameters:\n    k: []\n")
    node = Node("parity_empty", cli_args=["--ros-args", "--params-file", str(path)])
    try:
        node.declare_parameter("k", None, ParameterDescriptor(dynamic_typing=True))
        assert ros_parameters(ros, node, ["k"]) == {"k": None}
    finally:
        node.destroy_node()
    assert parse_params(path.read_text()).for_node("/parity_empty") == {"k": None}


@pytest.mark.parametrize("form", REFUSED)
def test_forms_ros_refuses_are_refused(ros, tmp_path, form):
    text = _file([form])
    path = tmp_path / "refused.yaml"
    path.write_text(text)
    with pytest.raises(Exception, match="parse params file|Couldn't parse|Failed to parse"):
        Node("parity_refused", cli_args=["--ros-args", "--params-file", str(path)],
             automatically_declare_parameters_from_overrides=True)
    with pytest.raises(ParamsYamlError, match=r"^line [34]: "):
        parse_params(text)


SECTIONS = """\
n1:
  ros__parameters: {a: 1, shared: n1}
/**:
  ros__parameters:
    shared: all
    nested: {deep: {x: 3e-1}}
ns:
  n2:
    ros__parameters: {b: 2}
/*/n1:
  ros__parameters: {c: yes}
/**/n1:
  ros__parameters: {d: [1, 2]}
/ns/*:
  ros__parameters: {e: "e"}
---
/**:
  ros__parameters: {later_document: 0x10}
"""


@pytest.mark.parametrize(("name", "namespace"), [("n1", "/"), ("n1", "/ns"), ("n2", "/ns"), ("n3", "/ns/deeper"),
                                                 ("other", "/")])
def test_node_sections_and_wildcards_match_ros(ros, tmp_path, name, namespace):
    path = tmp_path / "sections.yaml"
    path.write_text(SECTIONS)
    node = Node(name, namespace=namespace, cli_args=["--ros-args", "--params-file", str(path)],
                automatically_declare_parameters_from_overrides=True)
    try:
        fqn = node.get_fully_qualified_name()
        from_ros = ros_parameters(ros, node)
    finally:
        node.destroy_node()
    ours = parse_params(SECTIONS).for_node(fqn)
    assert set(from_ros) == set(ours) and all(same(from_ros[k], ours[k]) for k in ours), (from_ros, ours)


def test_set_values_read_as_ros_reads_minus_p(ros):
    args = ["--ros-args"]
    for i, text in enumerate(VALUES):
        args += ["-p", f"k{i}:={text}"]
    node = Node("parity_values", cli_args=args, automatically_declare_parameters_from_overrides=True)
    try:
        from_ros = ros_parameters(ros, node)
    finally:
        node.destroy_node()
    ours = {f"k{i}": parse_value_text(text) for i, text in enumerate(VALUES)}
    wrong = {VALUES[int(k[1:])]: (from_ros[k], ours[k]) for k in ours if not same(from_ros[k], ours[k])}
    assert not wrong, f"value: (ROS, ours) {wrong}"


#: Values whose text is easy to get wrong when written back: strings that look like other types,
#: escapes, doubles whose repr is a range error or an integer.
TRICKY = ["y", "3e-1", "~", "null", "0x10", "010", "", " lead", "a\"b'c\\d", "new\nline\ttab", "é ü 中 😀",
          "\x7f\x85\u2028", 5e-324, 1e-310, 1e300, -0.0, 3.0, 1e16, math.nan, math.inf, -math.inf,
          2**63 - 1, -(2**63), True, False, [0.1, 2.0], [1, 2], ["on", "1"], [True]]


def test_written_values_read_back_identically_by_ros(ros, tmp_path):
    params = {f"k{i}": v for i, v in enumerate(TRICKY)}
    text = dump_params([("/**", params)])
    path = tmp_path / "written.yaml"
    path.write_text(text)
    node = Node("parity_written", cli_args=["--ros-args", "--params-file", str(path)],
                automatically_declare_parameters_from_overrides=True)
    try:
        from_ros = ros_parameters(ros, node)
    finally:
        node.destroy_node()
    ours = parse_params(text).for_node("/parity_written")
    for key, value in params.items():
        assert same(from_ros[key], value), (key, value, from_ros[key])
        assert same(ours[key], value), (key, value, ours[key])


_SCALAR_VALUES = (st.booleans() | st.integers(-(2**63), 2**63 - 1) | st.floats()
                  | st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",))))


@settings(max_examples=300, deadline=None)
@given(st.one_of(_SCALAR_VALUES, st.lists(st.floats(), min_size=1, max_size=5),
                 st.lists(st.integers(-(2**63), 2**63 - 1), min_size=1, max_size=5),
                 st.lists(st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",))),
                          min_size=1, max_size=5)))
def test_format_value_round_trips(value):
    assert same(parse_value_text(format_value(value)), value)
    assert same(parse_params(dump_params([("/**", {"k": value})])).for_node("/n")["k"], value)
