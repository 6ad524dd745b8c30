"""An FMU co-simulation: export the plant as an FMU, throw it in FMPy, compare with simulate().

    python examples/fmu_cosimulation.py [--elements 20] [--out switch.fmu]

Needs the [fmu] extra (FMPy) and a C compiler. The FMU is exported with the points in the reverse
position (blade B on its rail), and FMPy's CVODE runs the paper's Fig 7 throw: the supply at 0 V until
1 s, then 120 V; the FMU's own supervisor cuts the motor off at the end of stroke.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from switch_casadi import SwitchModel, simulate
from switch_casadi.fmu import export_fmu

NORMAL = 1   # the FMU's direction input: +1 normal (blade A closes), -1 reverse
FIG7 = np.array([(t, volts, True, NORMAL) for t, volts in ((0.0, 0.0), (1.0, 0.0), (1.0, 120.0), (6.0, 120.0))],
                dtype=[("time", float), ("act0.voltage", float), ("act0.on", bool), ("direction", np.int32)])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, default=20, help="elements per blade (default 20)")
    ap.add_argument("--out", help="keep the FMU here (default: a temporary folder)")
    args = ap.parse_args(argv)
    from fmpy import simulate_fmu

    model = SwitchModel(n_elements=args.elements)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.out) if args.out else Path(tmp) / "switch.fmu"
        export_fmu(model, path)
        print(f"exported {path.name} ({path.stat().st_size / 1024:.0f} KiB)")
        fmu = simulate_fmu(str(path), stop_time=6.0, input=FIG7, output=["toe_a", "current", "closed_at"],
                           output_interval=1e-3)
    native = simulate(model)
    toe = float(np.max(np.abs(np.interp(native.t, fmu["time"], fmu["toe_a"]) - native["toe_a"])))
    closed_fmu, closed = float(fmu["closed_at"][-1]), native.events.closed_at
    print(f"closure: FMU {closed_fmu:.6f} s, simulate() {closed:.6f} s")
    print(f"largest toe difference over the run: {toe * 1e3:.2e} mm")
    return 0 if toe < 1e-4 and abs(closed_fmu - closed) < 1e-4 else 1


if __name__ == "__main__":
    raise SystemExit(main())
