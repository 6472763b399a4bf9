"""The run's rerun recording: one explicit RecordingStream saved to an .rrd file, with a blueprint.

The blueprint shows, at a glance: the 3D world (robot, valve, balance on the floor), the behaviour
tree coloured by status, the head camera with its detection, the run's figures as time series, and
the logs of events, tree transitions and supervisor decisions. Other modules log into `Recording.stream`; this module owns only the
stream's life cycle, the layout and the small helpers for scalars and events.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from sim_worlds.rerun_bodies import TIMELINE

APP_ID = "hubo-drc"


def blueprint() -> rrb.Blueprint:
    # Left: the 3D world (robot, valve, COM/ZMP/support polygon on the floor), seen from behind and
    # to the left so the robot and the valve are of a size, over the events and detection verdicts.
    # Middle: the behaviour tree coloured by status, the head camera with its detection, the tree's
    # transitions and the supervisor's decisions. Right: the figures a person checks.
    eye = rrb.EyeControls3D(position=[-2.4, 2.4, 2.0], look_target=[0.8, 0.0, 0.8], eye_up=[0, 0, 1])
    corner = rrb.PlotLegend(corner="RightTop")
    alone = rrb.PlotLegend(visible=False)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(name="World", origin="world", eye_controls=eye, background=[40, 44, 52]),
                rrb.TextLogView(name="Events and detections", origin="/", contents=["log", "camera/verdict"]),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.GraphView(name="Behaviour tree (yellow running, green success, red failure, grey not run)",
                              origin="tree"),
                rrb.Spatial2DView(name="Head camera and detection", origin="camera/image"),
                rrb.TextLogView(name="Tree transitions and supervisor decisions", origin="log",
                                contents=["log/tree", "log/supervisor"]),
                row_shares=[3, 3, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Valve angle (deg)", origin="metrics/valve_deg", plot_legend=alone),
                rrb.TimeSeriesView(name="Balance margins (m)", origin="metrics/margin_m", plot_legend=corner),
                rrb.Tabs(
                    rrb.TimeSeriesView(name="Torso tilt (deg)", origin="metrics/tilt_deg", plot_legend=alone),
                    rrb.TimeSeriesView(name="Pelvis height (m)", origin="metrics/height_m", plot_legend=alone),
                    rrb.TimeSeriesView(name="Foot loads (N, FT normal force)", origin="metrics/foot_load_n",
                                       plot_legend=corner),
                ),
                rrb.TimeSeriesView(name="Joint tracking error (deg)", origin="metrics/tracking_error_deg",
                                   plot_legend=corner, axis_y=rrb.ScalarAxis(range=(0.0, 5.0))),
                rrb.TimeSeriesView(name="CAN bus load (%)", origin="metrics/bus_utilisation_pct", plot_legend=corner,
                                   axis_y=rrb.ScalarAxis(range=(0.0, 100.0))),
            ),
            column_shares=[4, 3, 3],
        ),
        collapse_panels=True,
    )


class Recording:
    """A recording written to `path`, or streamed to a spawned viewer when `spawn`."""

    def __init__(self, path: Path | None, spawn: bool = False, recording_id: str | None = None):
        self.stream = rr.RecordingStream(APP_ID, recording_id=recording_id)
        if spawn:
            self.stream.spawn(default_blueprint=blueprint())
        if path is not None:
            self.stream.save(str(path), default_blueprint=blueprint())
        self.stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        self._scalar_times: dict[str, list[float]] = {}
        self._scalar_values: dict[str, list[float]] = {}

    def event(self, now_s: float, text: str, level: str = "INFO") -> None:
        self.stream.set_time(TIMELINE, duration=now_s)
        self.stream.log("log", rr.TextLog(text, level=level))

    def scalar(self, path: str, now_s: float, value: float) -> None:
        """Buffer one sample; `flush` sends them as columns (one log call per series, not per sample)."""
        self._scalar_times.setdefault(path, []).append(now_s)
        self._scalar_values.setdefault(path, []).append(value)

    def flush(self) -> None:
        for path, times in self._scalar_times.items():
            if times:
                rr.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(times))],
                                columns=rr.Scalars.columns(scalars=np.asarray(self._scalar_values[path])),
                                recording=self.stream)
        self._scalar_times.clear()
        self._scalar_values.clear()

    def close(self) -> None:
        """Send what is buffered and close the file; the file is closed even if sending fails."""
        try:
            self.flush()
        finally:
            try:
                self.stream.flush()
            finally:
                self.stream.disconnect()
