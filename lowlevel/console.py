"""`hubo-drc console`: hubo-console's commands against a running real-time stack, interactive or one-shot.

Commands: home JOINT | homeAll | ctrl JOINT on|off | ctrlAll on|off | init JOINT | initAll |
reset JOINT | zero JOINT | beep JOINT [S] | goto JOINT RAD | estop | status [JOINT] | help | quit.
Board commands go to `hubo-board-cmd` (the daemon runs each once); `goto` writes `hubo-ref` from the
newest reference; `status` reads `hubo-state`. Unknown commands and joints get a clear error
(exit 2 one-shot; a message and the prompt again interactive). It only sends and reads messages.
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lowlevel.ach_status import AchStatus, ChannelError
from lowlevel.channel import DEFAULT_PREFIX, Channel, ShmNamespace
from lowlevel.cli_args import DEFAULT_MODEL, add_model_argument, add_prefix_argument
from lowlevel.errors import UserError
from lowlevel.joint_limits import JointLimit, read_joint_limits
from lowlevel.joints import HUBO2PLUS_JOINTS, JOINT_SLOTS
from lowlevel.messages import (
    ALL_JOINTS,
    HUBO_BOARD_CMD,
    HUBO_BOARD_CMD_DTYPE,
    HUBO_REF,
    HUBO_REF_DTYPE,
    HUBO_STATE,
    HUBO_STATE_DTYPE,
    REF_FILTER,
    BoardCommand,
    JointStatus,
    from_bytes,
    to_bytes,
)

HELP = __doc__.split("\n\n")[1]
# A board counts its beep in tenths of a second, in one byte.
BEEP_MAX_S = 25.5


class ConsoleError(UserError):
    """A console command the user mistyped."""


@dataclass
class Console:
    ref: Channel
    state: Channel
    board_cmd: Channel
    limits: dict[str, JointLimit]
    _seq: int = 0

    @classmethod
    def connect(cls, prefix: str = DEFAULT_PREFIX, model: str | Path = DEFAULT_MODEL) -> Console:
        """Open the daemon's channels; `model` is the MJCF whose joint ranges `goto` keeps to."""
        limits = read_joint_limits(model)
        ns = ShmNamespace(prefix=prefix)
        try:
            return cls(ns.open(HUBO_REF), ns.open(HUBO_STATE), ns.open(HUBO_BOARD_CMD), limits)
        except ChannelError as err:
            raise UserError(f"console: {err} (is `hubo-drc daemon` running with --prefix {prefix}?)") from None

    def close(self) -> None:
        for ch in (self.ref, self.state, self.board_cmd):
            ch.close()

    # --- commands ----------------------------------------------------------------------------------

    def run(self, line: str) -> str:
        """Execute one command line; returns what to print. Raises ConsoleError on a mistake."""
        try:
            words = shlex.split(line)
        except ValueError as err:
            raise ConsoleError(f"cannot parse {line!r}: {err}") from None
        if not words:
            return ""
        cmd, args = words[0], words[1:]
        handlers = {
            "home": lambda: self._joint_cmd(BoardCommand.HOME, args),
            "homeAll": lambda: self._all_cmd(BoardCommand.HOME_ALL, args),
            "ctrl": lambda: self._ctrl(args),
            "ctrlAll": lambda: self._ctrl_all(args),
            "init": lambda: self._joint_cmd(BoardCommand.INIT, args),
            "initAll": lambda: self._all_cmd(BoardCommand.INIT_ALL, args),
            "reset": lambda: self._joint_cmd(BoardCommand.RESET, args),
            "zero": lambda: self._joint_cmd(BoardCommand.ZERO, args),
            "beep": lambda: self._beep(args),
            "estop": lambda: self._all_cmd(BoardCommand.ESTOP, args),
            "goto": lambda: self._goto(args),
            "status": lambda: self._status(args),
            "help": lambda: HELP,
        }
        if cmd not in handlers:
            raise ConsoleError(f"unknown command {cmd!r}; commands: {', '.join([*handlers, 'quit'])}")
        return handlers[cmd]()

    def _joint(self, args: list[str], usage: str, count: int = 1) -> str:
        if len(args) < count:
            raise ConsoleError(f"usage: {usage}")
        name = args[0]
        if name not in HUBO2PLUS_JOINTS:
            raise ConsoleError(f"unknown joint {name!r}; Hubo2+ joints: {' '.join(HUBO2PLUS_JOINTS)}")
        return name

    def _send(self, command: BoardCommand, joint: str | None, params: tuple[float, ...] = ()) -> str:
        self._seq += 1
        msg = np.zeros((), dtype=HUBO_BOARD_CMD_DTYPE)
        msg["seq"], msg["time"], msg["command"] = self._seq, time.monotonic(), int(command)
        msg["joint"] = JOINT_SLOTS[joint] if joint else ALL_JOINTS
        msg["param"][: len(params)] = params
        status = self.board_cmd.put(to_bytes(msg))
        if status is not AchStatus.OK:
            raise UserError(f"console: could not send {command.name}: {status.name}")
        return f"sent {command.name}" + (f" {joint}" if joint else "")

    def _joint_cmd(self, command: BoardCommand, args: list[str]) -> str:
        joint = self._joint(args, f"{command.name.lower()} JOINT")
        if len(args) > 1:
            raise ConsoleError(f"{command.name.lower()} takes one joint, got {' '.join(args)}")
        return self._send(command, joint)

    def _all_cmd(self, command: BoardCommand, args: list[str]) -> str:
        if args:
            raise ConsoleError(f"{command.name.lower()} takes no arguments, got {' '.join(args)}")
        return self._send(command, None)

    def _on_off(self, word: str, usage: str) -> bool:
        if word not in ("on", "off", "1", "0"):
            raise ConsoleError(f"usage: {usage} (on or off, got {word!r})")
        return word in ("on", "1")

    def _ctrl(self, args: list[str]) -> str:
        joint = self._joint(args, "ctrl JOINT on|off", 2)
        on = self._on_off(args[1], "ctrl JOINT on|off")
        return self._send(BoardCommand.CTRL_ON if on else BoardCommand.CTRL_OFF, joint)

    def _ctrl_all(self, args: list[str]) -> str:
        if len(args) != 1:
            raise ConsoleError("usage: ctrlAll on|off")
        on = self._on_off(args[0], "ctrlAll on|off")
        return self._send(BoardCommand.CTRL_ALL if on else BoardCommand.CTRL_OFF_ALL, None)

    def _beep(self, args: list[str]) -> str:
        joint = self._joint(args, "beep JOINT [SECONDS]")
        seconds = _number(args[1], "beep duration") if len(args) > 1 else 0.5
        if not 0 < seconds <= BEEP_MAX_S:
            raise ConsoleError(f"beep duration must be in (0, {BEEP_MAX_S:g}] s, got {args[1]}")
        return self._send(BoardCommand.BEEP, joint, (seconds,))

    def _goto(self, args: list[str]) -> str:
        joint = self._joint(args, "goto JOINT RAD", 2)
        value = _number(args[1], "goto angle")
        limit = self.limits[joint]
        if not limit.lower <= value <= limit.upper:
            raise ConsoleError(
                f"goto {joint} {args[1]}: outside {joint}'s range "
                f"[{limit.lower:+.4f}, {limit.upper:+.4f}] rad; nothing sent"
            )
        ref = self._newest_ref()
        ref["ref"][JOINT_SLOTS[joint]] = value
        ref["seq"] += 1
        ref["time"] = time.monotonic()
        status = self.ref.put(to_bytes(ref))
        if status is not AchStatus.OK:
            raise UserError(f"console: could not write {HUBO_REF}: {status.name}")
        return f"goto {joint} {value:+.4f} rad"

    def _newest_ref(self) -> np.ndarray:
        got = self.ref.get(last=True, copy=True)
        if got.data is not None:
            return from_bytes(got.data, HUBO_REF_DTYPE).copy()
        state = self._newest_state()
        ref = np.zeros((), dtype=HUBO_REF_DTYPE)
        ref["ref"] = state["joint"]["ref"]  # start from what the daemon holds, not from zero
        ref["mode"][:] = REF_FILTER
        return ref

    def _newest_state(self) -> np.ndarray:
        got = self.state.get(last=True, copy=True)
        if got.data is None:
            raise UserError("console: no hubo-state yet: is hubo-daemon running?")
        return from_bytes(got.data, HUBO_STATE_DTYPE)

    def _status(self, args: list[str]) -> str:
        joints = [self._joint(args, "status [JOINT]")] if args else list(HUBO2PLUS_JOINTS)
        s = self._newest_state()
        lines = [
            f"hubo-state seq {int(s['seq'])} t {float(s['time']):.3f} s  cycles {int(s['loop']['cycles'])} "
            f"late {int(s['loop']['late_cycles'])} ref-wait {int(s['loop']['ref_wait_cycles'])}  "
            f"bus use {100 * float(s['bus']['utilisation'][0]):.1f} % / {100 * float(s['bus']['utilisation'][1]):.1f} %",
            f"{'joint':5s} {'pos rad':>9s} {'ref rad':>9s}  flags",
        ]
        for name in joints:
            j = s["joint"][JOINT_SLOTS[name]]
            flags = JointStatus(int(j["status"]))
            shown = [str(f.name).lower() for f in JointStatus if f in flags]
            lines.append(f"{name:5s} {float(j['pos']):+9.4f} {float(j['ref']):+9.4f}  {' '.join(shown) or '-'}")
        return "\n".join(lines)


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ConsoleError(f"{what} must be a number, got {text!r}") from None
    if not math.isfinite(value):
        raise ConsoleError(f"{what} must be finite, got {text!r}")
    return value


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "console",
        help="hubo-console commands against the running real-time stack",
        description="hubo-console: " + HELP.replace("\n", " "),
    )
    add_prefix_argument(p)
    add_model_argument(p)
    p.add_argument("words", nargs=argparse.REMAINDER, help="one command to run (interactive without)")
    p.set_defaults(handler=console_command)


def console_command(args: argparse.Namespace) -> int:
    console = Console.connect(args.prefix, args.model)
    try:
        if args.words:
            print(console.run(shlex.join(args.words)))
            return 0
        while True:
            try:
                line = input("hubo> ")
            except EOFError:
                return 0
            if line.strip() in ("quit", "exit", "q"):
                return 0
            try:
                out = console.run(line)
            except ConsoleError as err:
                print(f"error: {err}", file=sys.stderr)
                continue
            if out:
                print(out)
    finally:
        console.close()
