"""Closure sensitivities for every scalar parameter against an independent finite-difference reference.

    python benchmarks/bench_sensitivity.py [--elements 20] [--names mu,L_m,...] [--workers 2]
                                           [--out benchmarks/bench_sensitivity_results.json]

For the default throw (120 V at 1 s, 2 x 20 elements) and each scalar parameter:

* the sensitivities: ``ClosureSensitivity`` at rtol = atol = 1e-9 (IDAS, forward sensitivities,
  each direction sized from a pilot run), in groups of GROUP parameters, L_m once more alone and
  in another group to show that a direction does not depend on the others;
* the reference: ``ReferenceClosure`` (CVODES on an ODE form of the same equations, accelerations
  from the numerically inverted mass matrix, no sensitivities, rtol = 1e-12, its own Newton on the
  closure), Richardson-extrapolated central differences at relative steps 1e-2 and 5e-3 (absolute
  where the value is 0), on --workers processes;
* the verdict for the closure time and each output at closure (toe velocity, current, actuator
  force, motor speed): "ok" when |sensitivity - reference| <= 1e-3 |reference| + the reference's own
  error estimate (the Richardson extrapolation against the finer central difference); "zero" when both
  are exactly zero (the parameter does not reach the throw before closure); "unresolved" when both
  elasticities |dy/dp p / y| are below 1e-7 (checked first): the sensitivities control each direction to about rtol
  = 1e-9 of its largest state sensitivity, so an output moved by less than 100 times that has no
  relative accuracy to check (and the reference resolves such a change, 1e-9 of the metric over
  its steps, only to a few per cent); otherwise "FAIL". A parameter on a
  branch point of the model (obstruction_gap = 0: any positive value puts an obstacle in the toe's
  way; obstruction_gap_b = 0 one where blade B starts) has no derivative and is listed as such.

Results (one row per parameter and metric) are written to --out as JSON, and a markdown table to
stdout. Targets: every row "ok", "zero" or "unresolved".
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from provenance import provenance, provenance_line

from switch_casadi.errors import SimulationError
from switch_casadi.io import write_text_atomic
from switch_casadi.model import SwitchModel
from switch_casadi.parameters import names as parameter_names
from switch_casadi.studies.sensitivity import AT_CLOSURE, ClosureSensitivity, ReferenceClosure, reference_derivatives

GROUP = 8
RELATIVE = 1e-3
RESOLUTION = 1e-7   # elasticity below which neither computation resolves a derivative (100 x the sensitivities' rtol)
BRANCH_POINTS = {"obstruction_gap": "no derivative at 0: any positive gap puts an obstacle in the toe's way",
                 "obstruction_gap_b": "no derivative at 0: any positive gap puts an obstacle where blade B starts"}
METRICS = ("closed_at_s", *AT_CLOSURE)

_worker: dict = {}


def _reference_row(args):
    """Finite differences of the reference for one parameter (in a worker process)."""
    n_elements, name, h = args
    if "ref" not in _worker:
        model = SwitchModel(n_elements=n_elements)
        _worker.update(model=model, ref=ReferenceClosure(model))
    model, ref = _worker["model"], _worker["ref"]
    start = time.perf_counter()
    try:
        fd = reference_derivatives(ref, model.parameter_vector(), name, h)
    except SimulationError as exc:      # the parameter it failed on, for the parent's traceback
        raise SimulationError(exc.t_reached, exc.solver, f"the reference for {name}: {exc.solver_message}") from None
    return name, fd, time.perf_counter() - start


def verdict(sens: float, fd: float, fd_error: float, value: float, scale: float) -> str:
    if sens == 0 and fd == 0:
        return "zero"
    if max(abs(sens), abs(fd)) * scale / abs(value) < RESOLUTION:
        return "unresolved"
    if abs(sens - fd) <= RELATIVE * abs(fd) + fd_error:
        return "ok"
    return "FAIL"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=20)
    ap.add_argument("--names", help="comma-separated parameters (default: all)")
    ap.add_argument("--workers", type=int, default=2, help="processes for the reference (default 2)")
    ap.add_argument("--out", default="benchmarks/bench_sensitivity_results.json")
    ap.add_argument("--tabulate", action="store_true",
                    help="recompute the verdicts and the table from --out's stored numbers, without integrating")
    args = ap.parse_args(argv)
    if args.tabulate:
        return tabulate(Path(args.out))
    names = args.names.split(",") if args.names else parameter_names()
    prov = provenance({"elements": args.elements, "names": args.names, "workers": args.workers})   # before the run
    model = SwitchModel(n_elements=args.elements)
    p = model.parameter_vector()
    differentiable = [n for n in names if n not in BRANCH_POINTS]

    sens, timings = {}, []
    for k in range(0, len(differentiable), GROUP):
        group = differentiable[k:k + GROUP]
        start = time.perf_counter()
        result = ClosureSensitivity(model, group).evaluate()
        timings.append({"names": group, "seconds": time.perf_counter() - start})
        sens.update({n: result for n in group})
        print(f"sensitivities {group}: {timings[-1]['seconds']:.1f} s", file=sys.stderr)
    nominal = next(iter(sens.values()))
    h = nominal["closed_at_s"] - 1.0
    independence = {}
    if "L_m" in differentiable:
        for label, group in (("alone", ["L_m"]), ("with K_t, J_m", ["K_t", "J_m", "L_m"])):
            independence[label] = ClosureSensitivity(model, group).evaluate()["d_closed_at_s"]["L_m"]
        independence["in the table"] = sens["L_m"]["d_closed_at_s"]["L_m"]

    start = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as pool:
        reference = {name: (fd, wall) for name, fd, wall in
                     pool.map(_reference_row, [(args.elements, n, h) for n in differentiable])}
    reference_s = time.perf_counter() - start

    rows = []
    for name in names:
        i = model.parameters.index(name)
        scale = abs(p[i]) if p[i] != 0 else 1.0
        if name in BRANCH_POINTS:
            rows.append({"parameter": name, "value": p[i], "metric": "all", "status": BRANCH_POINTS[name]})
            continue
        fd = reference[name][0]
        for metric in METRICS:
            s = sens[name]["d_closed_at_s" if metric == "closed_at_s" else f"d_{metric}"][name]
            value = nominal[metric] - (1.0 if metric == "closed_at_s" else 0.0)   # the duration for t_c
            f, f_err = fd[metric]
            rows.append({"parameter": name, "value": p[i], "metric": metric, "metric_value": value,
                         "sensitivity": s, "reference": f, "reference_error": f_err,
                         "relative_error": abs(s - f) / abs(f) if f else (0.0 if s == 0 else float("inf")),
                         "elasticity": s * scale / value, "status": verdict(s, f, f_err, value, scale)})
    summary = {"provenance": prov, "elements": args.elements, "closed_at_s": nominal["closed_at_s"], "rows": rows,
               "sensitivity_timings": timings, "reference_s": reference_s, "workers": args.workers,
               "L_m_independence": independence, "cpu_count": os.cpu_count(),
               "counts": {s: sum(r["status"] == s for r in rows) for s in {r["status"] for r in rows}}}
    write_text_atomic(Path(args.out), json.dumps(summary, indent=1, default=float))
    print(table(rows))
    print(f"\nstatus counts: {summary['counts']}; L_m dt_c/dL_m {independence}; reference {reference_s:.0f} s")
    return 0 if not any(r["status"] == "FAIL" for r in rows) else 1


def tabulate(path: Path) -> int:
    """Verdicts and table again from a results file (after a change of the criteria)."""
    summary = json.loads(path.read_text())
    for r in summary["rows"]:
        if r["metric"] != "all":
            scale = abs(r["value"]) if r["value"] != 0 else 1.0
            r["status"] = verdict(r["sensitivity"], r["reference"], r["reference_error"], r["metric_value"], scale)
    statuses = {r["status"] for r in summary["rows"]}
    summary["counts"] = {s: sum(r["status"] == s for r in summary["rows"]) for s in statuses}
    write_text_atomic(path, json.dumps(summary, indent=1, default=float))
    print(table(summary["rows"]))
    print(f"\nstatus counts: {summary['counts']}")
    return 0 if not any(r["status"] == "FAIL" for r in summary["rows"]) else 1


def table(rows) -> str:
    """Markdown: one line per parameter, dt_c/dp beside the reference, the worst output row."""
    lines = ["| parameter | value | dt_c/dp (sensitivity) | dt_c/dp (reference) | rel. error | "
             "worst output rel. error | status |", "|---|---|---|---|---|---|---|"]
    by_name: dict = {}
    for r in rows:
        by_name.setdefault(r["parameter"], []).append(r)
    for name, rs in by_name.items():
        if rs[0]["metric"] == "all":
            lines.append(f"| {name} | {rs[0]['value']:g} | - | - | - | - | {rs[0]['status']} |")
            continue
        tc = rs[0]
        outputs = [r for r in rs[1:] if r["status"] == "ok"]
        worst = max((r["relative_error"] for r in outputs), default=float("nan"))
        statuses = sorted({r["status"] for r in rs})
        lines.append(f"| {name} | {tc['value']:g} | {tc['sensitivity']:.6e} | {tc['reference']:.6e} | "
                     f"{tc['relative_error']:.1e} | {worst:.1e} | {', '.join(statuses)} |")
    return "\n".join(lines)


RESULTS = Path(__file__).with_name("bench_sensitivity_results.json")


def summary_table(summary: dict) -> str:
    """The verdicts' counts, the accuracy of the "ok" closure-time rows and the cost of both computations."""
    rows = summary.get("rows", [])
    counts = summary.get("counts", {})
    ok_closure = [r["relative_error"] for r in rows if r["metric"] == "closed_at_s" and r["status"] == "ok"]
    timings = summary.get("sensitivity_timings", [])
    lines = ["| figure | value |", "|---|---|", f"| rows (parameter × metric) | {len(rows)} |"]
    lines += [f"| {status} | {n} |" for status, n in sorted(counts.items())]
    if ok_closure:
        lines += [f"| closure time, \"ok\" rows: largest relative difference | {max(ok_closure):.1e} |",
                  f"| closure time, \"ok\" rows: median relative difference | {float(np.median(ok_closure)):.1e} |"]
    if timings:
        lines.append(f"| sensitivities of {sum(len(t['names']) for t in timings)} parameters, in {len(timings)} "
                     f"groups | {sum(t['seconds'] for t in timings):.0f} s |")
    if "reference_s" in summary:
        lines.append(f"| the reference, on {summary.get('workers', '?')} processes | {summary['reference_s']:.0f} s |")
    return "\n".join(lines)


def markdown_tables() -> dict[str, str]:
    """The docs' tables of the stored run (benchmarks/readme_numbers.py)."""
    summary = json.loads(RESULTS.read_text(encoding="utf-8"))
    line = provenance_line(summary.get("provenance"))
    return {"summary": f"{summary_table(summary)}\n\n{line}", "parameters": f"{table(summary['rows'])}\n\n{line}"}


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
