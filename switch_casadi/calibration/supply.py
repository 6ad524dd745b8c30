"""The supply of a recorded throw, as the replay feeds it to the model: the measured voltage
compressed into a few linear pieces (each knot of the input restarts the integrator, and a measured
voltage has one per sample), with its switch-on and cut-off placed between the samples that show
them, from the current; or a step, for a recording without a voltage column.

Where the supply falls to zero for good after switch-on the motor circuit opens there (armature
through R_brake), as simulate() opens it, so the supervisor's cut-off needs no modelling.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from ..errors import ParameterError
from ..model import as_direction
from ..supervisor import VoltageProfile
from .noise import noise_level

SMOOTHING = 11                      # samples of the moving average the supply's knots are chosen on
ZERO_BAND = 6.0                     # a stretch within this many smoothed noise levels of zero is zero
WINDOWS = (1, 3, SMOOTHING, 3 * SMOOTHING, 9 * SMOOTHING)    # samples of the means the line's bias is tested on
FALSE_KNOT = 0.01                   # chance that the noise alone adds a knot anywhere in a recording
SWITCH_ON_POINTS = 400              # samples of the model's switch-on current (and of tau) per sample interval

# ----------------------------------------------------------------------------- the supply
@dataclass
class SupplyProfile:
    """The replayed supply: knots (t_i, V_i) joined linearly, a jump where two knots share a time,
    and the time the motor circuit opens (None: it stays closed).

    tolerance: how far from the smoothed measurement the line may be [V]; max_error, rms_error: of
    the line against the raw samples [V] (at a jump, a sample belongs to the side whose level it
    shows), single-sample outliers left out.
    """

    times: np.ndarray
    values: np.ndarray
    off_at: float | None
    tolerance: float
    max_error: float = 0.0
    rms_error: float = 0.0
    spikes: tuple[float, ...] = ()      # times of single-sample outliers left out (``_spikes``)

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

    @property
    def switch_on(self) -> int | None:
        """Index j of the switch-on, the first jump up from zero (times[j] == times[j+1], values[j]
        == 0 < values[j+1]), or None."""
        jumps = np.flatnonzero((np.diff(self.times) == 0) & (self.values[:-1] == 0) & (self.values[1:] > 0))
        return int(jumps[0]) if jumps.size else None

    def switched_on_at(self, t_on: float) -> SupplyProfile:
        """The profile with its switch-on moved to ``t_on``, the level after it moved along its first
        piece's line (as ``compress_supply`` extends it back to the jump). t_on must lie after the
        knot before the switch-on and before the one after its first piece's start."""
        j = self.switch_on
        if j is None:
            raise ParameterError("the supply has no switch-on (a jump up from 0 V) to move")
        times, values = self.times.copy(), self.values.copy()
        lo = times[j - 1] if j > 0 else -np.inf
        hi = times[j + 2] if j + 2 < len(times) else np.inf
        if not lo < t_on < hi:
            raise ParameterError(f"switch-on at {t_on!r} s: it must lie between the supply's knots at {lo:g} s "
                                 f"and {hi:g} s")
        if j + 2 < len(times):
            values[j + 1] += (values[j + 2] - values[j + 1]) / (times[j + 2] - times[j + 1]) * (t_on - times[j + 1])
        times[j] = times[j + 1] = t_on
        return dataclasses.replace(self, times=times, values=values)

    @property
    def cut_off(self) -> int | None:
        """Index j of the cut-off's jump to zero (times[j-1] == times[j] == off_at, values[j] == 0
        after a level), or None."""
        if self.off_at is None:
            return None
        jumps = np.flatnonzero((self.times[1:] == self.off_at) & (self.times[:-1] == self.off_at)
                               & (self.values[1:] == 0)) + 1
        return int(jumps[0]) if jumps.size and jumps[0] >= 2 else None

    def cut_off_at(self, t_off: float) -> SupplyProfile:
        """The profile with its cut-off moved to ``t_off``, the level before it moved along its last
        piece's line. t_off must lie after that piece's start and before the next knot."""
        j = self.cut_off
        if j is None:
            raise ParameterError("the supply has no cut-off (a jump to 0 V where the circuit opens) to move")
        times, values = self.times.copy(), self.values.copy()
        lo, hi = times[j - 2], times[j + 1] if j + 1 < len(times) else np.inf
        if not lo < t_off < hi:
            raise ParameterError(f"cut-off at {t_off!r} s: it must lie between the supply's knots at {lo:g} s "
                                 f"and {hi:g} s")
        values[j - 1] += (values[j - 1] - values[j - 2]) / (times[j - 1] - times[j - 2]) * (t_off - times[j - 1])
        times[j - 1] = times[j] = t_off
        return dataclasses.replace(self, times=times, values=values, off_at=float(t_off))

    def with_events(self, switch_on: float | None = None, cut_off: float | None = None) -> SupplyProfile:
        """The profile with its switch-on and cut-off moved to the times given (None: left)."""
        out = self if switch_on is None else self.switched_on_at(switch_on)
        return out if cut_off is None else out.cut_off_at(cut_off)

    def sampled(self, t: np.ndarray) -> np.ndarray:
        """The replayed voltage at sample times (a sample at a jump shows the level before it)."""
        return np.array([self.value_left(ti) for ti in t])


def compress_supply(t: np.ndarray, v: np.ndarray, tolerance: float | None = None) -> SupplyProfile:
    """A few linear pieces through a measured supply voltage, within ``tolerance`` of it smoothed.

    tolerance [V]: default the level the noise of a SMOOTHING-sample mean of the voltage
    (``noise_level`` / sqrt(SMOOTHING)) reaches anywhere in the recording with probability
    FALSE_KNOT only (the Gaussian quantile for its len / SMOOTHING independent means: 4.2 of
    those noise levels for 4000 samples), and at least 0.1 % of its largest value. A tolerance
    the noise does reach puts knots on its peaks, each piece's level then carries the noise of
    its few samples, and those steps of the input show in the current as a slow residual of
    dV / R_m that the whiteness test reads as a misfit (a constant supply recorded with noise
    must replay as one level). Jumps (a change of more than ten tolerances and 5 % of the largest
    value from one sample to the next) are kept as jumps at the last sample that shows the old
    level (where simulate() puts them). Each stretch between jumps is a continuous line of a few
    pieces: knots chosen by Douglas-Peucker on a centred moving average of SMOOTHING samples, the
    knot values fitted by least squares to the raw samples, knots added until the line's residual,
    smoothed (``_line``: over WINDOWS), is within the tolerance everywhere (smoothing the residual,
    not the voltage, so a fast sag at switch-on is followed rather than blurred), and the knots it
    does without dropped. A stretch within the tolerance (and ZERO_BAND smoothed noise levels) of
    zero is exactly zero, from its first sample to its last. The motor circuit opens at the start
    of the last zero stretch after switch-on. The profile's max_error and rms_error are against
    the raw samples.
    A single-sample outlier (more than a jump off both neighbours, which agree) is left out first.
    """
    ok = ~np.isnan(v)
    t, v = np.asarray(t, dtype=float)[ok], np.asarray(v, dtype=float)[ok]
    if len(t) < 2:
        raise ParameterError("supply voltage: fewer than two valid samples")
    peak = float(np.max(np.abs(v)))
    smoothed_noise = noise_level(t, v) / np.sqrt(SMOOTHING)
    if tolerance is None:
        tolerance = max(_reached(len(t) / SMOOTHING) * smoothed_noise, 1e-3 * peak, 1e-9)
    elif not (isinstance(tolerance, int | float) and tolerance > 0):
        raise ParameterError(f"supply tolerance = {tolerance!r} V must be > 0")
    zero_band = max(tolerance, ZERO_BAND * smoothed_noise)       # no smoothed noise sample reaches it
    noisy = _reached(len(t) / SMOOTHING) * smoothed_noise >= tolerance   # the noise sets the tolerance
    jump = max(10 * tolerance, 0.05 * peak)
    spikes = _spikes(v, jump)
    spiked_at = t[spikes]
    t, v = t[~spikes], v[~spikes]
    breaks = np.flatnonzero(np.abs(np.diff(v)) > jump)          # a jump between samples k and k+1
    starts, ends = np.r_[0, breaks + 1], np.r_[breaks, len(t) - 1]
    times, values, zero = [], [], []
    for a, b in zip(starts, ends, strict=True):
        if _is_zero(v[a:b + 1], zero_band):                        # zero: its two ends are all it needs
            kt, kv = t[[a, b]] if b > a else t[[a]], np.zeros(2 if b > a else 1)
        else:
            kt, kv = _fit_stretch(t[a:b + 1], v[a:b + 1], tolerance, noisy)
        if a > 0:                                                  # the jump at the previous stretch's end
            kt, kv = _extended_back(kt, kv, t[a - 1])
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
    profile = SupplyProfile(times, values, off_at, float(tolerance), spikes=tuple(float(x) for x in spiked_at))
    error = profile.sampled(t) - v
    profile.max_error, profile.rms_error = float(np.max(np.abs(error))), float(np.sqrt(np.mean(error**2)))
    return profile


def _extended_back(kt: np.ndarray, kv: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """A stretch's knots with its first knot moved back to ``t`` (the jump before it) along the
    stretch's first piece: the level just after a jump is the line of the first samples that show
    it, extended (a supply that sags under the inrush is highest at switch-on, where no current
    flows yet), not the first sample's level held back over the interval before it."""
    kt, kv = kt.copy(), kv.copy()
    if len(kt) > 1:
        kv[0] += (kv[1] - kv[0]) / (kt[1] - kt[0]) * (t - kt[0])
    kt[0] = t
    return kt, kv


def _is_zero(v: np.ndarray, band: float) -> bool:
    """A stretch at 0 V: its mean, and its SMOOTHING-sample means, within ``band`` of zero. The
    moving averages near the stretch's ends average fewer samples (``_smoothed``), so they are
    noisier than the band allows for and are left out."""
    half = SMOOTHING // 2
    inner = _smoothed(v)[half:len(v) - half]
    return abs(float(np.mean(v))) <= band and bool(np.all(np.abs(inner) <= band))


def _spikes(v: np.ndarray, jump: float) -> np.ndarray:
    """Single-sample outliers: a sample more than ``jump`` off both its neighbours, on the same side,
    while they agree within it (a supply does not switch on and back off within one sample)."""
    out = np.zeros(len(v), bool)
    if len(v) >= 3:
        before, after = v[1:-1] - v[:-2], v[1:-1] - v[2:]
        out[1:-1] = ((np.abs(before) > jump) & (np.abs(after) > jump) & (np.sign(before) == np.sign(after))
                     & (np.abs(v[2:] - v[:-2]) <= jump))
    return out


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


def _fit_stretch(t: np.ndarray, v: np.ndarray, tol: float, noisy: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Knots of a continuous piecewise-linear least-squares fit within tol of every smoothed sample:
    Douglas-Peucker's on the smoothed samples (within tol sqrt(SMOOTHING / m) where a mean averages
    only m samples, near the stretch's ends, if the noise sets tol: that noise is then that much
    larger, and a knot there would follow it), a knot added where the line's local bias exceeds tol, then every knot the
    line does without dropped (a chord of Douglas-Peucker's ends on single noisy samples, so on a
    noisy constant it splits at the noise's peaks; those knots are not needed)."""
    if len(t) == 1:
        return t.copy(), v.copy()
    i = np.arange(len(t))
    averaged = 2 * np.minimum(np.minimum(i, len(t) - 1 - i), min(SMOOTHING // 2, (len(t) - 1) // 2)) + 1
    knots = sorted(douglas_peucker(t, _smoothed(v), tol * np.sqrt(SMOOTHING / averaged) if noisy else tol))
    while True:
        values, error = _line(t, v, knots, noisy)
        worst = int(np.argmax(np.where(np.isin(i, knots), 0.0, error)))
        if error[worst] <= tol:
            break
        knots = sorted({*knots, worst})
    allowed = np.maximum(tol, error)            # a knot's own sample may stay beyond tol, no worse
    k = 1
    while k < len(knots) - 1:
        trial = knots[:k] + knots[k + 1:]
        fitted, error = _line(t, v, trial, noisy)
        if np.all(error <= allowed):
            knots, values = trial, fitted
        else:
            k += 1
    return t[np.array(knots)], values


def _line(t: np.ndarray, v: np.ndarray, knots: list[int], noisy: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """The least-squares knot values and the line's local bias: its residual's moving averages over
    WINDOWS samples (a sag at switch-on lasts a few samples, a slow one's bias shows below the noise
    of a short mean), each scaled to the noise of a SMOOTHING-sample mean by the samples it averages
    (fewer near the stretch's ends) and to the level its noise reaches as often (fewer independent
    means for a longer window), the largest of them; not noisy (a tolerance the noise does not set):
    the moving averages as they are."""
    idx = np.array(knots)
    values = _least_squares_knots(t, v, idx)
    residual = np.interp(t, t[idx], values) - v
    i = np.arange(len(t))
    bias = np.zeros(len(t))
    for window in WINDOWS:
        if window > len(t) and window > 1:
            break
        averaged = 2 * np.minimum(np.minimum(i, len(t) - 1 - i), min(window // 2, (len(t) - 1) // 2)) + 1
        level = _reached(len(t) / window) / _reached(len(t) / SMOOTHING)
        scale = np.sqrt(averaged / SMOOTHING) / level if noisy else 1.0     # else the tolerance is in volts
        bias = np.maximum(bias, np.abs(_smoothed(residual, window)) * scale)
    return values, bias


def _reached(means: float) -> float:
    """The level (in its noise) that the largest of ``means`` independent Gaussian means passes with
    probability FALSE_KNOT."""
    return NormalDist().inv_cdf(1.0 - FALSE_KNOT / (2.0 * max(means, 1.0)))


def douglas_peucker(t, v, tol) -> set[int]:
    """Indices of the knots of a polyline within ``tol`` (a number, or one per sample) of v."""
    tol = np.broadcast_to(np.asarray(tol, dtype=float), np.shape(v))
    keep, stack = {0, len(t) - 1}, [(0, len(t) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        line = v[a] + (v[b] - v[a]) * (t[a + 1:b] - t[a]) / (t[b] - t[a])
        k = int(np.argmax(np.abs(v[a + 1:b] - line) / tol[a + 1:b])) + a + 1
        if abs(v[k] - line[k - a - 1]) > tol[k]:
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



# ----------------------------------------------------------------------------- switch-on and cut-off
def locate_switch_on(supply: SupplyProfile, t: np.ndarray, current: np.ndarray, model,
                     direction: str = "normal") -> SupplyProfile:
    """The switch-on located between the two samples that show it, from the current.

    A logger sees the supply jump between t_k (its last sample at 0 V) and t_k+1, and
    ``compress_supply`` puts the jump at t_k. After switch-on the current rises as the armature's
    R_m and L_m let it (eq 1; the motor barely turns yet), i(tau) ~ (V / L_m) tau (1 - tau / 2T)
    with T = L_m / R_m. The ratio of the first two samples after the jump, i(tau + dt) / i(tau),
    fixes tau almost regardless of the motor's constants (its leading term (tau + dt) / tau holds
    none of them), where the current itself would carry an error in L_m into tau in full. The
    ratio is matched against the model's own switch-on current from the throw's start state
    (simulate(), over two sample intervals); tau is clipped to one interval. The supply's first
    jump from zero moves to t_k+1 - tau; a supply without one, or a current that does not rise
    over those two samples, is left as it is.
    """
    from ..simulate import simulate
    times, values = supply.times, supply.values
    j = supply.switch_on
    if j is None:
        return supply
    k = int(np.searchsorted(t, times[j]))
    if k + 2 >= len(t) or t[k] != times[j] or np.any(times[j + 2:j + 3] < t[k + 1]):
        return supply
    dt = t[k + 1] - t[k]
    first, second = float(current[k + 1]), float(current[k + 2])
    if not (first > 0 and second > first and abs(t[k + 2] - t[k + 1] - dt) <= 1e-6 * dt):
        return supply
    run = simulate(model, voltage=float(values[j + 1]), t_step=0.0, t_end=2 * dt,
                   dt=max(dt / SWITCH_ON_POINTS, 1e-6), supervise=False, direction=direction, rtol=1e-9, atol=1e-9)
    tau, i = np.asarray(run.t), as_direction(direction).sign * np.asarray(run["current"])
    candidates = np.linspace(1e-3, 1.0, SWITCH_ON_POINTS) * dt
    ratio = np.interp(candidates + dt, tau, i) / np.interp(candidates, tau, i)
    observed = second / first
    late = float(np.interp(observed, ratio[::-1], candidates[::-1])) if np.all(np.diff(ratio) < 0) \
        else float(candidates[int(np.argmin(np.abs(ratio - observed)))])
    return supply.switched_on_at(float(t[k + 1] - late))


def locate_cut_off(supply: SupplyProfile, t: np.ndarray, current: np.ndarray, params) -> SupplyProfile:
    """The cut-off located between the two samples that show it, from the current.

    The supply falls to zero between t_k and t_k+1, and ``compress_supply`` opens the circuit at
    t_k. After the cut-off the armature is shorted through R_brake: L_m di/dt = -(R_m + R_brake) i
    - K_e omega_m (eq 1 with on = 0), and over a few milliseconds the motor's speed hardly changes,
    so the current decays towards -a, a = K_e omega_m / (R_m + R_brake), with T = L_m / (R_m +
    R_brake): i + a = (i_k + a) exp(-s / T), s the time since the cut-off. K_e omega_m is the
    back-EMF at t_k, V_k - R_m i_k. The ratio of two decays, over s to t_k+1 and over the next
    interval dt, cancels T (and so L_m): s = dt ln((i_k+1 + a) / (i_k + a)) / ln((i_k+2 + a) /
    (i_k+1 + a)). The cut-off, and the supply's jump to zero, move to t_k+1 - s; a profile
    without a cut-off, or samples that do not decay as this says, are left as they are.
    """
    if supply.off_at is None:
        return supply
    k = int(np.searchsorted(t, supply.off_at))
    if k + 2 >= len(t) or t[k] != supply.off_at or np.any(np.isnan(current[k:k + 3])):
        return supply
    dt = t[k + 1] - t[k]
    jump = np.flatnonzero((supply.times == t[k]) & (supply.values == 0))
    if not jump.size or jump[0] == 0 or supply.times[jump[0] - 1] != t[k] or abs(t[k + 2] - t[k + 1] - dt) > 1e-6 * dt:
        return supply
    level = supply.values[jump[0] - 1]
    a = (level - params.R_m * current[k]) / (params.R_m + params.R_brake)
    first, second = (current[k + 1] + a) / (current[k] + a), (current[k + 2] + a) / (current[k + 1] + a)
    if not (0 < first < 1 and 0 < second < 1):
        return supply
    since = dt * np.log(first) / np.log(second)
    if not 0 < since <= dt:
        return supply
    return supply.cut_off_at(float(t[k + 1] - since))


def step_supply(t, current, voltage: float, t_step, t_off) -> SupplyProfile:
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
