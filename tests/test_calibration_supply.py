"""The replayed supply's switch-on and cut-off placed between the samples that show them, and a
supply spike left out: against throws simulated far more finely than the logger samples them."""

import numpy as np
import pytest

from switch_casadi import SwitchModel, simulate
from switch_casadi.calibration import compress_supply, measured_throw, synthetic_recording
from switch_casadi.calibration.replay import Replay
from switch_casadi.forward_sensitivity import SensitivityIntegrator


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


@pytest.fixture(scope="module")
def recording(small):
    """A noise-free 120 V throw from rest, cut off by the supervisor at the end of stroke."""
    return synthetic_recording(small, voltage=120.0, t_step=0.5, t_end=4.5, noise={}, rtol=1e-9)


@pytest.fixture(scope="module")
def fine(small):
    """A throw simulated at 10 kHz whose switch-on (0.5023 s) and cut-off (3.4423 s) fall between the
    samples of a slower logger."""
    return simulate(small, voltage=120.0, t_step=0.5023, t_end=3.7, dt=1e-4, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("rate", [200.0, 2000.0, 10_000.0])
def test_switch_on_and_cut_off_between_samples_are_located_and_replayed_at_any_rate(small, fine, rate):
    from switch_casadi.calibration.synthetic import degrade
    rec = degrade(fine, rate_hz=rate, current_noise=0.0, toe_noise=0.0, voltage_noise=0.0, bits=None,
                  signals=("supply_voltage", "current", "toe_a"))
    throw = measured_throw(rec, small)
    jump = throw.supply.times[np.flatnonzero(np.diff(throw.supply.times) == 0)[0]]
    assert jump == pytest.approx(0.5023, abs=2e-3 / rate)                   # within 0.2 % of a sample interval
    Y, _ = Replay(small, throw, SensitivityIntegrator(small, 0, 1e-8, 1e-8)).evaluate(
        small.parameter_vector(), np.zeros((len(small.parameters), 0)))
    off = fine.events.motor_off_at
    assert throw.supply.off_at == pytest.approx(off, abs=0.1 / rate)         # within a tenth of an interval
    on = rec.t < off
    assert np.max(np.abs(Y[on, 0] - rec["current"][on])) < 1e-3             # A, against a 40 A inrush
    # after the cut-off the current reverses to -40 A within L_m / R_m: a cut-off 8 % of a 5 ms interval
    # off (200 Hz) shows, 0.06 % of 0.5 ms (2 kHz) hardly
    assert np.max(np.abs(Y[:, 0] - rec["current"])) < (2.0 if rate < 1000 else 0.01)
    assert np.max(np.abs(Y[:, 1] - rec["toe_a"])) < 2e-6                    # m


def test_a_single_sample_spike_in_the_supply_is_left_out(recording):
    v = recording["supply_voltage"].copy()
    v[1500] += 30.0
    supply = compress_supply(recording.t, v)
    assert supply.spikes == (pytest.approx(1.5),)
    assert supply.values == pytest.approx([0.0, 0.0, 120.0, 120.0, 0.0, 0.0], abs=1e-12)


def test_the_switch_on_is_located_even_with_the_motor_constants_off(small):
    """A motor 40 % more inductive and 20 % more resistive than the model: the ratio of the first two
    samples still places the switch-on within 4 % of a sample interval (the current alone: 30 %)."""
    from switch_casadi.calibration.synthetic import degrade
    truth = small.params.replace(L_m=1.4 * small.params.L_m, R_m=1.2 * small.params.R_m)
    res = simulate(small, voltage=120.0, t_step=0.5023, t_end=0.7, dt=1e-4, params=truth, rtol=1e-9, atol=1e-9)
    for rate in (1000.0, 2000.0):
        rec = degrade(res, rate_hz=rate, current_noise=0.0, toe_noise=0.0, voltage_noise=0.0, bits=None,
                      signals=("supply_voltage", "current", "toe_a"))
        supply = measured_throw(rec, small).supply
        jump = supply.times[np.flatnonzero(np.diff(supply.times) == 0)[0]]
        assert jump == pytest.approx(0.5023, abs=0.04 / rate)


def test_the_cut_off_is_located_even_with_the_motor_constants_off(small):
    """The decay after the cut-off, over two intervals, fixes when it began without L_m."""
    from switch_casadi.calibration.synthetic import degrade
    truth = small.params.replace(L_m=1.4 * small.params.L_m, R_m=1.2 * small.params.R_m)
    res = simulate(small, voltage=120.0, t_step=0.5, t_end=4.0, dt=1e-4, params=truth, rtol=1e-9, atol=1e-9)
    for rate in (1000.0, 2000.0):
        rec = degrade(res, rate_hz=rate, current_noise=0.0, toe_noise=0.0, voltage_noise=0.0, bits=None,
                      signals=("supply_voltage", "current", "toe_a"))
        off = measured_throw(rec, small).supply.off_at
        assert off == pytest.approx(res.events.motor_off_at, abs=0.03 / rate)     # snapped: up to 1 / rate


def test_a_noisy_rounded_pre_trigger_is_zero_up_to_the_switch_on():
    """40 samples of 0.2 V noise rounded to 12 bits over +-200 V: zero, whatever its end samples say."""
    t = np.arange(0.0, 1.0, 5e-3)
    rng = np.random.default_rng(3)
    v = np.where(t > 0.2, 120.0, 0.0) + rng.normal(0.0, 0.2, len(t))
    step = 400.0 / 4096
    v = step * np.round(v / step)
    supply = compress_supply(t, v)
    assert list(supply.times[:3]) == pytest.approx([0.0, 0.2, 0.2]) and list(supply.values[:2]) == [0.0, 0.0]
    assert supply.values[2] == pytest.approx(120.0, abs=0.2)


@pytest.mark.parametrize("seed", range(4))
def test_a_constant_supply_recorded_with_noise_replays_as_one_level(seed):
    """A logger's 0.2 V noise on a steady 100 V supply: a level or two while on (the noise's peaks
    are no knots; a chord through them made 80), each within 0.03 V: ten noise levels of the mean
    of 3900 samples, a tenth of the 0.3 V of 50-sample pieces."""
    rng = np.random.default_rng(seed)
    t = np.arange(4500) * 1e-3
    on = (t > 0.2) & (t < 4.1)
    v = np.where(on, 100.0, 0.0) + 0.2 * rng.standard_normal(len(t))
    v = np.round(v / 0.0977) * 0.0977                             # 12 bits over +-200 V
    profile = compress_supply(t, v)
    level = profile.values[profile.values > 50.0]
    assert len(level) <= 4
    assert np.all(np.abs(level - 100.0) < 0.03)
