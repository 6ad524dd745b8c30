"""Optimal profiles designed on the full model against the reduced design, replayed on the full model.

Run: .venv/bin/python benchmarks/bench_optimal_full.py [--elements 20] [--intervals 16]
     [--objectives energy peak_current time] [--direction normal|reverse|both] [--repeats 1] [--out FILE.json]
Stored: --intervals 16 --direction normal --out benchmarks/bench_optimal_full_results.json, and
        --intervals 16 --direction reverse --out benchmarks/bench_optimal_full_reverse_results.json
        (markdown_tables() writes docs/control.md's tables from them).

For each direction and objective (3.4 s throw for energy and peak current): the reduced design
(optimal.optimise, the baseline, timed in the same run, on at least its own 60 intervals) and the
full-model design (optimal_full.optimise_full, warm started from it), each replayed at rtol = atol =
1e-8 under the supervisor (optimal_full.verify: IDAS, from the end position the throw leaves, switched
on at 1 s) and checked against the request's bounds with no allowance; the full design's verdict is
that replay's (optimal_full.judge), IPOPT's status is reported beside it. Reported: solve wall and CPU
time (median over repeats; the full time includes the reduced warm start, the NLP build, the hold to
switch-on, the warm start's IDAS run and the verdict's replay), IPOPT iterations and status, and on
replay the integrator, the energy to closure and in all, peak current, landing speed, closure time
against plan, and how far each bound is exceeded. Every stored file carries its provenance (commit,
date, machine, load before the run, settings; provenance.py) and the load after it: timings on a
shared machine are only comparable within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from provenance import provenance, provenance_line, write_results
from switch_casadi_controllers.optimal import ProfileRequest, optimise
from switch_casadi_controllers.optimal_full import (
    WARM_INTERVALS,
    CollocationOptions,
    FullDesigner,
    optimise_full,
    verify,
)
from switch_casadi_controllers.reduced import ReducedModel

from switch_casadi.model import SwitchModel

STORED = {"normal": Path(__file__).with_name("bench_optimal_full_results.json"),
          "reverse": Path(__file__).with_name("bench_optimal_full_reverse_results.json")}


def timed(function):
    """(result, wall s, CPU s of this process)."""
    c0, w0 = time.process_time(), time.perf_counter()
    out = function()
    return out, time.perf_counter() - w0, time.process_time() - c0


def replay_figures(model, profile, t_start: float = 1.0, rep: dict | None = None) -> dict:
    """The replay's figures (rep: a verify() replay already made, else one made here)."""
    rep = rep or verify(model, profile, t_start)
    s, res = rep["summary"], rep["result"]
    to_closure = res.t <= (s["closed_at_s"] if s["closed"] else res.t[-1])
    return {"solver": rep["solver"], "closed_at_s": s["closed_at_s"], "closure_vs_plan_s": rep["closure_delay_s"],
            "energy_to_closure_J": float(np.trapezoid(res["power"][to_closure], res.t[to_closure])),
            "energy_J": s["energy_J"], "peak_current_A": s["peak_current_A"],
            "landing_speed_m_s": s["landing_speed_m_s"], "bounds_held": rep["bounds"], "excess": rep["excess"]}


def run_objective(model, objective: str, intervals: int, repeats: int, options: CollocationOptions,
                  direction: str = "normal") -> dict:
    rq = ProfileRequest(objective, None if objective == "time" else 3.4, intervals=intervals, max_cpu_time=600.0,
                        direction=direction)
    reduced = ReducedModel(model.params, model.n_elements)
    red_rq = replace(rq, intervals=max(intervals, WARM_INTERVALS))   # its RK4 needs its own fine grid
    red_runs = [timed(lambda: optimise(red_rq, reduced)) for _ in range(repeats)]
    full_runs = [timed(lambda: optimise_full(rq, model, options=options)) for _ in range(repeats)]
    red, full = red_runs[-1][0], full_runs[-1][0]
    build = timed(lambda: FullDesigner(model, rq, options))[1]
    row = {"direction": direction, "objective": objective, "intervals": intervals,
           "reduced": {"status": red.status, "intervals": red_rq.intervals,
                       "wall_s": float(np.median([r[1] for r in red_runs])),
                       "cpu_s": float(np.median([r[2] for r in red_runs])), "planned": red.predicted,
                       "replay": replay_figures(model, red)},
           "full": {"status": full.status, "converged": full.converged, "success": full.success,
                    "message": full.message, "wall_s": float(np.median([r[1] for r in full_runs])),
                    "cpu_s": float(np.median([r[2] for r in full_runs])), "nlp_build_s": build,
                    "ipopt": full.solver_stats, "planned": full.predicted}}
    if full.verification:
        row["full"]["replay"] = replay_figures(model, full, rep=full.verification["replay"])
        row["full"]["replay"]["closure_within_tolerance"] = full.verification["checks"]["closure"]
    row["full_over_reduced_time"] = row["full"]["wall_s"] / row["reduced"]["wall_s"]
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=20, help="elements per blade (default 20)")
    ap.add_argument("--intervals", type=int, default=16,
                    help="voltage knot intervals (default 16, the optimal-full controller's)")
    ap.add_argument("--objectives", nargs="+", default=["energy", "peak_current", "time"],
                    choices=["energy", "peak_current", "time"])
    ap.add_argument("--direction", choices=["normal", "reverse", "both"], default="normal",
                    help="throw direction(s): normal (blade A closes, from rest), reverse (blade B closes, from the "
                         "normal end position) or both (default normal)")
    ap.add_argument("--repeats", type=int, default=1, help="solves per objective and design (median reported)")
    ap.add_argument("--linear-solver", default="mumps", choices=["mumps", "spral"])
    ap.add_argument("--degree", type=int, default=3, help="Radau IIA points per interval (default 3)")
    ap.add_argument("--out", help="write the results as JSON here")
    args = ap.parse_args(argv)
    model = SwitchModel(n_elements=args.elements)
    options = CollocationOptions(degree=args.degree, linear_solver=args.linear_solver)
    directions = ["normal", "reverse"] if args.direction == "both" else [args.direction]
    settings = {**{k: v for k, v in vars(args).items() if k != "out"},
                "threads": {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}}
    prov, rows = provenance(settings), []
    for direction in directions:
        for objective in args.objectives:
            row = run_objective(model, objective, args.intervals, args.repeats, options, direction)
            rows.append(row)
            print(json.dumps(row, default=float), file=sys.stderr, flush=True)
    out = {"provenance": prov, "elements": args.elements, "states": len(model.states),
           "algebraics": len(model.algebraics), "degree": args.degree, "linear_solver": args.linear_solver,
           "load_average_after_1_5_15": [round(x, 2) for x in os.getloadavg()], "rows": rows}
    if args.out:
        write_results(args.out, out)
    print(json.dumps(out, indent=1, default=float))
    return 0


def _fmt(value, spec: str, scale: float = 1.0) -> str:
    return "–" if value is None else format(scale * value, spec)


def design_table(results: dict) -> str:
    """One direction's stored designs: reduced against full, with the full design's verdict."""
    lines = ["| objective | design | solve wall [s] | IPOPT | bounds on replay | energy to closure [J] | "
             "peak current [A] | landing [mm/s] | closure vs plan [ms] |", "|---|---|---|---|---|---|---|---|---|"]
    for row in results["rows"]:
        for name in ("reduced", "full"):
            d = row[name]
            rep = d.get("replay") or {}
            held = rep.get("bounds_held", {})
            broken = [name for name, ok in held.items() if not ok]
            verdict = "no replay" if not held else f"broken: {', '.join(broken)}" if broken else "held"
            ipopt = d["status"] + (f", {d['ipopt']['iterations']} it." if "ipopt" in d else "")
            title = f"{name} ({d.get('intervals', row['intervals'])} intervals)"
            lines.append(f"| {row['objective']} | {title} | {d['wall_s']:.1f} | {ipopt} | {verdict} | "
                         f"{_fmt(rep.get('energy_to_closure_J'), '.0f')} | {_fmt(rep.get('peak_current_A'), '.2f')} | "
                         f"{_fmt(rep.get('landing_speed_m_s'), '.2f', 1e3)} | "
                         f"{_fmt(rep.get('closure_vs_plan_s'), '+.1f', 1e3)} |")
    after = results.get("load_average_after_1_5_15")
    return "\n".join(lines) + "\n\n" + provenance_line(results.get("provenance")) + (
        f" *Load after the run {'/'.join(f'{x:g}' for x in after)}; {results['elements']} elements per blade, "
        f"{results['states']} states.*" if after else "")


def markdown_tables() -> dict[str, str]:
    """docs/control.md's tables, from the stored results of each direction."""
    return {f"designs_{direction}": design_table(json.loads(path.read_text(encoding="utf-8")))
            for direction, path in STORED.items()}


if __name__ == "__main__":
    raise SystemExit(main())
