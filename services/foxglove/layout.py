"""The Foxglove layout of a flight: ``python -m services.foxglove.layout > docs/foxglove/flatnav-layout.json``.

Built with foxglove-sdk's layout types, for the default prefix; the same layout opens a
recording (``flight.mcap``) and the live view (``ws://localhost:8765``), since both carry
the same topics. docs/foxglove/README.md says what each panel shows; a test checks the
committed file is this module's output.
"""

from __future__ import annotations

import sys

import foxglove.layouts as fl

from flatnav.messages import (CONTROL_COMMAND, DEFAULT_PREFIX, MISSION_STATUS, SIM_CAMERA,
                              SIM_STATE, VIEW_ANNOTATIONS, VIEW_CALIBRATION, VIEW_SCENE,
                              VIEW_TRANSFORMS)
from services.foxglove.convert import DRONE, WORLD


def _path(topic, field: str, prefix: str) -> str:
    """A Foxglove message path; the topic is quoted (it has no leading slash)."""
    return f'"{topic.full_key(prefix)}".{field}'


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=value, label=label) for value, label in series],
        show_legend=True, legend_display="top"))


def layout(prefix: str = DEFAULT_PREFIX) -> fl.Layout:
    scene = fl.ThreeDeePanel(title="3-D: drone, target, reference and flown paths",
                             config=fl.ThreeDeeConfig(
                                 fixed_frame=WORLD, follow_tf=DRONE, follow_mode="follow-position",
                                 topics={VIEW_SCENE.full_key(prefix): {"visible": True},
                                         VIEW_TRANSFORMS.full_key(prefix): {"visible": True}}))
    camera = fl.ImagePanel(title="camera: zone of interest, detection, estimate, desired path",
                           config=fl.ImageConfig(image_mode=fl.ImageModeConfig(
                               image_topic=SIM_CAMERA.full_key(prefix),
                               calibration_topic=VIEW_CALIBRATION.full_key(prefix),
                               annotations={VIEW_ANNOTATIONS.full_key(prefix):
                                            fl.ImageAnnotationSettings(visible=True)},
                               synchronize=True)))
    altitude = _plot("altitude z (m): performed, reference", [
        (_path(SIM_STATE, "z", prefix), "z"), (_path(CONTROL_COMMAND, "ref.z", prefix), "z_d")])
    horizontal = _plot("x, y (m): performed, reference", [
        (_path(SIM_STATE, "x", prefix), "x"), (_path(CONTROL_COMMAND, "ref.x", prefix), "x_d"),
        (_path(SIM_STATE, "y", prefix), "y"), (_path(CONTROL_COMMAND, "ref.y", prefix), "y_d")])
    commands = _plot("u1 (m/s^2), u2..u4 (rad/s^2)", [
        (_path(CONTROL_COMMAND, f"u[{i}]", prefix), f"u{i + 1}") for i in range(4)])
    phase = fl.StateTransitionsPanel(title="mission phase", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=_path(MISSION_STATUS, "phase", prefix),
                                         label="phase")]))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=altitude), fl.SplitItem(content=horizontal),
        fl.SplitItem(content=commands), fl.SplitItem(content=phase, proportion=0.5)])
    views = fl.SplitContainer(direction="column", items=[fl.SplitItem(content=scene),
                                                         fl.SplitItem(content=camera)])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(content=views, proportion=3), fl.SplitItem(content=plots, proportion=2)]))


if __name__ == "__main__":
    sys.stdout.write(layout().to_json() + "\n")
