"""The instants of a recorded throw's switch-on and cut-off as fitted terms: the supply moved along
its own lines, the exact sensitivities of the replay to them (against finite differences of
replays), a noise-free fit that finds them, and the level just after a supply jump."""

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchModel, simulate
from switch_casadi.calibration import calibrate, measured_throw
from switch_casadi.calibration.replay import Replay
from switch_casadi.calibration.supply import SupplyProfile
from switch_casadi.calibration.synthetic import degrade, sagging_supply_throw
from switch_casadi.forward_sensitivity import SensitivityIntegrator

SIGNALS = ("supply_voltage", "current", "toe_a")


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


@pytest.fixture(scope="module")
def truth(small):
    return small.params.replace(L_m=1.4 * small.params.L_m)


@pytest.fixture(scope="module")
def throw(small, truth):
    """A noise-free 1 kHz recording of a 120 V throw of a motor 40 % more inductive than the model,
    whose switch-on (0.5023 s) and supervisor's cut-off fall between the logger's samples."""
    res = simulate(small, voltage=120.0, t_step=0.5023, t_end=3.7, dt=1e-4, rtol=1e-9, atol=1e-9, params=truth)
    rec = degrade(res, rate_hz=1000.0, current_noise=0.0, toe_noise=0.0, voltage_noise=0.0, bits=None,
                  signals=SIGNALS)
    return measured_throw(rec, small), res


def test_events_move_along_the_supplys_own_lines():
    s = SupplyProfile(np.array([0.0, 0.5, 0.5, 0.503, 1.0, 1.0, 2.0]),
                      np.array([0.0, 0.0, 107.0, 104.0, 100.0, 0.0, 0.0]), 1.0, 0.1)
    assert (s.switch_on, s.cut_off) == (1, 5)
    on = s.switched_on_at(0.499)                       # one ms earlier on the line of slope -1 V/ms
    assert list(on.times[:4]) == [0.0, 0.499, 0.499, 0.503] and on.values[2] == pytest.approx(108.0)
    off = s.cut_off_at(1.001)                          # the last piece's slope: -4 V / 0.497 s
    assert off.off_at == 1.001 and list(off.times[4:6]) == [1.001, 1.001]
    assert off.values[4] == pytest.approx(100.0 - 4.0 / 0.497 * 1e-3)
    with pytest.raises(ParameterError, match="between the supply's knots"):
        s.switched_on_at(0.504)
    with pytest.raises(ParameterError, match="no switch-on"):
        SupplyProfile(np.array([0.0, 1.0]), np.array([120.0, 120.0]), None, 0.1).switched_on_at(0.5)


def test_the_replays_event_sensitivities_are_the_derivatives_of_moved_replays(small, throw):
    th, _ = throw
    p = small.parameter_vector()
    seeds = np.zeros((len(p), 1))
    seeds[small.parameters.index("L_m"), 0] = p[small.parameters.index("L_m")]
    shifts = (0.2, -0.2)
    _, dY = Replay(small, th, SensitivityIntegrator(small, 3, 1e-8, 1e-8)).evaluate(p, seeds, shifts)
    plain = Replay(small, th, SensitivityIntegrator(small, 0, 1e-8, 1e-8))
    h = 1e-3
    for e in range(2):
        up, down = list(shifts), list(shifts)
        up[e] += h
        down[e] -= h
        fd = (plain.evaluate(p, seeds[:, :0], up)[0] - plain.evaluate(p, seeds[:, :0], down)[0]) / (2 * h)
        assert np.linalg.norm(dY[:, :, 1 + e] - fd) < 0.01 * np.linalg.norm(fd), e
        assert np.max(np.abs(fd[:, 0])) > 1.0                  # A per interval: the current shows each event


def test_a_fit_of_l_m_finds_the_switch_on_and_cut_off(small, throw, truth):
    """Located with the model's L_m, the switch-on is 3.7 % of an interval late (the ratio of its
    first two samples depends on L_m a little); fitted with L_m, it is within 0.01 %."""
    th, res = throw
    fit = calibrate(small, [th], ["L_m"], noise={"current": 0.1, "toe_a": 1e-4})
    assert fit.names == ["L_m", "switch_on:1", "cut_off:1"]
    assert fit.estimates["L_m"] == pytest.approx(truth.L_m, rel=1e-4)
    on, off = th.supply.times[th.supply.switch_on], th.supply.off_at
    assert on - 0.5023 > 0.03e-3
    assert on + fit.estimates["switch_on:1"] == pytest.approx(0.5023, abs=1e-7)       # 0.01 % of an interval
    assert off + fit.estimates["cut_off:1"] == pytest.approx(res.events.motor_off_at, abs=1e-7)
    with pytest.raises(ParameterError, match="name a recording by its number"):
        calibrate(small, [th], ["R_m", "switch_on:2"])


def test_the_level_after_a_jump_is_the_sagging_supplys_line_extended_back(small):
    """At switch-on no current flows yet, so a supply behind 0.3 ohm is at its EMF there and sags as
    the inrush rises: the replayed level at the jump is the line of the first samples extended
    back (0.4 V under the EMF), not the first sample's level held back (1.9 V under it)."""
    res = sagging_supply_throw(small, 110.0, 0.3, t_step=0.5023, t_end=0.6, dt=1e-4)
    rec = degrade(res, rate_hz=1000.0, current_noise=0.0, toe_noise=0.0, voltage_noise=0.0, bits=None,
                  signals=SIGNALS)
    supply = measured_throw(rec, small).supply
    first = rec.t[np.searchsorted(rec.t, 0.5023)]
    level = supply.value_right(supply.times[supply.switch_on])
    assert level == pytest.approx(110.0, abs=0.5)
    assert 110.0 - rec["supply_voltage"][rec.t == first][0] > 1.5        # what holding the first sample gave
