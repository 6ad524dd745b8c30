"""Model-based fault diagnosis: which fault class of the library explains a recorded throw best.

Every class of the fault library (``studies.faults``) is a hypothesis about the recording: the
machine's baseline parameters (a calibrated parameter file) with the class's fault parameters
fitted (chair friction mu, obstruction gap, bar stiffness and damping, lock brake c_lock, blade
E), or a change of structure (a stretcher bar lost, one of several drives without supply), or
nothing (healthy). Each is fitted by the same least squares as a calibration, every class with
the same noise levels (estimated once from the recording's own second differences), from
several starting values (the baseline and the library's severities, the best of them refined),
and ranked by BIC = chi^2 + k ln N (or AIC = chi^2 + 2k), k its number of fitted parameters. BIC is
the default: a fault class fitted to a healthy throw lands at its healthy value and gains about one
unit of chi^2, which AIC's penalty of 2 per parameter cannot tell from a fault.

The supply voltage is replayed, so a low supply does not show in the fit of the current or the
toe; it shows in the voltage itself. The supply hypothesis fits the supply's level (k = 1),
every other class takes the rated voltage with a regulation tolerance (a Gaussian of standard
deviation ``supply_tolerance`` times the rating), which adds ((V - V_rated) / (tol V_rated))^2
to its chi^2. Without a recorded voltage the supply cannot be tested and is left out.

Each fault parameter is held on its fault's side of the healthy value (a fault hypothesis is never
fitted as a "better than healthy" switch), every step of the search at most a factor e^2.

The most likely class is reported with its fitted severity and the evidence margin to the next
class (the criterion's difference); below ``margin`` the diagnosis is "ambiguous" and names the
classes it cannot separate. From the same fits, the margins on the current alone say which
classes the current cannot separate and which only the toe position separates.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from ..errors import ParameterError, SimulationError
from ..parameters import SwitchParameters
from ..studies.faults import FAULTS, HEALTHY, THROW_SETTINGS, Structure
from .estimate import Problem, Settings, levenberg_marquardt
from .replay import MeasuredThrow, measured_throw

CRITERIA = ("bic", "aic")
# criterion difference below which two classes are not told apart: 6 is "strong evidence" for a BIC
# difference (Kass & Raftery 1995); it must stay below BIC's penalty ln N of one parameter (9.2 for
# 10^4 samples), or a healthy throw could never be told from a fault fitted at its healthy value
MARGIN = 6.0
SUPPLY_TOLERANCE = 0.03       # a healthy supply's regulation: standard deviation, fraction of the rating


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


@dataclass
class Diagnosis:
    """The ranked classes (best first), the verdict and what the current alone could tell.

    most_likely: the best-ranked class; ambiguous: whether others are within the margin of it
    (then ``candidates`` names them all, and no one of them is the diagnosis)."""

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

    @property
    def candidates(self) -> list[str]:
        """The classes the data cannot tell apart from the best (the best first)."""
        return [self.most_likely, *self.inseparable]

    def to_json(self) -> dict:
        """``diagnose --json``."""
        return {"most_likely": self.most_likely, "ambiguous": self.ambiguous, "candidates": self.candidates,
                "ranking": [{"fault": r.label, "severity": r.severity, "criterion": r.criterion, "variant": r.variant,
                             "chi2": r.chi2, "parameters": r.k, "converged": r.converged}
                            for r in self.ranking],
                "margin": self.margin, "criterion_name": self.criterion, "inseparable": self.inseparable,
                "current_alone_inseparable": self.current_inseparable, "needs_toe": self.needs_toe,
                "not_applicable": self.not_applicable, "noise": self.noise, "n_data": self.n_data,
                "wall_s": self.wall_s}


def diagnose(recording, baseline: SwitchParameters | None = None, base: Structure = HEALTHY,
             criterion: str = "bic", margin: float = MARGIN, rated_voltage: float = 120.0,
             supply_tolerance: float = SUPPLY_TOLERANCE, voltage: float | None = None, t_step: float | None = None,
             t_off: float | None = None, settings: Settings | None = None) -> Diagnosis:
    """Rank every fault class of the library as the explanation of ``recording`` (a Recording).

    baseline: the machine's parameters when healthy (default the model's defaults); base: its
    structure (drives, bars, mesh). voltage, t_step, t_off: the supply step and its cut-off if the
    recording has no supply voltage (``measured_throw``). settings: of the fits (settings.workers:
    processes for the classes).
    """
    settings = Settings() if settings is None else settings
    if criterion not in CRITERIA:
        raise ParameterError(f"criterion = {criterion!r}; allowed: {', '.join(CRITERIA)}")
    for name, value in (("margin", margin), ("rated_voltage", rated_voltage), ("supply_tolerance", supply_tolerance)):
        if not (isinstance(value, int | float) and value > 0):
            raise ParameterError(f"{name} = {value!r} must be > 0")
    wall = time.perf_counter()
    baseline = SwitchParameters() if baseline is None else baseline
    candidates, skipped = hypotheses(base)
    reference = base.build(baseline)
    throw = measured_throw(recording, reference, voltage=voltage, t_step=t_step, t_off=t_off)
    noise = {s: max(v, 1e-12) for s, v in throw.noise.items()}
    tasks = [(h, throw, baseline, noise, settings) for h in candidates]
    if settings.workers > 1:
        from .parallel import fork_map
        fitted = fork_map(_fit_hypothesis, tasks, settings.workers)   # dealt out one by one: balanced
    else:
        fitted = [_fit_hypothesis(task) for task in tasks]
    n_data = int(sum(np.sum(~np.isnan(y)) for y in throw.signals.values()))
    n_current = int(np.sum(~np.isnan(throw.signals["current"])))
    supply_chi2 = _supply_chi2(throw, rated_voltage, supply_tolerance)
    if supply_chi2 is None:
        skipped["supply"] = "no supply voltage recorded: the supply cannot be tested"
    else:
        healthy = next(r for r in fitted if r.label == "healthy")
        fitted.append(Ranked("supply", "supply level", {"voltage": _supply_level(throw)}, healthy.chi2, 1,
                             current_criterion=healthy.current_criterion, note="voltage channel"))
    for r in fitted:
        extra = supply_chi2 if (supply_chi2 is not None and r.label != "supply") else 0.0
        penalty = r.k * (math.log(n_data) if criterion == "bic" else 2.0)
        penalty_current = r.k * (math.log(n_current) if criterion == "bic" else 2.0)
        r.criterion = r.chi2 + extra + penalty
        r.current_criterion = r.current_criterion + extra + penalty_current
    best_per_class: dict[str, Ranked] = {}
    for r in sorted(fitted, key=lambda r: r.criterion):
        best_per_class.setdefault(r.label, r)
    ranking = list(best_per_class.values())
    top = ranking[0]
    gap = ranking[1].criterion - top.criterion if len(ranking) > 1 else math.inf
    inseparable = [r.label for r in ranking[1:] if r.criterion - top.criterion < margin]
    current_inseparable = [r.label for r in ranking[1:] if r.current_criterion - top.current_criterion < margin]
    has_toe = any(s != "current" for s in throw.signals)
    needs_toe = [c for c in current_inseparable if c not in inseparable] if has_toe else []
    return Diagnosis(top.label, bool(inseparable), float(gap), ranking, criterion, inseparable, current_inseparable,
                     needs_toe, skipped, noise, n_data, time.perf_counter() - wall)


def _fit_hypothesis(task) -> Ranked:
    """Fit one hypothesis: every starting value simulated (without sensitivities), the best refined
    by Levenberg-Marquardt."""
    hyp, throw, baseline, noise, settings = task
    model = _model(hyp.structure, baseline)
    probe = Problem(model, [throw], [], baseline, noise=noise, settings=settings)
    if not hyp.fit:
        return _ranked(hyp, {}, probe.residuals(np.zeros(0)).blocks, noise, 0)
    problem = Problem(model, [throw], list(hyp.fit), baseline, noise=noise, settings=settings,
                      bounds=hyp.bounds(baseline))
    best = None
    for start in ((), *hyp.starts):
        values = {**{u.name: u.to_theta(f) for u, f in zip(problem.unknowns, problem.phi0(), strict=True)},
                  **dict(start)}
        if any(u.log and values[u.name] <= 0 for u in problem.unknowns):
            continue                                   # a severity of zero is out of a logarithmic range
        phi = np.array([min(max(u.to_phi(values[u.name]), u.lo), u.hi) for u in problem.unknowns])
        probe.p0 = problem.parameters(phi)
        try:
            cost = probe.residuals(np.zeros(0)).chi2
        except SimulationError:
            continue
        if best is None or cost < best[0]:
            best = (cost, phi)
    if best is None:
        raise SimulationError(0.0, "idas", f"{hyp.label} ({hyp.variant}): no starting value could be simulated")
    phi = best[1]
    first = problem.residuals(phi)
    if np.all(np.linalg.norm(first.J, axis=0) == 0):              # the fault parameters do not reach the data
        return _ranked(hyp, _severity(problem, phi), first.blocks, noise, len(hyp.fit),
                       note="no influence at its best start")
    search = levenberg_marquardt(problem, phi, first=first)
    return _ranked(hyp, _severity(problem, search.phi), search.at.blocks, noise, len(hyp.fit), search.converged)


def _severity(problem: Problem, phi) -> dict[str, float]:
    return {u.name: u.to_theta(f) for u, f in zip(problem.unknowns, phi, strict=True)}


def _ranked(hyp: Hypothesis, severity, blocks, noise, k, converged=True, note="") -> Ranked:
    chi2 = sum(float(r @ r) / noise[s] ** 2 for s, r, _ in blocks)
    current = sum(float(r @ r) / noise[s] ** 2 for s, r, _ in blocks if s == "current")
    return Ranked(hyp.label, hyp.variant, severity, chi2, k, current_criterion=current, converged=converged,
                  note=note)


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
