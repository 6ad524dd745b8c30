"""Throws along paths the default parameters never take: a braking resistor (R_brake > 0; the default is 0)
and the overload trip of a reverse throw, whose current is negative.

Rigid stretcher bars and reverse throws in sequence are covered in test_simulate.py
(test_ten_throws_hold_their_end_positions, test_reverse_throw_closes_blade_b).
"""

import numpy as np
import pytest

from switch_casadi import simulate

R_BRAKE = 3.0   # ohm


@pytest.fixture(scope="module")
def braked(model, params):
    return simulate(model, params=params.replace(R_brake=R_BRAKE))


def test_braking_resistor_changes_nothing_before_the_cut_off(braked, throw):
    """R_brake is out of the circuit while the supply is on: the throw with 3 ohm is the default throw
    (R_brake = 0) up to the cut-off, the same closure and the same cut-off time."""
    assert braked.events.closed_at == pytest.approx(throw.events.closed_at, abs=1e-12)
    assert braked.events.motor_off_at == pytest.approx(throw.events.motor_off_at, abs=1e-12)
    on = braked.t < braked.events.motor_off_at
    assert on.sum() > 4000
    assert np.abs(braked.X[on] - throw.X[on]).max() <= 1e-12 * np.abs(throw.X[on]).max()


def test_braking_resistor_is_in_the_armature_after_the_cut_off(braked, throw, params):
    """After the cut-off the armature is shorted through R_m + R_brake: eq 1 with no supply,
    L di/dt + (R_m + R_brake) i + K_e omega_m = 0, holds on the samples (di/dt by central differences, from
    10 ms after the cut-off, past the 1.9 ms electrical transient), and fails by R_brake i (about half the
    back EMF) without the resistor; the braking current starts near -K_e omega / (R_m + R_brake), -20 A
    against the default's -44 A, and so does the rotor brake more slowly."""
    t, i, w = braked.t, braked["current"], braked["motor_speed"]
    off = braked.events.motor_off_at
    window = np.flatnonzero((t > off + 0.01) & (t < off + 0.1))
    di = (i[window + 1] - i[window - 1]) / (t[window + 1] - t[window - 1])
    emf = params.K_e * w[window]
    residual = params.L_m * di + (params.R_m + R_BRAKE) * i[window] + emf
    assert np.abs(residual).max() < 0.01 * np.abs(emf).min()
    without = params.L_m * di + params.R_m * i[window] + emf
    assert np.all(np.abs(without) > 0.4 * np.abs(emf))
    k = window[0]
    assert i[k] == pytest.approx(-params.K_e * w[k] / (params.R_m + R_BRAKE), rel=0.02)
    assert throw["current"][k] < 1.8 * i[k] < 0
    assert w[k + 50] > throw["motor_speed"][k + 50]


def test_reverse_overload_trip_acts_on_the_current_magnitude(model, params):
    """A reverse throw against a stone 5 mm before blade B's rail with an 8 A trip: the reversed motor's
    current is negative; it trips where the current first reaches -8 A after the blanking time (the samples'
    own crossing, interpolated by hand), with blade B's toe on the stone."""
    blocked = params.replace(obstruction_gap_b=0.005, trip_current=8.0)
    res = simulate(model, direction="reverse", t_end=6.5, params=blocked)
    ev = res.events
    assert ev.off_reason == "overload trip" and ev.closed_at is None and ev.obstruction_contact_at < ev.motor_off_at
    armed = ev.switched_on_at + blocked.trip_blanking
    t, i = res.t, res["current"]
    k = np.flatnonzero((t >= armed) & (np.abs(i) >= 8.0))[0]
    assert i[k] < 0 and i[k - 1] > -8.0
    crossing = t[k - 1] + (-8.0 - i[k - 1]) / (i[k] - i[k - 1]) * (t[k] - t[k - 1])
    assert ev.motor_off_at == pytest.approx(crossing, abs=1e-5)
    assert res["gap_b"][k] == pytest.approx(0.005, abs=2e-4) and res["obstruction_force"][k] > 0
