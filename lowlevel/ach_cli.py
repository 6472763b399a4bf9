"""`hubo-drc ach`: list, create, remove, inspect and watch shared-memory channels (like achtool/achcat).

Command-line glue over `lowlevel.channel` and `lowlevel.messages`: user mistakes become
`UserError`; it must hold no channel logic of its own and never import the simulator.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

import numpy as np

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel import DEFAULT_DIRECTORY, DEFAULT_FRAME_COUNT, DEFAULT_FRAME_SIZE, Channel, ShmNamespace
from lowlevel.cli_args import (
    add_prefix_argument,
    channel_errors,
    existing_directory,
    integer,
    non_negative_seconds,
    os_error_text,
)
from lowlevel.errors import UserError
from lowlevel.joints import SLOT_NAMES
from lowlevel.messages import (
    ALL_JOINTS,
    HUBO_BOARD_CMD,
    HUBO_REF,
    HUBO_STATE,
    MESSAGE_DTYPES,
    BoardCommand,
    JointStatus,
    RefMode,
    from_bytes,
)

_IMU_NAMES = ("left-foot", "right-foot", "body")
_FT_NAMES = ("right-hand", "left-hand", "right-foot", "left-foot")
_BUS_NAMES = ("lower", "upper")
_HEX_WIDTH = 16
# Each of frames and size stays below 2**30 so the file's geometry fits the header's 64-bit words;
# what the channel directory has room for is checked when the channel is created.
_GEOMETRY_MAX = 2**30


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add `ach` and its actions to the `hubo-drc` command line."""
    ach = subparsers.add_parser(
        "ach",
        help="inspect and manage shared-memory channels",
        description="Inspect and manage the Ach-style shared-memory channels of a real-time run.",
    )
    actions = ach.add_subparsers(dest="ach_action", metavar="ACTION", required=True)

    where = argparse.ArgumentParser(add_help=False)
    add_prefix_argument(where)
    where.add_argument(
        "--dir",
        dest="directory",
        type=existing_directory,
        default=DEFAULT_DIRECTORY,
        help=f"directory of the channel files (default {DEFAULT_DIRECTORY})",
    )

    ls = actions.add_parser("ls", parents=[where], help="list channels")
    ls.set_defaults(handler=_ls)

    cat = actions.add_parser(
        "cat",
        parents=[where],
        help="print frames as they arrive",
        description="Print the newest frame, then every new frame as it arrives. "
        f"{', '.join(MESSAGE_DTYPES)} are decoded; other channels "
        "are shown in hex.",
    )
    cat.add_argument("name", help="channel name")
    cat.add_argument(
        "--last", action="store_true", help="print only the newest frame at each wake-up, skipping older ones"
    )
    cat.add_argument("--count", type=integer(1, 2**63 - 1), metavar="N", help="stop after N frames")
    cat.add_argument(
        "--timeout",
        type=non_negative_seconds,
        metavar="SECONDS",
        help="give up (exit 1) when no new frame arrives for this long",
    )
    cat.add_argument("--hex", action="store_true", help="show known layouts in hex too")
    cat.set_defaults(handler=_cat)

    info = actions.add_parser("info", parents=[where], help="show a channel's geometry and state")
    info.add_argument("name", help="channel name")
    info.set_defaults(handler=_info)

    rm = actions.add_parser("rm", parents=[where], help="remove a channel")
    rm.add_argument("name", help="channel name")
    rm.set_defaults(handler=_rm)

    mk = actions.add_parser("mk", parents=[where], help="create a channel")
    mk.add_argument("name", help="channel name")
    mk.add_argument(
        "--frames",
        type=integer(1, _GEOMETRY_MAX),
        default=DEFAULT_FRAME_COUNT,
        metavar="N",
        help=f"frames in the ring (default {DEFAULT_FRAME_COUNT})",
    )
    mk.add_argument(
        "--size",
        type=integer(1, _GEOMETRY_MAX),
        metavar="BYTES",
        help=f"nominal frame size (default: the message size for {', '.join(MESSAGE_DTYPES)}, "
        f"else {DEFAULT_FRAME_SIZE})",
    )
    mk.add_argument("--mode", default="0600", metavar="OCTAL", help="permission bits (default 0600)")
    mk.set_defaults(handler=_mk)


def _namespace(args: argparse.Namespace) -> ShmNamespace:
    return ShmNamespace(prefix=args.prefix, directory=str(args.directory))


def _open(ns: ShmNamespace, name: str) -> Channel:
    """The channel, or a UserError naming what is wrong with it."""
    with channel_errors():
        return ns.open(name)


def _ls(args: argparse.Namespace) -> int:
    ns = _namespace(args)
    with channel_errors():
        names = ns.list()
    if not names:
        print(f"no channels in {ns.directory} with prefix {ns.prefix!r}", file=sys.stderr)
        return 0
    rows = [("NAME", "FRAMES", "FRAME_SIZE", "LAST_SEQ", "MODE", "PROBLEM")]
    for name in names:
        try:
            with ns.open(name) as channel:
                i = channel.info()
            rows.append((name, str(i.frame_count), str(i.frame_size), str(i.last_seq), f"{i.mode:04o}", ""))
        except ChannelError as err:
            rows.append((name, "-", "-", "-", "-", str(err)))
        except OSError as err:
            rows.append((name, "-", "-", "-", "-", os_error_text(err)))
    widths = [max(len(row[c]) for row in rows) for c in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(width) for cell, width in zip(row, widths, strict=True)).rstrip())
    return 0


def _info(args: argparse.Namespace) -> int:
    with _open(_namespace(args), args.name) as channel:
        i = channel.info()
    dtype = MESSAGE_DTYPES.get(i.name)
    layout = f"{i.name} message, {dtype.itemsize} bytes" if dtype is not None else "unknown (cat shows hex)"
    held = i.last_seq - i.oldest_seq + 1 if i.last_seq else 0
    for key, value in (
        ("name", i.name),
        ("path", i.path),
        ("frames", i.frame_count),
        ("frame size", f"{i.frame_size} B"),
        ("data size", f"{i.data_size} B (largest message)"),
        ("last seq", i.last_seq),
        ("oldest seq", i.oldest_seq),
        ("frames held", held),
        ("mode", f"{i.mode:04o}"),
        ("layout", layout),
    ):
        print(f"{key + ':':<12} {value}")
    return 0


def _rm(args: argparse.Namespace) -> int:
    ns = _namespace(args)
    with channel_errors():
        ns.unlink(args.name)
    return 0


def _mk(args: argparse.Namespace) -> int:
    ns = _namespace(args)
    try:
        mode = int(args.mode, 8)
    except ValueError:
        mode = -1
    if not 0 <= mode <= 0o777:
        raise UserError(f"--mode {args.mode!r}: expected octal permission bits such as 0600 or 0644")
    dtype = MESSAGE_DTYPES.get(args.name)
    size = args.size if args.size is not None else (dtype.itemsize if dtype is not None else DEFAULT_FRAME_SIZE)
    with channel_errors():
        ns.create(args.name, args.frames, size, mode=mode).close()
    return 0


def _cat(args: argparse.Namespace) -> int:
    render = _renderer(args.name, args.hex)
    printed = 0
    with _open(_namespace(args), args.name) as channel:
        result = channel.get(last=True)
        previous = result.seq - 1
        while True:
            if result.status is AchStatus.CORRUPT:
                raise UserError(
                    f"channel {args.name!r}: the channel is corrupt (guard words or index "
                    "overwritten); remove and recreate it"
                )
            if result.data is not None:
                skipped = result.seq - previous - 1
                note = f", {skipped} frame{'s' * (skipped != 1)} not shown" if skipped and printed else ""
                print(f"--- seq {result.seq}, {len(result.data)} bytes{note}")
                print(render(result.data), flush=True)
                printed += 1
                previous = result.seq
                if args.count is not None and printed >= args.count:
                    return 0
            result = channel.get(last=args.last, wait=True, timeout=args.timeout)
            if result.status is AchStatus.TIMEOUT:
                print(f"hubo-drc ach cat: no new frame on {args.name!r} within {args.timeout:g} s", file=sys.stderr)
                return 1


# ---------------------------------------------------------------------- rendering


def _renderer(name: str, force_hex: bool) -> Callable[[bytes], str]:
    dtype = MESSAGE_DTYPES.get(name)
    decode = {HUBO_REF: _render_ref, HUBO_STATE: _render_state, HUBO_BOARD_CMD: _render_board_cmd}.get(name)
    if force_hex or dtype is None or decode is None:
        return _hexdump

    def render(data: bytes) -> str:
        if len(data) != dtype.itemsize:
            return f"(not a {name} message: {len(data)} bytes, the layout has {dtype.itemsize})\n" + _hexdump(data)
        return decode(from_bytes(data, dtype))

    return render


def _hexdump(data: bytes) -> str:
    lines = []
    for start in range(0, len(data), _HEX_WIDTH):
        chunk = data[start : start + _HEX_WIDTH]
        text = "".join(chr(b) if 32 <= b < 127 else "." for b in chunk)
        lines.append(f"{start:08x}  {chunk.hex(' '):<{_HEX_WIDTH * 3 - 1}}  {text}")
    return "\n".join(lines)


def _enum_name(enum_type: type[RefMode] | type[BoardCommand], value: int) -> str:
    try:
        return enum_type(value).name
    except ValueError:
        return f"unknown({value})"


def _status_names(bits: int) -> str:
    names = [flag.name for flag in JointStatus if bits & flag and flag.name]
    unknown = bits & ~sum(JointStatus)
    if unknown:
        names.append(f"0x{unknown:x}")
    return "|".join(names) or "-"


def _render_ref(msg: np.ndarray) -> str:
    lines = [f"seq {int(msg['seq'])}  time {float(msg['time']):.6f} s"]
    for slot, joint in sorted(SLOT_NAMES.items()):
        lines.append(
            f"  {joint:<4} ref {float(msg['ref'][slot]):+.5f} rad  "
            f"mode {_enum_name(RefMode, int(msg['mode'][slot])):<10}  comply {int(msg['comply'][slot])}"
        )
    return "\n".join(lines)


def _render_state(msg: np.ndarray) -> str:
    lines = [f"seq {int(msg['seq'])}  time {float(msg['time']):.6f} s"]
    for label, imu in zip(_IMU_NAMES, msg["imu"], strict=True):
        lines.append(
            f"  imu {label:<10} a [{imu['ax']:+.3f} {imu['ay']:+.3f} {imu['az']:+.3f}] m/s2  "
            f"w [{imu['wx']:+.3f} {imu['wy']:+.3f} {imu['wz']:+.3f}] rad/s"
        )
    for label, ft in zip(_FT_NAMES, msg["ft"], strict=True):
        lines.append(f"  ft  {label:<10} mx {ft['mx']:+.3f}  my {ft['my']:+.3f} N m  fz {ft['fz']:+.2f} N")
    p, loop = msg["power"], msg["loop"]
    lines.append(f"  power {p['voltage']:.2f} V  {p['current']:.2f} A  {p['power']:.1f} W")
    lines.append(
        f"  loop cycles {int(loop['cycles'])}  late {int(loop['late_cycles'])}  "
        f"without fresh ref {int(loop['ref_wait_cycles'])}  max jitter {loop['max_jitter'] * 1e6:.1f} us"
    )
    for label, bus in zip(_BUS_NAMES, msg["bus"], strict=True):
        lines.append(
            f"  bus {label:<5} sent {int(bus['frames_sent'])}  dropped {int(bus['frames_dropped'])}  "
            f"corrupt {int(bus['frames_corrupt'])}  use {bus['utilisation'] * 100:.1f} %"
        )
    lines.append("  joint       ref       pos       vel     cur    duty    heat    tmp  act zer cmp  status")
    for slot, joint in sorted(SLOT_NAMES.items()):
        j = msg["joint"][slot]
        lines.append(
            f"  {joint:<4} {j['ref']:+9.4f} {j['pos']:+9.4f} {j['vel']:+9.4f} {j['cur']:+7.2f} "
            f"{j['duty']:+7.3f} {j['heat']:7.1f} {j['tmp']:6.1f}  {int(j['active']):>3} "
            f"{int(j['zeroed']):>3} {int(j['comply']):>3}  {_status_names(int(j['status']))}"
        )
    return "\n".join(lines)


def _render_board_cmd(msg: np.ndarray) -> str:
    joint = int(msg["joint"])
    target = "all joints" if joint == ALL_JOINTS else SLOT_NAMES.get(joint, f"slot {joint}")
    params = " ".join(f"{float(v):g}" for v in msg["param"])
    return (
        f"seq {int(msg['seq'])}  time {float(msg['time']):.6f} s  "
        f"{_enum_name(BoardCommand, int(msg['command']))} {target}  param [{params}]"
    )
