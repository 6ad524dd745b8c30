"""Optimal profiles designed on the full model against the reduced design, replayed on the full model.

Run: .venv/bin/python benchmarks/bench_optimal_full.py [--elements 20] [--intervals 60]
     [--objectives energy peak_current time] [--direction normal|reverse|both] [--repeats 1] [--out FILE.json]

For each direction and objective (3.4 s throw for energy and peak current): the reduced design
(optimal.optimise, the baseline, timed in the same run, on at least its own 60 intervals) and the
full-model design (optimal_full.optimise_full, warm started from it), each replayed at rtol = atol =
1e-8 under the supervisor (optimal_full.verify: IDAS,
from the end position the throw leaves, switched on at 1 s) and checked against the request's
bounds with no allowance. Reported: solve wall and CPU time (median over repeats; the full time
includes the reduced warm start, the NLP build, the hold to switch-on and the warm start's IDAS
run), IPOPT iterations and status, and on replay the integrator, the energy to closure and in all,
peak current, landing speed, closure time against plan, and how far each bound is exceeded.
The target: the 3.4 s minimum-energy profile on 2 x 20 elements in <= 60 s. The load average
(os.getloadavg) before and after is recorded: timings on a shared machine are only comparable
within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import replace

import numpy as np
from switch_casadi_controllers.optimal import ProfileRequest, optimise
from switch_casadi_controllers.optimal_full import (
    WARM_INTERVALS,
    CollocationOptions,
    FullDesigner,
    optimise_full,
    verify,
)
from switch_casadi_controllers.reduced import ReducedModel

from switch_casadi.io import write_text_atomic
from switch_casadi.model import SwitchModel


def timed(function):
    """(result, wall s, CPU s of this process)."""
    c0, w0 = time.process_time(), time.perf_counter()
    out = function()
    return out, time.perf_counter() - w0, time.process_time() - c0


def replay_figures(model, profile, t_start: float = 1.0) -> dict:
    rep = verify(model, profile, t_start)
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
           "full": {"status": full.status, "wall_s": float(np.median([r[1] for r in full_runs])),
                    "cpu_s": float(np.median([r[2] for r in full_runs])), "nlp_build_s": build,
                    "ipopt": full.solver_stats, "planned": full.predicted}}
    if full.success:
        row["full"]["replay"] = replay_figures(model, full)
    row["full_over_reduced_time"] = row["full"]["wall_s"] / row["reduced"]["wall_s"]
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=20, help="elements per blade (default 20)")
    ap.add_argument("--intervals", type=int, default=60, help="voltage knot intervals (default 60)")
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
    load_before, rows = os.getloadavg(), []
    for direction in directions:
        for objective in args.objectives:
            row = run_objective(model, objective, args.intervals, args.repeats, options, direction)
            rows.append(row)
            print(json.dumps(row, default=float), file=sys.stderr, flush=True)
    out = {"elements": args.elements, "states": len(model.states), "algebraics": len(model.algebraics),
           "degree": args.degree, "linear_solver": args.linear_solver,
           "load_average_1_5_15_min": {"before": load_before, "after": os.getloadavg()}, "rows": rows}
    text = json.dumps(out, indent=2, default=float)
    if args.out:
        write_text_atomic(args.out, text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
