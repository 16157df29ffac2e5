"""The Foxglove layout shipped with khsim (``khsim layout > khsim-layout.json``).

One layout for a live run and for a recording (live messages and the MCAP file share
topics and schemas). Built with the SDK's layout types (``foxglove.layouts``), so it
follows the layout format of the Foxglove version the SDK targets:

* a 3D panel on the table (``/scene``), the robots (``/tf``), their IR rays
  (``/robots/ir_rays``) and the planner's waypoints (``/planner/markers``), seen from
  above;
* a robot selector: a slider setting the layout variable ``robot`` (0..robots-1) that
  the panels below use;
* plots of the selected robot's 8 IR readings and its two wheel speeds;
* the selected robot's serial log (``/serial``, filtered on ``robot``) and the run's log
  and events (``/log``);
* the controls of a live run: pause, resume, a single step (service buttons) and the
  parameters panel (``khsim.paused``, ``khsim.speedup``, ``khsim.sim_time_s``).
"""

from __future__ import annotations

import foxglove.layouts as fl

from khsim.body import IR_COUNT
from khsim.live.controls import PREFIX

ROBOT_VARIABLE = "robot"
TABLE_MM = (2625.0, 2508.0)  # paper-table1's
SENSOR_NAMES = ("left 90", "left 45", "front-left", "front-right", "right 45", "right 90",
                "back-right", "back-left")  # fmt: skip
IR_COLORS = ("#e6194b", "#f58231", "#ffe119", "#3cb44b", "#42d4f4", "#4363d8", "#911eb4",
             "#f032e6")  # fmt: skip


def three_d(table_mm: tuple[float, float]) -> fl.ThreeDeePanel:
    """The 3D panel, looking straight down at the middle of a ``table_mm`` table."""
    w, h = (v / 1000.0 for v in table_mm)
    scene_topics = ("/scene", "/robots/ir_rays", "/planner/markers")
    return fl.ThreeDeePanel(
        title="Table",
        config=fl.ThreeDeeConfig(
            follow_tf="world",
            topics={t: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for t in scene_topics},
            camera_state=fl.ThreeDeeCameraState(
                perspective=False,
                distance=4.0,
                phi=0.0,
                theta_offset=0.0,
                target_offset=[1.3, 1.25, 0.0],
            ),  # fmt: skip
        ),
    )


def ir_plot() -> fl.PlotPanel:
    series = [
        fl.PlotSeries(
            value=f"/robots/proximity.values[${ROBOT_VARIABLE}][{k}]",
            label=f"IR {k} ({SENSOR_NAMES[k]})",
            color=IR_COLORS[k],
        )
        for k in range(IR_COUNT)
    ]
    config = fl.PlotConfig(paths=series, min_y_value=0, max_y_value=1023, show_legend=True)
    return fl.PlotPanel(title="IR readings of the selected robot", config=config)


def wheel_plot() -> fl.PlotPanel:
    series = [
        fl.PlotSeries(value=f"/robots/wheel_speeds.{side}_mm_s[${ROBOT_VARIABLE}]", label=side)
        for side in ("left", "right")
    ]
    return fl.PlotPanel(
        title="Wheel speeds of the selected robot, mm/s",
        config=fl.PlotConfig(paths=series, show_legend=True),
    )


def controls() -> fl.StackContainer:
    buttons = [
        fl.ServiceCallPanel(
            title=name,
            config=fl.ServiceCallConfig(
                service_name=PREFIX + name, request_payload=payload, button_text=name.capitalize()
            ),
        )
        for name, payload in (("pause", "{}"), ("resume", "{}"), ("step", '{"ticks": 1}'))
    ]
    return fl.StackContainer(
        title="Controls",
        panels=[fl.StackItem(panel=p, size=1) for p in buttons]
        + [fl.StackItem(panel=fl.ParametersPanel(title="Run"), size=2)],
    )


def layout(robots: int = 6, table_mm: tuple[float, float] = TABLE_MM) -> fl.Layout:
    """The layout: its robot selector goes from 0 to ``robots - 1``, its 3D view shows a
    ``table_mm`` (width, height) table whole."""
    selector = fl.VariableSliderPanel(
        title="Robot",
        config=fl.VariableSliderConfig(
            global_variable_name=ROBOT_VARIABLE,
            slider_props=fl.VariableSliderProps(min=0, max=max(robots - 1, 0), step=1),
        ),
    )
    serial = fl.RawMessagesPanel(
        title="Serial of the selected robot",
        config=fl.RawMessagesConfig(topic_path=f"/serial{{robot==${ROBOT_VARIABLE}}}"),
    )
    log = fl.LogPanel(title="Log and events", config=fl.LogConfig(topic_to_render="/log"))
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=0.5, content=selector),
            fl.SplitItem(proportion=2, content=ir_plot()),
            fl.SplitItem(proportion=1.5, content=wheel_plot()),
        ],
    )
    bottom = fl.SplitContainer(
        direction="row",
        items=[
            fl.SplitItem(proportion=1, content=serial),
            fl.SplitItem(proportion=1.5, content=log),
            fl.SplitItem(proportion=1, content=controls()),
        ],
    )
    top = fl.SplitContainer(
        direction="row",
        items=[fl.SplitItem(proportion=2, content=three_d(table_mm)), fl.SplitItem(content=right)],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="column",
            items=[fl.SplitItem(proportion=2, content=top), fl.SplitItem(content=bottom)],
        ),
        variables={ROBOT_VARIABLE: 0},
    )


def layout_json(robots: int = 6, table_mm: tuple[float, float] = TABLE_MM) -> str:
    return layout(robots, table_mm).to_json()
