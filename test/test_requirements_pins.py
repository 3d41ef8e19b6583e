"""requirements.txt names the ROS 2 distribution the way the design card does (issue 10).

The card lists ``ros-jazzy-rclpy`` and ``ros-jazzy-common-interfaces``: meta-packages that pin the
Jazzy wheels exactly, so a reader of requirements.txt sees the distribution, plus the RMW they do
not bring. Every requirement is pinned to one version.
"""

from __future__ import annotations

import re
from pathlib import Path

REQUIREMENTS = Path(__file__).resolve().parents[1] / "requirements.txt"


def pins() -> dict[str, str]:
    out = {}
    for line in REQUIREMENTS.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if line:
            m = re.fullmatch(r"([A-Za-z0-9_.-]+)==([0-9][0-9A-Za-z.+-]*)", line)
            assert m, f"not pinned to one version: {line!r}"
            out[m.group(1).lower()] = m.group(2)
    return out


def test_the_jazzy_wheels_are_required_by_their_distribution_names():
    p = pins()
    assert p.get("ros-jazzy-rclpy") == "7.1.6"
    assert p.get("ros-jazzy-common-interfaces") == "5.3.6"
    assert p.get("ros-rmw-fastrtps-cpp") == "8.4.3"
    # no second, unprefixed requirement that could drift from what the meta-packages pin
    assert "ros-rclpy" not in p and "ros-common-interfaces" not in p
