"""The Foxglove layout of config/foxglove/agpf.json, built with foxglove-sdk's layout types.

The 3-D panel (world frame, following the vehicle) with the obstacles, scan, paths and markers; beside it plots of
the clearance and speed (foxglove/<vid>/flight, with planner_local's speed limit) and the mode's transitions
(plan/local). Regenerate after a change here: `python -m agpf.view.layout > config/foxglove/agpf.json`.
"""

from __future__ import annotations

import json


def _path(topic: str, field: str) -> str:
    return f'"{topic}".{field}'  # Foxglove's message path, the topic quoted (it has no leading slash)


def layout(vid: str = "uav0") -> dict:
    import foxglove.layouts as fl

    scene_topics = {
        "foxglove/obstacles": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        f"foxglove/{vid}/markers": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        f"foxglove/{vid}/fence": fl.BaseRendererSceneUpdateTopicSettings(visible=True),
        f"foxglove/{vid}/scan": fl.BaseRendererLaserScanTopicSettings(visible=True, point_size=4.0,
                                                                         color_mode="flat", flat_color="#ffd24a"),
        f"foxglove/{vid}/cloud": fl.BaseRendererPointCloudTopicSettings(visible=True, point_size=2.0,
                                                                         color_mode="colormap", color_field="z", color_map="turbo"),
        f"foxglove/{vid}/voxels": fl.BaseRendererPointCloudTopicSettings(visible=True, point_shape="cube",
                                                                          cube_size=0.2, color_mode="colormap",
                                                                          color_field="z", color_map="rainbow"),
        f"foxglove/{vid}/global_path": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.06,
                                                                            gradient=("#3a8dff", "#3a8dff")),
        f"foxglove/{vid}/astar": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.03,
                                                                      gradient=("#999999", "#999999")),
        f"foxglove/{vid}/local_path": fl.BaseRendererPosesTopicSettings(visible=True, type="line", line_width=0.1,
                                                                           gradient=("#33dd66", "#33dd66")),
    }
    three_d = fl.ThreeDeePanel(title="AGPF: the flight", config=fl.ThreeDeeConfig(
        follow_tf=vid, follow_mode="follow-position", topics=scene_topics,
        camera_state=fl.ThreeDeeCameraState(distance=25.0, perspective=True, phi=35.0, target_offset=(0, 0, 0))))
    flight = f"foxglove/{vid}/flight"
    clearance = fl.PlotPanel(title="clearance (m)", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=_path(flight, "clearance_m"), label="clearance", color="#ff7043",
                      timestamp_method="receiveTime"),
        fl.PlotSeries(value=_path(flight, "clearance_static_m"), label="static", color="#9e9e9e",
                      timestamp_method="receiveTime", enabled=False),
    ], show_legend=True, min_y_value=0.0))
    speed = fl.PlotPanel(title="speed (m/s)", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=_path(flight, "speed_mps"), label="speed", color="#42a5f5", timestamp_method="receiveTime"),
        fl.PlotSeries(value=_path(f"agpf/{vid}/plan/local", "speed_limit_mps"), label="planner's limit",
                      color="#ab47bc", line_style="dashed", timestamp_method="receiveTime"),
    ], show_legend=True, min_y_value=0.0))
    mode = fl.StateTransitionsPanel(title="mode", config=fl.StateTransitionsConfig(paths=[
        fl.StateTransitionsSeries(value=_path(f"agpf/{vid}/plan/local", "mode"), label="mode",
                                  timestamp_method="receiveTime"),
        fl.StateTransitionsSeries(value=_path(f"agpf/{vid}/plan/local", "case"), label="Fig. 12 case",
                                  timestamp_method="receiveTime"),
    ]))
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=1.0, content=clearance), fl.SplitItem(proportion=1.0, content=speed),
        fl.SplitItem(proportion=0.8, content=mode)])
    doc = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2.0, content=three_d), fl.SplitItem(proportion=1.0, content=right)]))
    return json.loads(doc.to_json())


def topics_of(doc: dict) -> set[str]:
    """Every topic a layout names (3-D topics and the quoted topics of message paths)."""
    import re

    text = json.dumps(doc)
    found = set(re.findall(r'\\"([^"\\]+)\\"\.', text))  # "topic".field inside JSON strings
    for match in re.finditer(r'"topics": \{', text):
        depth, i = 0, match.end() - 1
        for j in range(i, len(text)):
            depth += {"{": 1, "}": -1}.get(text[j], 0)
            if depth == 0:
                found |= set(json.loads(text[i:j + 1]))
                break
    return found


if __name__ == "__main__":
    print(json.dumps(layout(), indent=1))
