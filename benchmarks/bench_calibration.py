"""Calibration and diagnosis on logger-like recordings: interval coverage, fit against truth, verdicts, time.

    python benchmarks/bench_calibration.py [--only diagnosis,timing,coverage] [--replicas 100]
        [--coverage-elements 4] [--elements 4] [--timing-elements 20] [--workers 2]
        [--out benchmarks/bench_calibration_results.json]

Recordings no test uses, made by simulate() with a truth that differs from the defaults in several
parameters at once and degraded as a data logger degrades them (``calibration.synthetic.degrade``:
rate, pre-trigger, white noise, a sensor offset, 12-bit quantisation, single outliers), the supply
behind an internal resistance so that it sags under load (``sagging_supply_throw``: the recorded
terminal voltage is the replayed input):

* coverage: --replicas fits of TRUTH (R_m, K_e, K_t, L_m, mu off the defaults) with independent
  logger noise, each to two recordings (110 V at 1 kHz with a 0.3 s pre-trigger, 95 V at 500 Hz
  with 0.1 s; 0.15 A and 0.2 mm noise, a 0.1 A current and 0.5 mm toe offset, one outlier each, a
  0.3 ohm supply), the fit starting from the defaults with both offsets fitted (FIT; with L_m,
  calibrate also fits each recording's switch-on and cut-off instants). Per parameter: the share
  of 95 % intervals holding the truth (target 90-99 %), its binomial half width, the errors; per
  replica: the z-scores (of the instants too), chi^2 of the fit and chi^2 at the truth under the
  same weights, the instants at the simulated ones (a fit ending clearly above the truth's chi^2
  is in a wrong basin) and whether it was adequate;
* diagnosis: CASES (every class at severities that are not the library's, healthy machines a few
  per cent off their file, rounded, with an outlier, an offset or a sagging supply, and faults
  outside the library: a winding fault R_m x 1.5, a gearbox drag, a stuck toe sensor), each
  degraded (1 kHz, 0.1 A / 0.1 mm, 12 bits, 0.2 s pre-trigger) and diagnosed against every class
  at --elements. Scored: the share right among confident verdicts (target >= 90 %), confident
  faults on healthy recordings (target none), "none" or ambiguous on the faults outside the
  library;
* timing: the time per diagnosis of TIMED cases at --timing-elements (target <= 30 s at 20
  elements, median and max): wall time under the machine's load at the time (the load average
  is in the provenance), and CPU seconds of all processes.

Results go to --out (each part with its provenance, written after every batch, so an interrupted
run keeps what it measured); ``markdown_tables()`` renders them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from provenance import provenance, provenance_line, write_results

from switch_casadi.calibration import Settings, calibrate, measured_throw
from switch_casadi.calibration.diagnosis import diagnose
from switch_casadi.calibration.estimate import Problem
from switch_casadi.calibration.parallel import fork_map
from switch_casadi.calibration.replay import EVENTS, event_times
from switch_casadi.calibration.synthetic import degrade, sagging_supply_throw
from switch_casadi.parameters import SwitchParameters
from switch_casadi.simulate import simulate
from switch_casadi.studies.faults import DUAL_DRIVE, HEALTHY, Structure

RESULTS = Path(__file__).resolve().parent / "bench_calibration_results.json"
FACTORS = {"R_m": 1.10, "K_e": 0.93, "K_t": 1.08, "L_m": 1.2, "mu": 1.25}
FIT = [*FACTORS, "offset:current", "offset:toe_a"]
OFFSETS = {"current": 0.1, "toe_a": 5e-4}
# (voltage V, logger rate Hz, pre-trigger s)
COVERAGE_THROWS = ((110.0, 1000.0, 0.3), (95.0, 500.0, 0.1))
LOGGER = {"current_noise": 0.15, "toe_noise": 2e-4, "voltage_noise": 0.2, "bits": 12, "outliers": 1}
SUPPLY_RESISTANCE = 0.3
BATCH = 2                       # replicas per batch of workers (results stored after each)


def truth() -> SwitchParameters:
    p = SwitchParameters()
    return p.replace(**{n: getattr(p, n) * f for n, f in FACTORS.items()})


# ----------------------------------------------------------------------------- coverage
_THROWS: dict = {}


def _clean_throws(elements: int):
    """The two simulated throws of the truth (simulated once per process; the replicas differ in noise)."""
    if elements not in _THROWS:
        model = HEALTHY.with_elements(elements).build(SwitchParameters())
        _THROWS[elements] = (model, [sagging_supply_throw(model, v, SUPPLY_RESISTANCE, t_end=4.5, dt=5e-4,
                                                          params=truth()) for v, _, _ in COVERAGE_THROWS])
    return _THROWS[elements]


def _replica(task) -> dict:
    elements, seed = task
    model, clean = _clean_throws(elements)
    recordings = [degrade(res, rate_hz=rate, pre_trigger_s=pre, current_offset=OFFSETS["current"],
                          toe_offset=OFFSETS["toe_a"], seed=10_000 + 10 * seed + k, signals=("supply_voltage",
                                                                                           "current", "toe_a"),
                          **LOGGER)
                  for k, (res, (_, rate, pre)) in enumerate(zip(clean, COVERAGE_THROWS, strict=True))]
    throws = [measured_throw(r, model) for r in recordings]
    start = time.perf_counter()
    try:
        result = calibrate(model, throws, FIT)
    except Exception as exc:                        # a failed replica is a result too
        return {"seed": seed, "failed": f"{type(exc).__name__}: {exc}"}
    wall = time.perf_counter() - start
    true = {**{n: getattr(truth(), n) for n in FACTORS}, **{f"offset:{c}": v for c, v in OFFSETS.items()},
            **_event_shifts(throws, clean)}
    problem = Problem(model, throws, result.names)
    phi_true = np.array([u.to_phi(true[u.name]) for u in problem.unknowns])
    chi2_truth = problem.residuals(phi_true).chi2
    return {"seed": seed, "wall_s": wall, "iterations": result.iterations, "adequate": result.adequate,
            "chi2": result.chi2, "chi2_truth": chi2_truth, "n_data": result.n_data,
            "errors": {n: result.estimates[n] / true[n] - 1 if n in FACTORS else result.estimates[n] - true[n]
                       for n in FIT},
            "covered": {n: bool(result.ci95[n][0] <= true[n] <= result.ci95[n][1]) for n in FIT},
            "z": {n: (result.estimates[n] - true[n]) / result.std_errors[n] if result.std_errors[n] else None
                  for n in FIT},
            "event_z": {n: (result.estimates[n] - true[n]) / result.std_errors[n] for n in result.names
                        if n not in FIT and result.std_errors[n]},
            "noise": result.noise, "searches": result.searches,
            "outliers": {c: v["count"] for c, v in result.outliers.items()},
            "ratios": {c: a.ratio for c, a in result.adequacy.items()}}


def _event_shifts(throws, clean) -> dict[str, float]:
    """The fitted events' true shifts [s]: the simulated switch-on and cut-off minus where the supply put them."""
    out = {}
    for r, (th, res) in enumerate(zip(throws, clean, strict=True)):
        for name, located, true in zip(EVENTS, event_times(th.supply),
                                       (res.events.switched_on_at, res.events.motor_off_at), strict=True):
            if located is not None:
                out[f"{name}:{r + 1}"] = float(true) - located
    return out


def coverage_summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if "failed" not in r]
    n = max(len(ok), 1)
    share = {p: float(np.mean([r["covered"][p] for r in ok])) if ok else None for p in FIT}
    return {"replicas": len(rows), "failed": len(rows) - len(ok),
            "coverage": share,
            "coverage_half_width": {p: 1.96 * math.sqrt(max(s * (1 - s), 1e-12) / n) if s is not None else None
                                    for p, s in share.items()},
            "adequate": float(np.mean([r["adequate"] for r in ok])) if ok else None,
            "chi2_minus_truth_max": float(max(r["chi2"] - r["chi2_truth"] for r in ok)) if ok else None,
            "chi2_minus_truth_median": float(np.median([r["chi2"] - r["chi2_truth"] for r in ok])) if ok else None,
            "mean_error": {p: float(np.mean([r["errors"][p] for r in ok])) if ok else None for p in FIT},
            "wall_s_median": float(np.median([r["wall_s"] for r in ok])) if ok else None}


def coverage(args, results: dict) -> None:
    rows: list[dict] = []
    settings = {"replicas": args.replicas, "elements": args.coverage_elements, "workers": args.workers,
                "fit": FIT, "truth_factors": FACTORS, "offsets": OFFSETS, "throws": COVERAGE_THROWS,
                "logger": LOGGER, "supply_resistance_ohm": SUPPLY_RESISTANCE}
    for first in range(0, args.replicas, BATCH):
        tasks = [(args.coverage_elements, k) for k in range(first, min(first + BATCH, args.replicas))]
        rows += fork_map(_replica, tasks, args.workers, key=lambda t: t[1] % args.workers)
        results["coverage"] = {"provenance": provenance(settings), **coverage_summary(rows), "rows": rows}
        write_results(args.out, results)
        s = results["coverage"]
        print(f"coverage: {len(rows)} replicas, {s['coverage']}, adequate {s['adequate']}, "
              f"chi2 - chi2(truth) max {s['chi2_minus_truth_max']}", file=sys.stderr, flush=True)


# ----------------------------------------------------------------------------- diagnosis
# (truth label, parameter settings, structure variant, supply EMF V, what else the logger or sensor does)
CASES = [
    ("healthy", {}, None, 120.0, {}),
    ("healthy", {"R_m": 1.03, "K_e": 0.98, "K_t": 1.02}, None, 120.0, {}),
    ("healthy", {"R_m": 0.97, "K_e": 1.02}, None, 120.0, {"current_offset": 0.1}),
    ("healthy", {}, None, 120.0, {"outliers": 1}),
    ("healthy", {}, None, 120.0, {"bits": 10}),
    ("healthy", {}, None, 120.0, {"sag": 0.3}),
    ("healthy", {}, None, 120.0, {"rate_hz": 500.0}),
    ("healthy", {"K_t": 0.97}, "dual drive", 120.0, {}),
    ("chair_friction", {"mu": 0.35}, None, 120.0, {}),
    ("chair_friction", {"mu": 0.52}, None, 120.0, {"current_offset": 0.1}),
    ("chair_friction", {"mu": 0.42, "R_m": 1.03}, None, 120.0, {"outliers": 1}),
    ("obstruction", {"obstruction_gap": 0.003}, None, 120.0, {}),
    ("obstruction", {"obstruction_gap": 0.007}, None, 120.0, {}),
    ("stretcher_bar", {}, "toe_bar_lost", 120.0, {}),
    ("stretcher_bar", {}, "back_bar_lost", 120.0, {}),
    ("stretcher_bar", {"k_bar": 300.0, "b_bar": 3e5}, None, 120.0, {}),
    ("stretcher_bar", {"k_bar": 30.0, "b_bar": 3e4}, None, 120.0, {"current_offset": -0.1}),
    ("lock", {"c_lock": 10.0}, None, 120.0, {}),
    ("lock", {"c_lock": 0.1}, None, 120.0, {}),
    ("blade_stiffness", {"E": 2.8e11}, None, 120.0, {}),
    ("blade_stiffness", {"E": 3.5e11}, None, 120.0, {"outliers": 1}),
    ("supply", {}, None, 100.0, {}),
    ("supply", {}, None, 90.0, {"sag": 0.3}),
    ("actuator", {}, "drive 1 failed", 120.0, {}),
    ("actuator", {}, "drive 0 failed", 120.0, {}),
    ("none", {"R_m": 1.5}, None, 120.0, {}),                       # a winding fault: outside the library
    ("none", {"R_m": 1.2}, None, 120.0, {}),
    ("none", {"J_m": 3.0}, None, 120.0, {}),                       # a gearbox drag on the rotor
    ("none", {}, None, 120.0, {"stuck_toe_s": 1.0}),               # the toe sensor stuck from 1 s
    ("none", {"R_m": 1.5}, None, 120.0, {"current_offset": 0.1}),
]
RELATIVE = ("R_m", "K_e", "K_t", "J_m")     # settings given as factors of the default


def _case_structure(variant, elements) -> tuple[Structure, Structure]:
    """(the structure the recording comes from, the machine's base structure for the diagnosis)."""
    single = HEALTHY.with_elements(elements)
    dual = Structure(drives=tuple((blade, elements) for blade, _ in DUAL_DRIVE.drives), n_elements=elements)
    scale = elements / 20
    if variant == "toe_bar_lost":
        return Structure((round(15 * scale),), single.drives, (), elements), single
    if variant == "back_bar_lost":
        return Structure((round(20 * scale),), single.drives, (), elements), single
    if variant in ("drive 1 failed", "drive 0 failed"):
        return Structure(None, dual.drives, (int(variant.split()[1]),), elements), dual
    if variant == "dual drive":
        return dual, dual
    return single, single


def case_recording(case, elements: int, seed: int):
    _, settings, variant, voltage, extra = case
    source, base = _case_structure(variant, elements)
    p0 = SwitchParameters()
    params = p0.replace(**{k: v * getattr(p0, k) if k in RELATIVE else v for k, v in settings.items()})
    model = source.build(params)
    run = {"t_end": 4.5, "dt": 5e-4, "params": params}
    res = sagging_supply_throw(model, voltage, extra["sag"], **run) if "sag" in extra else \
        simulate(model, voltage=voltage, t_step=0.5, rtol=1e-8, atol=1e-8, **run)
    logger = {k: v for k, v in extra.items() if k in ("current_offset", "outliers", "bits", "rate_hz")}
    rec = degrade(res, **{"rate_hz": 1000.0, "current_noise": 0.1, "toe_noise": 1e-4, "voltage_noise": 0.2,
                          "pre_trigger_s": 0.2, "seed": seed, "signals": ("supply_voltage", "current", "toe_a"),
                          **logger})
    if "stuck_toe_s" in extra:
        k = int(np.searchsorted(rec.t, extra["stuck_toe_s"]))
        rec.signals["toe_a"][k:] = rec.signals["toe_a"][k]
    return rec, base


def score(case, result) -> str:
    """right / wrong (confident verdicts), ambiguous, none."""
    label = case[0]
    if result.most_likely == "none":
        return "none"
    if result.ambiguous:
        return "ambiguous"
    return "right" if result.most_likely == label else "wrong"


def _cpu() -> float:
    """CPU seconds of this process and of its finished (forked) workers."""
    import resource
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def diagnosis(args, results: dict, part: str = "diagnosis", elements: int | None = None, cases=None) -> None:
    rows = []
    elements = args.elements if elements is None else elements
    cases = args.cases if cases is None else cases
    settings = {"elements": elements, "workers": args.workers, "cases": sorted(cases) if cases else len(CASES)}
    for k, case in enumerate(CASES):
        if cases is not None and k not in cases:
            continue
        start, cpu = time.perf_counter(), _cpu()
        try:
            rec, base = case_recording(case, elements, 500 + k)
            start, cpu = time.perf_counter(), _cpu()
            result = diagnose(rec, base=base, settings=Settings(workers=args.workers))
        except Exception as exc:
            rows.append({"case": k, "truth": case[0], "settings": case[1], "failed": f"{type(exc).__name__}: {exc}"})
            continue
        wall, cpu = time.perf_counter() - start, _cpu() - cpu
        rows.append({"case": k, "truth": case[0], "settings": case[1], "variant": case[2], "voltage": case[3],
                     "logger": case[4], "most_likely": result.most_likely, "ambiguous": result.ambiguous,
                     "candidates": result.candidates, "explained": result.explained,
                     "probabilities": result.probabilities, "closest": result.closest.label,
                     "severity": result.closest.severity, "verdict": score(case, result), "wall_s": wall,
                     "cpu_s": cpu})
        print(f"diagnosis {case[0]} {case[1] or ''} {case[2] or ''} {case[4] or ''}: {result.most_likely} "
              f"{result.candidates} ({rows[-1]['verdict']}, {wall:.1f} s)", file=sys.stderr, flush=True)
        results[part] = {"provenance": provenance(settings), **diagnosis_summary(rows), "rows": rows}
        write_results(args.out, results)


TIMED = (0, 8, 11, 17)          # healthy, chair friction, an obstruction, a worn lock


def timing(args, results: dict) -> None:
    """The time per diagnosis at --timing-elements on TIMED (wall under this machine's load, and CPU)."""
    diagnosis(args, results, "timing", args.timing_elements, set(TIMED))


def diagnosis_summary(rows: list[dict]) -> dict:
    ok = [r for r in rows if "failed" not in r]
    inside = [r for r in ok if r["truth"] != "none"]
    confident = [r for r in inside if r["verdict"] in ("right", "wrong")]
    healthy = [r for r in ok if r["truth"] == "healthy"]
    outside = [r for r in ok if r["truth"] == "none"]
    return {"recordings": len(rows), "failed": len(rows) - len(ok), "confident": len(confident),
            "right": sum(r["verdict"] == "right" for r in confident),
            "share_right": sum(r["verdict"] == "right" for r in confident) / max(len(confident), 1),
            "healthy": len(healthy),
            "healthy_confident_fault": sum(r["verdict"] == "wrong" for r in healthy),
            "healthy_with_healthy_among_candidates": sum("healthy" in r["candidates"] for r in healthy),
            "outside": len(outside),
            "outside_none_or_ambiguous": sum(r["verdict"] in ("none", "ambiguous") for r in outside),
            "wall_s_median": float(np.median([r["wall_s"] for r in ok])) if ok else None,
            "wall_s_max": float(np.max([r["wall_s"] for r in ok])) if ok else None,
            "cpu_s_median": float(np.median([r["cpu_s"] for r in ok])) if ok else None,
            "cpu_s_max": float(np.max([r["cpu_s"] for r in ok])) if ok else None}


# ----------------------------------------------------------------------------- tables
def markdown_tables(path: Path = RESULTS) -> dict[str, str]:
    """The stored results as Markdown tables: coverage per parameter, fit vs truth, diagnosis."""
    results = json.loads(Path(path).read_text())
    out = {}
    if "coverage" in results:
        c = results["coverage"]
        lines = [f"| parameter | 95 % interval coverage ({c['replicas']} replicas) | mean error |", "|---|---|---|"]
        for p in FIT:
            share, half = c["coverage"][p], c["coverage_half_width"][p]
            err = c["mean_error"][p]
            shown = f"{100 * err:+.2f} %" if p in FACTORS else f"{err:+.3g} (SI)"
            lines.append(f"| {p} | {100 * share:.0f} % +- {100 * half:.0f} | {shown} |")
        lines += ["", f"Adequate fits: {100 * c['adequate']:.0f} %; chi^2 of the fit minus chi^2 at the truth: "
                      f"median {c['chi2_minus_truth_median']:.3g}, largest {c['chi2_minus_truth_max']:.3g}; "
                      f"failed replicas: {c['failed']}; median fit {c['wall_s_median']:.0f} s.", "",
                  provenance_line(c.get("provenance"))]
        out["coverage"] = "\n".join(lines)
    if "diagnosis" in results:
        d = results["diagnosis"]
        lines = ["| truth | settings | verdict | most likely | candidates | time |", "|---|---|---|---|---|---|"]
        for r in d["rows"]:
            if "failed" in r:
                lines.append(f"| {r['truth']} | {r['settings']} | failed | {r['failed'][:60]} | | |")
                continue
            what = ", ".join([*(f"{k} {v:g}" for k, v in r["settings"].items()), *([r["variant"]] if r["variant"]
                                                                                  else []),
                              *(f"{k} {v:g}" for k, v in r["logger"].items()),
                              *([f"{r['voltage']:g} V"] if r["voltage"] != 120.0 else [])]) or "-"
            lines.append(f"| {r['truth']} | {what} | {r['verdict']} | {r['most_likely']} | "
                         f"{', '.join(r['candidates'])} | {r['wall_s']:.0f} s |")
        lines += ["", f"Right among confident verdicts: {d['right']} of {d['confident']}; confident faults on "
                      f"healthy recordings: {d['healthy_confident_fault']} of {d['healthy']}; faults outside the "
                      f"library read as none or ambiguous: {d['outside_none_or_ambiguous']} of {d['outside']}; time "
                      f"per diagnosis median {d['wall_s_median']:.0f} s, max {d['wall_s_max']:.0f} s.", "",
                  provenance_line(d.get("provenance"))]
        out["diagnosis"] = "\n".join(lines)
    if "timing" in results:
        t = results["timing"]
        lines = ["| case | elements | wall | CPU (all processes) |", "|---|---|---|---|"]
        elements = t["provenance"]["settings"]["elements"]
        for r in t["rows"]:
            if "failed" not in r:
                lines.append(f"| {r['truth']} {r['variant'] or ''} | {elements} | {r['wall_s']:.0f} s | "
                             f"{r['cpu_s']:.0f} s |")
        lines += ["", f"Median {t['wall_s_median']:.0f} s wall ({t['cpu_s_median']:.0f} s CPU), max "
                      f"{t['wall_s_max']:.0f} s wall ({t['cpu_s_max']:.0f} s CPU).", "",
                  provenance_line(t.get("provenance"))]
        out["timing"] = "\n".join(lines)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="diagnosis,timing,coverage")
    ap.add_argument("--replicas", type=int, default=100)
    ap.add_argument("--coverage-elements", type=int, default=4)
    ap.add_argument("--elements", type=int, default=4, help="elements per blade of the diagnosis cases")
    ap.add_argument("--timing-elements", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=RESULTS)
    ap.add_argument("--cases", type=lambda text: {int(k) for k in text.split(",")}, default=None,
                    help="diagnosis cases to run (indices into CASES; default all)")
    args = ap.parse_args(argv)
    stored = json.loads(args.out.read_text()) if args.out.exists() else {}
    results = {k: v for k, v in stored.items() if k in ("coverage", "diagnosis", "timing")}
    for part in args.only.split(","):
        {"coverage": coverage, "diagnosis": diagnosis, "timing": timing}[part](args, results)
    print(json.dumps({k: {kk: vv for kk, vv in v.items() if kk != "rows"} for k, v in results.items()
                      if isinstance(v, dict)}, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
