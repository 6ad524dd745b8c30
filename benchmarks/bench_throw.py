"""Benchmark of the simulation speed, runnable by anyone from a checkout.

    python benchmarks/bench_throw.py [--quick] [--json]

is ``switch-casadi bench``: the default throw with the fastest configuration, scipy's
solve_ivp (BDF, Radau, LSODA) on the same equations, a mesh sweep 10-160 elements per
blade, a batch of throws on one and two cores, and model build times; medians over
repeats, ratios measured in the same run. The measurements live in switch_casadi/bench.py.
``markdown_tables()`` gives the docs' tables of the stored run (benchmarks/readme_numbers.py).
"""

import json
import sys
from pathlib import Path

from provenance import provenance_line

RESULTS = Path(__file__).with_name("bench_throw_results.json")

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


def _load() -> dict:
    return json.loads(RESULTS.read_text(encoding="utf-8")) if RESULTS.exists() else {}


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


def markdown_tables() -> dict[str, str]:
    results = _load()
    line = provenance_line(results.get("provenance"))
    return {name: f"{table(results)}\n\n{line}"
            for name, table in (("headline", headline_table), ("accuracy", accuracy_table), ("mesh", mesh_table))}


if __name__ == "__main__":
    from switch_casadi.cli import main
    sys.exit(main(["bench", *sys.argv[1:]]))
