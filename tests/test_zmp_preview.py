"""Kajita's ZMP preview control on the cart-table: gains, tracking of a footstep ZMP plan, re-planning."""

from __future__ import annotations

import math

import numpy as np
import pytest

from motion.zmp_preview import GRAVITY_M_S2, PreviewController, SupportPhase, ZmpReference, cart_table, preview_gains

DT = 0.005
HEIGHT = 0.60  # Hubo2+'s COM at the walking height


@pytest.fixture(scope="module")
def gains():
    return preview_gains(HEIGHT, DT)


def footstep_reference(hold_s: float = 1.2) -> ZmpReference:
    """Four steps of 0.15 m, feet 0.18 m apart, 1 s each (0.2 s double support), then stop between the feet."""
    phases, t = [], hold_s
    for k in range(4):
        phases.append(SupportPhase(t, 0.2, (0.15 * k, 0.09 * (-1) ** (k + 1))))
        t += 1.0
    phases.append(SupportPhase(t, 0.6, (0.45, 0.0)))
    return ZmpReference.from_phases(0.0, (0.0, 0.0), phases)


def run(controller: PreviewController, ref: ZmpReference, duration_s: float):
    ahead = DT * np.arange(1, controller.horizon + 1)
    out = []
    for k in range(int(round(duration_s / DT))):
        t = k * DT
        out.append((t + DT, controller.advance(ref.sample(t), ref.sample(t + ahead))))
    return out


def test_the_cart_table_output_is_the_zmp_of_the_pendulum():
    a, b, c = cart_table(DT, HEIGHT)
    x = np.array([0.1, 0.2, 0.5])
    assert (c @ x)[0] == pytest.approx(0.1 - HEIGHT / GRAVITY_M_S2 * 0.5)
    assert (a @ x)[0] == pytest.approx(0.1 + 0.2 * DT + 0.5 * DT**2 / 2)


def test_gains_are_stable_and_the_preview_horizon_is_long_enough(gains):
    assert len(gains.gd) == 320  # 1.6 s at 5 ms
    assert abs(gains.gd[-1]) < 0.005 * abs(gains.gd[0])
    # The closed loop of the augmented system (integral of the error, state) must be stable.
    a, b, c = cart_table(DT, HEIGHT)
    a_t = np.block([[np.eye(1), c @ a], [np.zeros((3, 1)), a]])
    b_t = np.vstack([c @ b, b])
    k = np.concatenate([[gains.gi], gains.gx])[None, :]
    assert np.max(np.abs(np.linalg.eigvals(a_t - b_t @ k))) < 1.0


def test_the_zmp_follows_a_footstep_plan_and_the_com_comes_to_rest(gains):
    ref = footstep_reference()
    out = run(PreviewController.at_rest(gains, (0.0, 0.0)), ref, 8.0)
    errors = np.array([np.abs(s.zmp - ref.sample(t)).max() for t, s in out])
    assert errors.max() < 0.01  # the start transient, held under 1 cm by the 1.2 s hold
    assert errors[int(2.0 / DT) :].max() < 0.004  # once walking: millimetres
    final = out[-1][1]
    assert final.position == pytest.approx([0.45, 0.0], abs=1e-3)
    assert np.abs(final.velocity).max() < 1e-3
    # The COM sways less than the ZMP (it is the pendulum the ZMP swings under).
    sway = max(abs(s.position[1]) for _, s in out)
    assert 0.03 < sway < 0.09


def test_a_short_start_hold_makes_a_large_transient(gains):
    """Why the walk holds 1.2 s: a plan that appears 0.2 s before the first shift needs a far bigger ZMP jolt."""
    short = footstep_reference(hold_s=0.2)
    out = run(PreviewController.at_rest(gains, (0.0, 0.0)), short, 1.0)
    assert max(np.abs(s.zmp - short.sample(t)).max() for t, s in out) > 0.1


def test_replanning_keeps_the_past_of_the_reference():
    ref = footstep_reference()
    new = ref.continued(2.4, [SupportPhase(2.4, 0.2, (0.3, 0.2))])
    t = np.linspace(0.0, 2.4, 200)
    assert np.array_equal(new.sample(t), ref.sample(t))
    assert new.sample(3.0) == pytest.approx([0.3, 0.2])


def test_bad_input_is_a_value_error(gains):
    with pytest.raises(ValueError, match="com_height_m must be positive"):
        preview_gains(-0.6)
    with pytest.raises(ValueError, match="times must not decrease"):
        ZmpReference([0.0, 1.0, 0.5], np.zeros((3, 2)))
    with pytest.raises(ValueError, match="must be finite"):
        ZmpReference([0.0, 1.0], np.array([[0.0, 0.0], [math.nan, 0.0]]))
    with pytest.raises(ValueError, match="starts before the previous one ends"):
        ZmpReference.from_phases(
            0.0, (0.0, 0.0), [SupportPhase(1.0, 0.5, (0.1, 0.0)), SupportPhase(1.2, 0.2, (0.2, 0.0))]
        )
    controller = PreviewController.at_rest(gains, (0.0, 0.0))
    with pytest.raises(ValueError, match="reference is not finite"):
        controller.advance((math.nan, 0.0), np.zeros((controller.horizon, 2)))
    with pytest.raises(ValueError, match="reference must be"):
        controller.advance((0.0, 0.0), np.zeros((10, 2)))
