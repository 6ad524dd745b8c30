"""The MPC step as generated C against the same step in Python, on >= 10 000 recorded steps.

Run: .venv/bin/python benchmarks/bench_controller_c.py [--steps 10000] [--elements 10] [--paced] [--realtime]
     [--keep DIR] [--measurements FILE] [--out FILE.json]

1. Records the measurements the Python MPC sees in closed-loop throws on the full plant (every
   scenario, then again with noisy sensors of other seeds) until there are --steps of them.
2. Exports the MPC (switch-casadi export-controller mpc), compiles its standalone driver with
   cc -std=c99 -O2, and lets it replay the recording: per step the monotonic clock (wall) and
   the thread's CPU clock, median, p99 and maximum, deadline misses at 100 Hz (a step longer
   than the 10 ms period) and steps over 2 ms (the target: max <= 2 ms, no misses).
3. Replays the same recording through the Python controller (the same step Function in CasADi's
   virtual machine) in the same run, with the same clocks; checks that both give the same voltages,
   and counts the steps whose SQP stopped at its iteration limit (sqp_max_iter) rather than converged.

Where the maximum is missed, the summary says why: a step whose wall time far exceeds its CPU time
was preempted (another process had the core), one whose CPU time is long did the work itself or
lost its virtual CPU to the hypervisor (the guest counts stolen time as the running thread's: the
steal time /proc/stat reports over the C run is given). --paced releases the steps at 100 Hz, as
the control loop does (the wall time is then the response time from the release), --realtime asks
the driver for locked memory and SCHED_FIFO, the usual real-time setup. Times on a shared machine
are noisy: run it on a quiet one for the figures.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from provenance import provenance, provenance_line, write_results
from switch_casadi_controllers.export import (
    MeasurementRecorder,
    build,
    export_controller,
    read_measurements,
    write_measurements,
)
from switch_casadi_controllers.harness import ControlContext, HarnessConfig, Sensors, run_closed_loop
from switch_casadi_controllers.mpc import NonlinearMPC
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.integrate import Integrator
from switch_casadi.model import SwitchModel

PERIOD_S = 0.01
TARGET_MAX_S = 2e-3
TARGET_C_MEDIAN_US, TARGET_C_P99_US = 200.0, 1000.0
RESULTS = Path(__file__).resolve().parent / "bench_controller_c_steps_results.json"


def record(model, steps: int) -> tuple[list, list[np.ndarray]]:
    """Starts and measurement sequences of closed-loop MPC throws until there are ``steps`` samples."""
    integ = Integrator(model)
    recorder = MeasurementRecorder(NonlinearMPC())
    seed = 0
    while sum(len(t) for t in recorder.throws) < steps:
        for scenario in SCENARIOS.values():
            sensors = Sensors(toe_noise_m=1e-4, current_noise_A=0.2, speed_noise_rad_s=2.0, seed=seed) if seed else None
            run_closed_loop(model, recorder, scenario, HarnessConfig(sensors=sensors or Sensors()), integ)
            print(f"recorded {sum(len(t) for t in recorder.throws)} steps", file=sys.stderr, end="\r")
        seed += 1
    print(file=sys.stderr)
    return recorder.starts, [np.asarray(t) for t in recorder.throws]


def last_solve(solver) -> dict:
    """The stats of the solver's last solve inside another Function (the step): CasADi keeps them with the
    memory that call checked out, not memory 0 (a direct call's)."""
    for mem in range(1, 8):
        try:
            return solver.stats(mem)
        except RuntimeError:
            continue
    return {}


def python_replay(mpc: NonlinearMPC, starts, throws) -> dict:
    """The recording through the Python step Function, timed like the driver (first throw untimed), with
    each timed step's SQP iterations and whether it stopped at the iteration limit."""
    wall, cpu, volts, iterations, at_limit = [], [], [], [], 0
    for i, (start, ys) in enumerate(zip([starts[0], *starts], [throws[0], *throws], strict=True)):
        memory = np.asarray(mpc.start_function(*start)).ravel()
        for y in ys:
            t0, c0 = time.perf_counter(), time.thread_time()
            out = mpc.step_function(y, memory)
            c1, t1 = time.thread_time(), time.perf_counter()
            memory = np.asarray(out[1]).ravel()
            if i:
                wall.append(t1 - t0)
                cpu.append(c1 - c0)
                volts.append(float(out[0]))
                solve = last_solve(mpc.solver)
                iterations.append(solve.get("iter_count", -1))
                at_limit += solve.get("return_status") == "Maximum_Iterations_Exceeded"
    return {"wall": np.asarray(wall), "cpu": np.asarray(cpu), "volts": np.asarray(volts),
            "sqp": {"iteration_limit": mpc.settings.sqp_max_iter, "steps_at_iteration_limit": int(at_limit),
                    "mean_iterations": float(np.mean(iterations)) if iterations else None}}


def stats(wall: np.ndarray, cpu: np.ndarray) -> dict:
    us = 1e6
    return {"wall_us_median": float(np.median(wall) * us), "wall_us_p99": float(np.percentile(wall, 99) * us),
            "wall_us_max": float(wall.max() * us), "cpu_us_median": float(np.median(cpu) * us),
            "cpu_us_p99": float(np.percentile(cpu, 99) * us), "cpu_us_max": float(cpu.max() * us),
            "deadline_misses": int(np.sum(wall > PERIOD_S)),
            "steps_over_2ms": int(np.sum(wall > TARGET_MAX_S))}


def steal_seconds() -> float | None:
    """Time the hypervisor took from this virtual machine's CPUs so far (Linux /proc/stat), or None."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def jitter_source(summary: dict, steal_s: float | None = None) -> str:
    """Why the maximum was missed, from the clocks: preemption, the hypervisor, or the step's own work."""
    if summary["wall_us_max"] <= TARGET_MAX_S * 1e6:
        return "target met"
    steal = "" if steal_s is None else f"; the hypervisor took {steal_s:.2f} s of this machine's CPUs during the run"
    if summary["cpu_us_max"] <= TARGET_MAX_S * 1e6:
        if summary.get("sched_fifo"):
            return (f"the slowest step took {summary['wall_us_max']:.0f} us of wall time but no step used more than "
                    f"{summary['cpu_us_max']:.0f} us of CPU, under SCHED_FIFO that no process of this machine "
                    f"can preempt: the core went to the kernel or the hypervisor{steal}")
        return (f"preemption: the slowest step took {summary['wall_us_max']:.0f} us of wall time but no step used "
                f"more than {summary['cpu_us_max']:.0f} us of CPU; the thread was waiting for a core (load average "
                f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores){steal}")
    return (f"up to {summary['cpu_us_max']:.0f} us of CPU in one step: the step's own work, or time stolen from the "
            f"virtual CPU, which the guest counts as the running thread's{steal}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000, help="recorded MPC steps to replay (default 10000)")
    ap.add_argument("--elements", type=int, default=10, help="elements per blade of the recording plant (default 10)")
    ap.add_argument("--paced", action="store_true", help="driver releases the steps at 100 Hz (response times)")
    ap.add_argument("--realtime", action="store_true", help="driver with mlockall and SCHED_FIFO (if permitted)")
    ap.add_argument("--keep", metavar="DIR", help="keep the sources, driver and recording here")
    ap.add_argument("--measurements", metavar="FILE", help="replay this recording (from --keep) instead of recording")
    ap.add_argument("--out", metavar="FILE.json", default=str(RESULTS),
                    help="store the summary with its provenance in this file, under the run's kind (back to back "
                         f"or paced, with or without SCHED_FIFO); default {RESULTS.relative_to(RESULTS.parents[1])}")
    args = ap.parse_args()
    prov = provenance({k: getattr(args, k) for k in ("steps", "elements", "paced", "realtime")})   # before the run
    model = SwitchModel(n_elements=args.elements)
    starts, throws = read_measurements(args.measurements) if args.measurements else record(model, args.steps)
    workdir = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="bench_controller_c_"))
    workdir.mkdir(parents=True, exist_ok=True)
    write_measurements(workdir / "measurements.txt", starts, throws)

    mpc = NonlinearMPC()
    context = ControlContext(model, PERIOD_S, 120.0, 45.0, 1.0)
    t0 = time.perf_counter()
    exported = export_controller(mpc, context, workdir / "src")
    driver = build(exported, "driver")
    build_s = time.perf_counter() - t0
    command = [str(driver), "--time", str(workdir / "measurements.txt"), "--out", str(workdir / "volts.txt")]
    command += (["--paced"] if args.paced else []) + (["--realtime"] if args.realtime else [])
    steal0 = steal_seconds()
    c = json.loads(subprocess.run(command, capture_output=True, text=True, check=True).stdout)
    steal = None if steal0 is None else steal_seconds() - steal0
    c_volts = np.loadtxt(workdir / "volts.txt")
    py = python_replay(mpc, starts, throws)
    py_stats = stats(py["wall"], py["cpu"])
    summary = {"steps": c["steps"], "throws": len(throws), "export_and_compile_s": build_s,
               "c": {k: c[k] for k in ("wall_us_median", "wall_us_p99", "wall_us_max", "cpu_us_median",
                                       "cpu_us_p99", "cpu_us_max", "deadline_misses", "steps_over_2ms", "failed_steps",
                                       "paced", "memory_locked", "sched_fifo")}, "steal_s": steal,
               "python": py_stats, "sqp": py["sqp"],
               "median_cpu_ratio_python_to_c": py_stats["cpu_us_median"] / c["cpu_us_median"],
               "max_voltage_difference_V": float(np.max(np.abs(c_volts - py["volts"]))),
               "c_meets_target": bool(c["wall_us_max"] <= TARGET_MAX_S * 1e6 and c["deadline_misses"] == 0),
               "c_meets_median_p99_target": bool(c["wall_us_median"] <= TARGET_C_MEDIAN_US
                                                 and c["wall_us_p99"] <= TARGET_C_P99_US),
               "c_jitter": jitter_source(c, steal), "python_jitter": jitter_source(py_stats),
               "load_average": os.getloadavg()[0], "cores": os.cpu_count()}
    print(json.dumps(summary, indent=2))
    out = Path(args.out)
    stored = json.loads(out.read_text(encoding="utf-8")) if out.exists() else {}
    stored.setdefault("runs", {})[run_key(args.paced, args.realtime)] = {"provenance": prov, **summary}
    write_results(out, stored)


def run_key(paced: bool, realtime: bool) -> str:
    """The stored run's name: how the driver released the steps and on what scheduling."""
    return ("paced_100Hz" if paced else "back_to_back") + ("_sched_fifo" if realtime else "")


RUNS = {"back_to_back": "back to back", "back_to_back_sched_fifo": "back to back, SCHED_FIFO, locked memory",
        "paced_100Hz": "paced at 100 Hz", "paced_100Hz_sched_fifo": "paced at 100 Hz, SCHED_FIFO, locked memory"}


def mpc_steps_table(results: dict) -> str:
    """The C step against its targets, and the Python step, per stored run (docs/performance.md)."""
    rows = ["| run | MPC step | median us (wall / CPU) | p99 us (wall / CPU) | max us (wall / CPU) | target |",
            "|---|---|---|---|---|---|"]
    notes = []
    for key, run in _runs(results):
        for name, target in (("c", f"median <= {TARGET_C_MEDIAN_US:g}, p99 <= {TARGET_C_P99_US:g}"),
                             ("python", "")):
            t = run[name]
            rows.append(f"| {RUNS[key]} | {'generated C' if name == 'c' else 'Python (CasADi VM)'} | "
                        f"{t['wall_us_median']:.0f} / {t['cpu_us_median']:.0f} | "
                        f"{t['wall_us_p99']:.0f} / {t['cpu_us_p99']:.0f} | "
                        f"{t['wall_us_max']:.0f} / {t['cpu_us_max']:.0f} | {target} |")
        sqp = run["sqp"]
        notes.append(f"*{RUNS[key]}*: {run['steps']} recorded steps ({run['throws']} closed-loop throws); the SQP "
                     f"stopped at its limit of {sqp['iteration_limit']} iterations in {sqp['steps_at_iteration_limit']}"
                     f" of them (mean {sqp['mean_iterations']:.2f} iterations); load average "
                     f"{run['load_average']:.1f} on {run['cores']} cores. {provenance_line(run['provenance'])}")
    return "\n".join(rows) + "\n\n" + "\n\n".join(notes)


def step_table(results: dict) -> str:
    """One row per stored run: the C step's time against the Python controller's (docs/guide/export.md)."""
    lines = ["| run | steps | C step, median (wall / CPU) | C max (wall / CPU) | deadline misses (> 10 ms) | "
             "steps > 2 ms (wall) | Python median (wall) | Python / C (CPU) | largest voltage difference |",
             "|---|---|---|---|---|---|---|---|---|"]
    for key, run in _runs(results):
        c, py = run["c"], run["python"]
        lines.append(f"| {RUNS[key]} | {run['steps']} | "
                     f"{c['wall_us_median']:.0f} / {c['cpu_us_median']:.0f} µs | "
                     f"{c['wall_us_max'] / 1e3:.1f} / {c['cpu_us_max'] / 1e3:.2f} ms | {c['deadline_misses']} | "
                     f"{c['steps_over_2ms']} | {py['wall_us_median'] / 1e3:.2f} ms | "
                     f"{run['median_cpu_ratio_python_to_c']:.1f}× | {run['max_voltage_difference_V']:.1g} V |")
    dates = sorted({provenance_line(run["provenance"]) for _, run in _runs(results)})
    return "\n".join(lines) + "\n\n" + "\n\n".join(dates)


def _runs(results: dict) -> list[tuple[str, dict]]:
    return [(key, results["runs"][key]) for key in RUNS if key in results.get("runs", {})]


def markdown_tables() -> dict[str, str]:
    """The docs' tables of the stored runs (benchmarks/readme_numbers.py)."""
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    return {"steps": step_table(results), "mpc_steps": mpc_steps_table(results)}


if __name__ == "__main__":
    main()
