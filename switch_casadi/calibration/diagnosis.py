"""Model-based fault diagnosis: which fault class of the library explains a recorded throw, or none.

Every class of the fault library (``studies.faults``) is a hypothesis about the recording: the
machine's baseline parameters (a calibrated parameter file) with the class's fault parameters
fitted (chair friction mu, obstruction gap, bar stiffness and damping, lock brake c_lock, blade
E), or a change of structure (a stretcher bar lost, one of several drives without supply), or
nothing (healthy). Each is fitted by the same robust least squares as a calibration, with the
noise levels of the recording itself (``noise``: never rescaled to a fit), from several starting
values (the baseline and the library's severities, the best of them refined); a class's search is
given up once it is clearly worse than the best class fitted so far (CLEARLY_WORSE), as it can
then be no candidate.

Every class, healthy included, is fitted with the same nuisance terms: each channel's sensor
offset, and the motor constants BASELINE allowed off the baseline file by ``tolerance`` (a
Gaussian prior, one standard deviation in ln theta): a machine a few per cent off its file, a
logger's offset or a supply's internal resistance (which R_m absorbs when no voltage is
recorded) cannot pass for a fault.

A class explains the recording if its fit does within the noise (``adequacy``: rms residual
ratio and whiteness per channel) and its motor constants stay within PRIOR_LIMIT tolerances of
the file. If no class does, the verdict is "none": a fault outside the library, a sensor fault,
or a baseline that is not this machine's. Otherwise the classes are ranked by BIC = chi^2 / phi +
k ln N (or AIC, 2k), k the fault parameters fitted, phi = max(1, min sum ratio^2 / N) the
over-dispersion of the best fit without its outliers (so a slight misfit of every class does not
read as decisive evidence), and their probabilities are exp(-BIC / 2) normalised over the classes (healthy among
them): equal prior odds. BIC is the default: a fault class fitted to a healthy throw lands at its
healthy value and gains about one unit of chi^2, which AIC's penalty of 2 per parameter cannot
tell from a fault.

The supply voltage is replayed, so a low supply does not show in the fit of the current or the
toe; it shows in the voltage itself. The supply hypothesis fits the supply's level (k = 1),
every other class takes the rated voltage with a regulation tolerance (a Gaussian of standard
deviation ``supply_tolerance`` times the rating), which adds ((V - V_rated) / (tol V_rated))^2
to its chi^2. Without a recorded voltage the supply cannot be tested and is left out.

Each fault parameter is held on its fault's side of the healthy value (a fault hypothesis is never
fitted as a "better than healthy" switch), every step of the search at most a factor e^2.

The most likely explaining class is reported with its fitted severity and the evidence margin to
the next class (the criterion's difference); below ``margin``, or when its severity is within
HEALTHY_SPREAD of the healthy value, the diagnosis is "ambiguous" and names the classes it cannot
separate. From the same fits, the margins on the current alone say which classes the current
cannot separate and which only the toe position separates.
"""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, SimulationError
from ..parameters import SwitchParameters
from ..studies.faults import FAULTS, HEALTHY, THROW_SETTINGS, Structure
from .adequacy import ChannelAdequacy, adequacy
from .estimate import PRIOR, Problem, Settings, levenberg_marquardt, recorded_noise
from .replay import MeasuredThrow, measured_throw

CRITERIA = ("bic", "aic")
CHI2_TOL = 0.05               # a class's fit is done when a step would gain less (its evidence margin is 6)
# the sensitivities' tolerance at a search's accepted steps (the residuals stay at the fit's): a Jacobian a
# few 1e-4 off moves the Gauss-Newton step as little, and the convergence test by ~1e-7 chi^2, below CHI2_TOL
# but for a class misfitting by tens of thousands (no candidate)
JACOBIAN_TOL = 1e-5
# criterion difference below which two classes are not told apart: 6 is "strong evidence" for a BIC
# difference (Kass & Raftery 1995); it must stay below BIC's penalty ln N of one parameter (9.2 for
# 10^4 samples), or a healthy throw could never be told from a fault fitted at its healthy value
MARGIN = 6.0
SUPPLY_TOLERANCE = 0.03       # a healthy supply's regulation: standard deviation, fraction of the rating
BASELINE = ("R_m", "K_e", "K_t")   # motor constants a healthy machine may have off its file (R_m: the supply's too)
BASELINE_TOLERANCE = 0.05     # their standard deviation about the file, relative (a motor's rating tolerance)
PRIOR_LIMIT = 3.0             # beyond this many tolerances off the file, a fit does not explain the machine
HEALTHY_SPREAD = 0.15         # a fault severity within this (relative) of the healthy value is a healthy one
# a class still being fitted whose criterion, even after twice the gain a Gauss-Newton step promises, stays this
# far beyond the margin above the best class fitted so far is given up: it cannot become a candidate
CLEARLY_WORSE = 10 * MARGIN
DISPERSION_BOUND = 1.5        # the over-dispersion is at most this times the best chi^2 / N (outliers, Huber's loss)


@dataclass(frozen=True)
class Hypothesis:
    """One way the recording could have come about: a fault class, its variant, the model
    structure, the fault parameters fitted and their candidate starting values."""

    label: str
    variant: str
    structure: Structure
    fit: tuple[str, ...] = ()
    starts: tuple[tuple[tuple[str, float], ...], ...] = ()

    def bounds(self, baseline: SwitchParameters) -> dict[str, tuple[float, float]]:
        """Each fault parameter held on its fault's side of the healthy value (friction up, the
        lock's brake down, ...): the side all the library's severities lie on."""
        out = {}
        for name in self.fit:
            healthy = float(getattr(baseline, name))
            levels = [dict(start)[name] for start in self.starts]
            if all(v >= healthy for v in levels):
                out[name] = (healthy, math.inf)
            elif all(v <= healthy for v in levels):
                out[name] = (-math.inf, healthy)
        return out


def hypotheses(base: Structure = HEALTHY) -> tuple[list[Hypothesis], dict[str, str]]:
    """The library's classes as hypotheses on a machine of structure ``base``, and the classes
    that do not apply to it ({label: why})."""
    out = [Hypothesis("healthy", "healthy", base)]
    skipped: dict[str, str] = {}
    by_fit: dict[tuple, list[dict]] = {}
    for fault in FAULTS.values():
        if fault.label in ("healthy", "supply"):
            continue
        if fault.structure != HEALTHY:
            out += _structural(fault, base, skipped)
            continue
        names = tuple(sorted({k for level in fault.levels for k in level if k not in THROW_SETTINGS}))
        by_fit.setdefault((fault.label, names), []).extend(fault.levels)
    for (label, names), levels in by_fit.items():
        starts = tuple(dict.fromkeys(tuple((n, float(level[n])) for n in names) for level in levels))
        out.append(Hypothesis(label, "+".join(names), base, names, starts))
    return out, skipped


def in_direction(hyp: Hypothesis, direction: str) -> Hypothesis:
    """The hypothesis for a throw in ``direction``: the library's obstacle sits in the closing
    blade's gap, which in a reverse throw is blade B's (obstruction_gap_b)."""
    if direction == "normal" or "obstruction_gap" not in hyp.fit:
        return hyp
    rename = {"obstruction_gap": "obstruction_gap_b"}
    return Hypothesis(hyp.label, hyp.variant.replace("obstruction_gap", "obstruction_gap_b"), hyp.structure,
                      tuple(rename.get(n, n) for n in hyp.fit),
                      tuple(tuple((rename.get(n, n), v) for n, v in start) for start in hyp.starts))


def _structural(fault, base: Structure, skipped: dict) -> list[Hypothesis]:
    if fault.structure.failed:
        if len(base.drives) < 2:
            skipped[fault.label] = "one drive: no drive can fail while another works"
            return []
        return [Hypothesis(fault.label, f"drive {j} failed", Structure(base.bars, base.drives, (j,), base.n_elements))
                for j in range(len(base.drives))]
    scale = base.n_elements / fault.structure.n_elements       # the library's bar nodes are of its own mesh
    kept = tuple(round(node * scale) for node in fault.structure.bars)
    return [Hypothesis(fault.label, fault.name, Structure(kept, base.drives, base.failed, base.n_elements))]


@dataclass
class Ranked:
    """A hypothesis after its fit."""

    label: str
    variant: str
    severity: dict[str, float]
    chi2: float
    k: int
    criterion: float = 0.0
    current_criterion: float = 0.0
    converged: bool = True
    note: str = ""
    adequacy: dict[str, ChannelAdequacy] = field(default_factory=dict)
    explained: bool = False
    at_healthy: bool = False
    nuisance: dict[str, float] = field(default_factory=dict)


@dataclass
class Diagnosis:
    """The ranked classes (best first), the verdict and what the current alone could tell.

    most_likely: the best-ranked class that explains the recording ("none" if none does);
    ambiguous: whether others are within the margin of it (then ``candidates`` names them all, and
    no one of them is the diagnosis); probabilities: of every class, summing to one."""

    most_likely: str
    ambiguous: bool
    margin: float
    ranking: list[Ranked]
    criterion: str
    inseparable: list[str]
    current_inseparable: list[str]
    needs_toe: list[str]
    not_applicable: dict[str, str] = field(default_factory=dict)
    noise: dict[str, float] = field(default_factory=dict)
    n_data: int = 0
    wall_s: float = 0.0
    probabilities: dict[str, float] = field(default_factory=dict)
    explained: bool = True
    dispersion: float = 1.0
    direction: str = "normal"        # the recorded throw's ("reverse": blade B closing)

    @property
    def candidates(self) -> list[str]:
        """The classes the data cannot tell apart from the best (the best first; none: [])."""
        return [self.most_likely, *self.inseparable] if self.explained else []

    @property
    def closest(self) -> Ranked:
        """The best-ranked fit, whether or not it explains the recording."""
        return self.ranking[0]

    def to_json(self) -> dict:
        """``diagnose --json``."""
        return {"most_likely": self.most_likely, "ambiguous": self.ambiguous, "candidates": self.candidates,
                "explained": self.explained, "probabilities": self.probabilities, "dispersion": self.dispersion,
                "ranking": [{"fault": r.label, "severity": r.severity, "criterion": r.criterion, "variant": r.variant,
                             "chi2": r.chi2, "parameters": r.k, "converged": r.converged, "note": r.note,
                             "explains": r.explained, "at_healthy_severity": r.at_healthy, "nuisance": r.nuisance,
                             "adequacy": {s: {k: v for k, v in c.to_json().items() if k != "outlier_times"}
                                          for s, c in r.adequacy.items()}}
                            for r in self.ranking],
                "margin": self.margin if math.isfinite(self.margin) else None, "criterion_name": self.criterion,
                "inseparable": self.inseparable,
                "current_alone_inseparable": self.current_inseparable, "needs_toe": self.needs_toe,
                "not_applicable": self.not_applicable, "noise": self.noise, "n_data": self.n_data,
                "wall_s": self.wall_s, "direction": self.direction}


def diagnose(recording, baseline: SwitchParameters | None = None, base: Structure = HEALTHY,
             criterion: str = "bic", margin: float = MARGIN, rated_voltage: float = 120.0,
             supply_tolerance: float = SUPPLY_TOLERANCE, voltage: float | None = None, t_step: float | None = None,
             t_off: float | None = None, settings: Settings | None = None,
             tolerance: float = BASELINE_TOLERANCE, progress=None) -> Diagnosis:
    """Rank every fault class of the library as the explanation of ``recording`` (a Recording).

    baseline: the machine's parameters when healthy (default the model's defaults); base: its
    structure (drives, bars, mesh). voltage, t_step, t_off: the supply step and its cut-off if the
    recording has no supply voltage (``measured_throw``). settings: of the fits (settings.workers:
    processes for the classes). tolerance: how far (relative, one standard deviation) the machine's
    BASELINE parameters may be off the baseline file while healthy. progress(text): told of each
    class fitted.
    """
    settings = Settings() if settings is None else settings
    if criterion not in CRITERIA:
        raise ParameterError(f"criterion = {criterion!r}; allowed: {', '.join(CRITERIA)}")
    for name, value in (("margin", margin), ("rated_voltage", rated_voltage), ("supply_tolerance", supply_tolerance),
                        ("tolerance", tolerance)):
        if not (isinstance(value, int | float) and value > 0):
            raise ParameterError(f"{name} = {value!r} must be > 0")
    wall = time.perf_counter()
    baseline = SwitchParameters() if baseline is None else baseline
    candidates, skipped = hypotheses(base)
    reference = base.build(baseline)
    throw = measured_throw(recording, reference, voltage=voltage, t_step=t_step, t_off=t_off)
    candidates = [in_direction(h, throw.direction) for h in candidates]
    noise = {s: recorded_noise([throw], s) for s in throw.signals}
    settings = dataclasses.replace(settings, chi2_tol=max(settings.chi2_tol, CHI2_TOL),
                                   jacobian_tol=settings.jacobian_tol or JACOBIAN_TOL)
    told = progress or (lambda text: None)
    n_data = int(sum(np.sum(~np.isnan(y)) for y in throw.signals.values()))
    # the lowest chi^2 fitted so far, shared with forked workers, and how a search compares with it
    best = multiprocessing.get_context("fork").Value("d", math.inf)
    bound = (best, n_data, margin, max(len(h.fit) for h in candidates) * math.log(n_data))

    def fit(task) -> Ranked:
        ranked = _fit_hypothesis(task)
        told(f"{ranked.label} ({ranked.variant}): chi2 {ranked.chi2:.6g}")
        return ranked
    healthy = fit((candidates[0], throw, baseline, noise, settings, tolerance, {}, bound))
    tasks = [(h, throw, baseline, noise, settings, tolerance, healthy.nuisance, bound) for h in candidates[1:]]
    if settings.workers > 1:
        from .parallel import fork_map
        told(f"fitting {len(tasks)} more hypotheses on {settings.workers} processes")
        fitted = fork_map(_fit_hypothesis, tasks, settings.workers)   # dealt out one by one: balanced
    else:
        fitted = [fit(task) for task in tasks]
    fitted.insert(0, healthy)
    n_current = int(np.sum(~np.isnan(throw.signals["current"])))
    supply_chi2 = _supply_chi2(throw, rated_voltage, supply_tolerance)
    if supply_chi2 is None:
        skipped["supply"] = "no supply voltage recorded: the supply cannot be tested"
    else:
        fitted.append(dataclasses.replace(healthy, label="supply", variant="supply level",
                                          severity={"voltage": _supply_level(throw)}, k=1, note="voltage channel"))
    dispersion = max(1.0, min(sum(c.ratio**2 * (c.samples - c.outliers) for c in r.adequacy.values())
                               for r in fitted) / n_data)
    for r in fitted:
        extra = supply_chi2 if (supply_chi2 is not None and r.label != "supply") else 0.0
        penalty = r.k * (math.log(n_data) if criterion == "bic" else 2.0)
        penalty_current = r.k * (math.log(n_current) if criterion == "bic" else 2.0)
        r.criterion = r.chi2 / dispersion + extra + penalty
        r.current_criterion = r.current_criterion / dispersion + extra + penalty_current
    best_per_class: dict[str, Ranked] = {}
    for r in sorted(fitted, key=lambda r: r.criterion):
        best_per_class.setdefault(r.label, r)
    ranking = list(best_per_class.values())
    probabilities = _probabilities(ranking)
    explaining = [r for r in ranking if r.explained]
    if not explaining:
        return Diagnosis("none", False, math.inf, ranking, criterion, [], [], [], skipped, noise, n_data,
                         time.perf_counter() - wall, probabilities, False, dispersion, throw.direction)
    top = explaining[0]
    others = [r for r in ranking if r is not top]
    gap = others[0].criterion - top.criterion if others else math.inf
    inseparable = [r.label for r in others if r.criterion - top.criterion < margin]
    if top.label != "healthy" and top.at_healthy and "healthy" not in inseparable:
        inseparable.append("healthy")         # its severity is one a healthy machine has
    current_inseparable = [r.label for r in others if r.current_criterion - top.current_criterion < margin]
    has_toe = any(s != "current" for s in throw.signals)
    needs_toe = [c for c in current_inseparable if c not in inseparable] if has_toe else []
    return Diagnosis(top.label, bool(inseparable), float(gap), ranking, criterion, inseparable, current_inseparable,
                     needs_toe, skipped, noise, n_data, time.perf_counter() - wall, probabilities, True, dispersion,
                     throw.direction)


def _probabilities(ranking: list[Ranked]) -> dict[str, float]:
    """Posterior probabilities of the classes from their criterion (exp(-criterion / 2), equal prior
    odds), summing to one."""
    best = min(r.criterion for r in ranking)
    weights = {r.label: math.exp(-(r.criterion - best) / 2) for r in ranking}
    total = sum(weights.values())
    return {label: w / total for label, w in weights.items()}


def _fit_hypothesis(task) -> Ranked:
    """Fit one hypothesis with the nuisance terms (sensor offsets, the baseline's motor constants
    within their tolerance), these started from ``warm`` (the healthy fit's values): every starting
    value of its fault parameters simulated (without sensitivities), the best refined by
    Levenberg-Marquardt, which gives up once the class is clearly worse than the best so far
    (``_clearly_worse``)."""
    hyp, throw, baseline, noise, settings, tolerance, warm, bound = task
    model = _model(hyp.structure, baseline)
    nuisance = [*BASELINE, *(f"offset:{s}" for s in throw.signals)]
    priors = dict.fromkeys(BASELINE, math.log1p(tolerance))
    problem = Problem(model, [throw], [*hyp.fit, *nuisance], baseline, noise=noise, settings=settings,
                      bounds=hyp.bounds(baseline), priors=priors)
    phi = problem.phi0()
    for j, u in enumerate(problem.unknowns):
        if u.name in warm:
            phi[j] = u.to_phi(warm[u.name])
    if hyp.fit:
        phi = _best_start(hyp, problem, _model_probe(model, throw, baseline, noise, settings), phi)
    first = problem.residuals(phi)
    free = np.linalg.norm(first.J, axis=0) > 0          # a fault parameter that does not reach the data is held
    search = levenberg_marquardt(problem, phi, free, first=first, stop=_clearly_worse(*bound))
    best = bound[0]
    with best.get_lock():
        best.value = min(best.value, search.at.chi2)
    note = "" if free.all() else "no influence at its best start"
    if search.stopped:
        note = "; ".join(filter(None, [note, f"search given up at chi2 {search.at.chi2:.6g}: clearly worse than "
                                             f"the best class ({best.value:.6g})"]))
    return _ranked(hyp, problem, search, note)


def _clearly_worse(best, n_data: int, margin: float, slack: float):
    """stop(chi2, gain) for a class's search: whether, even with twice the gain a Gauss-Newton step
    promises, its criterion stays more than margin + CLEARLY_WORSE above that of the best chi^2
    fitted so far (best.value), under the largest over-dispersion that chi^2 allows and with the
    best class given the largest penalty of any (slack: in chi^2 / dispersion units)."""
    def stop(chi2: float, gain: float) -> bool:
        reference = best.value
        if not math.isfinite(reference):
            return False
        dispersion = max(1.0, DISPERSION_BOUND * reference / n_data)
        return (chi2 - 2 * gain - reference) / dispersion - slack > margin + CLEARLY_WORSE
    return stop


def _model_probe(model, throw, baseline, noise, settings) -> Problem:
    return Problem(model, [throw], [], baseline, noise=noise, settings=settings)


def _best_start(hyp: Hypothesis, problem: Problem, probe: Problem, warm: np.ndarray) -> np.ndarray:
    """The start of lowest chi^2 among the baseline and the library's severities of the class (the
    other unknowns at ``warm``)."""
    best = None
    for start in ((), *hyp.starts):
        phi = warm.copy()
        values = {u.name: u.to_theta(f) for u, f in zip(problem.unknowns, phi, strict=True)} | dict(start)
        if any(u.log and values[u.name] <= 0 for u in problem.unknowns):
            continue                                   # a severity of zero is out of a logarithmic range
        for j, u in enumerate(problem.unknowns):
            if u.name in hyp.fit:
                phi[j] = min(max(u.to_phi(values[u.name]), u.lo), u.hi)
        probe.p0 = problem.parameters(phi)
        try:
            cost = probe.residuals(np.zeros(0)).chi2
        except SimulationError:
            continue
        if best is None or cost < best[0]:
            best = (cost, phi)
    if best is None:
        raise SimulationError(0.0, "idas", f"{hyp.label} ({hyp.variant}): no starting value could be simulated")
    return best[1]


def _ranked(hyp: Hypothesis, problem: Problem, search, note: str) -> Ranked:
    at = search.at
    values = {u.name: u.to_theta(f) for u, f in zip(problem.unknowns, search.phi, strict=True)}
    severity = {name: values[name] for name in hyp.fit}
    channels = adequacy(at.residuals_by_channel(), problem.noise, problem.resolution, problem.floor)
    drift = {name: math.log(values[name] / float(getattr(problem.start, name))) / problem.noise[PRIOR + name]
             for name in problem.priors}
    explained = all(c.adequate for c in channels.values()) and all(abs(z) <= PRIOR_LIMIT for z in drift.values())
    current = 0.0
    offset = 0
    for b in at.blocks:
        n = len(b.residual)
        if b.signal == "current":
            current += float(at.e[offset:offset + n] @ at.e[offset:offset + n])
        offset += n
    nuisance = {name: values[name] for name in values if name not in hyp.fit}
    return Ranked(hyp.label, hyp.variant, severity, at.chi2, len(hyp.fit), current_criterion=current,
                  converged=search.converged, note=note, adequacy=channels, explained=explained,
                  at_healthy=_at_healthy(severity, problem.start), nuisance=nuisance)


def _at_healthy(severity: dict[str, float], baseline: SwitchParameters) -> bool:
    """Whether every fitted severity is within HEALTHY_SPREAD (relative) of the healthy value (a
    healthy value of zero: no spread)."""
    if not severity:
        return False
    for name, value in severity.items():
        healthy = float(getattr(baseline, name))
        if healthy == 0.0 or value <= 0.0 or abs(math.log(value / healthy)) > HEALTHY_SPREAD:
            return False
    return True


_MODELS: dict = {}


def _model(structure: Structure, baseline: SwitchParameters):
    """One model per structure and process (building one takes a fraction of a second)."""
    if structure not in _MODELS:
        _MODELS[structure] = structure.build(baseline)
    return _MODELS[structure]


def _supply_level(throw: MeasuredThrow) -> float:
    """The time-weighted mean supply while the motor is on and supplied (the plateau)."""
    pieces = [(a, b, v, slope) for a, b, v, slope, on in throw.supply.pieces(throw.t_end) if on and v + slope != 0]
    if not pieces:
        return 0.0
    total = sum(b - a for a, b, *_ in pieces)
    return float(sum((b - a) * (v + slope * (b - a) / 2) for a, b, v, slope in pieces) / total)


def _supply_chi2(throw: MeasuredThrow, rated: float, tolerance: float) -> float | None:
    if throw.supply.tolerance == 0.0:       # a step given on the command line, not a recorded voltage
        return None
    return ((_supply_level(throw) - rated) / (tolerance * rated)) ** 2
