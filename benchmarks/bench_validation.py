"""The validation against the paper and the default throws, stored for the docs' tables.

    python benchmarks/bench_validation.py [--elements 20] [--out benchmarks/bench_validation_results.json]

Runs every check of ``switch-casadi validate`` (Fig 6(a), Fig 6(b), Table 2, Fig 7), the paper's Fig 7
throw (120 V at 1 s, 6 s) with its energy balance, the reverse throw from the normal end, and the same
Fig 7 throw with the power-consistent motor (K_t = K_e), and stores them with their provenance.
``markdown_tables()`` gives the tables of docs/validation.md and the README (benchmarks/readme_numbers.py).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from provenance import provenance, provenance_line, write_results

RESULTS = Path(__file__).with_name("bench_validation_results.json")


def _si(summary: dict, name: str) -> float | None:
    """A length of the summary in m, whether it is keyed in m (``name_m``) or in mm (``name_mm``)."""
    if summary.get(f"{name}_m") is not None:
        return float(summary[f"{name}_m"])
    if summary.get(f"{name}_mm") is not None:
        return float(summary[f"{name}_mm"]) / 1e3
    return None


def throw_record(res) -> dict:
    """The figures of one throw the docs quote, in SI units, and its energy balance."""
    s = res.summary()
    return {"direction": s["direction"], "closed_at_s": s["closed_at_s"], "detected_at_s": s["detected_at_s"],
            "motor_off_at_s": s["motor_off_at_s"], "throw_time_s": s["throw_time_s"],
            "landing_speed_m_s": s["landing_speed_m_s"], "peak_current_A": s["peak_current_A"],
            "energy_J": s["energy_J"], "peak_contact_force_N": s["peak_contact_force_N"],
            "peak_penetration_m": _si(s, "peak_penetration"), "final_toe_a_m": _si(s, "final_toe_a"),
            "final_toe_b_m": _si(s, "final_toe_b"), "energy_balance": s["energy_balance"]}


def run(n_elements: int) -> dict:
    from switch_casadi import SwitchModel, SwitchParameters, simulate
    from switch_casadi.validation import checks_as_dicts, validation_checks

    params = SwitchParameters()
    start = time.perf_counter()
    checks, _ = validation_checks(params, n_elements)
    validate_s = time.perf_counter() - start
    model = SwitchModel(params, n_elements)
    normal = simulate(model)
    reverse = simulate(model, direction="reverse")
    consistent = simulate(SwitchModel(SwitchParameters.preset("power_consistent"), n_elements))
    settings = {"elements": n_elements, "throw": "120 V at 1 s, 6 s, dt 1 ms, IDAS rtol = atol = 1e-6"}
    return {"provenance": provenance(settings), "validate_s": validate_s, "checks": checks_as_dicts(checks),
            "throws": {"normal": throw_record(normal), "reverse": throw_record(reverse),
                       "power_consistent": throw_record(consistent)}}


# ------------------------------------------------------------------ the docs' tables
def _fmt(value, unit: str) -> str:
    """A check's value in the unit an engineer reads (lengths in mm)."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    base = unit.split(" ")[0]
    if base == "m":
        return f"{value * 1e3:.5g} mm"
    if base == "m/N":
        return f"{value * 1e3:.5g} mm/N"
    return f"{value:.5g} {unit}".strip()


def checks_table(results: dict) -> str:
    lines = ["| check | model | reference | error | limit | passed |", "|---|---|---|---|---|---|"]
    for c in results["checks"]:
        if c["error"] is None:
            error = ""
        else:
            error = f"{c['error']:.3g} %" if "%" in c["limit"] else _fmt(c["error"], c["unit"])
        lines.append(f"| `{c['name']}` | {_fmt(c['value'], c['unit'])} | {_fmt(c['reference'], c['unit'])} | {error} | "
                     f"{c['limit']} | {'yes' if c['passed'] else '**no**'} |")
    return "\n".join(lines)


def verdict_line(results: dict) -> str:
    checks = results["checks"]
    return (f"{sum(c['passed'] for c in checks)} of {len(checks)} checks pass "
            f"(`switch-casadi validate`, {results['validate_s']:.0f} s).")


THROW_ROWS = (("closure", "closed_at_s", lambda v: f"{v:.5f} s"),
              ("detection", "detected_at_s", lambda v: f"{v:.5f} s"),
              ("motor off", "motor_off_at_s", lambda v: f"{v:.5f} s"),
              ("throw time (closure after the step)", "throw_time_s", lambda v: f"{v:.4f} s"),
              ("landing speed", "landing_speed_m_s", lambda v: f"{v * 1e3:.3f} mm/s"),
              ("peak current", "peak_current_A", lambda v: f"{v:.2f} A"),
              ("energy supplied", "energy_J", lambda v: f"{v:.1f} J"),
              ("peak contact force", "peak_contact_force_N", lambda v: f"{v / 1e3:.2f} kN"),
              ("peak penetration", "peak_penetration_m", lambda v: f"{v * 1e3:.3f} mm"),
              ("final toe A", "final_toe_a_m", lambda v: f"{v * 1e3:.2f} mm"),
              ("final toe B", "final_toe_b_m", lambda v: f"{v * 1e3:.2f} mm"))


def throws_table(results: dict, names=("normal", "reverse", "power_consistent")) -> str:
    heads = {"normal": "Fig 7 (normal)", "reverse": "reverse, from the normal end",
             "power_consistent": "Fig 7, power-consistent motor"}
    throws = results["throws"]
    lines = ["| | " + " | ".join(heads[n] for n in names) + " |", "|---" * (len(names) + 1) + "|"]
    for label, key, fmt in THROW_ROWS:
        cells = [fmt(throws[n][key]) if throws[n].get(key) is not None else "—" for n in names]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    residuals = [throws[n]["energy_balance"]["relative_residual"] for n in names]
    lines.append("| energy balance residual (of the supply) | " + " | ".join(f"{r:.1e}" for r in residuals) + " |")
    return "\n".join(lines)


def energy_table(results: dict, name: str = "normal") -> str:
    eb = results["throws"][name]["energy_balance"]
    lines = ["| term | J |", "|---|---|"]
    lines += [f"| **in:** {key.removesuffix('_J').replace('_', ' ')} | {value:.2f} |"
              for key, value in eb.items() if key.endswith("_J") and key not in ("residual_J",)
              and isinstance(value, float)]
    lines += [f"| lost: {key.replace('_', ' ')} | {value:.2f} |"
              for key, value in sorted(eb["dissipated_J"].items(), key=lambda kv: -kv[1])]
    for when in ("start", "end"):
        stored = eb[f"stored_{when}_J"]
        lines.append(f"| stored at the {when} | {sum(stored.values()):.2f} ("
                     + ", ".join(f"{k.replace('_', ' ')} {v:.2f}" for k, v in stored.items() if abs(v) >= 0.005)
                     + ") |")
    lines.append(f"| **residual** | {eb['residual_J']:.4f} ({eb['relative_residual']:.1e} of the supply) |")
    return "\n".join(lines)


def markdown_tables() -> dict[str, str]:
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    line = provenance_line(results.get("provenance"))
    return {"verdict": f"{verdict_line(results)} {line}",
            "checks": f"{checks_table(results)}\n\n{verdict_line(results)}\n\n{line}",
            "throws": f"{throws_table(results)}\n\n{line}",
            "default_throw": f"{throws_table(results, ('normal',))}\n\n{line}",
            "energy": f"{energy_table(results)}\n\n{line}"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=20, help="elements per blade (default 20)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="results file (default: the stored one)")
    args = ap.parse_args(argv)
    results = run(args.elements)
    write_results(args.out, results)
    print(verdict_line(results))
    print(throws_table(results))
    return 0 if all(c["passed"] for c in results["checks"]) else 1


if __name__ == "__main__":
    sys.exit(main())
