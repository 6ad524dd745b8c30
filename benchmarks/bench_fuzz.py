"""The exported controllers under hostile and random measurements, at the sizes the fast tests cannot afford.

    python benchmarks/bench_fuzz.py [--part fuzz guard] [--sequences 100000] [--controllers pid mpc]

fuzz:
exports each controller, compiles the C fuzz harness tests/fuzz_controller.c against it (its checks:
voltage finite within +-V_MAX, the status's range codes equal to the faults injected, the voltage
held then 0 V from the BAD_SAMPLE_LIMIT-th bad sample, finite diagnostics, and the same voltages
without the rejected samples) and runs it once; a violation ends the run with the harness's message.
guard: what the fail-safe costs per step: the MPC's law alone and the law behind fail_safe_step,
generated as C and timed (thread CPU clock) on the same mid-throw sample, alternately.
Stores benchmarks/bench_fuzz_results.json (each part replaces its own entry); ``markdown_tables()``
gives the tables docs/controllers_c.md quotes.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import tempfile
import time
from pathlib import Path

from provenance import provenance, provenance_line, write_results
from switch_casadi_controllers.export import compiler, export_controller
from switch_casadi_controllers.harness import ControlContext
from switch_casadi_controllers.mpc import NonlinearMPC
from switch_casadi_controllers.pid import CascadePID

from switch_casadi import SwitchModel

HERE = Path(__file__).resolve().parent
HARNESS = HERE.parent / "tests" / "fuzz_controller.c"
RESULTS = HERE / "bench_fuzz_results.json"
CONTROLLERS = {"pid": (CascadePID, 16), "mpc": (NonlinearMPC, 4)}   # the controller, its longest sequence


def fuzz(name: str, model, folder: Path, sequences: int, seed: int) -> dict:
    """One controller's harness run: its JSON summary with the CPU time of the run."""
    make, max_length = CONTROLLERS[name]
    exported = export_controller(make(), ControlContext(model, 0.01, 120.0, 45.0, 1.0), folder / name)
    program = folder / f"fuzz_{name}"
    prefix = exported.prefix
    subprocess.run([compiler(), "-std=c99", "-O2", f"-DPREFIX={prefix}", f"-DMACRO={prefix.upper()}", "-include",
                    str(exported.files["api_header"]), "-o", str(program), str(HARNESS),
                    *map(str, exported.sources()), "-lm"], check=True, capture_output=True)
    wall, cpu = time.perf_counter(), _children_cpu()
    done = subprocess.run([str(program), str(sequences), str(seed), str(max_length)], capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{name}: the fuzz harness found a violation: {done.stderr.strip()}")
    summary = json.loads(done.stdout)
    return {**summary, "max_length": max_length, "seed": seed, "wall_s": time.perf_counter() - wall,
            "cpu_s": _children_cpu() - cpu}


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


TIMING_MAIN = r"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <time.h>
#include "NAME.h"
static const double m0[] = {MEMORY};
static double sink[8][1024], w[NAME_SZ_W + 1];
static casadi_int iw[NAME_SZ_IW + 1];
int main(void) {
    static const double y[3] = {0.0995, 60.0, 20.0};
    const double *arg[NAME_SZ_ARG + 1];
    double *res[NAME_SZ_RES + 1];
    struct timespec a, b;
    int k;
    arg[0] = y;
    arg[1] = m0;
    for (k = 0; k < NAME_SZ_RES; ++k) res[k] = sink[k];
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &a);
    for (k = 0; k < STEPS; ++k) NAME(arg, res, iw, w, 0);
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &b);
    printf("%.9g\n", ((double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec)) / STEPS);
    return 0;
}
"""


def guard_cost(model, folder: Path, steps: int = 2000, repeats: int = 5) -> dict:
    """CPU time per step (us) of the MPC's law and of the same law behind the fail-safe, median of
    ``repeats`` alternating runs of ``steps`` evaluations each, and the fail-safe's share."""
    import casadi as ca
    import numpy as np
    from switch_casadi_controllers.base import MeasurementLimits, fail_safe_step, with_fail_safe_memory

    mpc = NonlinearMPC()
    law, start = mpc.build(ControlContext(model, 0.01, 120.0, 45.0, 1.0))
    guarded = fail_safe_step(law, MeasurementLimits.of(mpc.reduced.c, 120.0), 120.0)
    programs = {}
    for name, f, first in (("law", law, start), ("guarded", guarded, with_fail_safe_memory(start))):
        generator = ca.CodeGenerator(f"{name}.c", {"with_header": True})
        generator.add(ca.Function(name, f.mx_in(), f.call(f.mx_in())))
        generator.generate(str(folder) + os.sep)
        memory = ", ".join(repr(float(v)) for v in np.asarray(first(1.0, 0.0)).ravel())
        (folder / f"{name}_main.c").write_text(TIMING_MAIN.replace("NAME", name).replace("MEMORY", memory)
                                               .replace("STEPS", str(steps)))
        programs[name] = folder / name
        subprocess.run([compiler(), "-std=c99", "-O2", f"-I{folder}", "-o", str(programs[name]),
                        str(folder / f"{name}_main.c"), str(folder / f"{name}.c"), "-lm"], check=True,
                       capture_output=True)
    times = {name: [] for name in programs}
    for _ in range(repeats):
        for name, program in programs.items():
            run = subprocess.run([str(program)], capture_output=True, text=True, check=True)
            times[name].append(1e6 * float(run.stdout))
    law_us, guarded_us = float(np.median(times["law"])), float(np.median(times["guarded"]))
    return {"steps": steps, "repeats": repeats, "law_us": law_us, "guarded_us": guarded_us,
            "law_us_runs": times["law"], "guarded_us_runs": times["guarded"], "memory_entries": law.nnz_in(1)}


def markdown_tables() -> dict[str, str]:
    results = json.loads(RESULTS.read_text())
    lines = ["| controller | sequences (samples each) | steps | hostile samples | fail-safe 0 V steps | "
             "law rejects | rerun steps, all equal | CPU |", "|---|---|---|---|---|---|---|---|"]
    for name, r in results["controllers"].items():
        lines.append(f"| {name.upper()} | {r['sequences']:,} (1–{r['max_length']}) | {r['steps']:,} | "
                     f"{r['hostile_samples']:,} | {r['fail_safe_steps']:,} | {r['law_rejects']} | "
                     f"{r['rerun_steps']:,} | {r['cpu_s']:.1f} s |".replace(",", " "))
    tables = {"fuzz": "\n".join(lines) + "\n\n" + provenance_line(results["provenance"])}
    if "guard" in results:
        g = results["guard"]
        def runs(key):
            return ", ".join(f"{t:.0f}" for t in g[key])
        tables["guard"] = ("| MPC step, CPU per step | median of runs | runs (µs) |\n|---|---|---|\n"
                           f"| the law alone | {g['law_us']:.0f} µs | {runs('law_us_runs')} |\n"
                           f"| behind the fail-safe | {g['guarded_us']:.0f} µs | {runs('guarded_us_runs')} |\n\n"
                           f"{g['repeats']} alternating runs of {g['steps']} evaluations each, on one mid-throw "
                           "sample.\n\n" + provenance_line(g["provenance"]))
    return tables


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", nargs="+", choices=("fuzz", "guard"), default=["fuzz", "guard"])
    parser.add_argument("--sequences", type=int, default=100_000)
    parser.add_argument("--controllers", nargs="+", choices=tuple(CONTROLLERS), default=list(CONTROLLERS))
    parser.add_argument("--elements", type=int, default=4, help="elements per blade of the design model")
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    model = SwitchModel(n_elements=args.elements)
    with tempfile.TemporaryDirectory() as tmp:
        if "fuzz" in args.part:
            prov = provenance({"sequences": args.sequences, "elements": args.elements, "seed": args.seed})
            out = {name: fuzz(name, model, Path(tmp), args.sequences, args.seed) for name in args.controllers}
            results.update({"provenance": prov, "controllers": out})
        if "guard" in args.part:
            prov = provenance({"elements": args.elements})
            results["guard"] = {"provenance": prov, **guard_cost(model, Path(tmp))}
    write_results(RESULTS, results)
    print("\n\n".join(markdown_tables().values()))


if __name__ == "__main__":
    main()
