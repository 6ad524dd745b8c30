"""Weighted nonlinear least squares of model parameters against measured throws and static data.

For recordings r, signals s and valid samples i, and static rows j, the residuals are

    e_rsi = (y_s(t_i; theta) - y_rsi) / sigma_s,      e_j = (k(theta) d_j - F_j) / sigma_F,

and theta minimises chi^2 = sum e^2 (the likelihood of Gaussian noise of standard deviation
sigma_s per signal). Each fitted parameter is searched as phi = ln theta where it is positive
(so a step is a relative change, and bounds from the parameter table become ln bounds), else
as theta / scale. The Jacobian d e / d phi is exact: forward sensitivities of the replayed throws
(``replay``) and the derivative of the static stiffness (``static``). The search is
Levenberg-Marquardt (Gauss-Newton with Marquardt's diagonal damping, Nielsen's update of the
damping, steps projected onto the bounds); a recording gives thousands of residuals for a few
parameters, so Gauss-Newton's J^T J is the Hessian's good approximation and IDAS's forward
sensitivities are cheaper than a multiple-shooting NLP over the 165 states.

Noise levels not given are estimated: first from each signal's own second differences
(``replay.noise_level``), then, after each fit, from the residuals, sigma_s^2 = RSS_s / (N_s -
n N_s / N), and the fit is repeated until they settle.

Uncertainty: with J = U S V^T at the optimum, Cov(phi) = V S^-2 V^T; standard errors and 95 %
intervals follow (in theta: exp(phi +- 1.96 se) for a logarithmic parameter, clipped to its
range). A direction v_k of parameter space whose standard error 1/s_k exceeds ``MAX_LN_ERROR``
(the data cannot pin that combination, prod theta_i^v_ik, within a factor of two at 95 %) is
reported as undetermined, and the parameters that take part in it (|v_ik| >= 0.3 of its largest
component) or whose own interval is that wide as unidentifiable.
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
from .replay import MeasuredThrow, Replay
from .static import PairStiffness, StaticData

Z95 = 1.959963984540054          # two-sided 95 % normal quantile
CHI2_95 = 3.841458820694124       # 95 % quantile of chi^2 with one degree of freedom
MAX_LN_ERROR = math.log(2) / Z95  # a combination known worse than a factor of 2 at 95 % is unidentifiable
NO_INFLUENCE = 1e-6               # |d chi / d phi| below this: the parameter does not reach the data
INVOLVED = 0.3                    # a parameter with this share of an undetermined combination is not determined
MAX_SE = 1e6                      # a standard error (in ln units) beyond this is reported as none: unbounded
MAX_STEP = 2.0                    # the largest step of one iteration in phi (a factor e^2 for ln theta)
CHI2_TOL = 1e-3                   # converged when a Gauss-Newton step would lower chi^2 by less than this
STATIC = "force"                  # the static data's signal name


class ConvergenceError(SwitchCasadiError):
    """The least-squares search did not converge (the CLI's exit status 3)."""


@dataclass(frozen=True)
class Settings:
    """How the fit runs. rtol, atol: of the replays' integration (atol relative to each variable's
    nominal size); max_iterations of one search; xtol: the search ends when no parameter moves by
    more than this (relative); workers: processes for the recordings (1: in this process);
    noise_rounds: refits after re-estimating the noise levels from the residuals."""

    rtol: float = 1e-6
    atol: float = 1e-6
    max_iterations: int = 40
    xtol: float = 1e-7
    workers: int = 1
    noise_rounds: int = 4


@dataclass(frozen=True)
class Unknown:
    """A fitted parameter: phi = ln(theta) if log else theta / scale; bounds in phi."""

    name: str
    log: bool
    scale: float
    lo: float
    hi: float

    def to_phi(self, theta: float) -> float:
        return math.log(theta) if self.log else theta / self.scale

    def to_theta(self, phi: float) -> float:
        return math.exp(phi) if self.log else phi * self.scale

    def dtheta_dphi(self, phi: float) -> float:
        return math.exp(phi) if self.log else self.scale


def unknowns(names, start: SwitchParameters, bounds: dict | None = None) -> list[Unknown]:
    """The fitted parameters with their transformation and bounds: the parameter table's range,
    narrowed to bounds[name] = (lo, hi) where given."""
    table = {row["name"]: row for row in describe()}
    bounds = bounds or {}
    out = []
    for name in names:
        if name not in table:
            raise ParameterError(f"fit: unknown parameter {name!r}; known: {', '.join(table)}")
        if names.count(name) > 1:
            raise ParameterError(f"fit: {name!r} is named twice")
        row, value = table[name], float(getattr(start, name))
        lo, hi = bounds.get(name, (row["lo"], row["hi"]))
        lo, hi = max(lo, row["lo"]), min(hi, row["hi"])
        if row["lo"] >= 0 and value > 0:
            out.append(Unknown(name, True, 1.0, math.log(lo) if lo > 0 else -math.inf, math.log(hi)))
        else:
            scale = abs(value) if value != 0 else 1.0
            out.append(Unknown(name, False, scale, lo / scale, hi / scale))
    return out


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

    def aic(self) -> float:
        return self.chi2 + 2 * len(self.names)

    def bic(self) -> float:
        return self.chi2 + len(self.names) * math.log(max(self.n_data, 1))

    def to_json(self) -> dict:
        """The machine-readable form (``calibrate --json``)."""
        return {"estimates": self.estimates, "std_errors": self.std_errors, "ci95": self.ci95,
                "correlation": {a: {b: float(self.correlation[i, j]) for j, b in enumerate(self.names)}
                                for i, a in enumerate(self.names)},
                "rmse": self.rmse, "iterations": self.iterations, "converged": self.converged,
                "unidentifiable": self.unidentifiable, "combinations": self.combinations,
                "singular_values": self.singular_values, "noise": self.noise, "chi2": self.chi2,
                "n_data": self.n_data, "at_bounds": self.at_bounds, "profiles": self.profiles,
                "wall_s": self.wall_s}


# ----------------------------------------------------------------------------- the problem
@dataclass
class Evaluation:
    """One evaluation of the model against the data: raw residual blocks (signal, model - data,
    d(model)/d phi), the model at every sample, the static stiffness, and the weighted e and J."""

    blocks: list
    outputs: list
    stiffness: float | None
    e: np.ndarray | None = None
    J: np.ndarray | None = None

    def weighted(self, noise: dict) -> Evaluation:
        """The same evaluation with its residuals divided by the noise levels."""
        e = np.concatenate([r / noise[s] for s, r, _ in self.blocks])
        J = np.concatenate([d / noise[s] for s, _, d in self.blocks])
        return Evaluation(self.blocks, self.outputs, self.stiffness, e, J)

    @property
    def chi2(self) -> float:
        return float(self.e @ self.e)


_INTEGRATORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def sensitivity_integrator(model, directions: int, rtol: float, atol: float) -> SensitivityIntegrator:
    """One SensitivityIntegrator per model, direction count and tolerances, kept while the model lives
    (its CasADi integrators are built once per call size: fits and diagnoses reuse them)."""
    cache = _INTEGRATORS.setdefault(model, {})
    key = (directions, rtol, atol)
    if key not in cache:
        cache[key] = SensitivityIntegrator(model, directions, rtol, atol)
    return cache[key]


class Problem:
    """Residuals e(phi) and their Jacobian for a set of throws and static data sharing parameters."""

    def __init__(self, model, throws: list[MeasuredThrow], names: list[str], start: SwitchParameters | None = None,
                 static: StaticData | None = None, noise: dict | None = None, settings: Settings = Settings(),
                 bounds: dict | None = None):
        if not throws and static is None:
            raise ParameterError("calibrate: give at least one recording or static data")
        self.model, self.throws, self.static, self.settings = model, list(throws), static, settings
        self.start = model.params if start is None else start
        self.unknowns = unknowns(list(names), self.start, bounds)
        self.p0 = model.parameter_vector(self.start)
        self._index = [model.parameters.index(u.name) for u in self.unknowns]
        self.signals = list(dict.fromkeys(s for th in self.throws for s in th.signals))
        given = dict(noise or {})
        for key, value in given.items():
            if key not in self.signals and key != STATIC:
                raise ParameterError(f"noise: {key!r} is not a fitted signal; fitted: {', '.join(self.signals)}")
            if not (isinstance(value, int | float) and value > 0):
                raise ParameterError(f"noise[{key!r}] = {value!r} must be a standard deviation > 0")
        self.fixed_noise = set(given)
        self.noise = {s: float(given.get(s, self._data_noise(s))) for s in self.signals}
        if static is not None:
            self.noise[STATIC] = float(given.get(STATIC, max(1e-3 * np.max(np.abs(static.force)), 1e-12)))
        self._integrator = sensitivity_integrator(model, len(self.unknowns), settings.rtol, settings.atol) \
            if self.throws else None
        self.replays = [Replay(model, th, self._integrator) for th in self.throws]
        self._stiffness = PairStiffness(model.n_elements, model.mesh.bars, model.mesh.tapered) if static else None
        self._pool = None
        self.evaluations = 0

    def _data_noise(self, signal: str) -> float:
        levels = [th.noise[signal] for th in self.throws if signal in th.noise]
        peak = max(float(np.nanmax(np.abs(th.signals[signal]))) for th in self.throws if signal in th.signals)
        return max(math.sqrt(float(np.mean(np.square(levels)))), 1e-9 * max(peak, 1e-30))

    def phi0(self) -> np.ndarray:
        return np.array([min(max(u.to_phi(self.p0[i]), u.lo), u.hi) for u, i in zip(self.unknowns, self._index,
                                                                                   strict=True)])

    def parameters(self, phi: np.ndarray) -> np.ndarray:
        p = self.p0.copy()
        p[self._index] = [u.to_theta(f) for u, f in zip(self.unknowns, phi, strict=True)]
        return p

    def switch_parameters(self, phi: np.ndarray) -> SwitchParameters:
        return self.start.replace(**{u.name: u.to_theta(f) for u, f in zip(self.unknowns, phi, strict=True)})

    def seeds(self, phi: np.ndarray) -> np.ndarray:
        """d p / d phi: one column per fitted parameter."""
        S = np.zeros((len(self.p0), len(self.unknowns)))
        for j, (u, f) in enumerate(zip(self.unknowns, phi, strict=True)):
            S[self._index[j], j] = u.dtheta_dphi(f)
        return S

    def raw(self, phi: np.ndarray) -> tuple[list, list[dict[str, np.ndarray]], float | None]:
        """(signal, model - data, d(model)/d phi) blocks over valid samples, unweighted; the model's
        signals at every sample of each recording; the pair's static stiffness (or None)."""
        p, S = self.parameters(phi), self.seeds(phi)
        self.evaluations += 1
        blocks, outputs, stiffness = [], [], None
        for th, (Y, dY) in zip(self.throws, self._replays(p, S), strict=True):
            outputs.append({name: Y[:, j] for j, name in enumerate(th.signals)})
            for j, name in enumerate(th.signals):
                data = th.signals[name]
                ok = ~np.isnan(data)
                blocks.append((name, Y[ok, j] - data[ok], dY[ok, j]))
        if self.static is not None:
            stiffness, dk = self._stiffness(p)
            blocks.append((STATIC, stiffness * self.static.toe - self.static.force,
                           np.outer(self.static.toe, dk @ S)))
        return blocks, outputs, stiffness

    def _replays(self, p, S):
        if self._pool is not None:
            return self._pool.evaluate(p, S)
        return [r.evaluate(p, S) for r in self.replays]

    def residuals(self, phi: np.ndarray, noise: dict | None = None) -> Evaluation:
        """The weighted residuals e and their Jacobian J at phi (with everything raw() gives)."""
        return Evaluation(*self.raw(phi)).weighted(self.noise if noise is None else noise)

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


def levenberg_marquardt(problem: Problem, phi: np.ndarray, free: np.ndarray | None = None,
                        noise: dict | None = None, first: Evaluation | None = None, progress=None) -> _Search:
    """Minimise |e(phi)|^2 over the free components of phi (others held), projected onto the bounds.

    first: the evaluation at phi if already made; progress(text): told of each accepted step."""
    s = problem.settings
    free = np.ones(len(phi), bool) if free is None else free
    lo, hi = np.array([u.lo for u in problem.unknowns]), np.array([u.hi for u in problem.unknowns])
    search = _Search(phi.copy(), first if first is not None else problem.residuals(phi, noise))
    cost, lam, nu = search.at.chi2, 1e-3, 2.0
    for _ in range(s.max_iterations):
        Jf = search.at.J[:, free]
        g, H = Jf.T @ search.at.e, Jf.T @ Jf
        if float(g @ (np.linalg.pinv(H) @ g)) < CHI2_TOL:     # a full Gauss-Newton step would gain nothing
            search.converged = True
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
            try:
                at = problem.residuals(trial, noise)
                cost_t = at.chi2
            except SimulationError:
                cost_t = math.inf
            rho = (cost - cost_t) / predicted
            if rho > 1e-4:
                break
            lam, nu = lam * nu, nu * 2
            if lam > 1e16:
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
    """Fit the parameters ``fit`` (names) to the throws and static data; returns a Calibration.

    Raises ParameterError for a parameter with no influence on the data, ConvergenceError if
    the search does not converge (nothing of a half-done fit is returned).
    """
    wall = time.perf_counter()
    if not list(fit):
        raise ParameterError("fit: name at least one parameter to fit")
    problem = Problem(model, throws, list(fit), start, static, noise, settings)
    try:
        phi = problem.phi0()
        first = problem.residuals(phi)
        _check_influence(problem, first.J)
        if progress:
            progress(f"fitting {', '.join(fit)} to {len(problem.throws)} recording(s)"
                     + (f" and {static.source}" if static is not None else "")
                     + f": {len(first.e)} residuals, chi2 {first.chi2:.6g} at the start")
        problem.start_workers()
        search = levenberg_marquardt(problem, phi, first=first, progress=progress)
        iterations = search.iterations
        for _ in range(settings.noise_rounds):
            if not search.converged:
                break
            updated = _noise_from_residuals(problem, search.at.blocks)
            change = max(abs(updated[s] / problem.noise[s] - 1) for s in updated) if updated else 0.0
            problem.noise.update(updated)
            # refit under the new weights (free when the optimum has not moved: the first
            # Gauss-Newton check ends it), so the estimates are the optimum of the noise reported
            search = levenberg_marquardt(problem, search.phi, first=search.at.weighted(problem.noise))
            iterations += search.iterations
            if progress:
                progress(f"noise re-estimated (largest change {100 * change:.2g} %); refit")
            if change < 0.01:
                break
        if not search.converged:
            raise ConvergenceError(f"calibrate: the fit did not converge in {settings.max_iterations} iterations "
                                   f"(last estimates: {_format(problem, search.phi)}); try other starting values "
                                   "(--params) or fewer parameters")
        result = summarise(problem, search.phi, search.at, iterations)
    finally:
        problem.close()
    result.wall_s = time.perf_counter() - wall
    return result


def _check_influence(problem: Problem, J: np.ndarray) -> None:
    norms = np.linalg.norm(J, axis=0)
    for u, norm in zip(problem.unknowns, norms, strict=True):
        if norm < NO_INFLUENCE:
            raise ParameterError(f"fit: parameter {u.name!r} has no influence on the data at its starting value "
                                 f"(its sensitivity is {norm:.1e}); it cannot be fitted from these measurements")


def _noise_from_residuals(problem: Problem, blocks) -> dict:
    n_total = sum(len(r) for _, r, _ in blocks)
    rss, count = {}, {}
    for name, r, _ in blocks:
        rss[name] = rss.get(name, 0.0) + float(r @ r)
        count[name] = count.get(name, 0) + len(r)
    n_par = len(problem.unknowns)
    out = {}
    for name in rss:
        if name in problem.fixed_noise:
            continue
        dof = count[name] - n_par * count[name] / n_total
        if dof > 0 and rss[name] > 0:
            out[name] = math.sqrt(rss[name] / dof)
    return out


def _format(problem: Problem, phi) -> str:
    return ", ".join(f"{u.name} = {u.to_theta(f):.6g}" for u, f in zip(problem.unknowns, phi, strict=True))


def summarise(problem: Problem, phi, at: Evaluation, iterations: int, converged: bool = True) -> Calibration:
    """Estimates, covariance, intervals, correlation and identifiability at phi (evaluated: ``at``)."""
    e, J, blocks = at.e, at.J, at.blocks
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
        if np.isclose(f, u.lo) or np.isclose(f, u.hi):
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
    rmse, counts = {}, {}
    for name, r, _ in blocks:
        rmse[name] = rmse.get(name, 0.0) + float(r @ r)
        counts[name] = counts.get(name, 0) + len(r)
    rmse = {n: math.sqrt(v / counts[n]) for n, v in rmse.items()}
    return Calibration(names, estimates, std_errors, ci95, correlation, rmse, dict(problem.noise), iterations,
                       converged, unidentifiable, combinations, [float(s) for s in sv], float(e @ e), len(e),
                       problem.switch_parameters(phi), at_bounds, fitted=at.outputs, static_stiffness=at.stiffness,
                       phi=np.array(phi), phi_covariance=cov)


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
