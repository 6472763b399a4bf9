"""The Hubo DBC compiled into fixed bit layouts: signal values <-> payload bytes without cantools per frame.

At start-up every message of hubo.dbc (as cantools parses it) becomes a `MessageLayout`: per
signal its shift, mask, sign bit and scaling, so that encoding is a few integer operations and
one `int.to_bytes`, and decoding one `int.from_bytes` and a shift per signal. cantools stays the
reference: tests compare this codec with it byte for byte over every message. Only what the Hubo
DBC uses is compiled (little-endian integer signals, one multiplexer level); anything else fails
when the layout is built, never while a frame is coded. This module checks no signal ranges
(`lowlevel.can_protocol` does, with errors naming the signal) and must not touch a bus or a clock.
"""

from __future__ import annotations

import functools
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from cantools.database.can import Message as DbcMessage
from cantools.database.can import Signal as DbcSignal
from cantools.database.conversion import IdentityConversion, LinearConversion, LinearIntegerConversion


class CodecError(ValueError):
    """Values or bytes the compiled layout cannot code (a missing signal, an unknown multiplexer id)."""


@dataclass(frozen=True, slots=True)
class SignalLayout:
    """Where one signal sits in the payload, read as one little-endian integer, and how it scales."""

    name: str
    shift: int  #: the signal's lowest bit in the payload integer
    mask: int  #: (1 << length) - 1
    sign_bit: int  #: 1 << (length - 1) for a signed signal, 0 otherwise
    scale: int | float
    offset: int | float
    exact: bool  #: the conversion is the identity (cantools codes the raw integer as it is)
    integer_scale: bool  #: an integer scale and offset (cantools' LinearIntegerConversion)
    minimum: float | None
    maximum: float | None
    unit: str
    mux_ids: frozenset[int] | None  #: multiplexer values this signal is sent under; None: always

    def to_raw(self, value: float) -> int:
        """The raw integer cantools encodes for a physical value (the same rounding)."""
        if self.exact:
            return round(value)
        if self.integer_scale:
            quotient, remainder = divmod(value - self.offset, self.scale)
            return round(quotient if remainder == 0 else (value - self.offset) / self.scale)
        return round((value - self.offset) / self.scale)

    def to_value(self, raw: int) -> int | float:
        """The physical value cantools decodes from a raw integer (the same arithmetic)."""
        return raw if self.exact else raw * self.scale + self.offset

    def field(self, payload: int) -> int:
        """This signal's raw integer in a payload read as a little-endian integer."""
        raw = (payload >> self.shift) & self.mask
        return raw - (self.sign_bit << 1) if raw & self.sign_bit else raw


@dataclass(frozen=True)
class MessageLayout:
    """One DBC message compiled: `encode` and `decode` code it exactly as cantools does."""

    frame_id: int
    name: str
    length: int
    signals: tuple[SignalLayout, ...]
    multiplexer: SignalLayout | None

    def active(self, mux: int | None) -> tuple[SignalLayout, ...]:
        """The signals a frame carries under multiplexer value `mux` (all of them without a multiplexer)."""
        if self.multiplexer is None:
            return self.signals
        known = self._mux_ids
        if mux not in known:
            raise CodecError(f"{self.name}: expected multiplexer id {' or '.join(map(str, known))}, but got {mux}")
        return tuple(s for s in self.signals if s.mux_ids is None or mux in s.mux_ids)

    @functools.cached_property
    def _struct(self) -> struct.Struct | None:
        """The layout as a struct format when every signal is a whole, byte-aligned 8/16/32-bit
        integer in ascending order (no multiplexer): then struct packs and unpacks it in C."""
        if self.multiplexer is not None:
            return None
        fmt, at = "<", 0
        for s in self.signals:
            width = s.mask.bit_length()
            if s.shift % 8 or width not in (8, 16, 32) or s.shift < 8 * at:
                return None
            fmt += "x" * (s.shift // 8 - at) + {8: "b", 16: "h", 32: "i"}[width].swapcase() * (not s.sign_bit)
            fmt += {8: "b", 16: "h", 32: "i"}[width] * bool(s.sign_bit)
            at = s.shift // 8 + width // 8
        return struct.Struct(fmt + "x" * (self.length - at))

    @functools.cached_property
    def _fields(self) -> tuple[tuple[int, int, int], ...]:
        return tuple((s.shift, s.mask, s.sign_bit) for s in self.signals)

    @functools.cached_property
    def _mux_ids(self) -> tuple[int, ...]:
        return tuple(sorted({i for s in self.signals if s.mux_ids is not None for i in s.mux_ids}))

    @functools.cached_property
    def _muxed(self) -> dict[int, MessageLayout]:
        return {
            m: MessageLayout(self.frame_id, f"{self.name}[{m}]", self.length, self.active(m), None)
            for m in self._mux_ids
        }

    def muxed(self, mux: int) -> MessageLayout:
        """The layout of the frames sent under multiplexer value `mux`: its signals, the multiplexer
        first, as a plain layout (so `unpack` reads them at once); CodecError for an unknown id."""
        sub = self._muxed.get(mux)
        if sub is None:
            self.active(mux)  # raises, naming the known ids
            raise CodecError(f"{self.name} has no multiplexer")
        return sub

    def pack(self, raws: Sequence[int]) -> bytes:
        """Raw integers of every signal, in DBC order (no multiplexer), each within its field, as
        the payload: the per-cycle path, for values the caller has range-checked."""
        if self._struct is not None:
            return self._struct.pack(*raws)
        payload = 0
        for (shift, mask, _), raw in zip(self._fields, raws, strict=True):
            payload |= (raw & mask) << shift
        return payload.to_bytes(self.length, "little")

    def unpack(self, data: bytes) -> list[int]:
        """The raw integers of every signal, in DBC order, of a full-length payload (no multiplexer)."""
        if self._struct is not None:
            return list(self._struct.unpack(data))
        payload = int.from_bytes(data, "little")
        out = []
        for shift, mask, sign_bit in self._fields:
            raw = (payload >> shift) & mask
            out.append(raw - (sign_bit << 1) if raw & sign_bit else raw)
        return out

    def encode(self, values: Mapping[str, float]) -> bytes:
        """Physical values of every signal the frame carries -> payload (cantools: scaling, no padding)."""
        mux = None
        if self.multiplexer is not None:
            mux_value = values.get(self.multiplexer.name)
            mux = None if mux_value is None else self.multiplexer.to_raw(mux_value)
        payload = 0
        for s in self.active(mux):
            try:
                value = values[s.name]
            except KeyError:
                raise CodecError(f"{self.name}: no value for signal {s.name}") from None
            payload |= (s.to_raw(value) & s.mask) << s.shift
        return payload.to_bytes(self.length, "little")

    def decode(self, data: bytes, allow_truncated: bool = False) -> dict[str, int | float]:
        """Payload -> physical values (cantools: scaling, no choices); a truncated payload drops the
        signals it does not reach, as cantools' allow_truncated does."""
        if len(data) != self.length and not (allow_truncated and len(data) < self.length):
            raise CodecError(f"{self.name}: wrong data size: {len(data)} instead of {self.length} bytes")
        bits = 8 * len(data)
        payload = int.from_bytes(bytes(data).ljust(self.length, b"\xff"), "little")
        out: dict[str, int | float] = {}
        mux = None
        if self.multiplexer is not None:
            m = self.multiplexer
            if m.shift + m.mask.bit_length() > bits:
                return {
                    s.name: s.to_value(s.field(payload)) for s in self.signals if _fits(s, bits) and s.mux_ids is None
                }
            mux = m.field(payload)
        for s in self.active(mux):
            if _fits(s, bits):
                out[s.name] = s.to_value(s.field(payload))
        return out


def _fits(s: SignalLayout, bits: int) -> bool:
    return s.shift + s.mask.bit_length() <= bits


def compile_signal(sig: DbcSignal, where: str) -> SignalLayout:
    if sig.byte_order != "little_endian":
        raise CodecError(f"{where}: {sig.name} is big-endian; the compiled codec takes little-endian signals only")
    if sig.is_float:
        raise CodecError(f"{where}: {sig.name} is a float signal; the compiled codec takes integer signals")
    # A value table (VAL_) only names numbers: signals are coded by number, never by name.
    conv = sig.conversion
    inner = getattr(conv, "_conversion", conv)  # a named signal's numeric conversion
    if not isinstance(inner, (IdentityConversion, LinearIntegerConversion, LinearConversion)):
        raise CodecError(f"{where}: {sig.name} has a {type(inner).__name__}, which the compiled codec does not take")
    exact = isinstance(inner, IdentityConversion)
    if sig.multiplexer_signal is not None and sig.multiplexer_ids is None:
        raise CodecError(f"{where}: {sig.name} is multiplexed without ids")
    return SignalLayout(
        name=sig.name,
        shift=sig.start,
        mask=(1 << sig.length) - 1,
        sign_bit=1 << (sig.length - 1) if sig.is_signed else 0,
        scale=1 if exact else inner.scale,
        offset=0 if exact else inner.offset,
        exact=exact,
        integer_scale=isinstance(inner, LinearIntegerConversion),
        minimum=sig.minimum,
        maximum=sig.maximum,
        unit=sig.unit or "",
        mux_ids=None if sig.multiplexer_ids is None else frozenset(sig.multiplexer_ids),
    )


def compile_message(message: DbcMessage) -> MessageLayout:
    """One DBC message's layout; CodecError if it uses what the compiled codec does not take."""
    where = f"{message.name} (0x{message.frame_id:03X})"
    if message.is_container or message.is_extended_frame:
        raise CodecError(f"{where}: container and 29-bit messages are not Hubo CAN 2.0A frames")
    signals = tuple(compile_signal(s, where) for s in message.signals)
    muxes = [s for s, d in zip(signals, message.signals, strict=True) if d.is_multiplexer]
    if len(muxes) > 1 or any(d.multiplexer_signal not in (None, *(m.name for m in muxes)) for d in message.signals):
        raise CodecError(f"{where}: more than one multiplexer level; the compiled codec takes one")
    if muxes and muxes[0].mux_ids is not None:
        raise CodecError(f"{where}: a multiplexer that is itself multiplexed")
    return MessageLayout(message.frame_id, message.name, message.length, signals, muxes[0] if muxes else None)
