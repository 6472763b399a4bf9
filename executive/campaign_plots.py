"""A campaign's plots as PNG (matplotlib, off-screen): OK and failed worlds against what varies between
worlds (valve type, distance, height, face yaw, lighting), and the distribution of each skill's time.

It draws from the judged entries only, with matplotlib's object API (no pyplot state), and
returns the files it wrote; it judges and computes nothing the report does not show.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from executive.campaign_store import WorldEntry

OK_COLOUR, FAILED_COLOUR = "#2a9d3a", "#c8312b"
#: Numeric features of a world, with their axis labels, in the order the report shows them.
FEATURES = (
    ("distance_m", "valve distance from the start (m)"),
    ("height_m", "valve height (m)"),
    ("face_yaw_deg", "valve face yaw off facing the robot (deg)"),
    ("lighting", "lighting scale"),
)


def write_plots(directory: Path, worlds: list[WorldEntry]) -> list[Path]:
    directory.mkdir(parents=True, exist_ok=True)
    written = [_valve_types(directory / "worlds_by_valve_type.png", worlds)]
    for key, label in FEATURES:
        if any(key in w.features for w in worlds):
            written.append(_strip(directory / f"worlds_by_{key}.png", worlds, key, label))
    if any(w.attempts for w in worlds):
        written.append(_skill_times(directory / "skill_times.png", worlds))
    return written


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path


def _valve_types(path: Path, worlds: list[WorldEntry]) -> Path:
    types = sorted({w.valve or "none" for w in worlds}) or ["none"]
    ok = [sum(1 for w in worlds if (w.valve or "none") == t and w.ok) for t in types]
    failed = [sum(1 for w in worlds if (w.valve or "none") == t and not w.ok) for t in types]
    fig = Figure(figsize=(5, 3.5))
    ax = fig.add_subplot()
    x = np.arange(len(types))
    ax.bar(x - 0.2, ok, 0.4, color=OK_COLOUR, label="OK")
    ax.bar(x + 0.2, failed, 0.4, color=FAILED_COLOUR, label="failed")
    ax.set_xticks(x, types)
    ax.set_ylabel("worlds")
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_title("OK and failed worlds by valve type")
    ax.legend()
    return _save(fig, path)


def _strip(path: Path, worlds: list[WorldEntry], key: str, label: str) -> Path:
    fig = Figure(figsize=(6, 2.8))
    ax = fig.add_subplot()
    for row, (name, colour, want) in enumerate((("failed", FAILED_COLOUR, False), ("OK", OK_COLOUR, True))):
        xs = [w.features[key] for w in worlds if w.ok is want and key in w.features]
        # Spread equal rows a little so worlds at one value stay visible one by one.
        ys = row + np.linspace(-0.15, 0.15, len(xs)) if len(xs) > 1 else np.full(len(xs), float(row))
        ax.scatter(xs, ys, color=colour, label=f"{name} ({len(xs)})", s=28)
    ax.set_yticks([0, 1], ["failed", "OK"])
    ax.set_ylim(-0.6, 1.6)
    ax.set_xlabel(label)
    ax.set_title(f"OK and failed worlds by {label.split(' (')[0]}")
    return _save(fig, path)


def _skill_times(path: Path, worlds: list[WorldEntry]) -> Path:
    kinds = list(dict.fromkeys(a.kind for w in worlds for a in w.attempts))
    fig = Figure(figsize=(max(5, 1.2 * len(kinds)), 3.8))
    ax = fig.add_subplot()
    times = [[a.duration_s for w in worlds for a in w.attempts if a.kind == k] for k in kinds]
    ax.boxplot(times, tick_labels=kinds)
    for i, kind in enumerate(kinds, start=1):
        for w in worlds:
            for a in w.attempts:
                if a.kind == kind:
                    ax.scatter(
                        [i],
                        [a.duration_s],
                        s=14,
                        zorder=3,
                        color=OK_COLOUR if a.outcome == "success" else FAILED_COLOUR,
                    )
    ax.set_ylabel("simulated time of an attempt (s)")
    ax.set_title("Each skill's time (green: succeeded, red: failed)")
    return _save(fig, path)
