"""Replay of measured throws: supply compression, noise levels, and the replayed signals and their
trajectory sensitivities against simulate() (the Integrator and the supervisor's own path), itself
differenced at a much tighter tolerance."""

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
    assert supply.tolerance == pytest.approx(3 * 0.2, rel=0.1)           # three noise levels, estimated
    clean = np.sqrt(np.mean((supply.sampled(t) - v) ** 2))               # the line's own error
    assert clean < 0.15
    assert 0.19 < supply.rms_error < np.hypot(0.2, clean) + 0.01          # against the raw samples: noise too
    assert len(supply.times) < 20                                         # a few pieces, not 3000 knots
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
