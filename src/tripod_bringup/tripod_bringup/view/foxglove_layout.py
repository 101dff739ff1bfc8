"""The Foxglove layout of docs/foxglove/tripod_layout.json, built with the SDK's layout classes
(``foxglove.layouts``), so the file follows the app's format by construction (issue 13).

``python -m tripod_bringup.view.foxglove_layout [OUT.json]`` writes it (default: the docs file);
tests/test_foxglove_layout.py checks that the committed file is what this builds.

Panels: a 3D panel on /robot/markers (the truth solid, the estimate see-through), plots of the
base x-y error against the reference (a user script: truth − the latest reference, mm), the 12
commanded torques, and the estimate against the truth for the base x and the front knee; below
the 3D panel, Foxglove's Parameters panel: the run's nodes' parameters, live (tripod-view serves
them, docs/live_tuning.md).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl

from tripod_msgs_py import topics
from tripod_msgs_py.names import ACTUATED_JOINTS, coordinate_index

LAYOUT_FILE = Path(__file__).resolve().parents[4] / "docs" / "foxglove" / "tripod_layout.json"
BASE_ERROR_TOPIC = "/tripod/base_error"  # made in the app by the layout's user script

BASE_ERROR_SCRIPT = f"""\
// e_xy = (x_b, y_b)_true - (x_b, y_b)_d in mm, the analysis' base error: each true state
// against the latest reference stamped at or before it.
import {{ Input }} from "./types.ts";

type Output = {{ x_mm: number; y_mm: number; xy_mm: number }};

export const inputs = ["{topics.GROUND_TRUTH_STATE}", "{topics.CONTROLLER_REFERENCE}"];
export const output = "{BASE_ERROR_TOPIC}";

let reference: number[] | undefined;

export default function script(
  event: Input<"{topics.GROUND_TRUTH_STATE}"> | Input<"{topics.CONTROLLER_REFERENCE}">,
): Output | undefined {{
  const p = event.message.position;
  if (event.topic === "{topics.CONTROLLER_REFERENCE}") {{
    reference = [p[0], p[1]];
    return undefined;
  }}
  if (reference === undefined) {{
    return undefined;
  }}
  const x = (p[0] - reference[0]) * 1000;
  const y = (p[1] - reference[1]) * 1000;
  return {{ x_mm: x, y_mm: y, xy_mm: Math.hypot(x, y) }};
}}
"""


def _series(path: str, label: str) -> fl.PlotSeries:
    # header stamps: sim time, the same axis live (tripod-view) and from a recording
    return fl.PlotSeries(value=path, label=label, timestamp_method="headerStamp")


def _plot(title: str, series: list[fl.PlotSeries], y_label: str) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=series, y_axis_label=y_label,
                                                          show_legend=True))


def build_layout() -> fl.Layout:
    three_d = fl.ThreeDeePanel(title="robot (truth solid, estimate see-through)",
                               config=fl.ThreeDeeConfig(
                                   follow_tf="world",
                                   topics={topics.ROBOT_MARKERS:
                                           fl.BaseRendererRosMarkerTopicSettings(visible=True)}))
    error = _plot("base x-y error vs reference", [
        fl.PlotSeries(value=f"{BASE_ERROR_TOPIC}.{k}", label=k) for k in
        ("x_mm", "y_mm", "xy_mm")], "mm")
    torques = _plot("commanded torques", [
        _series(f"{topics.CONTROLLER_EFFORT_COMMANDS}.effort[{i}]", name)
        for i, name in enumerate(ACTUATED_JOINTS)], "N m")
    estimate = _plot("estimate vs truth", [
        _series(f"{topic}.position[{coordinate_index(c)}]", f"{c} {who}")
        for c in ("base_x", "leg1_knee")
        for topic, who in ((topics.GROUND_TRUTH_STATE, "truth"),
                           (topics.ESTIMATOR_STATE, "estimate"))], "m, rad")
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=error), fl.SplitItem(content=torques),
        fl.SplitItem(content=estimate)])
    parameters = fl.ParametersPanel(title="parameters of the run's nodes (live)", config={})
    left = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=3, content=three_d),
        fl.SplitItem(proportion=2, content=parameters)])
    return fl.Layout(
        content=fl.SplitContainer(direction="row", items=[
            fl.SplitItem(proportion=3, content=left), fl.SplitItem(proportion=2,
                                                                  content=plots)]),
        user_scripts={"base_error": fl.UserScript(name="tripod base error",
                                                  source_code=BASE_ERROR_SCRIPT)})


def layout_json() -> str:
    """The layout as the committed file holds it: the SDK's JSON, indented for review."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else LAYOUT_FILE
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(layout_json())
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
