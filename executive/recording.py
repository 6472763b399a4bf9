"""The run's rerun recording: one explicit RecordingStream saved to an .rrd file, with a blueprint.

The blueprint shows, at a glance: the 3D world (robot, valve, distractors, balance on the floor;
the obstacle map there but switched off), the behaviour tree coloured by status, the head camera
with its detection, the run's figures as time series, and the logs of events, tree transitions and
supervisor decisions. Other modules log into `Recording.stream`; this module owns only the stream's
life cycle (batching, compaction when closed), the layout and the small helpers for scalars and
events.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from executive.rrd_compact import compact_rrd
from sim_worlds.rerun_bodies import TIMELINE

_LOG = logging.getLogger("hubo-drc.recording")
APP_ID = "hubo-drc"
OBSTACLES = "world/perceived_obstacles"  # hidden in the 3D view until switched on: it would hide the valve
# The SDK's chunk batcher cuts chunks on a wall-clock tick (0.2 s by default). A lock-step run goes
# slower than real time, so that tick leaves chunks of a row or two per entity; a longer one merges
# more of them while a live viewer still gets data every few seconds, and `close` compacts the
# file (`rrd_compact`) for what the tick could not merge.
BATCHER = rr.ChunkBatcherConfig(flush_tick=3.0, flush_num_bytes=2 * 1024 * 1024)
SCALAR_BATCH = 250  # samples a series holds before it goes out as columns (10 s at 25 Hz)


def blueprint() -> rrb.Blueprint:
    # What a person looks at first, biggest: the 3D world (robot, valve, distractors, COM/ZMP/support
    # polygon on the floor) seen from behind and to the left so the robot and the valve are of a
    # size, over the head camera with its detection; the behaviour tree, tall enough for one
    # readable line per node, over the tree's transitions, the supervisor's decisions and the
    # events. Right: the figures a person checks.
    eye = rrb.EyeControls3D(position=[-2.4, 2.4, 2.0], look_target=[0.8, 0.0, 0.8], eye_up=[0, 0, 1])
    corner = rrb.PlotLegend(corner="RightTop")
    alone = rrb.PlotLegend(visible=False)
    dark = [40, 44, 52]  # the status colours read on it, yellow included
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    name="World",
                    origin="world",
                    eye_controls=eye,
                    background=dark,
                    overrides={OBSTACLES: rrb.EntityBehavior(visible=False)},
                ),
                rrb.Spatial2DView(name="Head camera and detection", origin="camera/image"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.GraphView(
                    name="Behaviour tree (node: status)",
                    origin="tree",
                    background=rrb.archetypes.GraphBackground(color=dark),
                ),
                rrb.TextLogView(
                    name="Tree transitions and supervisor decisions",
                    origin="log",
                    contents=["log/tree", "log/supervisor"],
                ),
                rrb.TextLogView(name="Events and detections", origin="/", contents=["log", "camera/verdict"]),
                row_shares=[5, 2, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(name="Valve angle (deg)", origin="metrics/valve_deg", plot_legend=alone),
                rrb.TimeSeriesView(name="Balance margins (m)", origin="metrics/margin_m", plot_legend=corner),
                rrb.Tabs(
                    rrb.TimeSeriesView(name="Torso tilt (deg)", origin="metrics/tilt_deg", plot_legend=alone),
                    rrb.TimeSeriesView(name="Pelvis height (m)", origin="metrics/height_m", plot_legend=alone),
                    rrb.TimeSeriesView(
                        name="Foot loads (N, FT normal force)", origin="metrics/foot_load_n", plot_legend=corner
                    ),
                ),
                rrb.TimeSeriesView(
                    name="Joint tracking error (deg)",
                    origin="metrics/tracking_error_deg",
                    plot_legend=corner,
                    axis_y=rrb.ScalarAxis(range=(0.0, 5.0)),
                ),
                rrb.TimeSeriesView(
                    name="CAN bus load (%)",
                    origin="metrics/bus_utilisation_pct",
                    plot_legend=corner,
                    axis_y=rrb.ScalarAxis(range=(0.0, 100.0)),
                ),
            ),
            column_shares=[4, 3, 3],
        ),
        # the play bar on the run's own clock, at the run's end (the outcome) until a person scrubs
        rrb.TimePanel(state="collapsed", timeline=TIMELINE, play_state="following"),
        collapse_panels=True,
    )


class Recording:
    """A recording written to `path`, or streamed to a spawned viewer when `spawn`."""

    def __init__(self, path: Path | None, spawn: bool = False, recording_id: str | None = None):
        self.stream = rr.RecordingStream(APP_ID, recording_id=recording_id, batcher_config=BATCHER)
        self._uncompacted = path  # the file to compact once the stream is closed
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
        """Buffer one sample; a series goes out as columns (one call per `SCALAR_BATCH` samples, not
        one per sample) when it is full and at `flush`."""
        times = self._scalar_times.setdefault(path, [])
        times.append(now_s)
        self._scalar_values.setdefault(path, []).append(value)
        if len(times) >= SCALAR_BATCH:
            self._send_series(path)

    def _send_series(self, path: str) -> None:
        times = self._scalar_times.pop(path, [])
        values = self._scalar_values.pop(path, [])
        if times:
            rr.send_columns(
                path,
                indexes=[rr.TimeColumn(TIMELINE, duration=np.asarray(times))],
                columns=rr.Scalars.columns(scalars=np.asarray(values)),
                recording=self.stream,
            )

    def flush(self) -> None:
        for path in list(self._scalar_times):
            self._send_series(path)

    def close(self) -> None:
        """Send what is buffered, close the file, then compact it; the file is closed even if
        sending fails."""
        try:
            self.flush()
        finally:
            try:
                self.stream.flush()
            finally:
                self.stream.disconnect()
        if self._uncompacted is not None:
            path, self._uncompacted = self._uncompacted, None
            why = compact_rrd(path)
            if why is not None:
                _LOG.warning("recording left uncompacted: %s", why)
