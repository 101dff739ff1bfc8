"""docs/foxglove/tripod_layout.json (issue 13): what tripod_bringup.view.foxglove_layout builds with
the SDK's layout classes, and every topic it shows is one of the contract's."""
import json
import re

import pytest

from tripod_bringup.view.foxglove_layout import (
    BASE_ERROR_TOPIC,
    LAYOUT_FILE,
    build_layout,
    layout_json,
)
from tripod_msgs_py import topics

pytestmark = pytest.mark.core  # no ROS node, no process: `pytest -m core`


def _panels(node):
    if node.get("type") == "panel":
        yield node
    for item in node.get("items", []):
        yield from _panels(item["content"])


def test_committed_layout_is_the_generated_one():
    # regenerate with: .venv/bin/python -m tripod_bringup.view.foxglove_layout
    assert LAYOUT_FILE.read_text() == layout_json()


def test_layout_shows_contract_topics():
    layout = json.loads(build_layout().to_json())
    panels = {p["panelType"]: [] for p in _panels(layout["content"])}
    for p in _panels(layout["content"]):
        panels[p["panelType"]].append(p)
    assert set(panels) == {"ThreeDee", "Plot", "Parameters"} and len(panels["Plot"]) == 3
    assert len(panels["Parameters"]) == 1  # live tuning (issue 29): tripod-view serves them
    assert list(panels["ThreeDee"][0]["config"]["topics"]) == [topics.ROBOT_MARKERS]
    for plot in panels["Plot"]:
        for series in plot["config"]["paths"]:
            topic = re.match(r"(/[a-z_/]+)\.", series["value"]).group(1)
            assert topic in topics.ALL_TOPICS or topic == BASE_ERROR_TOPIC, series["value"]
    script = layout["userScripts"]["base_error"]["sourceCode"]
    inputs = re.search(r"inputs = \[(.*)\]", script).group(1)
    assert re.findall(r'"([^"]+)"', inputs) == [topics.GROUND_TRUTH_STATE,
                                                 topics.CONTROLLER_REFERENCE]
    assert f'output = "{BASE_ERROR_TOPIC}"' in script
