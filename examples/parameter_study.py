"""A parameter study: how slide-chair friction and the supply voltage change the throw.

    python examples/parameter_study.py [--elements 20] [--mu 0.1 0.2 0.4] [--voltage 100 120] [--out study.csv]

The model is built once; every parameter set runs on the same integrator (the parameters are symbolic
inputs), so a few dozen throws need no Dask. For large sweeps: switch-casadi sweep (docs/guide/studies.md).
"""

from __future__ import annotations

import argparse
import csv
import itertools

from switch_casadi import SwitchModel, SwitchParameters, simulate

COLUMNS = ("mu", "voltage_V", "closed_at_s", "throw_time_s", "landing_speed_m_s", "peak_current_A", "energy_J")


def study(model: SwitchModel, mus: list[float], voltages: list[float]) -> list[dict]:
    """One throw per (mu, voltage): the figures of its summary."""
    rows = []
    for mu, voltage in itertools.product(mus, voltages):
        s = simulate(model, voltage=voltage, params=model.params.replace(mu=mu)).summary()
        rows.append({"mu": mu, "voltage_V": voltage, **{k: s[k] for k in COLUMNS[2:]}})
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=20, help="elements per blade (default 20)")
    ap.add_argument("--mu", type=float, nargs="+", default=[0.1, 0.2, 0.3, 0.4], help="friction coefficients")
    ap.add_argument("--voltage", type=float, nargs="+", default=[100.0, 120.0], help="supply voltages, V")
    ap.add_argument("--out", help="also write the rows as CSV")
    args = ap.parse_args(argv)
    rows = study(SwitchModel(SwitchParameters(), n_elements=args.elements), args.mu, args.voltage)
    print(f"{'mu':>5} {'V':>6} {'closed at':>10} {'landing':>12} {'peak I':>8} {'energy':>8}")
    for r in rows:
        print(f"{r['mu']:5.2f} {r['voltage_V']:6.0f} {r['closed_at_s']:8.3f} s "
              f"{r['landing_speed_m_s'] * 1e3:7.2f} mm/s {r['peak_current_A']:6.1f} A {r['energy_J']:6.0f} J")
    if args.out:
        with open(args.out, "w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=COLUMNS)
            writer.writeheader()
            writer.writerows(rows)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
