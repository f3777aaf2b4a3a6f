"""The Foxglove layout of a flight (``docs/foxglove-layout.json``), built with the official SDK's
layout classes (``foxglove.layouts``), so its panel types and settings are Foxglove's own:

    python -m quadftc_sitl.recording.layout > docs/foxglove-layout.json

A 3D panel following ``base_link`` (the vehicle with its rotors coloured by their loss, the
reference attitude as a ghost, :mod:`.wellknown`), plots of roll/pitch/yaw against the
reference, the errors, the motor commands and the fault state (``/controller/internals``,
``/vehicle/faults``), the motor FDI's estimates and the supervisor's mode (the rows'
``logrow.FDI_FIELDS``, in a flight with ``--fdi``), and the Log panel on ``/log``.  ``tests/test_foxglove.py`` checks that the
file is what this builds and that every topic and field it names is in a recording.
"""
from __future__ import annotations

import json
import sys

from .wellknown import BODY, LOG_TOPIC, REFERENCE, SCENE_TOPIC, WORLD

INTERNALS = "/controller/internals"
FAULTS = "/vehicle/faults"
AXES = ("roll", "pitch", "yaw")


def build():
    """The layout as a ``foxglove.layouts.Layout``."""
    import foxglove.layouts as fl

    def plot(title, series):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=[fl.PlotSeries(value=v, label=label, timestamp_method="receiveTime")
                   for v, label in series],
            show_legend=True, legend_display="floating", show_x_axis_labels=True,
            show_y_axis_labels=True))

    three_d = fl.ThreeDeePanel(title="vehicle (rotors: green healthy, red lost; magenta ring: "
                                     "the FDI's failed motor; ghost: reference)",
                               config=fl.ThreeDeeConfig(
        follow_tf=BODY, fixed_frame=WORLD, follow_mode="follow-position",
        camera_state=fl.ThreeDeeCameraState(distance=2.5, perspective=True, phi=60,
                                            theta_offset=45),
        transforms={f"frame:{f}": fl.BaseRendererLayerSettingsTransform(visible=True)
                    for f in (WORLD, BODY, REFERENCE)},
        topics={SCENE_TOPIC: fl.BaseRendererSceneUpdateTopicSettings(visible=True)},
        layers={"grid": fl.BaseRendererGridLayerSettings(frame_id=WORLD, size=20,
                                                          divisions=20)}))
    attitude = plot("attitude against reference (rad)",
                    [(f"{INTERNALS}.{k}[{i}]", f"{AXES[i]} {k}") for i in range(3)
                     for k in ("attitude", "reference")])
    errors = plot("attitude errors (rad)",
                  [(f"{INTERNALS}.error[{i}]", AXES[i]) for i in range(3)])
    motors = plot("motor commands u1..u4",
                  [(f"{INTERNALS}.motors[{i}]", f"u{i + 1}") for i in range(4)])
    faults = plot("loss of effectiveness per motor",
                  [(f"{FAULTS}.loss[{i}]", f"motor {i + 1}") for i in range(4)])
    fdi = plot("FDI: loss estimate per motor; supervisor mode (0 nominal, 1 realloc., 2 spin)",
               [(f"{INTERNALS}.fdi_estimate[{i}]", f"motor {i + 1}") for i in range(4)]
               + [(f"{INTERNALS}.fdi_mode", "mode")])
    log = fl.LogPanel(title="STATUSTEXT", config=fl.LogConfig(topic_to_render=LOG_TOPIC,
                                                              min_log_level=1))

    def split(direction, *items):
        return fl.SplitContainer(direction=direction,
                                 items=[fl.SplitItem(proportion=p, content=c) for p, c in items])

    return fl.Layout(content=split(
        "row",
        (1.2, split("column", (3, three_d), (1, log))),
        (1, split("column", (1, attitude), (1, errors), (1, motors), (1, faults), (1, fdi)))))


def layout_json() -> str:
    """The layout file's text (indented, newline-terminated)."""
    return json.dumps(json.loads(build().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(layout_json())
