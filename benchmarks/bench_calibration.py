"""Calibration and diagnosis: speed, recovery and interval coverage, diagnosis accuracy, replay cost.

    python benchmarks/bench_calibration.py [--elements 20] [--replicas 40] [--workers 2]
        [--only speed,coverage,diagnosis,supply] [--out benchmarks/bench_calibration_results.json]

Synthetic recordings (``calibration.synthetic_recording``: simulate() with its supervisor, 1 kHz,
noise 0.1 A on the current and 0.1 mm on the toe, the supply voltage recorded) of a switch whose
R_m, K_e, L_m and K_t differ from the defaults by FACTORS (the fits start from the defaults):

* speed: the 4-parameter fit to three 5 s recordings (120, 105, 90 V), in this process (its
  integrators built by the first fit: timed as "first") and again warm, on 1 and on 2 processes;
  target <= 30 s;
* coverage: --replicas fits of the same truth with independent noise (2 recordings each, 120 and
  100 V): each parameter's error, and the share of 95 % intervals that contain the truth; targets:
  every estimate within 2 %, coverage 90-99 %;
* diagnosis: one recording of every fault class at severities that are not the library's (held
  out) and two healthy ones, diagnosed against every class (BIC, margin 6, --workers processes):
  the share of the confident diagnoses that are right (target >= 90 %), the ambiguous ones, what
  the current alone could not separate, and the time per recording (target <= 60 s);
* supply: a measured supply with a sag and 0.2 V noise, replayed after compression against the
  same throw with every sample a knot (simulate() restarting at each; the switch-on and the cut-off
  as jumps at the last sample of the old level, as the replay reads them): the knots and the
  largest difference in current and toe position, the cost of the compression.

Everything is measured in this run; the results go to --out as JSON and a summary to stdout.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from switch_casadi.calibration import Settings, calibrate, measured_throw, synthetic_recording
from switch_casadi.calibration.diagnosis import diagnose
from switch_casadi.calibration.parallel import fork_map
from switch_casadi.io import write_text_atomic
from switch_casadi.model import SwitchModel
from switch_casadi.parameters import SwitchParameters
from switch_casadi.studies.faults import DUAL_DRIVE, HEALTHY, Structure

FIT = ["R_m", "K_e", "L_m", "K_t"]
FACTORS = {"R_m": 1.2, "K_e": 0.85, "L_m": 1.4, "K_t": 1.15}
# held-out severities: none is one of the library's levels
CASES = [
    ("healthy", {}, None, 120.0), ("healthy", {}, None, 120.0),
    ("chair_friction", {"mu": 0.35}, None, 120.0), ("chair_friction", {"mu": 0.52}, None, 120.0),
    ("obstruction", {"obstruction_gap": 0.003}, None, 120.0), ("obstruction", {"obstruction_gap": 0.007}, None, 120.0),
    ("stretcher_bar", {}, "toe_bar_lost", 120.0), ("stretcher_bar", {}, "back_bar_lost", 120.0),
    ("stretcher_bar", {"k_bar": 300.0, "b_bar": 3e5}, None, 120.0),
    ("lock", {"c_lock": 10.0}, None, 120.0), ("lock", {"c_lock": 0.1}, None, 120.0),
    ("blade_stiffness", {"E": 2.8e11}, None, 120.0), ("blade_stiffness", {"E": 3.5e11}, None, 120.0),
    ("supply", {}, None, 100.0), ("supply", {}, None, 90.0),
    ("actuator", {}, "drive 1 failed", 120.0), ("healthy", {}, "dual drive", 120.0),
]


def truth(model) -> SwitchParameters:
    return model.params.replace(**{n: getattr(model.params, n) * f for n, f in FACTORS.items()})


def recordings(model, voltages, seed, t_end=5.0):
    return [measured_throw(synthetic_recording(model, truth(model), voltage=v, t_end=t_end, seed=seed + k), model)
            for k, v in enumerate(voltages)]


# ----------------------------------------------------------------------------- speed
def speed(elements: int) -> dict:
    model = SwitchModel(n_elements=elements)
    throws = recordings(model, (120.0, 105.0, 90.0), seed=100)
    out = {}
    for label, workers in (("first", 1), ("warm, 1 process", 1), ("warm, 2 processes", 2)):
        start = time.perf_counter()
        cpu = time.process_time()
        result = calibrate(model, throws, FIT, settings=Settings(workers=workers))
        out[label] = {"wall_s": time.perf_counter() - start, "cpu_s_this_process": time.process_time() - cpu,
                      "iterations": result.iterations,
                      "errors": {n: result.estimates[n] / getattr(truth(model), n) - 1 for n in FIT}}
        print(f"speed, {label}: {out[label]['wall_s']:.1f} s, {result.iterations} iterations", file=sys.stderr)
    return out


# ----------------------------------------------------------------------------- coverage
def _replica(args):
    elements, seed = args
    model = _model(HEALTHY.with_elements(elements))
    throws = recordings(model, (120.0, 100.0), seed=1000 + 10 * seed)
    result = calibrate(model, throws, FIT)
    t = truth(model)
    return {"seed": seed, "iterations": result.iterations,
            "errors": {n: result.estimates[n] / getattr(t, n) - 1 for n in FIT},
            "covered": {n: bool(result.ci95[n][0] <= getattr(t, n) <= result.ci95[n][1]) for n in FIT},
            "relative_se": {n: result.std_errors[n] / result.estimates[n] for n in FIT},
            "noise": result.noise}


def coverage(elements: int, replicas: int, workers: int) -> dict:
    start = time.perf_counter()
    rows = fork_map(_replica, [(elements, k) for k in range(replicas)], workers, key=lambda a: a[1] % workers)
    share = {n: float(np.mean([r["covered"][n] for r in rows])) for n in FIT}
    worst = {n: float(np.max(np.abs([r["errors"][n] for r in rows]))) for n in FIT}
    # the interval of the coverage itself: binomial, 95 %
    half = {n: 1.96 * math.sqrt(max(share[n] * (1 - share[n]), 1e-12) / replicas) for n in FIT}
    return {"replicas": rows, "coverage": share, "coverage_all": float(np.mean([all(r["covered"].values())
                                                                              for r in rows])),
            "coverage_binomial_half_width": half, "worst_relative_error": worst,
            "mean_relative_se": {n: float(np.mean([r["relative_se"][n] for r in rows])) for n in FIT},
            "wall_s": time.perf_counter() - start}


# ----------------------------------------------------------------------------- diagnosis
_MODELS: dict = {}


def _model(structure: Structure, params=None):
    if structure not in _MODELS:
        _MODELS[structure] = structure.build(params)
    return _MODELS[structure]


def _case_structure(variant, elements) -> tuple[Structure, Structure]:
    """(the structure the recording comes from, the machine's base structure for the diagnosis)."""
    single = HEALTHY.with_elements(elements)
    dual = DUAL_DRIVE.with_elements(elements)
    scale = elements / 20
    if variant == "toe_bar_lost":
        return Structure((round(15 * scale),), single.drives, (), elements), single
    if variant == "back_bar_lost":
        return Structure((round(20 * scale),), single.drives, (), elements), single
    if variant == "drive 1 failed":
        return Structure(None, dual.drives, (1,), elements), dual
    if variant == "dual drive":
        return dual, dual
    return single, single


def _cpu() -> float:
    """CPU seconds of this process and of its (forked, finished) workers."""
    import resource
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def diagnosis(elements: int, workers: int) -> dict:
    rows = []
    for k, (label, settings, variant, voltage) in enumerate(CASES):
        source, base = _case_structure(variant, elements)
        params = SwitchParameters().replace(**settings)
        rec = synthetic_recording(source.build(params), params, voltage=voltage, seed=500 + k)
        start, cpu = time.perf_counter(), _cpu()
        result = diagnose(rec, base=base, settings=Settings(workers=workers))
        wall, cpu = time.perf_counter() - start, _cpu() - cpu
        top = result.ranking[0]
        rows.append({"truth": label, "settings": settings, "variant": variant, "voltage": voltage,
                     "most_likely": result.most_likely, "ambiguous": result.ambiguous, "margin": result.margin,
                     "inseparable": result.inseparable, "current_alone_inseparable": result.current_inseparable,
                     "needs_toe": result.needs_toe, "severity": top.severity, "wall_s": wall, "cpu_s": cpu,
                     "ranking": [(r.label, r.variant, r.criterion) for r in result.ranking]})
        verdict = "ambiguous" if result.ambiguous else ("right" if result.most_likely == label else "WRONG")
        print(f"diagnosis {label} {settings or variant or ''}: {result.most_likely} ({verdict}, margin "
              f"{result.margin:.1f}, {wall:.1f} s)", file=sys.stderr)
    confident = [r for r in rows if not r["ambiguous"]]
    right = [r for r in confident if r["most_likely"] == r["truth"]]
    return {"cases": rows, "confident": len(confident), "right": len(right),
            "share_right": len(right) / max(len(confident), 1),
            "ambiguous": len(rows) - len(confident),
            "wall_s_median": float(np.median([r["wall_s"] for r in rows])),
            "wall_s_max": float(np.max([r["wall_s"] for r in rows])),
            "cpu_s_median": float(np.median([r["cpu_s"] for r in rows]))}


# ----------------------------------------------------------------------------- supply replay
def supply(elements: int) -> dict:
    from switch_casadi.calibration.replay import Replay
    from switch_casadi.forward_sensitivity import SensitivityIntegrator
    from switch_casadi.recording import Recording
    from switch_casadi.simulate import simulate
    from switch_casadi.supervisor import VoltageProfile
    model = SwitchModel(n_elements=elements)
    t = np.arange(0, 5.0 + 5e-4, 1e-3)
    on = (t > 0.5) & (t <= 3.6)
    clean = np.where(on, 120.0 - 10.0 * np.exp(-(np.maximum(t, 0.5) - 0.5) / 0.05) - 1.5 * (t - 0.5), 0.0)
    measured = clean + np.where(t > 0.45, np.random.default_rng(7).normal(0, 0.2, len(t)), 0.0)
    measured[t <= 0.45] = 0.0
    # every sample a knot, the two jumps vertical at the last sample of the old level (the replay's convention)
    jumps = [int(np.searchsorted(t, 0.5)), int(np.searchsorted(t, 3.6))]
    knots_t = np.insert(t, [j + 1 for j in jumps], t[jumps])
    knots_v = np.insert(measured, [j + 1 for j in jumps], measured[[j + 1 for j in jumps]])
    everywhere = simulate(model, voltage=VoltageProfile(knots_t, knots_v), t_end=5.0, dt=1e-3, rtol=1e-8,
                          atol=1e-8, supervise=False)
    rec = Recording(t, {"supply_voltage": measured, "current": everywhere["current"], "toe_a": everywhere["toe_a"]},
                    {"supply_voltage": "V", "current": "A", "toe_a": "m"}, "sagging supply")
    throw = measured_throw(rec, model)
    start = time.perf_counter()
    replay = Replay(model, throw, SensitivityIntegrator(model, 0, 1e-8, 1e-8))
    Y, _ = replay.evaluate(model.parameter_vector(), np.zeros((len(model.parameters), 0)))
    wall = time.perf_counter() - start
    differences = {name: float(np.max(np.abs(Y[:, j] - rec[name]))) for j, name in enumerate(throw.signals)}
    return {"samples": len(t), "knots": len(throw.supply.times), "tolerance_V": throw.supply.tolerance,
            "max_error_V": throw.supply.max_error, "rms_error_V": throw.supply.rms_error,
            "max_difference": differences, "replay_s": wall, "every_sample_s": everywhere.metadata["wall_time_s"],
            "off_at": throw.supply.off_at}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=20)
    ap.add_argument("--replicas", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default="speed,coverage,diagnosis,supply")
    ap.add_argument("--out", default="benchmarks/bench_calibration_results.json")
    args = ap.parse_args(argv)
    parts = args.only.split(",")
    path = Path(args.out)
    results = json.loads(path.read_text()) if path.exists() else {}
    results.update(elements=args.elements, cpu_count=os.cpu_count())
    for part, run in (("speed", lambda: speed(args.elements)),
                      ("coverage", lambda: coverage(args.elements, args.replicas, args.workers)),
                      ("diagnosis", lambda: diagnosis(args.elements, args.workers)),
                      ("supply", lambda: supply(args.elements))):
        if part in parts:
            results[part] = run()
            write_text_atomic(path, json.dumps(results, indent=1, default=float))
    summary = {k: v for k, v in results.items() if k != "coverage" and k != "diagnosis"}
    if "coverage" in results:
        c = results["coverage"]
        summary["coverage"] = {k: c[k] for k in ("coverage", "coverage_all", "worst_relative_error",
                                                 "mean_relative_se", "wall_s")}
    if "diagnosis" in results:
        d = results["diagnosis"]
        summary["diagnosis"] = {k: d.get(k) for k in ("confident", "right", "share_right", "ambiguous",
                                                      "wall_s_median", "wall_s_max", "cpu_s_median")}
    print(json.dumps(summary, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
