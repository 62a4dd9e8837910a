"""The live view's Foxglove layout, built with the SDK's layout classes (``foxglove.layouts``).

``deploy/foxglove/zentrack-layout.json`` is this layout (``zentrack view --write-layout FILE``
regenerates it; tests/test_view_core.py checks the file is current).  Its panels read the
fleet channels of components/view_core.py filtered by the ``$robot`` variable
(``/tracking{robot==$robot}.v``), so one layout serves any run: set ``robot`` in the Variables
tab to switch robots.  The 3-D panel (top-down, frame ``world``) shows ``/scene``: every
robot's reference path, driven path, point h and base.
"""

from __future__ import annotations

import json
from pathlib import Path

import foxglove.layouts as fl

from zentrack.components.view_core import LOG, SCENE, fleet_channel

#: the view's layout, relative to the repository (and in the installed zentrack.deploy)
LAYOUT_FILE = Path("deploy") / "foxglove" / "zentrack-layout.json"
ROBOT_VARIABLE = "robot"


def tracking_path(field: str) -> str:
    """``/tracking{robot==$robot}.<field>``: a field of the selected robot's tracking."""
    return f"{fleet_channel('tracking')}{{robot==${ROBOT_VARIABLE}}}.{field}"


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=tracking_path(f), label=label) for f, label in series],
        ),
    )


def layout(robot: str = "r1") -> fl.Layout:
    """3-D scene | errors, v and ω commanded vs applied, gains | controller and saturation
    over time, events."""
    scene = fl.ThreeDeePanel(
        title="scene (world, top-down)",
        config=fl.ThreeDeeConfig(
            follow_tf="world",
            follow_mode="follow-none",
            camera_state=fl.ThreeDeeCameraState(perspective=False, distance=6.0, phi=0.0),
            topics={fleet_channel(SCENE): fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        ),
    )
    plots = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(content=_plot("errors of h (m)", [("ex", "ex"), ("ey", "ey"), ("e", "|e|")])),
            fl.SplitItem(content=_plot("v (m/s)", [("v_cmd", "v commanded"), ("v", "v applied")])),
            fl.SplitItem(content=_plot("ω (rad/s)", [("w_cmd", "ω commanded"), ("w", "ω applied")])),
            fl.SplitItem(content=_plot("gains (1/s)", [("kx", "kx"), ("ky", "ky")])),
        ],
    )  # fmt: skip
    states = fl.StateTransitionsPanel(
        title="controller and saturation",
        config=fl.StateTransitionsConfig(
            paths=[
                fl.StateTransitionsSeries(value=tracking_path(f), label=f)
                for f in ("controller", "selected", "saturated", "sat_v", "sat_w")
            ]
        ),
    )
    events = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render=fleet_channel(LOG)))
    top = fl.SplitContainer(
        direction="row",
        items=[fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=plots)],
    )  # fmt: skip
    bottom = fl.SplitContainer(
        direction="row", items=[fl.SplitItem(content=states), fl.SplitItem(content=events)]
    )
    return fl.Layout(
        variables={ROBOT_VARIABLE: robot},
        content=fl.SplitContainer(
            direction="column",
            items=[fl.SplitItem(proportion=3, content=top), fl.SplitItem(proportion=1, content=bottom)],
        ),
    )  # fmt: skip


def layout_json(robot: str = "r1") -> str:
    """The layout as the committed file holds it (indented, one newline at the end)."""
    return json.dumps(json.loads(layout(robot).to_json()), indent=2, ensure_ascii=False) + "\n"
