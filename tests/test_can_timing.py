"""CAN 2.0A bit timing: CRC-15, bit stuffing against hand-worked frames, arbitration, Hubo bus load."""

from __future__ import annotations

import re

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lowlevel import can_timing as ct


def _crc15_by_division(bits: str) -> int:
    """The CRC's definition: remainder of M(x) * x^15 divided by the generator, over GF(2)."""
    generator = (1 << 15) | ct.CRC15_POLY
    remainder = int(bits, 2) << 15 if bits else 0
    for shift in range(remainder.bit_length() - 16, -1, -1):
        if remainder >> (shift + 15) & 1:
            remainder ^= generator << shift
    return remainder


def _destuff(stuffed: str) -> str:
    """Receiver's view: drop the bit that follows every 5 equal bits (counting stuff bits too)."""
    out, run_bit, run, skip = [], "", 0, False
    for b in stuffed:
        if skip:
            assert b != run_bit, "a stuff bit must be the complement of the run it ends"
            run_bit, run, skip = b, 1, False
            continue
        out.append(b)
        run = run + 1 if b == run_bit else 1
        run_bit = b
        if run == 5:
            skip = True
    return "".join(out)


def _msg(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


def test_crc15_matches_the_catalogued_check_value() -> None:
    # CRC-15/CAN (poly 0x4599, init 0, no reflection): check value of ASCII "123456789" is 0x059E.
    bits = "".join(f"{b:08b}" for b in b"123456789")
    assert ct.crc15(bits) == 0x059E == _crc15_by_division(bits)


def test_frame_with_no_data_and_identifier_zero_hand_worked() -> None:
    # SOF, 11 identifier bits, RTR, IDE, r0 and DLC are all 0, so the CRC (init 0) is 0 too:
    # 34 dominant bits. A recessive stuff bit follows every 5 of them (after bits 5, 10, ... 30).
    fb = ct.frame_bits(0x000, b"")
    assert fb.unstuffed == "0" * 34 and fb.crc == 0
    assert fb.stuffed == "00000" + ("1" + "00000") * 5 + "1" + "0000"
    assert fb.stuffed == "0000010000010000010000010000010000010000"
    assert (fb.stuff_bits, fb.length, fb.length_with_ifs) == (6, 50, 53)
    assert fb.wire.endswith("1" + "01" + "1111111")  # CRC delimiter, ACK slot pulled low, ACK delimiter, EOF


def test_all_zero_data_frame_hand_worked() -> None:
    # 15 zeros (SOF..r0): stuff bits after zeros 5, 10, 15; the third, a '1', runs into DLC's '1'.
    # Then 3 zeros of DLC + 64 data zeros = 67 zeros: 13 more stuff bits; CRC 0x145B = 001010001011011
    # adds its 2 leading zeros to the 2 left over: no more runs of 5. 3 + 13 = 16 stuff bits.
    fb = ct.frame_bits(0x000, bytes(8))
    assert fb.crc == 0x145B == _crc15_by_division(fb.unstuffed[:-15])
    assert fb.stuff_bits == 16
    assert fb.length == 34 + 64 + 16 + ct.TRAILER_BITS == 124


def test_alternating_0x55_data_frame_hand_worked() -> None:
    # Identifier 0x555 and data 0x55 alternate; only two runs reach 5: none in the header
    # ('0001000' then data's leading 0 makes 4 zeros), and the CRC 0x1B04 = 001101100000100 ends in
    # '00000' after the data's last '1' -> exactly one stuff bit.
    fb = ct.frame_bits(0x555, b"\x55" * 8)
    assert fb.crc == 0x1B04 == _crc15_by_division(fb.unstuffed[:-15])
    assert fb.stuff_bits == 1
    assert fb.length == 109


def test_maximum_stuffing_frame() -> None:
    # Identifier 0x02F with 0x3C data stuffs a bit every 4 bits through the data: 20 stuff bits,
    # the most of any identifier with a repeated data byte, under the 24-bit analytic bound.
    fb = ct.frame_bits(0x02F, b"\x3c" * 8)
    assert fb.crc == 0x07DF == _crc15_by_division(fb.unstuffed[:-15])
    assert fb.stuff_bits == 20 and fb.length == 128
    assert fb.length_with_ifs <= ct.worst_case_bits(8) == 135


def test_remote_frame_sets_rtr_and_carries_no_data() -> None:
    fb = ct.frame_bits(0x123, b"", remote=True, dlc=4)
    assert fb.unstuffed[12] == "1" and fb.unstuffed[15:19] == "0100"
    assert len(fb.unstuffed) == 34
    with pytest.raises(ValueError, match="remote frame carries no data"):
        ct.frame_bits(0x123, b"\x00", remote=True)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=8))
def test_stuffed_frames_obey_the_stuffing_rule(frame_id: int, data: bytes) -> None:
    fb = ct.frame_bits(frame_id, data)
    assert not re.search("000000|111111", fb.stuffed), "no six equal bits survive stuffing"
    assert _destuff(fb.stuffed) == fb.unstuffed
    assert fb.crc == _crc15_by_division(fb.unstuffed[:-15])
    assert fb.length_with_ifs == 47 + 8 * len(data) + fb.stuff_bits <= ct.worst_case_bits(len(data))
    assert ct.message_bits(_msg(frame_id, data)) == fb.length_with_ifs


def test_corrupted_frame_occupies_the_bus_up_to_the_ack_delimiter_plus_an_error_frame() -> None:
    msg = _msg(0x060, bytes(range(8)))
    fb = ct.message_frame_bits(msg)
    assert ct.corrupted_frame_bits(msg) == len(fb.stuffed) + 3 + 14 + 3
    assert ct.corrupted_frame_bits(msg) == ct.message_bits(msg) + 7


def test_frames_queued_together_leave_in_identifier_order_then_fifo() -> None:
    frames = [_msg(i, bytes([n])) for n, i in enumerate([0x160, 0x010, 0x060, 0x010, 0x001])]
    slots = ct.arbitrate(frames)
    assert [(s.arbitration_id, s.item.data[0]) for s in slots] == [
        (0x001, 4),
        (0x010, 1),
        (0x010, 3),
        (0x060, 2),
        (0x160, 0),
    ]
    for a, b in zip(slots, slots[1:]):
        assert b.start == pytest.approx(a.end)
    assert slots[0].start == 0.0 and slots[0].end == pytest.approx(ct.message_bits(frames[4]) / 1e6)


def test_data_frame_wins_over_a_remote_frame_with_the_same_identifier() -> None:
    timeline: ct.BusTimeline[str] = ct.BusTimeline()
    timeline.enqueue(0.0, 0x100, 60, "remote", remote=True)
    timeline.enqueue(0.0, 0x100, 100, "data")
    assert [s.item for s in timeline.resolve()] == ["data", "remote"]


def test_arbitration_happens_when_the_bus_frees_not_when_frames_are_queued() -> None:
    timeline: ct.BusTimeline[str] = ct.BusTimeline(bitrate=1_000_000)
    timeline.enqueue(0.0, 0x300, 100, "first")  # takes the idle bus at once, 100 us
    timeline.enqueue(10e-6, 0x200, 100, "queued early, high id")
    timeline.enqueue(50e-6, 0x050, 100, "queued later, low id")  # still before the bus frees
    timeline.enqueue(500e-6, 0x010, 100, "after an idle gap")
    slots = timeline.resolve()
    assert [s.item for s in slots] == ["first", "queued later, low id", "queued early, high id", "after an idle gap"]
    assert [round(s.start * 1e6) for s in slots] == [0, 100, 200, 500]
    assert slots[2].queue_delay == pytest.approx(190e-6)
    assert timeline.pending == 0 and timeline.busy_until == pytest.approx(600e-6)


def test_slot_length_scales_with_bitrate() -> None:
    msg = _msg(0x010, bytes(6))
    fast, slow = ct.arbitrate([msg])[0], ct.arbitrate([msg], bitrate=500_000)[0]
    assert slow.end - slow.start == pytest.approx(2 * (fast.end - fast.start))


def test_utilisation_counts_stuffed_bits_over_the_period() -> None:
    frames = [ct.frame_bits(0x000, b"")] * 2
    msgs = [_msg(0x000, b"")] * 2
    assert ct.utilisation(msgs, period_s=1e-3) == pytest.approx(2 * frames[0].length_with_ifs / 1000)
    with pytest.raises(ValueError, match="period"):
        ct.utilisation(msgs, period_s=0.0)


def test_hubo_frame_set_at_200_hz_loads_each_bus_like_the_thesis_reports() -> None:
    load = ct.hubo_bus_load()
    print(f"\nthesis: {ct.THESIS_UTILISATION:.0%} of a 1 Mbit/s bus at 200 Hz")
    for bus in load.values():
        print(
            f"{bus.channel}: {bus.frames} frames, {bus.bits:.0f} bits per cycle, utilisation {bus.utilisation:.1%} "
            f"(worst-case stuffing {bus.worst_case_utilisation:.1%}), stuffing overhead {bus.stuffing_overhead:.1%}"
        )
        assert 0.60 <= bus.utilisation <= 0.90
        assert bus.utilisation < bus.worst_case_utilisation < 1.0
        assert 0.02 < bus.stuffing_overhead < 0.20
    assert sum(b.frames for b in load.values()) == 76
    at_400_hz = ct.hubo_bus_load(rate_hz=400)
    assert at_400_hz[0].utilisation == pytest.approx(2 * load[0].utilisation)
    assert at_400_hz[0].utilisation > 1.0  # Hubo-Ach's loop could not run at 400 Hz on these buses


@settings(max_examples=500, deadline=None)
@given(st.integers(0, 0x7FF), st.binary(max_size=8))
def test_the_timed_length_of_a_frame_counts_the_stuff_bits_of_its_bit_sequence(frame_id: int, data: bytes) -> None:
    """The bus times frames by counting stuff bits on integers; the bit-string reference agrees."""
    fb = ct.frame_bits(frame_id, data)
    assert ct.message_bits(_msg(frame_id, data)) == fb.length_with_ifs
    assert ct.stuff_bit_count(int(fb.unstuffed, 2), len(fb.unstuffed)) == fb.stuff_bits
