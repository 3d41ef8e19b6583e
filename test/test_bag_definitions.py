"""Message definitions (schemas), type hashes and the metadata YAML, as rosbag2 Jazzy writes them."""

from __future__ import annotations

import json
import re

import pytest
import yaml
from ftquad_msgs_py.bag.message_definitions import (
    DELIMITER,
    MessageDefinitionError,
    find_interface_file,
    message_definition,
    type_description_hash,
)
from ftquad_msgs_py.bag.writer import dump_yaml, parse_qos_profiles, qos_profile_to_dict, serialize_qos_profiles
from mcap_ros2._dynamic import generate_dynamic

CONTRACT_TYPES = [
    "nav_msgs/msg/Odometry",
    "sensor_msgs/msg/JointState",
    "geometry_msgs/msg/WrenchStamped",
    "diagnostic_msgs/msg/DiagnosticArray",
    "nav_msgs/msg/Path",
    "rosgraph_msgs/msg/Clock",
]


def _sections(text: str) -> list[tuple[str, str]]:
    """(name, body) of each definition in a concatenated schema (root first, named '')."""
    parts = text.split(f"\n{DELIMITER}\n")
    out = [("", parts[0])]
    for part in parts[1:]:
        head, _, body = part.partition("\n")
        assert head.startswith("MSG: "), head
        out.append((head[5:], body))
    return out


def test_odometry_schema_is_root_then_each_dependency_once_depth_first():
    d = message_definition("nav_msgs/msg/Odometry")
    assert d.encoding == "ros2msg"
    sections = _sections(d.text)
    root = find_interface_file("nav_msgs", "msg", "Odometry", "msg").read_text()
    assert sections[0][1] == root  # verbatim
    # rosbag2: dependencies of each definition in sorted order, recursing before the next one.
    assert [name for name, _ in sections[1:]] == [
        "geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point",
        "geometry_msgs/Quaternion", "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
        "geometry_msgs/Vector3", "std_msgs/Header", "builtin_interfaces/Time",
    ]
    for name, body in sections[1:]:
        pkg, typ = name.split("/")
        assert body == find_interface_file(pkg, "msg", typ, "msg").read_text()


@pytest.mark.parametrize("type_name", CONTRACT_TYPES)
def test_schema_parses_with_mcap_ros2_and_has_every_dependency(type_name):
    d = message_definition(type_name)
    names = [n for n, _ in _sections(d.text)[1:]]
    assert len(names) == len(set(names))
    types = generate_dynamic(type_name, d.text)  # raises if a dependency is missing
    assert type_name in types


@pytest.mark.parametrize("type_name", CONTRACT_TYPES)
def test_type_hash_is_the_installed_type_description_hash(type_name):
    pkg, _, name = type_name.split("/")
    description = json.loads(find_interface_file(pkg, "msg", name, "json").read_text())
    assert description["type_hashes"][0]["type_name"] == type_name
    assert type_description_hash(type_name) == description["type_hashes"][0]["hash_string"]
    assert re.fullmatch(r"RIHS01_[0-9a-f]{64}", message_definition(type_name).type_hash)


def test_unknown_types_give_a_clear_error():
    with pytest.raises(MessageDefinitionError, match="no_such_msgs/msg/Thing"):
        message_definition("no_such_msgs/msg/Thing")
    with pytest.raises(MessageDefinitionError, match="not understood"):
        message_definition("Odometry")


class _Qos:
    """Stands in for rclpy's QoSProfile (what get_publishers_info_by_topic reports)."""

    history, depth, reliability, durability, liveliness = 3, 0, 1, 1, 1  # unknown, reliable, transient local
    avoid_ros_namespace_conventions = False

    class deadline:  # noqa: N801 - mimics rclpy.duration.Duration
        nanoseconds = 2**63 - 1

    lifespan = liveliness_lease_duration = deadline


def test_qos_text_is_what_rosbag2_jazzy_writes():
    text = serialize_qos_profiles([qos_profile_to_dict(_Qos)])
    inf = "\n    sec: 9223372036\n    nsec: 854775807"
    assert text == (
        "- history: unknown\n  depth: 0\n  reliability: reliable\n  durability: transient_local\n"
        f"  deadline:{inf}\n  lifespan:{inf}\n  liveliness: automatic\n"
        f"  liveliness_lease_duration:{inf}\n  avoid_ros_namespace_conventions: false")
    assert parse_qos_profiles(text) == [qos_profile_to_dict(_Qos)]
    # metadata v8 and older stored the policies as integers: still understood
    assert parse_qos_profiles(text.replace("unknown", "3").replace("reliable", "1"))[0]["reliability"] == "reliable"
    assert parse_qos_profiles("") == []


def test_yaml_emitter_round_trips_and_uses_yaml_cpp_style():
    doc = {"a": {"b": [{"c": 1, "d": ""}, {"c": 2, "d": "x y"}], "e": [], "f": {}, "g": True,
                 "h": "/ftquad/odom", "i": "null", "j": "RIHS01_00ff", "k": "1.5"}}
    text = dump_yaml(doc)
    assert yaml.safe_load(text) == {**doc, "a": {**doc["a"], "f": None}}
    assert "    - c: 1\n      d: \"\"\n" in text  # sequences indented under their key, "" quoted
    assert "  f: ~\n" in text and "  e: []\n" in text
