"""Sweep throughput on Dask: 2 workers against 1, Dask's overhead per case, a 1000-case sweep.

    python benchmarks/bench_sweep.py [--cases 1000] [--batch 24] [--repeats 3] [--t-end 8] [--dt 0.002]

Cases are a Latin hypercube over chair friction, supply voltage and Young's modulus (a Monte
Carlo of real throws: each closes, cuts off and brakes). Every figure is measured in this run:

* serial: the same cases through ``run_case`` in this process (no Dask): the baseline;
* 1 and 2 workers: the batch through the sweep's own task (``run_case_limited``: each case in
  its worker's child process, under the default case_timeout) on a warm LocalCluster (models
  built, integrators cached), wall time from submission to the last result; the two measured
  alternately, medians of repeats;
* overhead per case: (wall x workers / cases - time inside run_case) / time inside run_case;
  of it, the round trip to the worker's child process (a trivial call through runner.Runner);
* the full engine (``run_sweep``: spec, progress, Parquet parts) on --cases cases, 2 workers,
  cluster start-up included.

Targets: 2 workers >= 1.6x one worker; overhead < 10 %; 1000 cases < 2 minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

from switch_casadi.studies.runner import Runner
from switch_casadi.studies.spec import CASE_TIMEOUT_S, parse_spec
from switch_casadi.studies.sweep import dask_client, expand, run_case, run_case_limited, run_sweep

SPEC = """
[sweep]
name = "bench"
method = "lhs"
samples = {n}
seed = 11
flush_every = 50

[throw]
t_end = {t_end}
dt = {dt}

[parameters.mu]
low = 0.1
high = 0.5

[parameters.voltage]
low = 100.0
high = 130.0

[parameters.E]
low = 1.8e11
high = 2.6e11
"""


def _spec(n: int, t_end: float, dt: float):
    return parse_spec(SPEC.format(n=n, t_end=t_end, dt=dt), origin="bench")


def serial(cases, throw) -> tuple[float, list[float]]:
    """Wall time of the cases run one after another in this process, and each case's own time."""
    run_case(cases[0], throw)                                  # build the model and integrators first
    start = time.perf_counter()
    inside = [run_case(c, throw)[0]["case_wall_s"] for c in cases]
    return time.perf_counter() - start, inside


def on_dask(client, cases, throw) -> tuple[float, list[float]]:
    """Wall time of the batch on the client's workers, and each case's time inside its worker."""
    futures = client.map(run_case_limited, cases, throw=throw, timeout=CASE_TIMEOUT_S, pure=False)
    start = time.perf_counter()
    results = client.gather(futures)   # this client's own (distributed.wait would use the default client)
    wall = time.perf_counter() - start
    rows = [row for row, _ in results]
    assert all(r["status"] == "done" for r in rows), [r["error"] for r in rows if r["status"] != "done"]
    return wall, [r["case_wall_s"] for r in rows]


def runner_round_trip(calls: int = 500) -> float:
    """Median seconds of one call through a case runner's child process, for a trivial function."""
    child = Runner()
    try:
        child.call(json.dumps, json.dumps, ({"mu": 0.1},), CASE_TIMEOUT_S)   # start the child
        times = []
        for _ in range(calls):
            start = time.perf_counter()
            child.call(json.dumps, json.dumps, ({"mu": 0.1},), CASE_TIMEOUT_S)
            times.append(time.perf_counter() - start)
    finally:
        child.close()
    return statistics.median(times)


def warm(client, cases, throw, workers: int) -> None:
    """One case per worker first, so every worker has built its model and integrators."""
    for address in list(client.scheduler_info()["workers"])[:workers]:
        client.gather(client.submit(run_case_limited, cases[0], throw, timeout=CASE_TIMEOUT_S, pure=False,
                                    workers=[address]))


def measure(cases, throw, repeats: int) -> tuple[dict, dict]:
    """1 and 2 workers, each on its own warm LocalCluster, measured alternately so that a change
    in the machine's load (other jobs share its CPUs) affects both alike."""
    with dask_client(workers=1) as one, dask_client(workers=2) as two:
        warm(one, cases, throw, 1)
        warm(two, cases, throw, 2)
        runs: dict[int, list] = {1: [], 2: []}
        for _ in range(repeats):
            for n, client in ((1, one), (2, two)):
                runs[n].append(on_dask(client, cases, throw))
    return tuple(_figures(n, runs[n], len(cases)) for n in (1, 2))


def _figures(workers: int, runs, n_cases: int) -> dict:
    wall = statistics.median(w for w, _ in runs)
    inside = statistics.median(statistics.mean(t) for _, t in runs)
    per_case = wall * workers / n_cases
    return {"workers": workers, "wall_s": wall, "cases_per_s": n_cases / wall, "inside_case_s": inside,
            "overhead_frac": (per_case - inside) / inside}


def full_sweep(n: int, t_end: float, dt: float, workers: int) -> dict:
    spec = _spec(n, t_end, dt)
    with tempfile.TemporaryDirectory() as tmp:
        start = time.perf_counter()
        counts = run_sweep(spec, Path(tmp) / "out", workers=workers, progress=False)
        wall = time.perf_counter() - start
    return {"cases": n, "workers": workers, "wall_s": wall, "done": counts["done"], "failed": counts["failed"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=60, help="cases per throughput measurement (default 60)")
    ap.add_argument("--repeats", type=int, default=3, help="repeats of each throughput measurement (median)")
    ap.add_argument("--cases", type=int, default=1000, help="cases of the full-engine sweep (0: skip)")
    ap.add_argument("--t-end", type=float, default=8.0, help="simulated seconds per throw (default 8)")
    ap.add_argument("--dt", type=float, default=2e-3, help="output interval, s (default 0.002)")
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = ap.parse_args(argv)

    spec = _spec(args.batch, args.t_end, args.dt)
    cases, throw = expand(spec), spec.throw_settings
    load_before = os.getloadavg()
    serial_runs = [serial(cases, throw) for _ in range(args.repeats)]
    base_wall = statistics.median(w for w, _ in serial_runs)
    one, two = measure(cases, throw, args.repeats)
    result = {"machine_cpus": os.cpu_count(), "t_end_s": args.t_end, "dt_s": args.dt,
              "batch": args.batch, "repeats": args.repeats,
              "serial": {"wall_s": base_wall, "per_case_s": base_wall / len(cases)},
              "one_worker": one, "two_workers": two, "speedup_2_vs_1": one["wall_s"] / two["wall_s"],
              "one_worker_vs_serial": base_wall / one["wall_s"], "runner_round_trip_s": runner_round_trip()}
    if args.cases:
        result["full_sweep"] = full_sweep(args.cases, args.t_end, args.dt, 2)
    result["load_average_1min"] = {"before": load_before[0], "after": os.getloadavg()[0]}
    if args.json:
        print(json.dumps(result, indent=2))
        return 0
    print(f"{len(cases)} cases ({args.t_end:g} s throws, dt {args.dt:g} s), medians of {args.repeats}; "
          f"{result['machine_cpus']} CPUs, load average {load_before[0]:.1f} before, "
          f"{result['load_average_1min']['after']:.1f} after (other jobs share the CPUs):")
    print(f"  serial, in process   {base_wall:7.2f} s   {base_wall / len(cases):.3f} s/case")
    for r in (one, two):
        print(f"  dask, {r['workers']} worker(s)     {r['wall_s']:7.2f} s   {r['cases_per_s']:.2f} cases/s   "
              f"inside case {r['inside_case_s']:.3f} s   overhead {100 * r['overhead_frac']:.1f} %")
    print(f"  speed-up 2 vs 1 worker: {result['speedup_2_vs_1']:.2f}x (target >= 1.6x)")
    print(f"  round trip to a worker's case process: {result['runner_round_trip_s'] * 1e3:.3f} ms")
    if args.cases:
        fs = result["full_sweep"]
        print(f"  run_sweep {fs['cases']} cases, 2 workers (start-up, Parquet): {fs['wall_s']:.1f} s "
              f"({fs['done']} done, {fs['failed']} failed; target < 120 s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
