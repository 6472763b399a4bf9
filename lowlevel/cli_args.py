"""Argument types and options the `hubo-drc` commands share: channel prefix, durations, numbers, files.

Each type turns a command-line word into a checked value or raises `argparse.ArgumentTypeError`
saying what was expected, so a mistake ends as one line and exit code 2 before anything starts;
`channel_errors` does the same for a channel that cannot be created or opened at start-up. It
checks arguments only: it opens no channel and starts nothing.
"""

from __future__ import annotations

import argparse
import errno
import math
import os
import re
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel import DEFAULT_PREFIX
from lowlevel.config_files import file_kind
from lowlevel.errors import UserError

#: A world's seed is a 32-bit unsigned number (the world file's range, and what numpy seeds from).
SEED_MAX = 2**32 - 1
#: The robot's MJCF: the daemon reads its joint limits from it, the supervisor its model.
DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "sim_worlds" / "robots" / "hubo2plus.xml"

# A prefix becomes part of file names (with the channel name and a temporary suffix), so it keeps
# to the characters of a channel name and leaves room under the file system's 255-byte names.
PREFIX_MAX = 128
_PREFIX_RE = re.compile(r"[A-Za-z0-9_.\-]*")


def channel_prefix(text: str) -> str:
    """A channel file prefix: letters, digits, '-', '_' and '.', not starting with '.'."""
    if len(text) > PREFIX_MAX:
        raise argparse.ArgumentTypeError(f"prefix is {len(text)} characters long; at most {PREFIX_MAX} are allowed")
    if not _PREFIX_RE.fullmatch(text) or text.startswith("."):
        raise argparse.ArgumentTypeError(
            f"prefix {text!r}: use only A-Z a-z 0-9 - _ . (no path characters), not starting with '.'"
        )
    return text


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def positive_seconds(text: str) -> float:
    """A finite duration in seconds, > 0."""
    value = _number(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a duration in seconds > 0, got {text!r}")
    return value


def non_negative_seconds(text: str) -> float:
    """A finite duration in seconds, >= 0."""
    value = _number(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a duration in seconds >= 0, got {text!r}")
    return value


def integer(minimum: int, maximum: int) -> Callable[[str], int]:
    """An argument type for a whole number in [minimum, maximum]."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
        if not minimum <= value <= maximum:
            raise argparse.ArgumentTypeError(f"expected a whole number in [{minimum}, {maximum}], got {text}")
        return value

    parse.__name__ = "integer"
    return parse


def existing_file(text: str) -> Path:
    """A file that exists and can be read (not a directory)."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    kind = file_kind(path.stat().st_mode)
    if kind is not None:
        raise argparse.ArgumentTypeError(f"{text}: is {kind}, not a regular file")
    if not os.access(path, os.R_OK):
        raise argparse.ArgumentTypeError(f"{text}: not readable")
    return path


def existing_directory(text: str) -> Path:
    """A directory that exists."""
    path = Path(text)
    if not path.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such directory")
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: not a directory")
    return path


def _writable_directory(directory: Path, text: str) -> None:
    if not directory.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {directory} is not a directory")
    if not os.access(directory, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"{text}: cannot create it: {directory} is not writable")


def output_file(text: str) -> Path:
    """A file to write in an existing directory, not a directory itself."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a directory, expected a file name")
    if path.exists():
        if not os.access(path, os.W_OK):
            raise argparse.ArgumentTypeError(f"{text}: not writable")
    else:
        parent = path.absolute().parent
        if not parent.exists():
            raise argparse.ArgumentTypeError(f"{text}: no such directory {parent}")
        _writable_directory(parent, text)
    return path


def output_directory(text: str) -> Path:
    """A directory to write into (created if missing), not a file."""
    path = Path(text)
    if path.exists():
        if not path.is_dir():
            raise argparse.ArgumentTypeError(f"{text}: exists and is not a directory")
        if not os.access(path, os.W_OK | os.X_OK):
            raise argparse.ArgumentTypeError(f"{text}: not writable")
    else:  # created with its parents: the nearest existing ancestor must take new entries
        ancestor = path.absolute().parent
        while not ancestor.exists():
            ancestor = ancestor.parent
        _writable_directory(ancestor, text)
    return path


def add_prefix_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--prefix", type=channel_prefix, default=DEFAULT_PREFIX, help=f"channel file prefix (default {DEFAULT_PREFIX})"
    )


def add_duration_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=positive_seconds, metavar="S", help="stop after S seconds of wall time")


def add_model_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--model",
        type=existing_file,
        default=DEFAULT_MODEL,
        help="robot MJCF (default: the Hubo2+ model shipped in sim_worlds/robots)",
    )


def add_rt_priority_argument(p: argparse.ArgumentParser, default: int) -> None:
    p.add_argument(
        "--rt-priority",
        type=integer(0, 99),
        default=default,
        metavar="N",
        help=f"run the control loop as SCHED_FIFO at priority N, 1-99 (0: an ordinary task; default {default}); "
        "where the kernel refuses, the loop runs unprotected and its figures say why",
    )


def add_stats_argument(p: argparse.ArgumentParser) -> None:
    p.add_argument("--stats", type=output_file, help="also write the figures as JSON to this file")


@contextmanager
def channel_errors(what: str | None = None) -> Iterator[None]:
    """A channel that cannot be created, opened or removed becomes a UserError naming it (exit 2).

    Also a channel too large for its directory (ValueError) and one whose file cannot be mapped
    or written (OSError); `what` names the command or process, when given.
    """
    lead = f"{what}: " if what else ""
    try:
        yield
    except ChannelError as err:
        hint = "; see `hubo-drc ach ls`" if err.status in (AchStatus.ENOENT, AchStatus.CORRUPT) else ""
        raise UserError(f"{lead}{err}{hint}") from None
    except OSError as err:
        raise UserError(f"{lead}{os_error_text(err)}") from None
    except ValueError as err:
        raise UserError(f"{lead}{err}") from None


def os_error_text(err: OSError) -> str:
    """One line for an OSError: the file, the reason, the errno name."""
    name = errno.errorcode.get(err.errno or 0, "OSError")
    where = f"{err.filename}: " if err.filename else ""
    return f"{where}{err.strerror or err} ({name})"
