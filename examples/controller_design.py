"""A controller design: a PI speed loop tuned on the 3-state design model, checked on the full plant.

    python examples/controller_design.py [--elements 10] [--crossover 40] [--scenarios nominal friction_high]

1. The design model (switch_casadi_controllers.reduced) and the sampled PI speed loop tuned on it:
   gain and phase margins.
2. The cascade PID built on that loop, run through the closed-loop harness on the full nonlinear model
   in each scenario: landing speed and drive current against the targets (5 mm/s, 20 A).
"""

from __future__ import annotations

import argparse
import json

from switch_casadi_controllers.harness import HarnessConfig, run_closed_loop
from switch_casadi_controllers.pid import CascadePID, tune_speed_loop
from switch_casadi_controllers.reduced import ReducedModel
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi import SwitchModel


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=10, help="elements per blade of the plant (default 10)")
    ap.add_argument("--crossover", type=float, default=40.0, help="speed-loop crossover, rad/s (default 40)")
    ap.add_argument("--scenarios", nargs="+", default=["nominal", "friction_high"], choices=sorted(SCENARIOS))
    ap.add_argument("--json", help="also write the design and the rows as JSON")
    args = ap.parse_args(argv)

    model = SwitchModel(n_elements=args.elements)
    dt = HarnessConfig().dt
    design = tune_speed_loop(ReducedModel(model.params, args.elements), dt, args.crossover)
    print(f"speed loop on the design model: kp = {design.kp:.4g} V/(rad/s), ki = {design.ki:.4g} V/rad, "
          f"GM {design.gain_margin_dB:.1f} dB, PM {design.phase_margin_deg:.1f} deg at "
          f"{design.crossover_rad_s:.1f} rad/s")
    rows = []
    for name in args.scenarios:
        run = run_closed_loop(model, CascadePID(crossover_rad_s=args.crossover), SCENARIOS[name])
        row = run.row()
        rows.append(row)
        print(f"{name:>16}: closed at {row['closed_at_s']:.3f} s, landing {row['landing_speed_m_s'] * 1e3:.2f} mm/s, "
              f"drive current {row['peak_drive_current_A']:.1f} A, {row['energy_J']:.0f} J, "
              f"{'succeeded' if row['success'] else 'FAILED'}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump({"design": vars(design), "rows": rows}, fh, indent=1, default=float)
        print(f"wrote {args.json}")
    return 0 if all(r["success"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
