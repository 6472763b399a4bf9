"""The Ray pool: a campaign's worlds as Ray tasks (one CPU each) on a local or a running Ray cluster.

`RayPool(address)` joins a cluster (`"auto"` or an address) or starts a local instance (None).
Each task runs one world process on whichever machine Ray picks, in a scratch directory there,
and sends back its result.json, its stderr and, when the world failed or recordings are kept,
its recording; the pool writes them into the job's directory on this machine, so a campaign's
OUT looks the same whichever pool ran it. Like the local pool it yields (job, WorldRun) as
worlds end and stops every running world when closed. Every machine needs this project installed
at the same path (the mission files are read there). It runs and ships; it does not judge.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from executive.campaign_world import STOP_GRACE_S, WorldJob, WorldRun, run_world_process
from lowlevel.errors import UserError

_WAIT_S = 1.0
_SHIPPED = ("result.json", "stderr.txt")
RECORDING = "recording.rrd"
INSTALL_HINT = "pip install 'hubo-drc[cluster]'"


def _world_task(job_json: str, keep_recordings: bool) -> dict[str, Any]:
    """On a Ray worker: one world process in a scratch directory, and the files to send back."""
    from executive.judge import judge

    job = WorldJob.model_validate_json(job_json)
    with tempfile.TemporaryDirectory(prefix=f"hubo-campaign-{job.id}-") as scratch:
        run = run_world_process(job.model_copy(update={"out_dir": scratch}))
        names = list(_SHIPPED)
        if keep_recordings or run.result is None or not judge(run.result).ok:
            names.append(RECORDING)
        files = {n: (Path(scratch) / n).read_bytes() for n in names if (Path(scratch) / n).exists()}
    return {"run": dataclasses.asdict(run), "files": files}


class RayPool:
    def __init__(self, address: str | None, slots: int | None, keep_recordings: bool):
        try:
            import ray
        except ImportError:
            raise UserError(f"--ray needs Ray, which is not installed: {INSTALL_HINT}") from None
        self._ray, self._keep = ray, keep_recordings
        env = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
        try:
            if address is None:
                self._start_local(slots, env)
            else:
                ray.init(
                    address=address, log_to_driver=False, logging_level=logging.WARNING, runtime_env={"env_vars": env}
                )
        except (ConnectionError, ValueError) as err:
            raise UserError(
                f"--ray {address}: no Ray cluster reached ({err}); start one with `ray start --head` "
                f"or run `--ray` alone for a local one"
            ) from None
        self._started = address is None
        cpus = int(ray.cluster_resources().get("CPU", 1))
        # No more tasks in flight than CPUs: the ones in flight are the worlds running now.
        self.slots = min(slots, cpus) if slots else cpus
        where = "a local Ray instance" if address is None else f"the Ray cluster at {address}"
        self.description = f"{where}, {cpus} CPUs, {self.slots} worlds at a time"
        self._task = ray.remote(num_cpus=1, max_retries=0)(_world_task)

    def _start_local(self, slots: int | None, env: dict[str, str]) -> None:
        """A local Ray instance; tried twice, as its raylet has only 30 s to register on a loaded machine."""
        for attempt in (1, 2):
            try:
                self._ray.init(
                    num_cpus=slots,
                    include_dashboard=False,
                    log_to_driver=False,
                    logging_level=logging.WARNING,
                    runtime_env={"env_vars": env},
                )
                return
            except Exception as err:  # Ray raises a bare Exception when its node times out starting
                self._ray.shutdown()
                if attempt == 2 or "timed out during startup" not in str(err):
                    raise

    def run(self, jobs: list[WorldJob], on_start: Callable[[WorldJob], None]) -> Iterator[tuple[WorldJob, WorldRun]]:
        ray = self._ray
        waiting, in_flight = list(jobs), {}
        try:
            while waiting or in_flight:
                while waiting and len(in_flight) < self.slots:
                    job = waiting.pop(0)
                    in_flight[self._task.remote(job.model_dump_json(), self._keep)] = job
                    on_start(job)
                done, _ = ray.wait(list(in_flight), num_returns=1, timeout=_WAIT_S)
                for ref in done:
                    job = in_flight.pop(ref)
                    yield job, self._unpack(job, ref)
        finally:
            for ref in in_flight:
                ray.cancel(ref)  # a KeyboardInterrupt in the task, which ends its world process
            if in_flight:
                ray.wait(list(in_flight), num_returns=len(in_flight), timeout=STOP_GRACE_S + 5.0)
            if self._started:
                ray.shutdown()

    def _unpack(self, job: WorldJob, ref: Any) -> WorldRun:
        """The task's run, its files written into the job's directory here."""
        try:
            payload = self._ray.get(ref)
        except self._ray.exceptions.RayError as err:  # the task or its worker died: judged as a crash
            return WorldRun(None, str(err)[-4000:], None, "unknown (Ray worker lost)", 0.0)
        out = Path(job.out_dir)
        out.mkdir(parents=True, exist_ok=True)
        for name, data in payload["files"].items():
            (out / name).write_bytes(data)
        return WorldRun(**payload["run"])
