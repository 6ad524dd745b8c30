"""MPC step time (EKF, SQP, warm start: the step Function) per control step (median, max) on the
nominal closed-loop throw at 100 Hz, in Python (benchmarks/bench_controller_c.py: the same in C).

Run: .venv/bin/python benchmarks/bench_mpc.py [--repeats 3]
Wall-clock times (what real time needs) and the solver thread's CPU time (what the solver costs when
other processes preempt it on this shared machine) are both reported. Baseline in the same run: one
step of the full plant (IDAS, 165 states) over the same period, the work the harness does per sample.
The slowest steps are re-evaluated to tell the algorithm's worst case from preemption spikes.
The target is median <= 5 ms and max <= 20 ms per step.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
from switch_casadi_controllers.base import measurement_vector
from switch_casadi_controllers.harness import run_closed_loop
from switch_casadi_controllers.mpc import NonlinearMPC
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.integrate import Integrator
from switch_casadi.model import SwitchModel


class RecordingMPC(NonlinearMPC):
    """The MPC, keeping each step's inputs (measurement and memory) for re-solving."""

    def reset(self, context):
        self.saved = []
        super().reset(context)

    def step(self, m):
        self.saved.append((measurement_vector(m), self.memory.copy()))
        return super().step(m)


def resolve_slowest(mpc, k: int = 5, repeats: int = 20) -> float:
    """Largest median CPU time (ms) of re-evaluating the k slowest steps: the algorithm's own worst
    case, separated from preemption by the other processes on this shared machine."""
    worst = 0.0
    for i in np.argsort(mpc.solve_cpu_times)[-k:]:
        y, memory = mpc.saved[i]
        times = []
        for _ in range(repeats):
            c0 = time.thread_time()
            mpc.step_function(y, memory)
            times.append(time.thread_time() - c0)
        worst = max(worst, float(np.median(times)) * 1e3)
    return worst


def plant_step_times(model, integ, n: int = 100, dt: float = 0.01) -> np.ndarray:
    p = model.parameter_vector()
    x, u = model.rest_state(), model.input_vector(120.0)
    out = []
    for k in range(n):
        z = model.consistent_algebraics(x, u, p)
        t0 = time.perf_counter()
        X, _ = integ.run(x, z, u, p, k * dt, (k + 1) * dt, 10)
        out.append(time.perf_counter() - t0)
        x = X[-1]
    return np.asarray(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3, help="closed-loop throws to time (default 3)")
    args = ap.parse_args()
    model = SwitchModel()
    integ = Integrator(model)
    solve, cpu, resolved = [], [], []
    for _ in range(args.repeats):
        mpc = RecordingMPC()
        run_closed_loop(model, mpc, SCENARIOS["nominal"], integrator=integ)
        solve.extend(mpc.solve_times)
        cpu.extend(mpc.solve_cpu_times)
        resolved.append(resolve_slowest(mpc))
    solve_ms, cpu_ms = np.asarray(solve) * 1e3, np.asarray(cpu) * 1e3
    plant_ms = plant_step_times(model, integ) * 1e3
    print(json.dumps({"steps": len(solve_ms), "mpc_solve_ms_median": float(np.median(solve_ms)),
                      "mpc_solve_ms_p95": float(np.percentile(solve_ms, 95)),
                      "mpc_solve_ms_max": float(np.max(solve_ms)),
                      "mpc_cpu_ms_median": float(np.median(cpu_ms)), "mpc_cpu_ms_max": float(np.max(cpu_ms)),
                      "slowest_steps_resolved_ms": max(resolved),
                      "plant_step_ms_median": float(np.median(plant_ms)),
                      "ratio_mpc_to_plant_median": float(np.median(solve_ms) / np.median(plant_ms)),
                      "meets_target": bool(np.median(solve_ms) <= 5.0 and np.max(solve_ms) <= 20.0)}, indent=2))


if __name__ == "__main__":
    main()
