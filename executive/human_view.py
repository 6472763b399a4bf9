"""The person's skeleton from a motion-capture clip, drawn in the run's own recording beside the robot.

While the stream player plays a score, each step logs the clip's frame at the score's time (frame f
of the clip is played at the score's start + f x frame time, as `motion.mocap_retarget.resample`
lays it out) under `world/human`, moved sideways by `offset` so the person and the robot stand side
by side in the 3D view; before the score starts the skeleton stands in the clip's first frame, after
it ends in its last. It only draws: it reads the player's score and the clip, never the simulator.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import rerun as rr

from executive.recording import Recording
from motion.mocap_retarget import HumanClip
from motion.stream_player import StreamPlayer
from sim_worlds.rerun_bodies import TIMELINE

ENTITY = "world/human"
COLOUR = (230, 160, 60)
#: The view's period (s): the clip's frames (30 Hz for the shipped clip) drawn without skipping.
PERIOD_S = 0.02


class HumanSkeletonView:
    """Logs the clip's skeleton, in step with the score the player plays, `offset` (m, world) away."""

    name = "human skeleton"

    def __init__(self, recording: Recording, clip: HumanClip, player: StreamPlayer, offset: Sequence[float]):
        self._stream = recording.stream
        self._clip = clip
        self._player = player
        self._offset = np.asarray(offset, float)
        self._start_s: float | None = None  # the score's start, once the player has one
        self._logged: int | None = None  # the frame last drawn

    def frame_at(self, now_s: float) -> int:
        """The clip's frame shown at `now_s`: the first before the score, the last after it."""
        if self._start_s is None:
            return 0
        f = round((now_s - self._start_s) / self._clip.frame_s)
        return int(min(max(f, 0), self._clip.frames - 1))

    def step(self, now_s: float) -> None:
        score = self._player.score
        if self._start_s is None and score is not None:
            self._start_s = score.start_s
        f = self.frame_at(now_s)
        if f == self._logged:
            return
        self._logged = f
        pts = self._clip.positions[f] + self._offset
        strips = [[pts[p], pts[k]] for k, p in enumerate(self._clip.parents) if p >= 0]
        self._stream.set_time(TIMELINE, duration=now_s)
        self._stream.log(f"{ENTITY}/skeleton", rr.LineStrips3D(strips, colors=[COLOUR]))
        self._stream.log(f"{ENTITY}/joints", rr.Points3D(pts, radii=0.02, colors=[COLOUR]))
