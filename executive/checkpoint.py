"""The executive's checkpoint: what a restarted executive needs to resume a mission, written crash-safely.

A `Checkpoint` holds the tree's state (every node's status, time spent running and ticks, and the
history of transitions), the blackboard, the mission time spent, the valve angle the robot
measured turning so far (over every run of the mission), the robot's odometry stance and, in
lock-step only, a snapshot of the simulation (a lock-step run's world dies with its process).
`write_checkpoint` replaces the file atomically (a temp file in the same directory, fsync,
`os.replace`, fsync of the directory), so a process killed at any instant leaves the last
complete checkpoint or the one before, never a torn file. A durable write costs about 13 ms on a
shared VM's disk, too long for a 200 Hz loop: `CheckpointWriter` does it on its own thread, the
newest checkpoint replacing one not yet written. `load_checkpoint` reads one back; a
missing, corrupt or foreign file is a `UserError` naming it. It stores and loads; it must not
decide what to resume (that is `executive.resume`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import threading
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from lowlevel.errors import UserError

CHECKPOINT_FILE = "checkpoint.json"
CHECKPOINT_FORMAT = "hubo-drc checkpoint"
CHECKPOINT_VERSION = 1


class NodeState(BaseModel):
    """One node of the tree as the checkpoint saw it (py_trees' status name)."""

    model_config = ConfigDict(extra="forbid")
    kind: str
    parent: str | None
    status: Literal["INVALID", "RUNNING", "SUCCESS", "FAILURE"]
    running_s: float = Field(ge=0.0)
    ticks: int = Field(ge=0)


class SimSnapshot(BaseModel):
    """A lock-step run's simulation: MuJoCo's integration state (`mj_getState`, mjSTATE_INTEGRATION)
    and the valve's angle when the mission began (the judge's ground truth, never the robot's)."""

    model_config = ConfigDict(extra="forbid")
    state: list[float]
    valve_angle0_deg: float | None


class TurnRest(BaseModel):
    """turn_valve's last reading at rest: the mission's turn then, and perception's spoke angle."""

    model_config = ConfigDict(extra="forbid")
    turned_deg: float  # the turn of the mission (over every run) at that reading
    spoke_rad: float  # perception's spoke angle then (modulo the pitch)
    pitch_rad: float = Field(gt=0.0)  # the spoke pitch: 2 pi / spokes


class Checkpoint(BaseModel):
    model_config = ConfigDict(extra="forbid")
    format: Literal["hubo-drc checkpoint"] = CHECKPOINT_FORMAT
    version: Literal[1] = CHECKPOINT_VERSION
    mission: str  # the mission's name
    mission_file: str
    mission_digest: str  # sha256 of the mission file's text: a changed mission is not resumed
    world: dict[str, Any]  # the world file's content, as the run used it
    world_source: str
    spent_s: float = Field(ge=0.0)  # mission time spent, over every run
    starts: int = Field(ge=1)  # how many times the executive has started on this mission
    done: bool = False  # the tree ended (success, failure or a safe stop): nothing to resume
    nodes: dict[str, NodeState]
    history: list[dict[str, Any]]
    blackboard: dict[str, Any]  # encoded with `encode`
    turned_deg: float  # the valve turn the robot measured (turn_valve's reading), over every run
    turn_rest: TurnRest | None = None  # the last reading at rest of it
    odometry: tuple[float, float, float] | None  # the stance (x m, y m, yaw rad) in the odometry frame
    simulation: SimSnapshot | None = None


def file_digest(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_checkpoint(path: Path, checkpoint: Checkpoint) -> None:
    """Replace `path` with `checkpoint`, atomically and durably."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    data = checkpoint.model_dump_json().encode()
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    directory = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(directory)
    finally:
        os.close(directory)


class CheckpointWriter:
    """Writes checkpoints to one file on a thread of its own: `submit` never waits on the disk."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self._pending: Checkpoint | None = None
        self._error: BaseException | None = None
        self._closed = False
        self._cv = threading.Condition()
        self.written = 0
        self._thread = threading.Thread(target=self._run, name="checkpoint-writer", daemon=True)
        self._thread.start()

    def submit(self, checkpoint: Checkpoint) -> None:
        """Write `checkpoint` soon (a failed earlier write raises here: OSError naming the file)."""
        with self._cv:
            if self._error is not None:
                raise OSError(f"{self.path}: writing the checkpoint failed: {self._error}") from self._error
            self._pending = checkpoint
            self._cv.notify()

    def close(self) -> None:
        """Write what is pending and stop the thread."""
        with self._cv:
            self._closed = True
            self._cv.notify()
        self._thread.join()
        if self._error is not None:
            raise OSError(f"{self.path}: writing the checkpoint failed: {self._error}") from self._error

    def _run(self) -> None:
        while True:
            with self._cv:
                while self._pending is None and not self._closed:
                    self._cv.wait()
                checkpoint, self._pending = self._pending, None
                if checkpoint is None:
                    return
            try:
                write_checkpoint(self.path, checkpoint)
                self.written += 1
            except OSError as err:
                with self._cv:
                    self._error = err
                return


def load_checkpoint(path: Path) -> Checkpoint:
    """The checkpoint in `path` (a file, or a run directory holding checkpoint.json)."""
    path = Path(path)
    if path.is_dir():
        path = path / CHECKPOINT_FILE
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise UserError(f"{path}: no checkpoint there (a run writes OUT/{CHECKPOINT_FILE} as it ticks)") from None
    except (OSError, UnicodeDecodeError) as err:
        raise UserError(f"{path}: cannot read the checkpoint: {err}") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as err:
        raise UserError(f"{path}: not a checkpoint: corrupt JSON at line {err.lineno}, column {err.colno}") from None
    if not isinstance(data, dict) or data.get("format") != CHECKPOINT_FORMAT:
        raise UserError(f"{path}: not a hubo-drc checkpoint (no `format: {CHECKPOINT_FORMAT}`)")
    if data.get("version") != CHECKPOINT_VERSION:
        raise UserError(
            f"{path}: checkpoint version {data.get('version')!r}; this hubo-drc reads version {CHECKPOINT_VERSION}"
        )
    try:
        return Checkpoint.model_validate(data)
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise UserError(f"{path}: corrupt checkpoint: {where}: {first['msg']}") from None


def _blackboard_types() -> dict[str, type]:
    """The structured values the skills put on the blackboard, by name: only these are rebuilt."""
    from motion.footsteps import Stance
    from perception.tracker import ValveEstimate

    return {"ValveEstimate": ValveEstimate, "Stance": Stance}


def encode(value: Any) -> Any:
    """A blackboard value as JSON: numbers, text, lists, mappings, arrays and the skills' dataclasses."""
    if isinstance(value, np.ndarray):
        return {"__array__": value.tolist(), "dtype": str(value.dtype)}
    if isinstance(value, np.generic):
        return value.item()
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        name = type(value).__name__
        if name not in _blackboard_types():
            raise TypeError(f"blackboard value of type {name} cannot be checkpointed")
        return {"__dataclass__": name, **{f.name: encode(getattr(value, f.name)) for f in dataclasses.fields(value)}}
    if isinstance(value, dict):
        return {str(k): encode(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [encode(v) for v in value]
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise TypeError(f"blackboard value of type {type(value).__name__} cannot be checkpointed")


def decode(value: Any) -> Any:
    """The inverse of `encode`."""
    if isinstance(value, list):
        return [decode(v) for v in value]
    if not isinstance(value, dict):
        return value
    if "__array__" in value:
        return np.asarray(value["__array__"], dtype=value["dtype"])
    if "__dataclass__" in value:
        fields = {k: decode(v) for k, v in value.items() if k != "__dataclass__"}
        cls = _blackboard_types().get(value["__dataclass__"])
        if cls is None:
            raise ValueError(f"unknown blackboard type {value['__dataclass__']!r}")
        return cls(**fields)
    return {k: decode(v) for k, v in value.items()}
