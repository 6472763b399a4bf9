"""The on-disk cache of sparse reachable maps: where it lives, the key a map is filed under, reading and writing.

A map is filed under a key that hashes what its samples depend on: the MJCF file's contents, the
chain, the frame, the static posture, the collision inflation, the seed and the sample count, so
a changed model can never load a stale map. Files are written to a temporary name and renamed, so
a reader never sees half a map; an unreadable file is reported as absent, never trusted. What it
must not do: build maps or judge samples (that is `motion.srm`'s); it files and fetches arrays.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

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


def cache_key(
    robot: RobotModel,
    joint_names: Sequence[str],
    frame: str,
    static: Mapping[str, float],
    inflation_scale: float,
    seed: int,
    samples: int,
) -> str:
    """The hex digest a map with these inputs is filed under."""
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
            }
        ).encode()
    )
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
