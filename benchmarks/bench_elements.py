"""Which meshes the default throw integrates at which tolerances (the range SwitchModel documents).

    python benchmarks/bench_elements.py [--elements 160 200 300 ...] [--tol 1e-6 1e-3] [--timeout 600]
                                        [--solver idas] [--json]

Each (elements, tolerance) runs the paper's Fig 7 throw (120 V at 1 s, 6 s; rtol = atol = tolerance) in a
fresh process with a wall-clock limit and an address-space limit, the up-front mesh check of simulate()
turned off, and reports: closed or the solver's failure, closure time, model build and simulation wall
times, and the peak resident memory. One line per run on stdout. model.MESH_LIMITS comes from these runs.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

CHILD = """
import importlib, json, resource, sys, time
from switch_casadi import SwitchModel, SimulationError, simulate
# measure past the documented limits: turn off simulate()'s up-front mesh check
importlib.import_module("switch_casadi.simulate").check_mesh_for_tolerances = lambda *limits: None
n, tol, solver = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
t0 = time.perf_counter()
model = SwitchModel(n_elements=n)
build = time.perf_counter() - t0
t0 = time.perf_counter()
try:
    res = simulate(model, solver=solver, rtol=tol, atol=tol)
    out = {"ok": True, "closed_at_s": res.events.closed_at, "final_toe_a_m": float(res["toe_a"][-1])}
except SimulationError as exc:
    out = {"ok": False, "error": str(exc)[:200]}
out.update(build_s=build, simulate_s=time.perf_counter() - t0,
           peak_rss_MB=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
print(json.dumps(out))
"""


def run(n: int, tol: float, solver: str, timeout: float, memory_gb: float) -> dict:
    def limit():
        cap = int(memory_gb * 2**30)
        resource.setrlimit(resource.RLIMIT_AS, (cap, cap))
    start = time.perf_counter()
    try:
        proc = subprocess.run([sys.executable, "-c", CHILD, str(n), repr(tol), solver], capture_output=True,
                              text=True, timeout=timeout, preexec_fn=limit)
    except subprocess.TimeoutExpired:
        return {"elements": n, "tol": tol, "ok": False, "error": f"no result within {timeout:g} s"}
    row = {"elements": n, "tol": tol, "wall_s": time.perf_counter() - start}
    lines = proc.stdout.strip().splitlines()
    if proc.returncode == 0 and lines:
        row.update(json.loads(lines[-1]))
    else:
        tail = (proc.stderr.strip().splitlines() or ["(no output)"])[-1]
        row.update(ok=False, error=f"exit {proc.returncode}: {tail[:200]}")
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, nargs="+", default=[160, 200, 250, 300, 400, 600, 1000, 2000])
    ap.add_argument("--tol", type=float, nargs="+", default=[1e-6, 1e-3])
    ap.add_argument("--solver", default="idas", choices=("idas", "cvodes"))
    ap.add_argument("--timeout", type=float, default=600.0, help="wall-clock limit per run, s")
    ap.add_argument("--memory-gb", type=float, default=8.0, help="address-space limit per run, GB")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    rows = []
    for n in args.elements:
        for tol in args.tol:
            row = run(n, tol, args.solver, args.timeout, args.memory_gb)
            rows.append(row)
            print(json.dumps(row) if args.json else
                  f"{n:5d} elements, tol {tol:g}: " + (f"closed at {row['closed_at_s']:.4f} s" if row["ok"] else
                                                        f"FAILED ({row['error']})")
                  + "".join(f", {k} {row[k]:.3g}" for k in ("build_s", "simulate_s", "peak_rss_MB") if k in row),
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
