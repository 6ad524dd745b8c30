"""Weighted nonlinear least squares of model parameters against measured throws and static data.

For recordings r, channels s and valid samples i, and static rows j, the residuals are

    e_rsi = (g_s y_s(t_i; theta) + o_s - y_rsi) / sigma_s,      e_j = (k(theta) d_j - F_j) / sigma_F,

with a sensor gain g_s and offset o_s (1 and 0 unless fitted: ``gain:current``, ``offset:toe_a``),
and theta minimises sum rho(e), Huber's loss (e^2 where |e| <= HUBER, 2 HUBER |e| - HUBER^2
beyond): Gaussian noise's likelihood for ordinary samples, while one bad sample pulls on the fit
no harder than a residual of HUBER noise levels. It is minimised as least squares of the rescaled
residuals sign(e) sqrt(rho(e)) (Triggs et al., bundle adjustment, 2000); beyond FAR noise
levels a sample adds a constant. Each fitted parameter is
searched as phi = ln theta where it is positive (so a step is a relative change, and bounds from
the parameter table become ln bounds), else as theta / scale. The Jacobian d e / d phi is exact:
forward sensitivities of the replayed throws (``replay``), the derivative of the static stiffness
(``static``), and the sensor terms (linear). The search is Levenberg-Marquardt (Gauss-Newton with
Marquardt's diagonal damping, Nielsen's update of the damping, steps projected onto the bounds).

The noise levels sigma_s are the recording's own (``noise.noise_level``: its differences, robust,
with its resolution's floor) or given; they are never rescaled to the fit's residuals, so a misfit
shows as residuals larger than the noise (``adequacy``) instead of disappearing into it. Static
data alone, a few rows without a time series, are the exception: unless given, their noise is the
regression estimate from their residuals (``_static_noise``), and the result says so.

The search starts from the given values; if it ends at a bound of a parameter's range or does
not explain the data, a staged search (the sensor terms and the best-determined half of the
parameters first, then all) is run too, and the lower chi^2 kept.

Uncertainty: with J = U S V^T at the optimum, Cov(phi) = V S^-2 V^T; standard errors and 95 %
intervals follow (in theta: exp(phi +- 1.96 se) for a logarithmic parameter, clipped to its
range). A direction v_k of parameter space whose standard error 1/s_k exceeds ``MAX_LN_ERROR``
(the data cannot pin that combination, prod theta_i^v_ik, within a factor of two at 95 %) is
reported as undetermined, and the parameters that take part in it (|v_ik| >= 0.3 of its largest
component) or whose own interval is that wide as unidentifiable. Two parameters correlated
beyond STRONG are reported with the combination of the two the data do determine (the 2 x 2
covariance's direction of least variance) and its interval.
"""

from __future__ import annotations

import dataclasses
import math
import time
import weakref
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, SimulationError, SwitchCasadiError
from ..forward_sensitivity import SensitivityIntegrator
from ..parameters import SwitchParameters, describe
from .adequacy import ChannelAdequacy, adequacy, verdict
from .noise import resolution
from .replay import EVENTS, MeasuredThrow, Replay, event_times
from .static import PairStiffness, StaticData

Z95 = 1.959963984540054          # two-sided 95 % normal quantile
CHI2_95 = 3.841458820694124       # 95 % quantile of chi^2 with one degree of freedom
MAX_LN_ERROR = math.log(2) / Z95  # a combination known worse than a factor of 2 at 95 % is unidentifiable
NO_INFLUENCE = 1e-6               # |d chi / d phi| below this: the parameter does not reach the data
INVOLVED = 0.3                    # a parameter with this share of an undetermined combination is not determined
MAX_SE = 1e6                      # a standard error (in ln units) beyond this is reported as none: unbounded
MAX_STEP = 2.0                    # the largest step of one iteration in phi (a factor e^2 for ln theta)
STATIC = "force"                  # the static data's signal name
HUBER = 3.0                       # residuals beyond this many noise levels count linearly (Huber's loss)
FAR = 1e4                         # and beyond this many, not at all
STRONG = 0.99                     # |correlation| beyond which a pair is reported as one combination
NUISANCE = ("offset", "gain")     # sensor terms fitted as "offset:channel", "gain:channel"
GAIN_RANGE = (0.5, 2.0)           # a sensor gain's range
PRIOR = "prior:"                  # prefix of the pseudo-channels of parameters with a prior
STALL_GAIN = 0.25                 # chi^2 a search that no step improves may still be short of (its noise)
EVENT_RANGE = 1.0                 # sample intervals an event may move from where the supply located it


class ConvergenceError(SwitchCasadiError):
    """The least-squares search did not converge (the CLI's exit status 3)."""


@dataclass(frozen=True)
class Settings:
    """How the fit runs. rtol, atol: of the replays' integration (atol relative to each variable's
    nominal size); max_iterations of one search; xtol: the search ends when no parameter moves by
    more than this (relative); workers: processes for the recordings (1: in this process);
    staged: whether a search that ends at a bound or without explaining the data is followed by a
    staged one (``best_search``); chi2_tol: converged when a full Gauss-Newton step would lower
    chi^2 by less than this; jacobian_tol: rtol and atol of the sensitivities at a point whose
    outputs are already known from an integration without them (a search's accepted step: the
    residuals stay those of rtol, atol; the Jacobian only guides the next step), None: rtol, atol."""

    rtol: float = 1e-6
    atol: float = 1e-6
    max_iterations: int = 40
    xtol: float = 1e-7
    workers: int = 1
    staged: bool = True
    chi2_tol: float = 1e-3
    jacobian_tol: float | None = None


@dataclass(frozen=True)
class Unknown:
    """A fitted parameter: phi = ln(theta) if log else theta / scale; bounds in phi. kind: a model
    "parameter", or a sensor's "offset" or "gain" on ``channel``."""

    name: str
    log: bool
    scale: float
    lo: float
    hi: float
    kind: str = "parameter"
    channel: str = ""

    def to_phi(self, theta: float) -> float:
        return math.log(theta) if self.log else theta / self.scale

    def to_theta(self, phi: float) -> float:
        return math.exp(phi) if self.log else phi * self.scale

    def dtheta_dphi(self, phi: float) -> float:
        return math.exp(phi) if self.log else self.scale


def unknowns(names, start: SwitchParameters, bounds: dict | None = None,
             scales: dict[str, float] | None = None) -> list[Unknown]:
    """The fitted parameters with their transformation and bounds: the parameter table's range,
    narrowed to bounds[name] = (lo, hi) where given; a sensor term "offset:channel" (in units of
    scales[channel], the channel's noise) or "gain:channel" for a channel in ``scales``."""
    table = {row["name"]: row for row in describe()}
    bounds, scales = bounds or {}, scales or {}
    out = []
    for name in names:
        if names.count(name) > 1:
            raise ParameterError(f"fit: {name!r} is named twice")
        if ":" in name:
            out.append(_sensor_term(name, scales))
            continue
        if name not in table:
            raise ParameterError(f"fit: unknown parameter {name!r}; known: {', '.join(table)}, and "
                                 "offset:CHANNEL, gain:CHANNEL")
        row, value = table[name], float(getattr(start, name))
        lo, hi = bounds.get(name, (row["lo"], row["hi"]))
        lo, hi = max(lo, row["lo"]), min(hi, row["hi"])
        if row["lo"] >= 0 and value > 0:
            out.append(Unknown(name, True, 1.0, math.log(lo) if lo > 0 else -math.inf, math.log(hi)))
        else:
            scale = abs(value) if value != 0 else 1.0
            out.append(Unknown(name, False, scale, lo / scale, hi / scale))
    return out


def event_terms(throws: list[MeasuredThrow]) -> list[str]:
    """The fit's names of the EVENTS the recordings' supplies have: "switch_on:1", "cut_off:1", ...
    (the recording's number, from 1)."""
    return [f"{kind}:{r + 1}" for r, th in enumerate(throws)
            for kind, t in zip(EVENTS, event_times(th.supply), strict=True) if t is not None]


def event_unknown(name: str, throws: list[MeasuredThrow]) -> Unknown:
    """An event's time as a fitted term: theta its shift [s] from where the supply located it, phi
    that shift in the recording's sample intervals, within EVENT_RANGE of them, short of the
    supply's neighbouring knots (the event must stay between them) and between the two samples that
    bracket it (whose voltages show it: beyond them the replay has a kink, a sample's current
    leaving zero)."""
    kind, _, which = name.partition(":")
    if not which.isdigit() or not 1 <= int(which) <= len(throws):
        raise ParameterError(f"fit: {name!r}: name a recording by its number, 1 .. {len(throws)}")
    r = int(which) - 1
    supply = throws[r].supply
    t = event_times(supply)[EVENTS.index(kind)]
    if t is None:
        raise ParameterError(f"fit: {name!r}: recording {r + 1} ({throws[r].source}) has no {kind.replace('_', '-')} "
                             "located between its samples")
    interval = float(np.median(np.diff(throws[r].t)))
    if kind == "switch_on":
        j = supply.switch_on
        before, after = (supply.times[j - 1] if j > 0 else -np.inf), (supply.times[j + 2] if j + 2 < len(supply.times)
                                                                      else np.inf)
    else:
        j = supply.cut_off
        before, after = supply.times[j - 2], (supply.times[j + 1] if j + 1 < len(supply.times) else np.inf)
    samples = throws[r].t
    k = max(int(np.searchsorted(samples, t, side="right")) - 1, 0)      # the last sample before the event
    last, first = samples[k], samples[min(k + 1, len(samples) - 1)]
    lo = max(-EVENT_RANGE, 0.99 * (before - t) / interval, (last - t) / interval)
    hi = min(EVENT_RANGE, 0.99 * (after - t) / interval, 0.999 * (first - t) / interval)
    return Unknown(name, False, interval, lo, hi, kind, str(r))


def _sensor_term(name: str, scales: dict[str, float]) -> Unknown:
    kind, _, channel = name.partition(":")
    if kind not in NUISANCE:
        raise ParameterError(f"fit: {name!r}: a sensor term is {' or '.join(k + ':CHANNEL' for k in NUISANCE)}")
    if channel not in scales:
        raise ParameterError(f"fit: {name!r}: {channel!r} is not a fitted channel; fitted: {', '.join(scales)}")
    if kind == "offset":
        return Unknown(name, False, float(scales[channel]), -math.inf, math.inf, kind, channel)
    return Unknown(name, True, 1.0, math.log(GAIN_RANGE[0]), math.log(GAIN_RANGE[1]), kind, channel)


@dataclass
class Calibration:
    """The result of a fit: estimates with their uncertainty, identifiability and fit quality."""

    names: list[str]
    estimates: dict[str, float]
    std_errors: dict[str, float | None]
    ci95: dict[str, list[float]]
    correlation: np.ndarray
    rmse: dict[str, float]
    noise: dict[str, float]
    iterations: int
    converged: bool
    unidentifiable: list[str]
    combinations: list[dict]
    singular_values: list[float]
    chi2: float
    n_data: int
    params: SwitchParameters
    at_bounds: list[str] = field(default_factory=list)
    wall_s: float = 0.0
    profiles: dict = field(default_factory=dict)
    fitted: list[dict[str, np.ndarray]] = field(default_factory=list)   # per recording: the model at each sample
    static_stiffness: float | None = None                              # N/m, the fitted pair's, with static data
    phi: np.ndarray | None = None
    phi_covariance: np.ndarray | None = None
    adequacy: dict[str, ChannelAdequacy] = field(default_factory=dict)
    determined: list[dict] = field(default_factory=list)   # strongly correlated pairs: what the data fix
    warnings: list[str] = field(default_factory=list)
    searches: list[dict] = field(default_factory=list)      # each search run: how it started, its chi^2

    @property
    def adequate(self) -> bool:
        """Whether the fit explains every channel within its noise (``adequacy``)."""
        return all(c.adequate for c in self.adequacy.values())

    @property
    def inadequacy(self) -> str:
        """One line naming the channels the fit does not explain and their ratio ('' if none)."""
        return verdict(self.adequacy)

    @property
    def outliers(self) -> dict[str, dict]:
        return {name: {"count": c.outliers, "times": c.outlier_times} for name, c in self.adequacy.items()
                if c.outliers}

    def aic(self) -> float:
        return self.chi2 + 2 * len(self.names)

    def bic(self) -> float:
        return self.chi2 + len(self.names) * math.log(max(self.n_data, 1))

    def to_json(self) -> dict:
        """The machine-readable form (``calibrate --json``). Intervals are 95 % intervals only when
        the fit is adequate: otherwise ``ci95`` holds None and ``ci_if_adequate`` what they would be."""
        intervals = {"ci95": self.ci95} if self.adequate else \
            {"ci95": dict.fromkeys(self.ci95), "ci_if_adequate": self.ci95}
        return {"estimates": self.estimates, "std_errors": self.std_errors, **intervals,
                "adequate": self.adequate, "inadequacy": self.inadequacy,
                "adequacy": {name: {k: v for k, v in c.to_json().items() if k != "outlier_times"}
                             for name, c in self.adequacy.items()},
                "outliers": self.outliers, "determined_combinations": self.determined, "warnings": self.warnings,
                "searches": self.searches,
                "correlation": {a: {b: float(self.correlation[i, j]) for j, b in enumerate(self.names)}
                                for i, a in enumerate(self.names)},
                "rmse": self.rmse, "iterations": self.iterations, "converged": self.converged,
                "unidentifiable": self.unidentifiable, "combinations": self.combinations,
                "singular_values": self.singular_values, "noise": self.noise, "chi2": self.chi2,
                "n_data": self.n_data, "at_bounds": self.at_bounds, "profiles": self.profiles,
                "wall_s": self.wall_s}


# ----------------------------------------------------------------------------- the problem
@dataclass(frozen=True)
class Block:
    """One channel of one recording (or the static data, or a prior): model - data at its valid
    samples, d(model)/d phi, and the samples' times."""

    signal: str
    residual: np.ndarray
    jacobian: np.ndarray
    times: np.ndarray


def huber(e: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Residuals rescaled so their squares sum to Huber's loss, sign(e) sqrt(rho(e)), and the
    derivative of the rescaled residual by e. Beyond FAR noise levels the loss stays at its value
    there (the sample no longer pulls at all), so an absurd sample (1e300) cannot swamp chi^2's
    precision."""
    a = np.minimum(np.abs(e), FAR)
    big = a > HUBER
    root = np.sqrt(np.where(big, 2 * HUBER * a - HUBER**2, 1.0))
    slope = np.where(big, HUBER / root, 1.0)
    return np.where(big, np.sign(e) * root, e), np.where(np.abs(e) < FAR, slope, 0.0)


@dataclass
class Evaluation:
    """One evaluation of the model against the data: raw residual blocks, the model at every
    sample, the static stiffness, and the weighted (Huber-rescaled) e and J."""

    blocks: list[Block]
    outputs: list
    stiffness: float | None
    e: np.ndarray | None = None
    J: np.ndarray | None = None

    def weighted(self, noise: dict) -> Evaluation:
        """The same evaluation with its residuals divided by the noise levels and rescaled to
        Huber's loss (a prior's residual stays quadratic)."""
        es, Js = [], []
        for b in self.blocks:
            e, J = b.residual / noise[b.signal], b.jacobian / noise[b.signal]
            if not b.signal.startswith(PRIOR):
                e, slope = huber(e)
                J = J * slope[:, None]
            es.append(e)
            Js.append(J)
        return Evaluation(self.blocks, self.outputs, self.stiffness, np.concatenate(es), np.concatenate(Js))

    @property
    def chi2(self) -> float:
        return float(self.e @ self.e)

    def residuals_by_channel(self) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
        """{channel: [(residual, times), ...]} of the measured channels (no priors)."""
        out: dict[str, list] = {}
        for b in self.blocks:
            if not b.signal.startswith(PRIOR):
                out.setdefault(b.signal, []).append((b.residual, b.times))
        return out


_INTEGRATORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def sensitivity_integrator(model, directions: int, rtol: float, atol: float) -> SensitivityIntegrator:
    """One SensitivityIntegrator per model, direction count and tolerances, kept while the model lives
    (its CasADi integrators are built once per call size: fits and diagnoses reuse them)."""
    cache = _INTEGRATORS.setdefault(model, {})
    key = (directions, rtol, atol)
    if key not in cache:
        cache[key] = SensitivityIntegrator(model, directions, rtol, atol)
    return cache[key]


def _known_sizes(throw: MeasuredThrow, names: list[str]) -> np.ndarray | None:
    """The sizes of the directions of ``names`` in an earlier replay of the throw, if all are known."""
    if not names or any(n not in throw.direction_sizes for n in names):
        return None
    return np.array([throw.direction_sizes[n] for n in names])


def replay_accuracy(throws: list[MeasuredThrow], signal: str, settings: Settings = Settings()) -> float:
    """How closely a replay reproduces a channel: IDAS keeps each variable's local error within
    atol (relative to its nominal size) + rtol of its value, so a replay, or a recording made by
    the model itself, is exact only to about (rtol + atol) times the channel's size (the 99th
    percentile of |y|: no outlier sets it)."""
    size = max(float(np.nanpercentile(np.abs(th.signals[signal]), 99)) for th in throws if signal in th.signals)
    return (settings.rtol + settings.atol) * size


def recorded_noise(throws: list[MeasuredThrow], signal: str, settings: Settings = Settings()) -> float:
    """A channel's noise level over the recordings: the root mean square of each recording's own
    (``noise.noise_level``), at least the replay's accuracy (``replay_accuracy``): a noiseless
    recording is not reproduced more exactly than that."""
    levels = [th.noise[signal] for th in throws if signal in th.noise]
    return max(math.sqrt(float(np.mean(np.square(levels)))), replay_accuracy(throws, signal, settings), 1e-300)


class Problem:
    """Residuals e(phi) and their Jacobian for a set of throws and static data sharing parameters.

    priors: {parameter: standard deviation of ln theta (or theta / scale)} about its start value,
    each a pseudo-residual (how far a baseline may be off its file)."""

    def __init__(self, model, throws: list[MeasuredThrow], names: list[str], start: SwitchParameters | None = None,
                 static: StaticData | None = None, noise: dict | None = None, settings: Settings = Settings(),
                 bounds: dict | None = None, priors: dict[str, float] | None = None):
        if not throws and static is None:
            raise ParameterError("calibrate: give at least one recording or static data")
        self.model, self.throws, self.static, self.settings = model, list(throws), static, settings
        self.start = model.params if start is None else start
        self.signals = list(dict.fromkeys(s for th in self.throws for s in th.signals))
        given = dict(noise or {})
        for key, value in given.items():
            if key not in self.signals and key != STATIC:
                raise ParameterError(f"noise: {key!r} is not a fitted signal; fitted: {', '.join(self.signals)}")
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ParameterError(f"noise[{key!r}] = {value!r} must be a finite standard deviation > 0")
        self.noise = {s: float(given.get(s, recorded_noise(self.throws, s, settings))) for s in self.signals}
        self.resolution = {s: max(resolution(th.signals[s]) for th in self.throws if s in th.signals)
                           for s in self.signals}
        self.floor = {s: replay_accuracy(self.throws, s, settings) for s in self.signals}
        if static is not None:
            self.noise[STATIC] = float(given.get(STATIC, max(1e-3 * np.max(np.abs(static.force)), 1e-12)))
        names = list(names)
        regular = iter(unknowns([n for n in names if n.partition(":")[0] not in EVENTS], self.start, bounds,
                                {s: self.noise[s] for s in self.signals}))
        self.unknowns = [event_unknown(n, self.throws) if n.partition(":")[0] in EVENTS else next(regular)
                         for n in names]
        if len(set(names)) < len(names):
            raise ParameterError(f"fit: {next(n for n in names if names.count(n) > 1)!r} is named twice")
        self.p0 = model.parameter_vector(self.start)
        self._physical = [j for j, u in enumerate(self.unknowns) if u.kind == "parameter"]
        self._index = [model.parameters.index(self.unknowns[j].name) for j in self._physical]
        self._sensor = {(u.kind, u.channel): j for j, u in enumerate(self.unknowns) if u.kind in NUISANCE}
        self._events = {(EVENTS.index(u.kind), int(u.channel)): j for j, u in enumerate(self.unknowns)
                        if u.kind in EVENTS}
        self.priors = dict(priors or {})
        for name, sd in self.priors.items():
            if name not in names:
                raise ParameterError(f"prior: {name!r} is not fitted")
            self.noise[PRIOR + name] = float(sd)
        directions = len(self._physical) + (len(EVENTS) if self._events else 0)
        self._integrator = sensitivity_integrator(model, directions, settings.rtol, settings.atol) \
            if self.throws else None
        physical = [self.unknowns[j].name for j in self._physical]
        self.replays = [Replay(model, th, self._integrator, sizes=None if self._events else _known_sizes(th, physical))
                        for th in self.throws]
        self._plain: list[Replay] | None = None      # the same replays without sensitivities (built on first use)
        self._loose: list[Replay] | None = None      # and with them at settings.jacobian_tol
        self._known: tuple[bytes, list[np.ndarray]] | None = None   # the last plain replays' p and outputs
        self._stiffness = PairStiffness(model.n_elements, model.mesh.bars, model.mesh.tapered) if static else None
        self._pool = None
        self.evaluations = 0

    def phi0(self) -> np.ndarray:
        out = np.zeros(len(self.unknowns))                   # a sensor term starts at gain 1, offset 0
        for j, i in zip(self._physical, self._index, strict=True):
            u = self.unknowns[j]
            out[j] = min(max(u.to_phi(self.p0[i]), u.lo), u.hi)
        return out

    def parameters(self, phi: np.ndarray) -> np.ndarray:
        p = self.p0.copy()
        p[self._index] = [self.unknowns[j].to_theta(phi[j]) for j in self._physical]
        return p

    def switch_parameters(self, phi: np.ndarray) -> SwitchParameters:
        return self.start.replace(**{self.unknowns[j].name: self.unknowns[j].to_theta(phi[j]) for j in self._physical})

    def seeds(self, phi: np.ndarray) -> np.ndarray:
        """d p / d phi of the model parameters: one column per fitted model parameter."""
        S = np.zeros((len(self.p0), len(self._physical)))
        for c, (j, i) in enumerate(zip(self._physical, self._index, strict=True)):
            S[i, c] = self.unknowns[j].dtheta_dphi(phi[j])
        return S

    def _sensor_values(self, phi, channel: str) -> tuple[float, float, int | None, int | None]:
        """(gain, offset, index of the gain in phi, index of the offset) of a channel's sensor."""
        jg, jo = self._sensor.get(("gain", channel)), self._sensor.get(("offset", channel))
        gain = self.unknowns[jg].to_theta(phi[jg]) if jg is not None else 1.0
        offset = self.unknowns[jo].to_theta(phi[jo]) if jo is not None else 0.0
        return gain, offset, jg, jo

    def raw(self, phi: np.ndarray, jacobian: bool = True) -> tuple[list[Block], list[dict[str, np.ndarray]],
                                                                   float | None]:
        """Residual blocks over valid samples, unweighted; the model of each recorded signal (the
        sensor's gain and offset applied) at every sample; the pair's static stiffness (or None).
        jacobian=False: the throws integrated without sensitivities (the model parameters' columns of
        their Jacobians zero)."""
        p, S = self.parameters(phi), self.seeds(phi)
        self.evaluations += 1
        n = len(self.unknowns)
        blocks, outputs, stiffness = [], [], None
        shifts = self._shifts(phi)
        k = len(self._physical)
        replays = self._replays(p, S, shifts) if jacobian else self._plain_replays(p, S, shifts)
        for r, (th, (Y, dY)) in enumerate(zip(self.throws, replays, strict=True)):
            recorded = {}
            for j, name in enumerate(th.signals):
                gain, offset, jg, jo = self._sensor_values(phi, name)
                data = th.signals[name]
                ok = ~np.isnan(data)
                recorded[name] = gain * Y[:, j] + offset
                D = np.zeros((int(ok.sum()), n))
                D[:, self._physical] = gain * dY[ok, j, :k]
                for e in range(len(EVENTS)):                  # a shift phi (intervals) moves y by dY per interval
                    if (e, r) in self._events:
                        D[:, self._events[e, r]] = gain * dY[ok, j, k + e]
                if jg is not None:
                    D[:, jg] = Y[ok, j] * self.unknowns[jg].dtheta_dphi(phi[jg])
                if jo is not None:
                    D[:, jo] = self.unknowns[jo].scale
                blocks.append(Block(name, recorded[name][ok] - data[ok], D, th.t[ok]))
            outputs.append(recorded)
        if self.static is not None:
            stiffness, dk = self._stiffness(p)
            D = np.zeros((len(self.static.toe), n))
            D[:, self._physical] = np.outer(self.static.toe, dk @ S)
            blocks.append(Block(STATIC, stiffness * self.static.toe - self.static.force, D,
                                np.arange(len(self.static.toe), dtype=float)))
        start = self.phi0()
        for name in self.priors:
            j = [u.name for u in self.unknowns].index(name)
            row = np.zeros((1, n))
            row[0, j] = 1.0
            blocks.append(Block(PRIOR + name, np.array([phi[j] - start[j]]), row, np.zeros(1)))
        return blocks, outputs, stiffness

    def _shifts(self, phi) -> list | None:
        """Per recording, how far each of its EVENTS is moved (sample intervals); None if none is fitted."""
        if not self._events:
            return None
        return [tuple(float(phi[self._events[e, r]]) if (e, r) in self._events else 0.0 for e in range(len(EVENTS)))
                for r in range(len(self.throws))]

    def _replays(self, p, S, shifts=None):
        if self._pool is not None:
            return self._pool.evaluate(p, S, shifts)
        tol = self.settings.jacobian_tol
        if tol is not None and shifts is None and self._known is not None and self._known[0] == p.tobytes():
            if self._loose is None:
                names = [self.unknowns[j].name for j in self._physical]
                loose = sensitivity_integrator(self.model, len(self._physical), tol, tol)
                self._loose = [Replay(self.model, th, loose, r, _known_sizes(th, names))
                               for th, r in zip(self.throws, self.replays, strict=True)]
            replays = self._loose
            out = [(Y, r.evaluate(p, S)[1]) for Y, r in zip(self._known[1], replays, strict=True)]
        else:
            replays = self.replays
            out = [r.evaluate(p, S, None if shifts is None else shifts[i]) for i, r in enumerate(replays)]
        names = [self.unknowns[j].name for j in self._physical]
        for th, r in zip(self.throws, replays, strict=True):   # the physical directions' (events' follow them)
            th.direction_sizes.update(zip(names, r.sizes[:len(names)], strict=True))
        return out

    def _plain_replays(self, p, S, shifts=None):
        """The throws' outputs without sensitivities (several times cheaper), with zero derivatives."""
        if self._pool is not None:                   # the workers hold integrators with sensitivities only
            return self._replays(p, S, shifts)
        if self._plain is None:
            plain = sensitivity_integrator(self.model, 0, self.settings.rtol, self.settings.atol)
            self._plain = [Replay(self.model, th, plain, r) for th, r in zip(self.throws, self.replays, strict=True)]
        outputs = [r.evaluate(p, S[:, :0], None if shifts is None else shifts[i])[0]
                   for i, r in enumerate(self._plain)]
        self._known = (p.tobytes(), outputs)
        columns = S.shape[1] + (len(EVENTS) if self._events else 0)   # as the replays' with sensitivities
        return [(Y, np.zeros((*Y.shape, columns))) for Y in outputs]

    def residuals(self, phi: np.ndarray, noise: dict | None = None, jacobian: bool = True) -> Evaluation:
        """The weighted residuals e and their Jacobian J at phi (with everything raw() gives);
        jacobian=False: the throws integrated without sensitivities, for chi^2 (J's model-parameter
        columns zero)."""
        return Evaluation(*self.raw(phi, jacobian)).weighted(self.noise if noise is None else noise)

    def start_workers(self) -> None:
        """Spread the recordings over settings.workers processes (after the integrators are built)."""
        if self.settings.workers > 1 and len(self.replays) > 1 and self._pool is None:
            from .parallel import ReplayPool
            self._pool = ReplayPool(self.replays, self.settings.workers)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None


# ----------------------------------------------------------------------------- Levenberg-Marquardt
@dataclass
class _Search:
    phi: np.ndarray
    at: Evaluation
    iterations: int = 0          # accepted steps
    converged: bool = False
    stopped: bool = False        # ended by ``stop`` before converging


def levenberg_marquardt(problem: Problem, phi: np.ndarray, free: np.ndarray | None = None,
                        noise: dict | None = None, first: Evaluation | None = None, progress=None,
                        stop=None) -> _Search:
    """Minimise |e(phi)|^2 over the free components of phi (others held), projected onto the bounds.

    Converged when a full Gauss-Newton step would gain less than chi2_tol, or when no damped step
    lowers chi^2 while the full step would gain less than STALL_GAIN: the replays reproduce chi^2
    only to their integration tolerance, and a gain of STALL_GAIN is a move of at most
    sqrt(STALL_GAIN) = 0.5 standard errors along any direction.

    first: the evaluation at phi if already made; progress(text): told of each accepted step;
    stop(chi2, gain): whether to end the search where it stands (gain: what a full Gauss-Newton
    step would lower chi^2 by), asked before each step."""
    s = problem.settings
    free = np.ones(len(phi), bool) if free is None else free
    lo, hi = np.array([u.lo for u in problem.unknowns]), np.array([u.hi for u in problem.unknowns])
    search = _Search(phi.copy(), first if first is not None else problem.residuals(phi, noise))
    cost, lam, nu = search.at.chi2, 1e-3, 2.0
    for _ in range(s.max_iterations):
        Jf = search.at.J[:, free]
        g, H = Jf.T @ search.at.e, Jf.T @ Jf
        gain = float(g @ (np.linalg.pinv(H) @ g))
        if gain < s.chi2_tol:                   # a full Gauss-Newton step would gain nothing
            search.converged = True
            return search
        if stop is not None and stop(cost, gain):
            search.stopped = True
            return search
        D = np.diag(np.maximum(np.diag(H), 1e-12 * max(float(np.max(np.diag(H))), 1e-300)))
        while True:
            step = np.linalg.solve(H + lam * D, -g)
            step *= min(1.0, MAX_STEP / float(np.max(np.abs(step))))   # at most a factor e^2 per step
            trial = search.phi.copy()
            trial[free] = np.clip(search.phi[free] + step, lo[free], hi[free])
            taken = trial[free] - search.phi[free]
            predicted = -(2 * g @ taken + taken @ H @ taken)
            if not np.any(taken) or predicted <= 0:      # held by the bounds
                search.converged = True
                return search
            try:                       # a trial's chi^2 needs no sensitivities: only an accepted step's does
                cost_t = problem.residuals(trial, noise, jacobian=False).chi2
                rho = (cost - cost_t) / predicted
                if rho > 1e-4:
                    at = problem.residuals(trial, noise)
                    cost_t = at.chi2
                    break
            except SimulationError:
                pass
            lam, nu = lam * nu, nu * 2
            if lam > 1e16:                      # no step lowers chi^2: within its noise if the gain is that small
                search.converged = gain < STALL_GAIN
                return search
        search.phi, search.at, cost = trial, at, cost_t
        search.iterations += 1
        if progress:
            progress(f"iteration {search.iterations}: chi2 {cost:.6g}, "
                     f"largest step {float(np.max(np.abs(taken))):.2e}, damping {lam:.1e}")
        lam, nu = lam * max(1 / 3, 1 - (2 * rho - 1) ** 3), 2.0
        if float(np.max(np.abs(taken))) < s.xtol:
            search.converged = True
            return search
    return search


# ----------------------------------------------------------------------------- the fit
def calibrate(model, throws: list[MeasuredThrow], fit, start: SwitchParameters | None = None,
              static: StaticData | None = None, noise: dict | None = None, settings: Settings = Settings(),
              progress=None) -> Calibration:
    """Fit the parameters ``fit`` (names; sensor terms as "offset:current", "gain:toe_a") to the
    throws and static data; returns a Calibration (with its adequacy: whether it explains the data).

    With L_m, the times of the supplies' switch-ons and cut-offs are fitted too (``event_terms``,
    unless named): the few samples of the inrush and of the decay after the cut-off that determine
    L_m determine those instants with it, and an instant held where the supply placed it (from
    three samples) would leave its error out of the intervals.

    Raises ParameterError for a parameter with no influence on the data, ConvergenceError if
    the search does not converge (nothing of a half-done fit is returned).
    """
    wall = time.perf_counter()
    fit = list(fit)
    if not fit:
        raise ParameterError("fit: name at least one parameter to fit")
    if "L_m" in fit:
        fit += [n for n in event_terms(throws) if n not in fit]
    problem = Problem(model, throws, fit, start, static, noise, settings)
    try:
        phi = problem.phi0()
        first = problem.residuals(phi)
        _check_influence(problem, first.J)
        if progress:
            progress(f"fitting {', '.join(fit)} to {len(problem.throws)} recording(s)"
                     + (f" and {static.source}" if static is not None else "")
                     + f": {len(first.e)} residuals, chi2 {first.chi2:.6g} at the start")
        problem.start_workers()
        search, searches = best_search(problem, phi, first, progress)
        if static is not None and STATIC not in (noise or {}) and search.converged:
            search = _static_noise(problem, search, progress)
        if not search.converged:
            raise ConvergenceError(f"calibrate: the fit did not converge in {settings.max_iterations} iterations "
                                   f"(last estimates: {_format(problem, search.phi)}); try other starting values "
                                   "(--params) or fewer parameters")
        result = summarise(problem, search.phi, search.at, sum(s["iterations"] for s in searches))
    finally:
        problem.close()
    result.searches = searches
    result.warnings = _warnings(problem, noise)
    result.wall_s = time.perf_counter() - wall
    return result


def _static_noise(problem: Problem, search: _Search, progress=None) -> _Search:
    """Static data (a few rows, no time series to take differences of) carry no noise level of
    their own: unless given, it is the regression estimate sigma^2 = RSS / (N_F - n N_F / N), and
    the fit is repeated under it until it settles."""
    for _ in range(4):
        block = next(b for b in search.at.blocks if b.signal == STATIC)
        n_total = sum(len(b.residual) for b in search.at.blocks)
        dof = len(block.residual) * (1 - len(problem.unknowns) / n_total)
        level = math.sqrt(float(block.residual @ block.residual) / dof) if dof > 0 else 0.0
        if level <= 0:
            return search
        change = abs(level / problem.noise[STATIC] - 1)
        problem.noise[STATIC] = level
        search = levenberg_marquardt(problem, search.phi, first=search.at.weighted(problem.noise))
        if progress:
            progress(f"static data's noise from their residuals: {level:.4g} N; refit")
        if change < 0.01:
            break
    return search


def _warnings(problem: Problem, noise: dict | None) -> list[str]:
    """What the user should know about the fit beyond its numbers."""
    out = []
    if problem.static is not None and STATIC not in (noise or {}):
        out.append("the static data's noise was estimated from their own residuals (no repeated measurements): "
                   "their adequacy is not tested; give --noise force=STD to test it")
    stepped = [th.source for th in problem.throws if th.supply.tolerance == 0.0]
    if stepped and "R_m" in [u.name for u in problem.unknowns]:
        out.append(f"no supply voltage recorded in {', '.join(stepped)}: the fitted R_m includes the supply's "
                   "internal resistance and the leads' (record the voltage at the machine to separate them)")
    return out


def best_search(problem: Problem, phi: np.ndarray, first: Evaluation, progress=None) -> tuple[_Search, list[dict]]:
    """The search from phi, and, if it ends at a bound or does not explain the data, a staged one
    (the sensor terms and the better-determined half of the parameters first, then all) from the
    same start: the converged one of lower chi^2 (and a log of both)."""
    direct = levenberg_marquardt(problem, phi, first=first, progress=progress)
    log = [{"search": "direct", "chi2": direct.at.chi2, "iterations": direct.iterations,
            "converged": direct.converged}]
    physical = np.array([u.kind == "parameter" for u in problem.unknowns])
    if not problem.settings.staged or physical.sum() < 2 or (direct.converged and _explains(problem, direct)):
        return direct, log
    se = np.sqrt(np.diag(np.linalg.pinv(first.J.T @ first.J)))
    order = np.argsort(np.where(physical, se, -np.inf))        # sensor terms first, then the best determined
    free = np.zeros(len(phi), bool)
    free[order[:int((~physical).sum()) + max(1, int(physical.sum()) // 2)]] = True
    if progress:
        progress("the direct search ended " + ("at a bound" if direct.converged else "unconverged")
                 + " or without explaining the data; a staged search: "
                 + ", ".join(u.name for u, f in zip(problem.unknowns, free, strict=True) if f) + " first")
    stage = levenberg_marquardt(problem, phi, free, first=first, progress=progress)
    staged = levenberg_marquardt(problem, stage.phi, first=stage.at, progress=progress)
    log.append({"search": "staged", "chi2": staged.at.chi2, "iterations": stage.iterations + staged.iterations,
                "converged": staged.converged})
    runs = [r for r in (direct, staged) if r.converged] or [direct]
    return min(runs, key=lambda r: r.at.chi2), log


def _explains(problem: Problem, search: _Search) -> bool:
    """Whether a search's end lies inside every bound and explains every channel."""
    lo, hi = np.array([u.lo for u in problem.unknowns]), np.array([u.hi for u in problem.unknowns])
    held = np.array([u.kind not in EVENTS for u in problem.unknowns])     # an event at a sample is no warning
    inside = not np.any(held & (np.isclose(search.phi, lo) | np.isclose(search.phi, hi)))
    channels = adequacy(search.at.residuals_by_channel(), problem.noise, problem.resolution, problem.floor)
    return inside and all(c.adequate for c in channels.values())


def _check_influence(problem: Problem, J: np.ndarray) -> None:
    norms = np.linalg.norm(J, axis=0)
    for u, norm in zip(problem.unknowns, norms, strict=True):
        if norm < NO_INFLUENCE:
            raise ParameterError(f"fit: parameter {u.name!r} has no influence on the data at its starting value "
                                 f"(its sensitivity is {norm:.1e}); it cannot be fitted from these measurements")


def _format(problem: Problem, phi) -> str:
    return ", ".join(f"{u.name} = {u.to_theta(f):.6g}" for u, f in zip(problem.unknowns, phi, strict=True))


def summarise(problem: Problem, phi, at: Evaluation, iterations: int, converged: bool = True) -> Calibration:
    """Estimates, covariance, intervals, correlation, identifiability and adequacy at phi (evaluated: ``at``)."""
    e, J = at.e, at.J
    names = [u.name for u in problem.unknowns]
    _, sv, Vt = np.linalg.svd(J, full_matrices=False)
    inv_sv = 1.0 / np.maximum(sv, 1e-150)                 # a zero singular value: a variance of 1e300
    cov = (Vt.T * inv_sv**2) @ Vt
    se_phi = np.sqrt(np.diag(cov))
    std = np.outer(se_phi, se_phi)
    correlation = np.where(std > 0, cov / np.where(std > 0, std, 1.0), 0.0)
    estimates, std_errors, ci95, at_bounds = {}, {}, {}, []
    for j, (u, f) in enumerate(zip(problem.unknowns, phi, strict=True)):
        estimates[u.name] = u.to_theta(f)
        std_errors[u.name] = float(u.dtheta_dphi(f) * se_phi[j]) if se_phi[j] < MAX_SE else None
        lo, hi = max(f - Z95 * se_phi[j], u.lo), min(f + Z95 * se_phi[j], u.hi)   # clipped to the range
        ci95[u.name] = [float(u.to_theta(lo)), float(u.to_theta(hi))]
        if u.kind not in EVENTS and (np.isclose(f, u.lo) or np.isclose(f, u.hi)):
            at_bounds.append(u.name)
    combinations, involved = [], set()
    for k in range(len(sv)):
        if inv_sv[k] > MAX_LN_ERROR:
            v = Vt[k] / np.max(np.abs(Vt[k]))
            combinations.append({"parameters": {n: float(c) for n, c in zip(names, v, strict=True) if abs(c) > 0.05},
                                 "expression": _expression(problem.unknowns, v),
                                 "std_error": float(inv_sv[k]) if inv_sv[k] < MAX_SE else None})
            involved |= {n for n, c in zip(names, v, strict=True) if abs(c) >= INVOLVED}
    unidentifiable = [n for n, s in zip(names, se_phi, strict=True) if s > MAX_LN_ERROR or n in involved]
    noise = {s: v for s, v in problem.noise.items() if not s.startswith(PRIOR)}
    channels = adequacy(at.residuals_by_channel(), noise, problem.resolution, problem.floor)
    rmse = {name: c.rms_residual for name, c in channels.items()}          # without the outliers
    return Calibration(names, estimates, std_errors, ci95, correlation, rmse, noise, iterations,
                       converged, unidentifiable, combinations, [float(s) for s in sv], float(e @ e), len(e),
                       problem.switch_parameters(phi), at_bounds, fitted=at.outputs, static_stiffness=at.stiffness,
                       phi=np.array(phi), phi_covariance=cov, adequacy=channels,
                       determined=determined_pairs(problem.unknowns, phi, Vt, inv_sv, correlation))


def determined_pairs(unknowns_: list[Unknown], phi, Vt: np.ndarray, inv_sv: np.ndarray,
                     correlation: np.ndarray) -> list[dict]:
    """Each pair correlated beyond STRONG as the combination a phi_i + b phi_j of least variance
    (the data's direction; scaled so its largest coefficient is 1), with its value and 95 % interval
    (in theta: prod theta^c for logarithmic parameters). The variance is taken over the directions
    the data bound (standard error below MAX_SE): an unbounded direction (E / I from static data
    alone) would swamp the pair's covariance in rounding, and the combination is then the one
    direction of the pair that is bounded."""
    bounded = inv_sv < MAX_SE
    cov = (Vt[bounded].T * inv_sv[bounded] ** 2) @ Vt[bounded]
    out = []
    for i, j in zip(*np.triu_indices(len(unknowns_), 1), strict=True):
        if abs(correlation[i, j]) <= STRONG:
            continue
        values, vectors = np.linalg.eigh(cov[np.ix_([i, j], [i, j])])
        k = 1 if values[0] <= 1e-12 * values[1] else 0       # a pair with one bounded direction: that one
        v = vectors[:, k]
        c = v / v[np.argmax(np.abs(v))]
        se = math.sqrt(max(values[k], 0.0)) / float(np.max(np.abs(v)))
        centre = float(c @ phi[[i, j]])
        log = unknowns_[i].log and unknowns_[j].log
        show = math.exp if log else float
        out.append({"parameters": [unknowns_[i].name, unknowns_[j].name], "correlation": float(correlation[i, j]),
                    "coefficients": [float(c[0]), float(c[1])],
                    "expression": _expression([unknowns_[i], unknowns_[j]], c),
                    "value": show(centre), "std_error": se,
                    "ci95": [show(centre - Z95 * se), show(centre + Z95 * se)]})
    return out


def _expression(unknowns, v) -> str:
    """A direction of phi as the product (or sum) of parameters it moves."""
    parts = []
    for u, c in zip(unknowns, v, strict=True):
        if abs(c) > 0.05:
            parts.append(f"{u.name}^{c:+.2f}" if u.log else f"{c:+.2f} {u.name}/{u.scale:g}")
    return " * ".join(parts)


# ----------------------------------------------------------------------------- profile likelihood
def profile_likelihood(model, throws, result: Calibration, name: str, start: SwitchParameters | None = None,
                       static: StaticData | None = None, points: int = 7, width: float = 3.0,
                       settings: Settings = Settings()) -> dict:
    """chi^2 with ``name`` fixed on a grid of ``points`` values across +- width standard errors and
    every other fitted parameter refitted; the 95 % profile interval is where chi^2 rises by 3.84.

    The noise levels stay those of the fit. Returns {"values", "delta_chi2", "ci95", "wald_ci95"}.
    """
    if name not in result.names:
        raise ParameterError(f"profile: {name!r} was not fitted; fitted: {', '.join(result.names)}")
    problem = Problem(model, throws, result.names, start, static, dict(result.noise),
                      dataclasses.replace(settings, workers=settings.workers))
    try:
        j = result.names.index(name)
        u = problem.unknowns[j]
        se = math.sqrt(result.phi_covariance[j, j])
        half = width * min(se, 1.0)
        grid = np.clip(result.phi[j] + np.linspace(-half, half, points), u.lo, u.hi)
        free = np.ones(len(result.names), bool)
        free[j] = False
        values = np.empty(points)
        middle = int(np.argmin(np.abs(grid - result.phi[j])))
        for side in (range(middle, points), range(middle, -1, -1)):   # outward, each from its neighbour
            phi = result.phi.copy()
            for idx in side:
                phi[j] = grid[idx]
                if free.any():
                    search = levenberg_marquardt(problem, phi, free)
                    phi, values[idx] = search.phi, search.at.chi2
                else:
                    values[idx] = problem.residuals(phi).chi2
        chi2 = values - result.chi2
    finally:
        problem.close()
    thetas = np.array([u.to_theta(f) for f in grid])
    return {"values": thetas.tolist(), "delta_chi2": chi2.tolist(), "ci95": _crossings(thetas, chi2),
            "wald_ci95": result.ci95[name]}


def _crossings(x: np.ndarray, d: np.ndarray) -> list[float | None]:
    """Where d (smallest near its minimum) rises through CHI2_95 on either side (None if it does not)."""
    k = int(np.argmin(d))

    def cross(a: int, b: int) -> float:
        return float(x[a] + (x[b] - x[a]) * (CHI2_95 - d[a]) / (d[b] - d[a]))
    left = next((cross(i, i - 1) for i in range(k, 0, -1) if d[i] < CHI2_95 <= d[i - 1]), None)
    right = next((cross(i, i + 1) for i in range(k, len(x) - 1) if d[i] < CHI2_95 <= d[i + 1]), None)
    return [left, right]
