"""Benchmark of the simulation speed, runnable by anyone from a checkout.

    python benchmarks/bench_throw.py [--quick] [--json]
    python benchmarks/bench_throw.py --requirements [--elements 20 80] [--rtol 1e-3 1e-6] [--rounds 7]
    python benchmarks/bench_throw.py --store        (the full run, stored with its provenance for the docs)

is ``switch-casadi bench``: the default throw with the fastest configuration, scipy's
solve_ivp (BDF, Radau, LSODA) on the same equations, a mesh sweep 10-160 elements per
blade, a batch of throws on one and two cores, and model build times; medians over
repeats, ratios measured in the same run. The measurements live in switch_casadi/bench.py.
``markdown_tables()`` gives the docs' tables of the stored run (benchmarks/readme_numbers.py).

--requirements measures the two performance targets on their own, into REQUIREMENTS (with the
provenance: commit, date, load): the whole default throw against its motor-on phase (process CPU
time in interleaved rounds, the per-round ratios and their median, steps, and when the motion after
the cut-off has settled to within the tolerance; bench.bench_whole_throw), and the warm build in
fresh processes with the compiled-code and model caches present ($SWITCH_CASADI_CACHE; medians of
its parts; bench.bench_warm_build). Thread pools are pinned to one thread (the script runs itself
again with OMP, OpenBLAS and MKL set to 1).
"""

import argparse
import json
import os
import sys
from pathlib import Path

from provenance import provenance, provenance_line, write_results

RESULTS = Path(__file__).with_name("bench_throw_results.json")
REQUIREMENTS = Path(__file__).with_name("bench_throw_requirements_results.json")
WHOLE_TARGET, WARM_BUILD_TARGET_S = 1.3, 0.5
PINNED = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

# (label, key, format of the value): the headline figures; a key the stored run lacks is left out
HEADLINE = (
    ("default throw, fastest configuration", "throw_wall_s", lambda v: f"{v * 1e3:.1f} ms"),
    ("real-time factor", "realtime_factor", lambda v: f"{v:.0f}×"),
    ("the same throw with every output evaluated", "throw_with_all_outputs_wall_s", lambda v: f"{v * 1e3:.1f} ms"),
    ("`simulate()` with its defaults (rtol = atol = 1e-6, not compiled)", "default_config_wall_s",
     lambda v: f"{v * 1e3:.1f} ms"),
    ("toe against a 1e-9 reference", "max_toe_diff_vs_reference_m", lambda v: f"{v * 1e3:.3f} mm"),
    ("best scipy `solve_ivp`", "scipy_best_wall_s", lambda v: f"{v * 1e3:.0f} ms"),
    ("speed-up over the best scipy", "speedup_vs_scipy", lambda v: f"{v:.1f}×"),
    ("cost exponent over the mesh, 20 to 160 elements", "mesh_exponent", lambda v: f"N^{v:.2f}"),
    ("64 throws, 2 processes against 1", "batch_speedup", lambda v: f"{v:.2f}×"),
    ("model build, warm (compiled code cached)", "build_warm_s", lambda v: f"{v:.2f} s"),
    ("model build, cold (compiles)", "build_cold_s", lambda v: f"{v:.1f} s"),
)


def _load(path: Path = RESULTS) -> dict:
    return json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}


def _number(value) -> float | None:
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def headline_table(results: dict) -> str:
    lines = ["| figure | measured |", "|---|---|"]
    for label, key, fmt in HEADLINE:
        value = _number(results.get(key))
        if value is not None:
            lines.append(f"| {label} | {fmt(value)} |")
    return "\n".join(lines)


def accuracy_table(results: dict) -> str:
    lines = ["| rtol = atol | time | toe error |", "|---|---|---|"]
    for row in results.get("accuracy") or []:
        wall, toe = _number(row.get("wall_s")), _number(row.get("max_toe_diff_m"))
        if wall is not None and toe is not None:
            lines.append(f"| {row.get('rtol')} | {wall * 1e3:.1f} ms | {toe * 1e3:.4f} mm |")
    return "\n".join(lines)


def mesh_table(results: dict) -> str:
    lines = ["| elements per blade | variables | ms per simulated second |", "|---|---|---|"]
    for row in results.get("mesh") or []:
        wall = _number(row.get("wall_per_sim_s"))
        if wall is not None:
            lines.append(f"| {row.get('elements', '?')} | {row.get('variables', '?')} | {wall * 1e3:.2f} |")
    return "\n".join(lines)


def whole_throw_table(results: dict) -> str:
    lines = ["| elements | rtol | motor-on phase CPU ms | whole throw CPU ms | whole / phase (rounds) | median "
             "| target | steps phase / whole | cut-off at s | settled to the tolerance at s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results.get("whole_throw") or []:
        rounds = ", ".join(f"{x:.2f}" for x in r["ratio_runs"])
        lines.append(f"| {r['elements']} | {r['rtol']:g} | {r['phase_cpu_s'] * 1e3:.1f} | {r['whole_cpu_s'] * 1e3:.1f} "
                     f"| {rounds} | {r['ratio']:.2f} | {WHOLE_TARGET} | {r['phase_steps']} / {r['whole_steps']} "
                     f"| {r['motor_off_at_s']:.3f} | {r['settled_at_s']:.3f} |")
    lines += ["", "| elements | rtol | steps of the whole throw: to the cut-off (event searches included) "
              "| 0.1 s after it (the motor braking) | 0.1 s from the lock's engagement (at s) | the rest |",
              "|---|---|---|---|---|---|"]
    for r in results.get("whole_throw") or []:
        w = r.get("steps_by_stretch")
        if w:
            at = "-" if w["lock_at_s"] is None else f"{w['lock_at_s']:.3f}"
            lines.append(f"| {r['elements']} | {r['rtol']:g} | {w['to_cut_off']} | {w['braking']} "
                         f"| {w['lock']} ({at}) | {w['settled']} |")
    return "\n".join(lines)


def warm_build_table(results: dict) -> str:
    b = results.get("warm_build")
    if not b:
        return "| warm build | not measured |\n|---|---|"
    runs = ", ".join(f"{x:.2f}" for x in b["build_s_runs"])
    return "\n".join([
        "| warm build (fresh process, caches present) | s | target |", "|---|---|---|",
        f"| whole build, median of runs ({runs}) | {b['build_s']:.3f} | <= {WARM_BUILD_TARGET_S} |",
        f"| of which imports | {b['import_s']:.3f} | |",
        f"| model (SwitchModel) | {b['model_s']:.3f} | |",
        f"| integrator (Integrator, compiled library loaded) | {b['integrator_s']:.3f} | |",
        f"| first throw over a warm one (CasADi's integrators built) | {b['first_throw_extra_s']:.3f} | |"])


def markdown_tables() -> dict[str, str]:
    results = _load()
    line = provenance_line(results.get("provenance"))
    tables = {name: f"{table(results)}\n\n{line}"
              for name, table in (("headline", headline_table), ("accuracy", accuracy_table), ("mesh", mesh_table))}
    required = _load(REQUIREMENTS)
    line = provenance_line(required.get("provenance"))
    tables.update({name: f"{table(required)}\n\n{line}"
                   for name, table in (("whole_throw", whole_throw_table), ("warm_build", warm_build_table))})
    return tables


def requirements(argv) -> int:
    if any(os.environ.get(name) != "1" for name in PINNED):
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **dict.fromkeys(PINNED, "1")})
    from switch_casadi.bench import Sizes, bench_warm_build, bench_whole_throw
    from switch_casadi.compiled import cache_dir
    from switch_casadi.model import SwitchModel
    ap = argparse.ArgumentParser(description="the whole throw against its motor-on phase, and the warm build")
    ap.add_argument("--requirements", action="store_true")
    ap.add_argument("--elements", type=int, nargs="+", default=[20, 80])
    ap.add_argument("--rtol", type=float, nargs="+", default=[1e-3, 1e-6])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--builds", type=int, default=7, help="fresh processes timed for the warm build")
    ap.add_argument("--out", type=Path, default=REQUIREMENTS)
    args = ap.parse_args(argv)
    settings = {k: v for k, v in vars(args).items() if k not in ("requirements", "out")}
    start = provenance(settings)
    out = {"whole_throw": []}
    for n in args.elements:
        model = SwitchModel(n_elements=n)
        for rtol in args.rtol:
            out["whole_throw"].append(bench_whole_throw(model, rtol, args.rounds, args.repeats))
            print(json.dumps(out["whole_throw"][-1]), flush=True)
    out["warm_build"] = bench_warm_build(Sizes(elements=args.elements[0]), str(cache_dir()), args.builds)
    print(json.dumps(out["warm_build"]), flush=True)
    out["provenance"] = {**provenance(settings), "load_average_at_start": start["load_average_1_5_15"]}
    write_results(args.out, out)
    return 0


def stored(argv) -> int:
    """``switch-casadi bench`` on the full sizes, its report printed and stored in RESULTS with the provenance
    (the docs' tables come from it)."""
    if any(os.environ.get(name) != "1" for name in PINNED):
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **dict.fromkeys(PINNED, "1")})
    from switch_casadi.bench import FULL, format_report, run_all
    ap = argparse.ArgumentParser(description="the speed benchmark, stored with its provenance")
    ap.add_argument("--store", action="store_true")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    start = provenance({"sizes": "FULL"})
    result = run_all(FULL, progress=True)
    print(format_report(result))
    result["provenance"] = {**provenance({"sizes": "FULL"}), "load_average_at_start": start["load_average_1_5_15"]}
    write_results(args.out, result)
    return 0


if __name__ == "__main__":
    if "--requirements" in sys.argv[1:]:
        sys.exit(requirements(sys.argv[1:]))
    if "--store" in sys.argv[1:]:
        sys.exit(stored(sys.argv[1:]))
    from switch_casadi.cli import main
    sys.exit(main(["bench", *sys.argv[1:]]))
