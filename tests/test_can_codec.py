"""The compiled CAN codec against cantools, the reference: byte for byte on every message of hubo.dbc."""

from __future__ import annotations

import pytest
from cantools.database.can import Message as DbcMessage
from hypothesis import given, settings
from hypothesis import strategies as st

from lowlevel.can_codec import CodecError, MessageLayout, compile_message
from lowlevel.can_dbc import database, layout

MESSAGES = sorted(database().messages, key=lambda m: m.frame_id)


def _value(sig, raw: int) -> float:
    return raw if sig.scale == 1 and sig.offset == 0 else raw * sig.scale + sig.offset


def _raw_range(sig) -> tuple[int, int]:
    """The raw integers whose physical values lie inside the signal's DBC range and its bit width."""
    lo_bits, hi_bits = (
        (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (0, (1 << sig.length) - 1)
    )
    lo = max(lo_bits, round((sig.minimum - sig.offset) / sig.scale)) if sig.minimum is not None else lo_bits
    hi = min(hi_bits, round((sig.maximum - sig.offset) / sig.scale)) if sig.maximum is not None else hi_bits
    return lo, hi


@st.composite
def signal_values(draw, message: DbcMessage) -> dict[str, float]:
    """A value for every signal the frame carries, in range; boundaries are drawn often."""
    values: dict[str, float] = {}
    mux_ids = sorted({i for s in message.signals if s.multiplexer_ids for i in s.multiplexer_ids})
    mux = draw(st.sampled_from(mux_ids)) if mux_ids else None
    for sig in message.signals:
        if sig.multiplexer_ids is not None and mux not in sig.multiplexer_ids:
            continue
        if sig.is_multiplexer:
            values[sig.name] = mux
            continue
        lo, hi = _raw_range(sig)
        raw = draw(st.one_of(st.sampled_from((lo, hi, 0 if lo <= 0 <= hi else lo)), st.integers(lo, hi)))
        # The physical value a sender passes: on the raw grid, or anywhere between two of its points.
        value = _value(sig, raw)
        if draw(st.booleans()) and sig.scale != 1:
            value = min(max(value + draw(st.floats(-0.49, 0.49)) * sig.scale, sig.minimum), sig.maximum)
        values[sig.name] = value
    return values


@st.composite
def message_and_values(draw) -> tuple[DbcMessage, dict[str, float]]:
    message = draw(st.sampled_from(MESSAGES))
    return message, draw(signal_values(message))


def test_every_message_of_the_dbc_compiles():
    assert len(MESSAGES) > 70
    for m in MESSAGES:
        compiled = layout(m.frame_id)
        assert isinstance(compiled, MessageLayout)
        assert (compiled.name, compiled.length) == (m.name, m.length)
        assert [s.name for s in compiled.signals] == [s.name for s in m.signals]


def test_every_message_at_its_signals_bounds_codes_as_cantools():
    """Every message, under every multiplexer value, with all its signals at their lowest, highest
    and zero raw values: byte for byte and value for value what cantools gives."""
    for message in MESSAGES:
        compiled = layout(message.frame_id)
        mux_ids = sorted({i for s in message.signals if s.multiplexer_ids for i in s.multiplexer_ids})
        for mux in mux_ids or [None]:
            for pick in (0, 1, 2):
                values: dict[str, float] = {}
                for sig in message.signals:
                    if sig.multiplexer_ids is not None and mux not in sig.multiplexer_ids:
                        continue
                    lo, hi = _raw_range(sig)
                    raw = (lo, hi, 0 if lo <= 0 <= hi else lo)[pick]
                    values[sig.name] = mux if sig.is_multiplexer else _value(sig, raw)
                reference = message.encode(values, scaling=True, padding=False, strict=False)
                assert compiled.encode(values) == reference, (message.name, mux, values)
                assert compiled.decode(reference) == message.decode(reference, decode_choices=False, scaling=True)


# The bounds above cover every message; these draws cover the values between them.
@settings(max_examples=500, deadline=None)
@given(message_and_values())
def test_encodes_and_decodes_byte_for_byte_as_cantools(case):
    message, values = case
    compiled = layout(message.frame_id)
    reference = message.encode(values, scaling=True, padding=False, strict=False)
    assert compiled.encode(values) == reference
    assert compiled.decode(reference) == message.decode(reference, decode_choices=False, scaling=True)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(MESSAGES), st.data())
def test_decodes_any_payload_as_cantools(message, data):
    """Any bytes of the message's length (and any truncation of them) decode to cantools' values."""
    payload = data.draw(st.binary(min_size=message.length, max_size=message.length))
    cut = data.draw(st.integers(0, message.length))
    compiled = layout(message.frame_id)
    for chunk, truncated in ((payload, False), (payload[:cut], True)):
        try:
            expected = message.decode(chunk, decode_choices=False, scaling=True, allow_truncated=truncated)
        except Exception:
            with pytest.raises(CodecError):
                compiled.decode(chunk, allow_truncated=truncated)
        else:
            assert compiled.decode(chunk, allow_truncated=truncated) == expected


def test_raw_packing_matches_the_value_encoder_on_every_message():
    """The per-cycle packer (raw integers in DBC order) puts each signal where encode does."""
    for m in MESSAGES:
        mux_ids = sorted({i for s in m.signals if s.multiplexer_ids for i in s.multiplexer_ids})
        for mux in mux_ids or [None]:
            # Under a multiplexer value, the layout of the signals that frame carries, multiplexer first.
            compiled = layout(m.frame_id) if mux is None else layout(m.frame_id).muxed(mux)
            signals = [s for s in m.signals if s.multiplexer_ids is None or mux in s.multiplexer_ids]
            raws = [mux if s.is_multiplexer else _raw_range(s)[1] for s in signals]
            values = {s.name: _value(s, r) for s, r in zip(signals, raws)}
            assert compiled.pack(raws) == m.encode(values, scaling=True, padding=False, strict=False)
            assert compiled.unpack(compiled.pack(raws)) == raws


def test_a_missing_signal_or_an_unknown_multiplexer_id_is_an_error_naming_it():
    enc = next(m for m in MESSAGES if any(s.is_multiplexer for s in m.signals))
    compiled = layout(enc.frame_id)
    with pytest.raises(CodecError, match="GROUP.*|multiplexer id 0 or 1, but got 7"):
        compiled.encode({"GROUP": 7})
    ref = next(m for m in MESSAGES if m.name == "REF_JMC0")
    with pytest.raises(CodecError, match="REF_JMC0: no value for signal REF1_MAG"):
        layout(ref.frame_id).encode({"REF0_MAG": 1, "REF0_NEG": 0})


def test_a_message_the_compiled_codec_cannot_take_fails_when_compiled():
    import cantools

    db = cantools.database.load_string(
        'VERSION ""\nBU_: A\nBO_ 5 BIG: 2 A\n SG_ X : 7|16@0+ (1,0) [0|65535] "" A\n', database_format="dbc"
    )
    with pytest.raises(CodecError, match="BIG .*X is big-endian"):
        compile_message(db.messages[0])
