"""A measured throw replayed through the model: its supply voltage as the input, the model's outputs
at the sample times, and their sensitivities to the fitted parameters.

The measured supply voltage is the input, so the supervisor's cut-off in the recording needs no
modelling: where the supply falls to zero for good after switch-on, the motor circuit opens there
(armature through R_brake), as simulate() opens it. The voltage is compressed into a few linear
pieces first (``compress_supply``): each knot of the input restarts the integrator, and a
measured voltage has one per sample.

The model is integrated on a uniform grid at the recording's median sample interval, starting at
its first sample, plus every knot of the supply; a sample on that grid reads it, a sample off it
(irregular sampling) is interpolated by a cubic through the four nearest grid times of its supply
piece. The recording must start with the switch at rest, as simulate() does (the model's rest
state, zero supply); a missing sample (NaN) is left out of the fit, a gap is integrated through.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError
from ..forward_sensitivity import (
    OutputSensitivities,
    SensitivityIntegrator,
    Trajectory,
    balanced_seeds,
    sensitivity_size,
)
from ..supervisor import VoltageProfile

SUPPLY = "supply_voltage"
NOT_FITTED = (SUPPLY, "power")      # the input itself, and a product of it with the current
SMOOTHING = 11                      # samples of the moving average the supply's knots are chosen on
CALL_SIZES = (256, 1024, 2048)      # intervals per integrator call (each size is built once)
ON_GRID = 1e-6                      # a time within this fraction of the interval of a grid time is on it


# ----------------------------------------------------------------------------- noise
def noise_level(t: np.ndarray, y: np.ndarray) -> float:
    """Standard deviation of white noise on a smooth signal, from its second differences.

    d_i = y_{i+1} - 2 y_i + y_{i-1} over evenly spaced valid samples has variance 6 sigma^2 for
    white noise, and a smooth signal's own second difference (y'' dt^2) is far smaller except at
    a few fast transients, which the median absolute deviation ignores.
    """
    ok = ~np.isnan(y)
    t, y = t[ok], y[ok]
    if len(y) < 5:
        return 0.0
    dt = np.diff(t)
    even = np.abs(dt[1:] - dt[:-1]) <= 1e-6 * np.median(dt)
    d = (y[2:] - 2 * y[1:-1] + y[:-2])[even]
    if len(d) < 3:
        return 0.0
    return float(1.4826 * np.median(np.abs(d - np.median(d))) / np.sqrt(6.0))


# ----------------------------------------------------------------------------- the supply
@dataclass
class SupplyProfile:
    """The replayed supply: knots (t_i, V_i) joined linearly, a jump where two knots share a time,
    and the time the motor circuit opens (None: it stays closed).

    tolerance: how far from the smoothed measurement the line may be [V]; max_error, rms_error: of
    the line against the raw samples [V] (at a jump, a sample belongs to the side whose level it shows).
    """

    times: np.ndarray
    values: np.ndarray
    off_at: float | None
    tolerance: float
    max_error: float = 0.0
    rms_error: float = 0.0

    def pieces(self, t_end: float) -> list[tuple[float, float, float, float, float]]:
        """Linear pieces (start, end, voltage at start, slope, on) covering [times[0], t_end]."""
        cuts = sorted(set(self.times[self.times < t_end]) | {t_end})
        if self.off_at is not None and self.off_at < t_end:
            cuts = sorted(set(cuts) | {self.off_at})
        out = []
        for a, b in itertools.pairwise(cuts):
            va, vb = self.value_right(a), self.value_left(b)
            on = 0.0 if self.off_at is not None and a >= self.off_at else 1.0
            out.append((a, b, va, (vb - va) / (b - a), on))
        return out

    @functools.cached_property
    def line(self) -> VoltageProfile:
        """The knots as the simulation reads a supply (value_left, value_right at a jump)."""
        return VoltageProfile(self.times, self.values)

    def value_right(self, t: float) -> float:
        return self.line.value_right(t)

    def value_left(self, t: float) -> float:
        return self.line.value_left(t)

    def sampled(self, t: np.ndarray) -> np.ndarray:
        """The replayed voltage at sample times (a sample at a jump shows the level before it)."""
        return np.array([self.value_left(ti) for ti in t])


def compress_supply(t: np.ndarray, v: np.ndarray, tolerance: float | None = None) -> SupplyProfile:
    """A few linear pieces through a measured supply voltage, within ``tolerance`` of it smoothed.

    tolerance [V]: default three times the voltage's noise level (``noise_level``) and at least
    0.1 % of its largest value. Jumps (a change of more than ten tolerances and 5 % of the largest
    value from one sample to the next) are kept as jumps at the last sample that shows the old
    level (where simulate() puts them). Each stretch between jumps is smoothed by a centred
    moving average of SMOOTHING samples (noise falls by its square root), its knots chosen by
    Douglas-Peucker on the smoothed samples, the knot values fitted by least squares to the raw
    samples, and knots added until every smoothed sample is within the tolerance. A stretch within
    the tolerance of zero is exactly zero. The motor circuit opens at the start of the last zero
    stretch after switch-on. The profile's max_error and rms_error are against the raw samples.
    """
    ok = ~np.isnan(v)
    t, v = np.asarray(t, dtype=float)[ok], np.asarray(v, dtype=float)[ok]
    if len(t) < 2:
        raise ParameterError("supply voltage: fewer than two valid samples")
    peak = float(np.max(np.abs(v)))
    if tolerance is None:
        tolerance = max(3.0 * noise_level(t, v), 1e-3 * peak, 1e-9)
    elif not (isinstance(tolerance, int | float) and tolerance > 0):
        raise ParameterError(f"supply tolerance = {tolerance!r} V must be > 0")
    jump = max(10 * tolerance, 0.05 * peak)
    breaks = np.flatnonzero(np.abs(np.diff(v)) > jump)          # a jump between samples k and k+1
    starts, ends = np.r_[0, breaks + 1], np.r_[breaks, len(t) - 1]
    times, values, zero = [], [], []
    for a, b in zip(starts, ends, strict=True):
        kt, kv = _fit_stretch(t[a:b + 1], v[a:b + 1], tolerance)
        if np.all(np.abs(_smoothed(v[a:b + 1])) <= tolerance):
            kv = np.zeros_like(kv)
        if a > 0:                                                  # the jump at the previous stretch's end
            kt[0] = t[a - 1]
        times += list(kt)
        values += list(kv)
        zero.append(bool(np.all(kv == 0)))
    times, values = np.array(times), np.array(values)
    off_at = None
    if zero[-1] and not all(zero):
        last = len(starts) - 1
        while last > 0 and zero[last - 1]:
            last -= 1
        if last > 0:
            off_at = float(t[starts[last] - 1])
    profile = SupplyProfile(times, values, off_at, float(tolerance))
    error = profile.sampled(t) - v
    profile.max_error, profile.rms_error = float(np.max(np.abs(error))), float(np.sqrt(np.mean(error**2)))
    return profile


def _smoothed(v: np.ndarray, window: int | None = None) -> np.ndarray:
    """Centred moving average over ``window`` samples (fewer, still centred, near the ends)."""
    window = SMOOTHING if window is None else window
    half = min(window // 2, (len(v) - 1) // 2)
    if half == 0:
        return v.copy()
    c = np.r_[0.0, np.cumsum(v)]
    i = np.arange(len(v))
    reach = np.minimum(np.minimum(i, len(v) - 1 - i), half)
    return (c[i + reach + 1] - c[i - reach]) / (2 * reach + 1)


def _fit_stretch(t: np.ndarray, v: np.ndarray, tol: float) -> tuple[np.ndarray, np.ndarray]:
    """Knots of a continuous piecewise-linear least-squares fit within tol of every smoothed sample."""
    if len(t) == 1:
        return t.copy(), v.copy()
    smooth = _smoothed(v)
    knots = sorted(_douglas_peucker(t, smooth, tol))
    while True:
        idx = np.array(knots)
        values = _least_squares_knots(t, v, idx)
        error = np.abs(np.interp(t, t[idx], values) - smooth)
        worst = int(np.argmax(error))
        if error[worst] <= tol or worst in knots:
            return t[idx], values
        knots = sorted({*knots, worst})


def _douglas_peucker(t, v, tol) -> set[int]:
    keep, stack = {0, len(t) - 1}, [(0, len(t) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        line = v[a] + (v[b] - v[a]) * (t[a + 1:b] - t[a]) / (t[b] - t[a])
        k = int(np.argmax(np.abs(v[a + 1:b] - line))) + a + 1
        if abs(v[k] - line[k - a - 1]) > tol:
            keep.add(k)
            stack += [(a, k), (k, b)]
    return keep


def _least_squares_knots(t, v, idx) -> np.ndarray:
    """Values at the knots t[idx] of the continuous piecewise-linear least-squares fit (hat functions)."""
    tk = t[idx]
    seg = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
    w = (t - tk[seg]) / (tk[seg + 1] - tk[seg])
    A = np.zeros((len(t), len(tk)))
    A[np.arange(len(t)), seg] = 1 - w
    A[np.arange(len(t)), seg + 1] += w
    return np.linalg.lstsq(A, v, rcond=None)[0]


# ----------------------------------------------------------------------------- a measured throw
@dataclass
class MeasuredThrow:
    """A recording prepared for fitting: the signals to fit, their noise, the replayed supply.

    signals: {name: samples (NaN where missing)}, model outputs; noise: {name: estimated standard
    deviation}; supply: the compressed supply (``compress_supply``), or a step for a recording
    without a voltage column.
    """

    source: str
    t: np.ndarray
    signals: dict[str, np.ndarray]
    noise: dict[str, float]
    supply: SupplyProfile
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)

    @property
    def t_end(self) -> float:
        return float(self.t[-1])


def measured_throw(recording, model, signals=None, voltage: float | None = None, t_step: float | None = None,
                   tolerance: float | None = None, t_off: float | None = None) -> MeasuredThrow:
    """Prepare a recording (``switch_casadi.recording.Recording``) for fitting ``model``.

    signals: the outputs to fit (default every model output in the recording except the supply
    voltage and the power). The supply comes from the recording's supply_voltage column, or, if
    it has none, from ``voltage``: a step at ``t_step`` (default the first sample), cut off at
    ``t_off`` (default: found in the current, ``cut_off_in_current``).
    """
    t = np.asarray(recording.t, dtype=float)
    if "current" not in recording.signals:
        raise ParameterError(f"{recording.source}: no 'current' column (time and current are required)")
    if len(t) < 3:
        raise ParameterError(f"{recording.source}: fewer than three samples")
    available = [n for n in recording.signals if n in model.outputs and n not in NOT_FITTED]
    names = available if signals is None else list(signals)
    for name in names:
        if name not in model.outputs:
            raise ParameterError(f"signal {name!r} is not a model output; outputs: {', '.join(model.outputs)}")
        if name not in recording.signals:
            raise ParameterError(f"{recording.source}: no {name!r} column to fit; it has: "
                                 f"{', '.join(recording.signals)}")
        if name == SUPPLY:
            raise ParameterError(f"{SUPPLY} is the replayed input, not a signal to fit")
        if np.all(np.isnan(recording.signals[name])):
            raise ParameterError(f"{recording.source}: column {name!r} has no valid sample")
    if SUPPLY in recording.signals:
        supply = compress_supply(t, recording.signals[SUPPLY], tolerance)
    elif voltage is not None:
        supply = _step_supply(t, np.asarray(recording.signals["current"], dtype=float), float(voltage), t_step, t_off)
    else:
        raise ParameterError(f"{recording.source}: no supply_voltage column; give the supply voltage (--voltage) "
                             "and its step time (--t-step)")
    signals_ = {n: np.asarray(recording.signals[n], dtype=float) for n in names}
    noise = {n: noise_level(t, y) for n, y in signals_.items()}
    current = np.asarray(recording.signals["current"], dtype=float)
    _check_at_rest(recording.source, current, noise_level(t, current))
    units = {n: model.outputs.units[n] for n in names}
    return MeasuredThrow(str(recording.source), t, signals_, noise, supply, units, dict(recording.metadata))


def _step_supply(t, current, voltage: float, t_step, t_off) -> SupplyProfile:
    step_at = t[0] if t_step is None else float(t_step)
    if not t[0] <= step_at < t[-1]:
        raise ParameterError(f"t_step = {step_at!r} s lies outside the recording ({t[0]:g} .. {t[-1]:g} s)")
    off = cut_off_in_current(t, current, step_at) if t_off is None else float(t_off)
    if off is not None and not step_at < off <= t[-1]:
        raise ParameterError(f"t_off = {off!r} s must lie after the step ({step_at:g} s) and within the recording")
    return SupplyProfile(np.array([t[0], step_at, step_at]), np.array([0.0, 0.0, voltage]), off, 0.0)


def cut_off_in_current(t: np.ndarray, current: np.ndarray, t_step: float) -> float | None:
    """When the motor circuit opened, from the current alone: the sample before its largest fall
    from one sample to the next after the inrush peak. At a cut-off the armature current collapses
    within L_m/R_m (4 ms), and reverses where the armature is shorted; during a throw it changes
    slowly. None if no fall exceeds ten noise levels and 10 % of the peak (no cut-off recorded)."""
    ok = ~np.isnan(current)
    t, i = t[ok], current[ok]
    after = np.flatnonzero(t > t_step)
    if len(after) < 3:
        return None
    peak = after[0] + int(np.argmax(i[after]))
    falls = -np.diff(i[peak:])
    if len(falls) == 0:
        return None
    k = int(np.argmax(falls))
    if falls[k] < max(10 * noise_level(t, i), 0.1 * float(np.max(np.abs(i)))):
        return None
    return float(t[peak + k])


def _check_at_rest(source: str, current: np.ndarray, noise: float) -> None:
    """The replay starts from the model's rest state: the first valid current sample must be zero
    (within five noise levels, or 5 % of the largest current)."""
    valid = current[~np.isnan(current)]
    first, peak = float(valid[0]), float(np.max(np.abs(valid)))
    if abs(first) > max(5 * noise, 0.05 * peak):
        raise ParameterError(f"{source}: the current is {first:.4g} A at the first sample; a recording must start "
                             "with the switch at rest (record from before switch-on)")


# ----------------------------------------------------------------------------- the model on the grid
@dataclass
class _Grid:
    """Model times, what each interval's inputs are, and how each sample reads the model times."""

    times: np.ndarray           # (M+1,) model times, times[0] = the first sample
    U: np.ndarray               # (M, nu) inputs over the interval ending at times[j+1]
    starts: np.ndarray          # (M,) start of that interval's supply piece
    local: np.ndarray           # (M+1,) each model time's time within its supply piece
    rows: np.ndarray            # (n, 4) model-time indices each sample reads
    weights: np.ndarray         # (n, 4) their weights


def _grid(model, throw: MeasuredThrow) -> _Grid:
    t = throw.t
    dt = float(np.median(np.diff(t)))
    count = int(np.ceil((t[-1] - t[0]) / dt - ON_GRID)) + 1
    uniform = t[0] + dt * np.arange(count)
    pieces = throw.supply.pieces(t[-1])
    knots = np.array([a for a, *_ in pieces[1:]])
    near = np.abs(knots[:, None] - uniform[None, :]).min(axis=1) <= ON_GRID * dt if len(knots) else np.zeros(0, bool)
    times = np.unique(np.r_[uniform, knots[~near]])
    # snap grid times that sit on a knot onto it exactly (the input changes there)
    for k in knots[near]:
        times[np.argmin(np.abs(times - k))] = k
    starts_of = np.array([a for a, *_ in pieces])
    piece = np.clip(np.searchsorted(starts_of, times[:-1], side="right") - 1, 0, len(pieces) - 1)
    U = np.array([model.input_vector(pieces[j][2], pieces[j][3], on=pieces[j][4]) for j in piece])
    starts = starts_of[piece]
    local = np.r_[0.0, times[1:] - starts]
    rows, weights = _reading(t, times, starts_of)
    return _Grid(times, U, starts, local, rows, weights)


def _reading(t: np.ndarray, times: np.ndarray, piece_starts: np.ndarray):
    """Each sample's model-time indices and weights: the time itself if it is on the grid, else a
    cubic (Lagrange) through the nearest grid times of the same supply piece (fewer near its ends)."""
    n = len(t)
    rows, weights = np.zeros((n, 4), dtype=int), np.zeros((n, 4))
    spacing = np.median(np.diff(times))
    piece_ends = np.r_[piece_starts[1:], times[-1]]
    for i, ti in enumerate(t):
        k = min(int(np.searchsorted(times, ti)), len(times) - 1)
        if abs(times[k] - ti) <= ON_GRID * spacing:
            rows[i, 0], weights[i, 0] = k, 1.0
            continue
        j = max(int(np.searchsorted(piece_starts, ti, side="right")) - 1, 0)
        near = [c for c in range(k - 2, k + 2) if 0 <= c < len(times) and piece_starts[j] <= times[c] <= piece_ends[j]]
        nodes = times[near]
        w = [np.prod([(ti - nodes[b]) / (nodes[a] - nodes[b]) for b in range(len(near)) if b != a])
             for a in range(len(near))]
        rows[i, :len(near)], weights[i, :len(near)] = near, w
    return rows, weights


class Replay:
    """One measured throw through one model: the fitted signals at its samples and their
    sensitivities by the directions given as seeds.

    integrator: a SensitivityIntegrator of this model with as many directions as the seeds have
    columns (shared between replays; its integrators are built once per call size).
    """

    def __init__(self, model, throw: MeasuredThrow, integrator: SensitivityIntegrator):
        if integrator.model is not model:
            raise ParameterError("integrator was built for another model")
        self.model, self.throw, self.integ = model, throw, integrator
        self.names = list(throw.signals)
        self.grid = _grid(model, throw)
        self._outputs = OutputSensitivities(model, self.names, integrator.k)
        self._sizes: np.ndarray | None = None     # each direction's sensitivity size at the last call

    def evaluate(self, p: np.ndarray, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Y (n, m): the fitted signals at the samples; dY (n, m, k): their derivatives along the
        seeds (n_p, k). Directions are balanced by the sizes of the previous call (or unbalanced
        the first time): their accuracy is then each relative to its own size."""
        k = self.integ.k
        balanced, factors = balanced_seeds(seeds, self._sizes) if self._sizes is not None else (seeds, np.ones(k))
        Ym, dYm = self._model_times(p, balanced)
        g = self.grid
        Y = np.einsum("nr,nrm->nm", g.weights, Ym[g.rows])
        dY = np.einsum("nr,nrmk->nmk", g.weights, dYm[g.rows]) * factors
        return Y, dY

    def _model_times(self, p, seeds):
        g, m = self.grid, self.model
        k = self.integ.k
        M = len(g.times) - 1
        Y, dY = np.empty((M + 1, len(self.names))), np.empty((M + 1, len(self.names), k))
        x, Xs = m.rest_state(), np.zeros((len(m.states), k))
        z, Zs = self.integ.consistent_start(0.0, x, Xs, g.U[0], p, seeds)
        y0, dy0 = self._outputs(np.array([0.0]), Trajectory(x[None], z[None], Xs[None], Zs[None]), g.U[0], p, seeds)
        Y[0], dY[0] = y0[0], dy0[0]
        sizes = np.zeros(k)
        j = 0
        while j < M:
            remaining = M - j
            n = next((s for s in CALL_SIZES if s >= remaining), CALL_SIZES[-1])
            used = min(n, remaining)
            times, U, starts = g.times[j + 1:j + 1 + used], g.U[j:j + used], g.starts[j:j + used]
            if used < n:                                   # past the end: the last inputs held
                extra = g.times[-1] + (g.times[-1] - g.times[-2]) * np.arange(1, n - used + 1)
                times = np.r_[times, extra]
                U, starts = np.r_[U, np.repeat(U[-1:], n - used, 0)], np.r_[starts, np.repeat(starts[-1], n - used)]
            traj = self.integ.run(x, Xs, p, seeds, g.times[j], times, U, starts)
            y, dy = self._outputs(np.r_[g.local[j + 1:j + 1 + used], times[used:] - starts[used:]], traj, U, p,
                                  seeds)
            Y[j + 1:j + 1 + used], dY[j + 1:j + 1 + used] = y[:used], dy[:used]
            sizes = np.maximum(sizes, sensitivity_size(m, traj.XS[:used]))
            x, Xs = traj.X[used - 1], traj.XS[used - 1]
            j += used
        self._sizes = sizes
        return Y, dY
