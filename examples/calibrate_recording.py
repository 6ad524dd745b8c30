"""A calibration from a recording: fit the motor's constants to a recorded throw.

    python examples/calibrate_recording.py [RECORDING.csv] [--fit R_m,K_e] [--elements 20] [--out fitted.toml]

Without a recording, one is made: a switch whose motor differs from Table 1 (R_m x 1.2, K_e x 0.9) throws
at 120 V, recorded at 1 kHz with 0.1 A and 0.1 mm of noise, written as CSV the way a logger would
(``t [s], current [A], supply_voltage [V], toe_a [mm]``). The recording is read back, its supply replayed
through the model, and the parameters fitted with their standard errors and 95 % intervals.
"""

from __future__ import annotations

import argparse
import csv
import tempfile
from pathlib import Path

from switch_casadi import SwitchModel
from switch_casadi.calibration import calibrate, measured_throw, synthetic_recording
from switch_casadi.recording import read_recording

TRUTH = {"R_m": 1.2, "K_e": 0.9}     # the recorded switch's motor, as factors of Table 1


def write_recording(model: SwitchModel, path: Path) -> dict[str, float]:
    """Record a throw of a switch with the TRUTH motor to ``path`` (CSV); returns the true values."""
    truth = {name: getattr(model.params, name) * factor for name, factor in TRUTH.items()}
    rec = synthetic_recording(model, model.params.replace(**truth), voltage=120.0, t_end=4.0)
    with open(path, "w", newline="", encoding="utf-8") as fh:
        out = csv.writer(fh)
        out.writerow(["t [s]", "current [A]", "supply_voltage [V]", "toe_a [mm]"])
        for k, t in enumerate(rec.t):
            out.writerow([f"{t:.6f}", f"{rec.signals['current'][k]:.5f}", f"{rec.signals['supply_voltage'][k]:.4f}",
                          f"{rec.signals['toe_a'][k] * 1e3:.4f}"])
    return truth


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("recording", nargs="?", help="a recorded throw (CSV or Parquet); default: one made here")
    ap.add_argument("--fit", default="R_m,K_e", help="parameters to fit, comma-separated (default R_m,K_e)")
    ap.add_argument("--elements", type=int, default=20, help="elements per blade (default 20)")
    ap.add_argument("--out", help="write the fitted parameters as TOML (for --params)")
    args = ap.parse_args(argv)

    model = SwitchModel(n_elements=args.elements)
    truth = {}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(args.recording) if args.recording else Path(tmp) / "throw_120V.csv"
        if not args.recording:
            truth = write_recording(model, path)
            print(f"recorded a throw of a switch with R_m = {truth['R_m']:.4g} ohm, K_e = {truth['K_e']:.4g} V*s/rad")
        throw = measured_throw(read_recording(path), model)
    fit = calibrate(model, [throw], args.fit.split(","))
    print(f"{'parameter':>10} {'estimate':>12} {'std error':>10} {'95 % interval':>26} {'truth':>10}")
    for name in fit.names:
        lo, hi = fit.ci95[name]
        true = f"{truth[name]:10.5g}" if name in truth else ""
        print(f"{name:>10} {fit.estimates[name]:12.6g} {fit.std_errors[name]:10.2g} [{lo:11.6g}, {hi:11.6g}] {true}")
    print(f"converged: {fit.converged} in {fit.iterations} iterations; residual rms: "
          + ", ".join(f"{s} {v:.3g}" for s, v in fit.rmse.items()))
    if args.out:
        fit.params.save(args.out, sources={name: "fitted (examples/calibrate_recording.py)" for name in fit.names})
        print(f"wrote {args.out}")
    return 0 if fit.converged else 1


if __name__ == "__main__":
    raise SystemExit(main())
