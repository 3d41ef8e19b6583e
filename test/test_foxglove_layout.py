"""config/foxglove_layout.json: the Foxglove layout for a ``make demo`` bag (and a live or launched system).

Checks the layout's structure (every panel of the mosaic configured, and nothing else) and that every
plotted message path resolves to a number in messages built by the project's own converters, so a
renamed status key or topic breaks this test instead of silently blanking a plot. The paths use
Foxglove's message path syntax: ``/topic.field[i].field[:]{key=="name"}.value``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from ftquad_msgs_py.records import ControllerStatusRecord
from ftquad_msgs_py.topics import BODY_FRAME, TOPICS, VIEW_TOPICS, WORLD_FRAME

from ftquad_msgs_py import converters as cv

LAYOUT = Path(__file__).resolve().parents[1] / "config" / "foxglove_layout.json"
_STEP = re.compile(r'\.(\w+)|\[(\d+)\]|\[:\]\{(\w+)=="([^"]*)"\}')


def resolve(message, path: str) -> list:
    """The values ``path`` (without its topic) selects in ``message``: the subset of Foxglove's message
    path syntax this layout uses (fields, indices, a ``[:]{field=="value"}`` filter)."""
    values = [message]
    pos = 0
    while pos < len(path):
        m = _STEP.match(path, pos)
        assert m, f"unsupported message path syntax at {path[pos:]!r}"
        field, index, key, wanted = m.groups()
        if field is not None:
            values = [getattr(v, field) for v in values]
        elif index is not None:
            values = [v[int(index)] for v in values]
        else:
            values = [item for v in values for item in v if str(getattr(item, key)) == wanted]
        pos = m.end()
    return values


def leaves(node) -> list[str]:
    return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])


@pytest.fixture(scope="module")
def layout():
    return json.loads(LAYOUT.read_text())


def sample_messages() -> dict:
    status = ControllerStatusRecord(stamp_ns=2_000_000, mode=2, transversal_error=0.0123, speed=0.2999,
                                    arc_length=1.5, lam=1.06, yaw_rate=9.49, det=-2985.4)
    return {
        TOPICS["controller_status"].name: cv.record_message(status),
        TOPICS["rotor_thrust"].name: cv.rotor_message([22.0, 0.0, 21.5, 0.4], 2_000_000),
    }


def test_the_mosaic_shows_every_configured_panel_once(layout):
    assert {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"} <= set(layout)
    panels = leaves(layout["layout"])
    assert len(panels) == len(set(panels)) and set(panels) == set(layout["configById"])
    assert {p.split("!")[0] for p in panels} == {"3D", "Plot"}


def test_the_3d_scene_draws_the_recorded_topics_in_the_world_frame(layout):
    scene = layout["configById"]["3D!ftquad"]
    assert scene["followTf"] == WORLD_FRAME
    known = {t.name for t in TOPICS.values()} | {t.name for t in VIEW_TOPICS.values()}
    assert set(scene["topics"]) <= known
    assert {"/ftquad/path", "/ftquad/ground_truth/odom", "/ftquad/markers"} <= set(scene["topics"])
    assert all(settings["visible"] for settings in scene["topics"].values())


def test_every_plotted_path_resolves_to_a_number_in_real_messages(layout):
    messages = sample_messages()
    plotted = {}
    for panel_id, config in layout["configById"].items():
        if not panel_id.startswith("Plot!"):
            continue
        assert config["xAxisVal"] == "timestamp"
        for series in config["paths"]:
            topic, _, rest = series["value"].partition(".")
            assert topic in messages, (panel_id, series["value"])
            values = resolve(messages[topic], "." + rest)
            assert len(values) == 1, (series["value"], values)
            plotted[series["value"]] = float(values[0])
            assert series["timestampMethod"] == "headerStamp"  # sim time, as recorded
    key = '/ftquad/controller_status.status[0].values[:]{key=="%s"}.value'
    assert plotted[key % "transversal_error"] == 0.0123
    assert plotted[key % "speed"] == 0.2999 and plotted[key % "yaw_rate"] == 9.49
    assert [plotted[f"/ftquad/rotor_thrust.effort[{i}]"] for i in range(4)] == [22.0, 0.0, 21.5, 0.4]
    assert messages[TOPICS["rotor_thrust"].name].header.frame_id == BODY_FRAME


def test_a_renamed_status_key_would_fail_here():
    messages = sample_messages()
    path = '.status[0].values[:]{key=="transversal_err"}.value'
    assert resolve(messages[TOPICS["controller_status"].name], path) == []
