"""hubo-daemon's reference shaping: Hubo-Ach's mode formulas and the safety it lacked."""

from __future__ import annotations

import numpy as np
import pytest

from lowlevel.joint_limits import read_joint_limits
from lowlevel.joints import HUBO_JOINT_COUNT, JOINT_SLOTS
from lowlevel.messages import COMPLIANT, ENC_FILTER, REF, REF_FILTER
from lowlevel.ref_filter import RIGID_RETURN_RAD, RefFilter, RefFilterConfig
from sim_worlds.scene import ROBOT_MJCF

LIMITS = read_joint_limits(ROBOT_MJCF)
K = JOINT_SLOTS["RKN"]
N = HUBO_JOINT_COUNT
CFG = RefFilterConfig(period_s=0.005, filter_length=40, startup_hold_s=0.8, stale_ref_s=0.1)


def started(measured: float = 0.3) -> tuple[RefFilter, np.ndarray]:
    f = RefFilter(LIMITS, CFG)
    p = np.zeros(N)
    p[K] = measured
    f.start(0.0, p)
    return f, p


def offer(f: RefFilter, t: float, value: float, mode: int = REF_FILTER, comply: int = 0) -> None:
    r = np.zeros(N)
    r[K] = value
    assert f.offer(t, r, np.full(N, mode, dtype=np.int16), np.full(N, comply, dtype=np.int8))


def test_startup_hold_keeps_the_measured_posture_for_0_8_s():
    f, p = started(0.3)
    offer(f, 0.1, 1.0, REF)
    assert f.cycle(0.5, p)[K] == 0.3
    offer(f, 0.81, 1.0, REF)
    assert f.cycle(0.81, p)[K] != 0.3


def test_ref_filter_formula():
    f, p = started(0.3)
    offer(f, 1.0, 0.5)
    out = f.cycle(1.0, p)
    assert out[K] == pytest.approx((39 * 0.3 + 0.5) / 40)
    assert f.cycle(1.005, p)[K] == pytest.approx((39 * out[K] + 0.5) / 40)


def test_ref_mode_is_direct_within_the_step_limit():
    f, p = started(0.3)
    offer(f, 1.0, 0.31, REF)
    assert f.cycle(1.0, p)[K] == pytest.approx(0.31)


def test_compliant_follows_the_measured_position():
    f, p = started(0.3)
    offer(f, 1.0, 1.2, COMPLIANT)
    p[K] = 0.42
    assert f.cycle(1.0, p)[K] == pytest.approx(0.42)


def test_enc_filter_formula_starts_from_the_measured_position():
    f, p = started(0.3)
    offer(f, 1.0, 0.5, ENC_FILTER)
    p[K] = 0.31
    assert f.cycle(1.0, p)[K] == pytest.approx((39 * 0.31 + 0.5) / 40)


def test_back_to_rigid_filters_from_the_measured_position_until_close():
    f, p = started(0.3)
    offer(f, 1.0, 0.6, REF, comply=1)
    p[K] = 0.45
    assert f.cycle(1.0, p)[K] == pytest.approx(0.45)
    offer(f, 1.005, 0.6, REF, comply=0)
    t = 1.005
    out = f.cycle(t, p)
    assert out[K] == pytest.approx((39 * 0.45 + 0.6) / 40)  # not a jump to 0.6
    for _ in range(400):
        t += 0.005
        p[K] = out[K]
        out = f.cycle(t, p)
        offer(f, t, 0.6, REF)
    assert abs(out[K] - 0.6) < RIGID_RETURN_RAD


def test_max_step_limits_each_cycle_to_vmax_times_the_period():
    f, p = started(0.0)
    offer(f, 1.0, 1.0, REF)
    out = f.cycle(1.0, p)
    assert out[K] == pytest.approx(LIMITS["RKN"].vmax * 0.005)
    assert f.stats.step_clamped[K] == 1


def test_references_outside_the_joint_range_are_clamped():
    f, p = started(LIMITS["RKN"].upper - 0.001)
    offer(f, 1.0, 5.0, REF)
    assert f.cycle(1.0, p)[K] <= LIMITS["RKN"].upper
    assert f.stats.limit_clamped[K] == 1


def test_nan_reference_is_refused_and_changes_nothing():
    f, p = started(0.3)
    offer(f, 1.0, 0.31, REF)
    assert f.cycle(1.0, p)[K] == pytest.approx(0.31)
    bad = np.zeros(N)
    bad[K] = np.nan
    assert not f.offer(1.005, bad, np.full(N, REF, dtype=np.int16), np.zeros(N, dtype=np.int8))
    assert f.stats.rejected_refs == 1
    assert f.cycle(1.005, p)[K] == pytest.approx(0.31)  # still the last good reference


def test_watchdog_holds_the_last_reference_when_hubo_ref_goes_stale():
    f, p = started(0.3)
    offer(f, 1.0, 0.31, REF)
    held = f.cycle(1.0, p)[K]
    assert not f.stale
    p[K] = 0.0  # whatever the joint does now, the reference stays
    for k in range(1, 40):
        out = f.cycle(1.0 + k * 0.005, p)
    assert f.stale and out[K] == held
    assert f.stats.stale_cycles > 0
