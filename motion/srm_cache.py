"""The on-disk cache of sparse reachable maps: where it lives, the key a map is filed under, reading and writing.

A map is filed under a key that hashes everything its samples depend on, so no change can load a
map built before it: the MJCF file's contents; the chain, the frame, the static posture and the
configuration it makes; the collision inflation, the seed and the sample count; the source of the
code that decides which draws are kept and where they land (the modules of the self-collision
guard's class and of the robot model's, and the builder function); and the Pinocchio and coal
versions. Code is keyed by its source text, not by a version constant, because a constant is
only as fresh as the last person who remembered to bump it: any edit to the guard is a new key.
Files are written to a temporary name and renamed, so a reader never sees half a map; an
unreadable file is reported as absent, never trusted. What it must not do: build maps or judge
samples (that is `motion.srm`'s); it files and fetches arrays.
"""

from __future__ import annotations

import hashlib
import inspect
import json
import os
import sys
import tempfile
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from supervisor.robot_model import RobotModel

CACHE_ENV = "HUBO_DRC_SRM_CACHE"
DEFAULT_CACHE_DIR = Path("~/.cache/hubo-drc/srm")
_FORMAT = 1  # bumped when the stored layout changes, so old cache files stop matching


@dataclass(frozen=True)
class CachedSamples:
    """The arrays of one filed map: positions (n, 3), orientations (n, 4 xyzw), joint values (n, k)."""

    positions: np.ndarray
    quaternions: np.ndarray
    joint_values: np.ndarray


def cache_dir(override: str | Path | None = None) -> Path:
    """The SRM cache directory: the argument, else $HUBO_DRC_SRM_CACHE, else ~/.cache/hubo-drc/srm."""
    chosen = override if override is not None else os.environ.get(CACHE_ENV) or DEFAULT_CACHE_DIR
    return Path(chosen).expanduser()


def code_sources(code: Sequence[type | Callable[..., object]]) -> list[str]:
    """The source texts a map's samples depend on: for a class, every module of its MRO (a guard's
    verdicts come from its module's helpers as much as from its methods); for a function, itself."""
    seen: set[str] = set()
    texts = []
    for obj in code:
        if not isinstance(obj, type):
            texts.append(inspect.getsource(obj))
            continue
        for cls in obj.__mro__:
            if cls.__module__ != "builtins" and cls.__module__ not in seen:
                seen.add(cls.__module__)
                texts.append(inspect.getsource(sys.modules[cls.__module__]))
    return texts


def cache_key(
    robot: RobotModel,
    joint_names: Sequence[str],
    frame: str,
    static: Mapping[str, float],
    inflation_scale: float,
    seed: int,
    samples: int,
    *,
    static_q: np.ndarray,
    code: Sequence[type | Callable[..., object]],
) -> str:
    """The hex digest a map with these inputs is filed under; `code` holds the classes and functions
    whose source decides the samples (see `code_sources`)."""
    h = hashlib.sha256()
    h.update(f"srm-format-{_FORMAT}\n".encode())
    h.update(Path(robot.mjcf_path).read_bytes())
    h.update(
        json.dumps(
            {
                "joints": list(joint_names),
                "frame": frame,
                "seed": seed,
                "samples": samples,
                "static": sorted((k, round(float(v), 12)) for k, v in static.items()),
                "inflation": round(inflation_scale, 12),
                "pinocchio": pin.__version__,
                "coal": coal.__version__,
            }
        ).encode()
    )
    h.update(np.ascontiguousarray(static_q, dtype=np.float64).tobytes())
    for text in code_sources(code):
        h.update(hashlib.sha256(text.encode()).digest())
    return h.hexdigest()


def load_cached(path: Path, key: str) -> CachedSamples | None:
    """The arrays filed at `path` under `key`; None when the file is missing, unreadable or another key's."""
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) == key:
                return CachedSamples(z["positions"], z["quaternions"], z["joint_values"])
    except (OSError, ValueError, KeyError, zipfile.BadZipFile):
        pass  # an unreadable cache file is rebuilt and replaced, never trusted
    return None


def write_atomically(path: Path, key: str, samples: CachedSamples) -> None:
    """Write to a temporary file and rename it: a reader never sees half a map."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".npz.tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(
                f,
                key=np.array(key),
                positions=samples.positions,
                quaternions=samples.quaternions,
                joint_values=samples.joint_values,
            )
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
