"""The linear analysis at the moving operating point, stored for the docs' tables.

    python benchmarks/bench_linear.py [--elements 20] [--out benchmarks/bench_linear_results.json]

Runs ``switch-casadi linearise --json`` (the default: the throw passing 50 mm at 35 mm/s, DAE form, sliding
friction, a balanced reduction, a 1 V step of the linear against the nonlinear model) and stores its report
with the provenance. ``markdown_tables()`` gives the tables of docs/guide/analyse.md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from provenance import provenance, provenance_line, write_results

RESULTS = Path(__file__).with_name("bench_linear_results.json")


def run(n_elements: int) -> dict:
    command = [sys.executable, "-m", "switch_casadi.cli", "linearise", "--elements", str(n_elements), "--json"]
    report = json.loads(subprocess.run(command, capture_output=True, text=True, check=True).stdout)
    return {"provenance": provenance({"command": " ".join(["switch-casadi", *command[3:]])}), "report": report}


def _hz(values) -> str:
    return ", ".join(f"{v:.5g}" for v in values) + " Hz"


def summary_table(report: dict) -> str:
    rows = [("operating point", report.get("operating_point")), ("form, friction",
            f"{report.get('form')}, {report.get('friction')}"), ("states", report.get("n_states"))]
    gains = report.get("dc_gains", {})
    rows += [(f"DC gain {name.replace('_per_', ' per ')}", f"{value:.4g}") for name, value in gains.items()]
    if "blade_modes_hz" in report:
        rows.append(("uniform blade: FE modes", _hz(report["blade_modes_hz"])))
    if "analytic_blade_modes_hz" in report:
        rows.append(("uniform blade: Euler–Bernoulli", _hz(report["analytic_blade_modes_hz"])))
    if "tapered_blade_modes_hz" in report:
        rows.append(("tapered blade: FE modes", _hz(report["tapered_blade_modes_hz"])))
    if "reduced_order" in report:
        band = report.get("reduced_error_band_hz", ["?", "?"])
        rows.append((f"{report.get('reduced_method')} reduction to {report['reduced_order']} states, "
                     f"{band[0]:g}–{band[1]:g} Hz",
                     f"{report['reduced_max_error_db']:.2g} dB, {report['reduced_max_error_deg']:.2g}°"))
    for signal, error in (report.get("linear_vs_nonlinear_errors") or {}).items():
        rows.append((f"{report.get('step_V', 1):g} V step, linear against nonlinear: {signal}",
                     f"{error:.2g} relative"))
    lines = ["| quantity | value |", "|---|---|"]
    lines += [f"| {name} | {value} |" for name, value in rows if value is not None]
    return "\n".join(lines)


def pole_groups(poles: list[dict], rel: float = 1e-3) -> list[tuple[dict, int]]:
    """Poles of the upper half plane, slowest first, those within ``rel`` of each other as one (pole, count)."""
    def value(p):
        im = p["im"] if abs(p["im"]) > 1e-6 * abs(complex(p["re"], p["im"])) else 0.0   # solver noise: real
        return complex(p["re"], im)
    groups: list[tuple[dict, int]] = []
    for p in sorted((p for p in poles if p["im"] >= 0), key=lambda p: abs(value(p))):
        if groups and abs(value(p) - value(groups[-1][0])) <= rel * abs(value(p)):
            groups[-1] = (groups[-1][0], groups[-1][1] + 1)
        else:
            groups.append((p, 1))
    return groups


def pole_table(report: dict, count: int = 12) -> str:
    """The slowest poles (repeated ones counted once) with the energy store each lives in."""
    poles = report.get("pole_table", [])
    lines = ["| pole (1/s) | Hz | count | where its energy lives (the first of a group) |", "|---|---|---|---|"]
    for p, n in pole_groups(poles)[:count]:
        im = p["im"] if abs(p["im"]) > 1e-6 * abs(complex(p["re"], p["im"])) else 0.0
        pole = f"{p['re']:.4g}" + (f" ± {im:.4g}j" if im else "")
        lines.append(f"| {pole} | {p['hz']:.3g} | {n} | {p['meaning']} |")
    if poles:
        fastest = min(p["re"] for p in poles)
        lines.append(f"\n{len(poles)} poles in all (complex pairs counted twice); the fastest at {fastest:.3g} 1/s.")
    return "\n".join(lines)


def markdown_tables() -> dict[str, str]:
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    line = provenance_line(results.get("provenance"))
    report = results["report"]
    return {"summary": f"{summary_table(report)}\n\n{line}", "poles": f"{pole_table(report)}\n\n{line}"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=20, help="elements per blade (default 20)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="results file (default: the stored one)")
    args = ap.parse_args(argv)
    results = run(args.elements)
    write_results(args.out, results)
    print(summary_table(results["report"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
