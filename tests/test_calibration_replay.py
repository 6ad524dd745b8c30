"""Replay of measured throws: supply compression, noise levels, and the replayed signals and their
trajectory sensitivities against simulate() (the Integrator and the supervisor's own path), itself
differenced at a much tighter tolerance."""

import re
from statistics import NormalDist

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchModel, simulate
from switch_casadi.calibration import compress_supply, measured_throw, noise_level, synthetic_recording
from switch_casadi.calibration.replay import Replay
from switch_casadi.forward_sensitivity import SensitivityIntegrator
from switch_casadi.recording import Recording
from switch_casadi.supervisor import VoltageProfile

NAMES = ("R_m", "mu")


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


@pytest.fixture(scope="module")
def recording(small):
    """A noise-free 120 V throw from rest, cut off by the supervisor at the end of stroke."""
    return synthetic_recording(small, voltage=120.0, t_step=0.5, t_end=4.5, noise={}, rtol=1e-9)


@pytest.fixture(scope="module")
def replayed(small, recording):
    throw = measured_throw(recording, small)
    p = small.parameter_vector()
    seeds = np.zeros((len(p), len(NAMES)))
    for j, name in enumerate(NAMES):
        i = small.parameters.index(name)
        seeds[i, j] = p[i]                             # d/d ln p
    replay = Replay(small, throw, SensitivityIntegrator(small, len(NAMES), 1e-8, 1e-8))
    return throw, replay, replay.evaluate(p, seeds)


def test_a_step_and_its_cut_off_compress_to_two_jumps(recording):
    events = recording.metadata["events"]
    supply = compress_supply(recording.t, recording["supply_voltage"])
    assert supply.values == pytest.approx([0.0, 0.0, 120.0, 120.0, 0.0, 0.0], abs=1e-12)
    assert supply.times[1] == supply.times[2] == pytest.approx(0.5)       # the jump at the last 0 V sample
    assert supply.off_at == pytest.approx(events["motor_off_at"], abs=1e-12)
    assert supply.max_error == pytest.approx(0.0, abs=1e-9)


def test_a_noisy_sag_compresses_within_its_tolerance():
    t = np.arange(0, 3.0, 1e-3)
    v = np.where(t > 0.5, 120.0 - 8.0 * np.exp(-(t - 0.5) / 0.3) - 2.0 * (t - 0.5), 0.0)
    noisy = v + np.random.default_rng(1).normal(0, 0.2, len(t))
    supply = compress_supply(t, noisy)
    # the level the largest of the 3000 / 11 independent 11-sample means of the noise passes at 1 %
    reached = NormalDist().inv_cdf(1 - 0.01 / (2 * 3000 / 11))           # 4.1
    assert supply.tolerance == pytest.approx(reached * 0.2 / np.sqrt(11), rel=0.1)
    clean = np.sqrt(np.mean((supply.sampled(t) - v) ** 2))               # the line's own error
    assert clean < 0.06
    assert 0.19 < supply.rms_error < np.hypot(0.2, clean) + 0.01          # against the raw samples: noise too
    assert len(supply.times) < 100                                        # tens of pieces, not 3000 knots
    # within the tolerance of the smoothed samples, whose noise is 0.2 / sqrt(11): near the clean supply too
    assert np.max(np.abs(supply.sampled(t) - v)) < supply.tolerance + 4 * 0.2 / np.sqrt(11)
    assert supply.off_at is None
    with pytest.raises(ParameterError, match="tolerance"):
        compress_supply(t, noisy, tolerance=-1.0)


def test_noise_level_of_white_noise_on_a_smooth_signal():
    t = np.arange(0, 5.0, 1e-3)
    y = 10 * np.sin(2 * np.pi * 0.5 * t) + np.random.default_rng(2).normal(0, 0.1, len(t))
    y[::97] = np.nan                                                      # missing samples are skipped
    assert noise_level(t, y) == pytest.approx(0.1, rel=0.05)


def test_replay_reproduces_simulate(replayed, recording):
    # simulate() (Integrator, supervisor) against the replay (SensitivityIntegrator, the recorded supply)
    throw, _, (Y, _) = replayed
    for j, name in enumerate(throw.signals):
        scale = np.max(np.abs(recording[name]))
        assert np.max(np.abs(Y[:, j] - recording[name])) < 1e-5 * scale, name


def test_trajectory_sensitivities_match_differences_of_simulate(small, replayed):
    """d y(t_i) / d ln p against central differences of simulate() at rtol = 1e-10 with the same
    supply (knots of the replay, motor circuit open from the cut-off: with R_brake = 0 the same)."""
    throw, _, (_, dY) = replayed
    supply = throw.supply
    knots = sorted(zip(supply.times, supply.values, strict=True), key=lambda k: k[0])
    profile = VoltageProfile([k[0] for k in knots], [k[1] for k in knots])
    for j, name in enumerate(NAMES):
        base = getattr(small.params, name)
        runs = [simulate(small, voltage=profile, t_end=throw.t_end, params=small.params.replace(**{name: base * f}),
                         rtol=1e-10, atol=1e-10, supervise=False) for f in (1 + 1e-3, 1 - 1e-3)]
        for i, signal in enumerate(throw.signals):
            up, down = (np.interp(throw.t, run.t, run[signal]) for run in runs)
            fd = (up - down) / 2e-3
            assert np.max(np.abs(dY[:, i, j] - fd)) < 2e-3 * np.max(np.abs(fd)), (name, signal)


def test_irregular_samples_read_the_same_trajectory(small, recording, replayed):
    _, replay, (Y, _) = replayed
    keep = np.ones(len(recording.t), bool)
    keep[1::3] = False                                                   # every third sample gone
    t = recording.t[keep] + np.where(np.arange(keep.sum()) % 5 == 2, 3e-4, 0.0)   # and some moved off the grid
    rec = Recording(t, {n: np.interp(t, recording.t, recording[n]) for n in recording.signals}, recording.units,
                    "irregular")
    rec.signals["supply_voltage"][:] = replay.throw.supply.sampled(t)
    irregular = Replay(small, measured_throw(rec, small), SensitivityIntegrator(small, 0, 1e-8, 1e-8))
    Yi, _ = irregular.evaluate(small.parameter_vector(), np.zeros((len(small.parameters), 0)))
    reference = np.array([np.interp(t, recording.t, Y[:, j]) for j in range(Y.shape[1])]).T
    # the cubic reads the model between grid times; the linear reference errs by dt^2 y''/8 near the inrush
    assert np.max(np.abs(Yi[:, 0] - reference[:, 0])) < 0.3
    assert np.max(np.abs(Yi[:, 1] - reference[:, 1])) < 1e-6


def test_bad_recordings(small, recording):
    signals = dict(recording.signals)
    without_current = Recording(recording.t, {k: v for k, v in signals.items() if k != "current"},
                                recording.units, "no-current.csv")
    with pytest.raises(ParameterError, match="no 'current'"):
        measured_throw(without_current, small)
    with pytest.raises(ParameterError, match="not a model output"):
        measured_throw(recording, small, signals=["current", "nonsense"])
    k = int(np.searchsorted(recording.t, 0.51))                          # 10 ms into the inrush
    late = Recording(recording.t[k:], {n: v[k:] for n, v in signals.items()}, recording.units, "late.csv")
    with pytest.raises(ParameterError, match="at rest"):
        measured_throw(late, small)
    no_supply = Recording(recording.t, {"current": signals["current"]}, {"current": "A"}, "current-only.csv")
    with pytest.raises(ParameterError, match="--voltage"):
        measured_throw(no_supply, small)
    throw = measured_throw(no_supply, small, voltage=120.0, t_step=0.5)
    assert list(throw.supply.values) == [0.0, 0.0, 120.0]
    # the cut-off found in the current: within one sample of the supervisor's (at the end of stroke)
    assert throw.supply.off_at == pytest.approx(recording.metadata["events"]["motor_off_at"], abs=1.01e-3)
    empty = Recording(recording.t, {**signals, "toe_a": np.full(len(recording.t), np.nan)}, recording.units, "x")
    with pytest.raises(ParameterError, match="no valid sample"):
        measured_throw(empty, small)


# ----------------------------------------------------------------------------- where a recording starts, which way
REVERSE_NAMES = ("R_m", "E")     # E moves the bent blades of the normal end a reverse throw starts from


@pytest.fixture(scope="module")
def reverse(small):
    """A noise-free reverse throw (blade B closing) from the normal end, 120 V, cut off by the supervisor."""
    rec = synthetic_recording(small, voltage=120.0, t_step=0.3, t_end=3.5, noise={}, rtol=1e-9,
                              signals=("supply_voltage", "current", "toe_a", "toe_b"), direction="reverse")
    throw = measured_throw(rec, small)
    p = small.parameter_vector()
    seeds = np.zeros((len(p), len(REVERSE_NAMES)))
    for j, name in enumerate(REVERSE_NAMES):
        i = small.parameters.index(name)
        seeds[i, j] = p[i]
    replay = Replay(small, throw, SensitivityIntegrator(small, len(REVERSE_NAMES), 1e-8, 1e-8))
    return rec, throw, replay.evaluate(p, seeds)


def test_a_reverse_throw_is_found_and_replayed_from_the_normal_end(reverse):
    rec, throw, (Y, _) = reverse
    assert throw.direction == "reverse"
    assert rec["supply_voltage"].min() == pytest.approx(-120.0)             # recorded with the relay's polarity
    assert throw.supply.values.max() == pytest.approx(120.0)                # replayed in the throw direction
    assert rec["toe_a"][0] == pytest.approx(0.1, abs=1e-3) and rec["toe_a"][-1] < 1e-3   # stroke -> 0
    for j, name in enumerate(throw.signals):
        scale = np.max(np.abs(rec[name]))
        assert np.max(np.abs(Y[:, j] - rec[name])) < 1e-5 * scale, name


def test_reverse_sensitivities_include_the_start_that_moves_with_the_parameters(small, reverse):
    """Against central differences of simulate(direction="reverse"), whose start (the normal end)
    is rebuilt from each perturbed parameter set."""
    _, throw, (_, dY) = reverse
    supply = throw.supply
    profile = VoltageProfile(*zip(*sorted(zip(supply.times, supply.values, strict=True), key=lambda k: k[0]),
                                  strict=True))
    for j, name in enumerate(REVERSE_NAMES):
        base = getattr(small.params, name)
        runs = [simulate(small, voltage=profile, t_end=throw.t_end, params=small.params.replace(**{name: base * f}),
                         rtol=1e-10, atol=1e-10, supervise=False, direction="reverse") for f in (1 + 1e-3, 1 - 1e-3)]
        for i, signal in enumerate(throw.signals):
            up, down = (np.interp(throw.t, run.t, run[signal]) for run in runs)
            fd = (up - down) / 2e-3
            assert np.max(np.abs(dY[:, i, j] - fd)) < 3e-3 * np.max(np.abs(fd)) + 1e-12, (name, signal)


def test_a_recording_that_starts_in_motion_is_refused_saying_where(small, recording):
    k = int(np.searchsorted(recording.t, 1.5))                              # mid-throw: toe well off both ends
    late = Recording(recording.t[k:], {n: v[k:] for n, v in recording.signals.items()}, recording.units, "late.csv")
    toe = recording["toe_a"][k] * 1e3
    assert 5.0 < toe < 95.0
    with pytest.raises(ParameterError, match=rf"late.csv: motion at the first sample \(t = 1.5 s\): toe_a is "
                                             rf"{toe:.4g} mm \(at rest: within 10 mm of 0 mm\)"):
        measured_throw(late, small)


@pytest.mark.parametrize("pre_trigger", [0.0, 0.013, 0.5])
def test_any_pre_trigger_starts_at_rest(small, recording, pre_trigger):
    k = int(np.searchsorted(recording.t, 0.5 - pre_trigger - 1e-9))
    cut = Recording(recording.t[k:], {n: v[k:] for n, v in recording.signals.items()}, recording.units, "cut.csv")
    throw = measured_throw(cut, small)
    assert throw.direction == "normal" and throw.t[0] == pytest.approx(0.5 - pre_trigger, abs=1e-9)


def test_what_a_logger_measures_is_fitted_by_default(small, tmp_path):
    from switch_casadi.recording import read_recording
    res = simulate(small, t_step=0.2, t_end=1.0)
    res.to_csv(tmp_path / "run.csv")
    rec = read_recording(tmp_path / "run.csv")
    throw = measured_throw(rec, small)
    assert list(throw.signals) == [n for n in rec.signals if n in ("current", "toe_a", "toe_b", "actuator_force")]
    unused = set(throw.metadata["unused_columns"])
    assert {"contact_force_b [N]", "penetration_b [m]", "gap_a [m]", "power [W]"} <= unused


@pytest.mark.parametrize("value,refused", [(1e300, True), (-2e4, True), (500.0, False)])
def test_a_sample_no_logger_could_record_is_refused_naming_its_row(small, recording, value, refused):
    current = recording["current"].copy()
    current[700] = value
    rec = Recording(recording.t, {**recording.signals, "current": current}, recording.units, "spike.csv")
    if not refused:                  # within ten ranges of the stall current: left to the fit's robust loss
        assert measured_throw(rec, small).signals["current"][700] == value
        return
    with pytest.raises(ParameterError, match=re.escape(f"spike.csv: current, row 701 (t = 0.7 s): {value:.6g} A is "
                                                       "not a measurement: it lies more than 10 widths outside the "
                                                       "physical range +-46.15 A (the stall current at 120 V)")):
        measured_throw(rec, small)


def test_a_toe_far_outside_its_travel_is_refused(small, recording):
    toe = recording["toe_a"].copy()
    toe[1200] = 2.0                                                          # 2 m on a 0.1 m stroke
    rec = Recording(recording.t, {**recording.signals, "toe_a": toe}, recording.units, "toe.csv")
    with pytest.raises(ParameterError, match=r"toe_a, row 1201 .*range 0 \.\. 100 mm \(the toe's travel\)"):
        measured_throw(rec, small)


def test_times_in_ms_under_a_seconds_header_are_refused(small, recording):
    slow = Recording(1e3 * recording.t, recording.signals, recording.units, "ms.csv")
    with pytest.raises(ParameterError, match=r"ms.csv: samples every 1 s \(1 Hz\); a throw needs at least 50 Hz"):
        measured_throw(slow, small)


def test_samples_on_the_grid_read_it_and_others_a_cubic():
    from switch_casadi.calibration.replay import _reading
    times = np.arange(11) * 0.1
    t = np.array([0.3 + 1e-13, 0.3 - 1e-13, 0.55, 0.25, 0.05, 0.97])  # rounding either side of 0.3; off the grid
    rows, weights = _reading(t, times, np.array([0.0]))
    assert rows[0, 0] == rows[1, 0] == 3 and weights[0, 0] == weights[1, 0] == 1.0
    assert not np.any(weights[:2, 1:])

    def cubic(x):
        return 2 * x**3 - x**2 + 0.5 * x + 1

    def quadratic(x):
        return -x**2 + 0.5 * x + 1
    inside, ends = slice(2, 4), slice(4, 6)           # four grid times around it; three near the grid's ends
    assert np.allclose(np.sum(weights * cubic(times)[rows], axis=1)[inside], cubic(t[inside]), rtol=0, atol=1e-12)
    assert np.allclose(np.sum(weights * quadratic(times)[rows], axis=1)[ends], quadratic(t[ends]), rtol=0,
                       atol=1e-12)


def test_a_replay_balanced_from_known_sizes_gives_the_same_sensitivities(small, replayed):
    throw, replay, (Y, dY) = replayed
    p = small.parameter_vector()
    seeds = np.zeros((len(p), len(NAMES)))
    for j, name in enumerate(NAMES):
        i = small.parameters.index(name)
        seeds[i, j] = p[i]
    again = Replay(small, throw, replay.integ, replay, sizes=replay.sizes)
    Y2, dY2 = again.evaluate(p, seeds)
    assert np.max(np.abs(Y2 - Y)) < 1e-6 * np.max(np.abs(Y))
    for j in range(len(NAMES)):
        assert np.max(np.abs(dY2[..., j] - dY[..., j])) < 1e-4 * np.max(np.abs(dY[..., j])), NAMES[j]
