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
   virtual machine) in the same run, with the same clocks; checks that both give the same voltages.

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


def python_replay(mpc: NonlinearMPC, starts, throws) -> dict:
    """The recording through the Python step Function, timed like the driver (first throw untimed)."""
    wall, cpu, volts = [], [], []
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
    return {"wall": np.asarray(wall), "cpu": np.asarray(cpu), "volts": np.asarray(volts)}


def stats(wall: np.ndarray, cpu: np.ndarray) -> dict:
    us = 1e6
    return {"wall_us_median": float(np.median(wall) * us), "wall_us_p99": float(np.percentile(wall, 99) * us),
            "wall_us_max": float(wall.max() * us), "cpu_us_median": float(np.median(cpu) * us),
            "cpu_us_max": float(cpu.max() * us), "deadline_misses": int(np.sum(wall > PERIOD_S)),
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
    ap.add_argument("--out", metavar="FILE.json", help="also write the summary here")
    args = ap.parse_args()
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
                                       "cpu_us_max", "deadline_misses", "steps_over_2ms", "failed_steps",
                                       "paced", "memory_locked", "sched_fifo")}, "steal_s": steal,
               "python": py_stats,
               "median_cpu_ratio_python_to_c": py_stats["cpu_us_median"] / c["cpu_us_median"],
               "max_voltage_difference_V": float(np.max(np.abs(c_volts - py["volts"]))),
               "c_meets_target": bool(c["wall_us_max"] <= TARGET_MAX_S * 1e6 and c["deadline_misses"] == 0),
               "c_jitter": jitter_source(c, steal), "python_jitter": jitter_source(py_stats),
               "load_average": os.getloadavg()[0], "cores": os.cpu_count()}
    text = json.dumps(summary, indent=2)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")


if __name__ == "__main__":
    main()
