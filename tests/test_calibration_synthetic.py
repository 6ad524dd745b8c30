"""What a data logger makes of a throw (degrade) and a throw from a supply with an internal
resistance (sagging_supply_throw), checked against the numbers put in."""

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchModel
from switch_casadi.calibration.synthetic import LOGGER_RANGES, OUTLIER_SIZE, degrade, sagging_supply_throw
from switch_casadi.recording import Recording


def _throw(rate=10_000.0, t_end=2.0, t_on=0.5):
    """A hand-made throw: a 120 V step at t_on, a current decaying from 40 A, a toe ramp."""
    t = np.arange(0.0, t_end + 0.5 / rate, 1.0 / rate)
    on = t > t_on
    signals = {"supply_voltage": np.where(on, 120.0, 0.0), "current": np.where(on, 40.0 * np.exp(-(t - t_on)), 0.0),
               "toe_a": np.clip(0.1 * (t - t_on), 0.0, 0.1), "toe_b": np.clip(0.1 * (t - t_on), 0.0, 0.1)}
    units = {"supply_voltage": "V", "current": "A", "toe_a": "m", "toe_b": "m"}
    return Recording(t, signals, units, "hand-made", {"events": {"switched_on_at": t_on}})


def test_the_logger_keeps_every_nth_sample_from_its_pre_trigger():
    rec = degrade(_throw(), rate_hz=2000.0, pre_trigger_s=0.2, bits=None, current_noise=0.0, toe_noise=0.0,
                  voltage_noise=0.0)
    assert rec.t[0] == pytest.approx(0.3, abs=1e-12)
    assert np.diff(rec.t) == pytest.approx(np.full(len(rec.t) - 1, 5e-4), abs=1e-12)
    assert rec["current"][rec.t > 0.5][0] == pytest.approx(40.0 * np.exp(-5e-4), rel=1e-9)   # not interpolated
    assert rec.metadata["events"]["switched_on_at"] == 0.5


def test_noise_offset_and_quantisation_have_the_sizes_asked_for():
    rec = degrade(_throw(t_end=6.0), rate_hz=1000.0, current_noise=0.15, toe_noise=2e-4, voltage_noise=0.1,
                  current_offset=0.1, bits=12, seed=3)
    step = (LOGGER_RANGES["current"][1] - LOGGER_RANGES["current"][0]) / 4096
    assert rec.metadata["logger"]["quantisation_step"]["current"] == pytest.approx(step)
    levels = (rec["current"] - LOGGER_RANGES["current"][0]) / step
    assert levels == pytest.approx(np.round(levels), abs=1e-6)                  # on the ADC's levels
    before = rec["current"][rec.t < 0.5]                                        # 500 samples of offset + noise
    assert before.mean() == pytest.approx(0.1, abs=3 * 0.15 / np.sqrt(500))
    assert before.std() == pytest.approx(np.hypot(0.15, step / np.sqrt(12)), rel=0.1)
    toe = rec["toe_a"][rec.t > 2.0] - 0.1                                       # at rest on the rail
    assert toe.std() == pytest.approx(2e-4, rel=0.1)


def test_a_saturating_channel_clips_at_its_range():
    rec = degrade(_throw(), rate_hz=1000.0, ranges={"current": (-20.0, 20.0)}, current_noise=0.0)
    assert rec["current"].max() == pytest.approx(20.0)


def test_outliers_are_single_samples_of_the_stated_size_at_the_rows_reported():
    clean = degrade(_throw(), rate_hz=1000.0, bits=None, seed=5)
    dirty = degrade(_throw(), rate_hz=1000.0, bits=None, seed=5, outliers=3)
    rows = dirty.metadata["logger"]["outlier_rows"]["current"]
    assert len(rows) == 3
    jump = dirty["current"] - clean["current"]
    assert np.abs(jump[rows]) == pytest.approx(np.full(3, OUTLIER_SIZE * 0.15), rel=1e-9)
    assert np.count_nonzero(np.delete(jump, rows)) == 0


def test_bad_settings_are_refused_naming_them():
    with pytest.raises(ParameterError, match="not a whole multiple of rate_hz = 3000"):
        degrade(_throw(), rate_hz=3000.0)
    with pytest.raises(ParameterError, match=r"pre_trigger_s = 0\.8 s must be in"):
        degrade(_throw(), pre_trigger_s=0.8)
    with pytest.raises(ParameterError, match=r"current noise = -0\.1"):
        degrade(_throw(), current_noise=-0.1)
    with pytest.raises(ParameterError, match="outliers on actuator_force"):
        degrade(_throw(), outliers={"actuator_force": 1})


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


def test_a_sagging_supply_is_the_emf_less_the_drop_across_its_resistance(small):
    res = sagging_supply_throw(small, 110.0, 0.3, t_step=0.2, t_end=4.0, dt=1e-3, rtol=1e-7)
    v, i = np.asarray(res["supply_voltage"]), np.asarray(res["current"])
    closed = v > 0
    assert res.events.closed_at is not None                                 # the throw still completes
    assert np.max(np.abs(v + 0.3 * i - 110.0)[closed]) < 0.02                # V = V0 - R_s i, sample by sample
    assert v[closed].min() < 110.0 - 0.3 * 0.8 * i.max()                     # it sags at the inrush
    assert res.metadata["sag"]["passes"] <= 6


def test_a_bad_internal_resistance_is_refused(small):
    with pytest.raises(ParameterError, match=r"internal_resistance = -0\.3 ohm must be a number in \[0, 100\)"):
        sagging_supply_throw(small, 110.0, -0.3)
