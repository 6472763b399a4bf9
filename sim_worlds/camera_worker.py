"""The head camera rendered off the physics thread, for the simulated robot on the wall clock.

A software render pair takes tens of ms; in the real-time sim that long a pause of the 1 kHz
physics stops the boards' replies too, so hubo-daemon loses them and the robot falls behind its
clock. `CameraWorker` answers the same requests as `CameraComponent`, but at a request it copies
the simulation state (one `mj_copyData`, some 10 us) and renders that copy on its own thread as an
ordinary (not real-time) task, while the physics goes on; the frame carries the time of the copy,
so it shows the world as it was at its stamp. One render at a time: requests that come while one
is busy are answered by the next. Lock-step runs keep `CameraComponent`, which renders in place
and stays deterministic. It renders and publishes; it must not step the physics or touch its data
beyond the copy.
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np

from lowlevel.camera_frame import Intrinsics
from lowlevel.realtime import leave_realtime
from sim_worlds.camera import CameraComponent, CameraNamespace, HeadCamera, create_camera_channels
from sim_worlds.world_file import Sensors

#: How long the worker may take to make its renderer (an EGL context and the model's textures).
START_TIMEOUT_S = 60.0


class CameraWorker(CameraComponent):
    """A `CameraComponent` whose captures render a copy of the state on a worker thread."""

    def __init__(
        self,
        model: mujoco.MjModel,
        data: mujoco.MjData,
        sensors: Sensors,
        rng: np.random.Generator,
        namespace: CameraNamespace | None = None,
    ):
        self._model, self._data = model, data
        self._copy = mujoco.MjData(model)
        self._stamp = 0.0
        self._job, self._free, self._stopping = threading.Event(), threading.Event(), threading.Event()
        self._free.set()
        self._made = threading.Event()
        self._failure: BaseException | None = None
        self._camera_made: HeadCamera | None = None
        self._thread = threading.Thread(target=self._run, args=(sensors, rng), name="head-camera", daemon=True)
        self._thread.start()
        if not self._made.wait(START_TIMEOUT_S):
            raise RuntimeError(f"the head camera's renderer was not made within {START_TIMEOUT_S:g} s")
        self._raise_failure()
        assert self._camera_made is not None
        channels = create_camera_channels(namespace, self._camera_made.intrinsics) if namespace else (None, None)
        super().__init__(self._camera_made, *channels)

    @property
    def intrinsics(self) -> Intrinsics:
        return self._camera.intrinsics

    def _idle(self) -> bool:
        self._raise_failure()
        return self._free.is_set()

    def _capture(self, now_s: float) -> None:
        mujoco.mj_copyData(self._copy, self._model, self._data)
        self._stamp = now_s
        self._free.clear()
        self._job.set()

    def _run(self, sensors: Sensors, rng: np.random.Generator) -> None:
        leave_realtime()  # rendering must never take the CPU from the physics it copies
        try:
            self._camera_made = HeadCamera(self._model, self._copy, sensors, rng)
        except BaseException as err:  # reported on the physics thread, which owns the process's outcome
            self._failure = err
        self._made.set()
        if self._camera_made is None:
            return
        try:
            while True:
                self._job.wait()
                self._job.clear()
                if self._stopping.is_set():
                    return
                self._publish(self._camera_made.capture(self._stamp))
                self._free.set()
        except BaseException as err:
            self._failure = err
        finally:
            self._camera_made.close()

    def _raise_failure(self) -> None:
        if self._failure is not None:
            raise RuntimeError(f"head camera: {type(self._failure).__name__}: {self._failure}") from self._failure

    def close(self) -> None:
        """Stop the worker after the render in progress, if any."""
        self._stopping.set()
        self._job.set()
        self._thread.join(timeout=START_TIMEOUT_S)
