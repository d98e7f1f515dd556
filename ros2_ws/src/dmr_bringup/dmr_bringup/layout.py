"""The Foxglove layout shipped with DMR (layouts/dmr.json beside this module), built with
foxglove.layouts: a 3D panel on the scene (/dmr/markers and /dmr/path, the same from a bag and live; the
viewer's /dmr/scene is listed, hidden: it draws the same; the plan is /dmr/path), plots of the tracking
errors, the voltages and the velocity estimate against the truth with its 2-sigma band (the user
script layouts/estimate_band.ts), and the diagnostics.

`python -m dmr_bringup.layout [FILE]` writes it (default: the shipped file); a test holds the
shipped file to what this builds.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import foxglove.layouts as fl
from dmr_common.topics import DIAGNOSTICS, MARKERS, PATH, TRACKING_ERROR, TRUTH_LEADER, WHEEL_VOLTAGE, WORLD_FRAME

from .viewer_node import SCENE_CHANNEL

HERE = Path(__file__).resolve().parent / "layouts"
SHIPPED = HERE / "dmr.json"
BAND = "/foxglove_script/estimate_band"


def _plot(title, series, y_label):
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(paths=[fl.PlotSeries(value=v, label=label) for v, label in series], y_axis_label=y_label, show_legend=True),
    )


def build() -> fl.Layout:
    scene = fl.ThreeDeePanel(
        title="scene",
        config=fl.ThreeDeeConfig(
            fixed_frame=WORLD_FRAME,
            follow_tf=WORLD_FRAME,
            topics={
                MARKERS.name: fl.BaseRendererRosMarkerTopicSettings(visible=True),
                PATH.name: fl.BaseRendererPosesTopicSettings(visible=True, type="line"),  # the plan (not in the markers)
                SCENE_CHANNEL: fl.BaseRendererSceneUpdateTopicSettings(visible=False),
            },
        ),
    )
    e = TRACKING_ERROR.name
    truth = TRUTH_LEADER.name
    plots = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(
                content=_plot(
                    "tracking error",
                    [(f"{e}.vector.x", "e_x [m]"), (f"{e}.vector.y", "e_y [m]"), (f"{e}.vector.z", "e_theta [rad]")],
                    "error",
                )
            ),
            fl.SplitItem(
                content=_plot(
                    "wheel voltages", [(f"{WHEEL_VOLTAGE.name}.effort[0]", "u_R [V]"), (f"{WHEEL_VOLTAGE.name}.effort[1]", "u_L [V]")], "V"
                )
            ),
            fl.SplitItem(
                content=_plot(
                    "v1: estimate, 2-sigma band, truth",
                    [
                        (f"{BAND}.v", "estimate"),
                        (f"{BAND}.v_low", "-2 sigma"),
                        (f"{BAND}.v_high", "+2 sigma"),
                        (f"{truth}.twist.twist.linear.x", "truth"),
                    ],
                    "m/s",
                )
            ),
            fl.SplitItem(
                content=_plot(
                    "w1: estimate, 2-sigma band, truth",
                    [
                        (f"{BAND}.w", "estimate"),
                        (f"{BAND}.w_low", "-2 sigma"),
                        (f"{BAND}.w_high", "+2 sigma"),
                        (f"{truth}.twist.twist.angular.z", "truth"),
                    ],
                    "rad/s",
                )
            ),
        ],
    )
    diagnostics = fl.DiagnosticsSummaryPanel(title="diagnostics", config=fl.DiagnosticsSummaryConfig(topic_to_render=DIAGNOSTICS.name))
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[
                fl.SplitItem(
                    proportion=3,
                    content=fl.SplitContainer(
                        direction="column",
                        items=[fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=1, content=diagnostics)],
                    ),
                ),
                fl.SplitItem(proportion=2, content=plots),
            ],
        ),
        user_scripts={"estimate_band": fl.UserScript(name="DMR estimate band", source_code=(HERE / "estimate_band.ts").read_text())},
    )


def layout_json() -> str:
    return json.dumps(json.loads(build().to_json()), indent=2) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    out = Path(argv[0]) if argv else SHIPPED
    out.write_text(layout_json())
    print(f"dmr: Foxglove layout written to {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
