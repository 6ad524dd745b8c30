"""``switch-casadi sweep`` and ``switch-casadi faults``: parameter sweeps and the fault dataset on Dask.

Both need the optional study packages (``pip install 'switch-casadi[studies]'``); without them
they stop with one line naming what to install.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..cli import output_dir_arg, positive_int, print_json
from . import DEFAULT_MAX_CASES, DEFAULT_MAX_GB, require

FRICTION_GRID = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.55, 0.6)


def cmd_sweep(args) -> int:
    require("distributed", "pyarrow", "pandas", "scipy")
    from .spec import load_spec
    from .sweep import run_sweep
    counts = run_sweep(load_spec(args.spec), args.out, scheduler=args.scheduler, workers=args.workers,
                       progress=not args.json, max_cases=args.max_cases, max_gb=args.max_gb)
    if args.json:
        print_json(counts)
    else:
        aside = f"; {counts['set_aside']} damaged part(s) set aside, their cases rerun" if counts["set_aside"] else ""
        killed = f", {counts['killed']} killed (run again on resume)" if counts["killed"] else ""
        print(f"sweep: {counts['cases']} cases: {counts['done']} done, {counts['failed']} failed{killed}, "
              f"{counts['skipped']} already recorded{aside}; results in {counts['out']}/results/")
    return 0


def cmd_faults(args) -> int:
    require("distributed", "pyarrow", "pandas")
    import pandas as pd

    from ..model import SwitchModel
    from ..plotting import save_figure
    from .dataset import build_dataset, friction_curve, friction_figure, signature_figure
    from .sensitivity import ClosureSensitivity
    from .sweep import dask_client
    noise = {"current": args.current_noise, "power": args.power_noise, "toe_a": args.position_noise}
    out = Path(args.out)
    with dask_client(args.scheduler, args.workers) as client:
        report = build_dataset(out, args.rate, noise, args.seed, args.t_end, args.dt, client=client,
                               progress=not args.json)
        figures = []
        if not args.no_plots:
            curve = friction_curve(out, FRICTION_GRID, args.t_end, args.dt, client=client, progress=not args.json)
            sens = ClosureSensitivity(SwitchModel(), ["mu"]).evaluate()
            save_figure(friction_figure(curve, sens), out / "closure_vs_friction.png")
            save_figure(signature_figure(pd.read_parquet(out / "signatures.parquet"),
                                         pd.read_parquet(out / "labels.parquet")), out / "current_signatures.png")
            figures = [str(out / "closure_vs_friction.png"), str(out / "current_signatures.png")]
            report["d_closure_d_mu_s"] = sens["d_closed_at_s"]["mu"]
    report.update(out=str(out), figures=figures)
    if args.json:
        print_json(report)
    else:
        print(f"fault dataset: {report['samples']} samples ({report['failed']} failed), {report['rows']} rows at "
              f"{args.rate:g} Hz in {out}/signatures.parquet and labels.parquet")
        for fig in figures:
            print(f"  figure: {fig}")
    return 0


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{value} must be a positive number")
    return value


def _noise(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value >= 0:
        raise argparse.ArgumentTypeError(f"{value} must be >= 0 (a standard deviation)")
    return value


def register(subparsers) -> None:
    sw = subparsers.add_parser("sweep", help="run (or resume) a parameter sweep on Dask from a TOML spec",
                               description="Run every case of SPEC.toml (grid, random or Latin hypercube over "
                                           "parameters and fault scenarios) on Dask; results are written "
                                           "incrementally as Parquet parts in DIR/results/. Rerunning into the "
                                           "same DIR skips the cases already recorded; a damaged part is set aside "
                                           "(*.damaged) and its cases run again. One run at a time per DIR "
                                           "(DIR/sweep.lock). A case still running after sweep.case_timeout "
                                           "seconds (default 600) is stopped and recorded as failed; a case whose "
                                           "process was killed (a signal, the OOM killer) is run again on resume, "
                                           "up to sweep.max_attempts runs. Ctrl-C stops the sweep within seconds, "
                                           "keeping what was recorded (exit status 130). A sweep above --max-cases "
                                           "or --max-gb is refused before it starts.")
    sw.add_argument("spec", metavar="SPEC.toml", help="sweep specification (see switch_casadi/studies/spec.py)")
    sw.add_argument("--out", metavar="DIR", required=True, type=output_dir_arg("--out"),
                    help="output folder (resumable; created with its parents)")
    sw.add_argument("--scheduler", metavar="ADDR", help="an existing Dask scheduler, e.g. tcp://host:8786 "
                                                        "(default: an embedded LocalCluster)")
    sw.add_argument("--workers", type=positive_int, help="worker processes of the LocalCluster (default: CPUs)")
    sw.add_argument("--max-cases", metavar="N", type=positive_int, default=DEFAULT_MAX_CASES,
                    help=f"refuse a sweep of more cases (default {DEFAULT_MAX_CASES:,}; see docs/studies.md)")
    sw.add_argument("--max-gb", metavar="GB", type=_positive, default=DEFAULT_MAX_GB,
                    help=f"refuse a sweep whose results need more memory to read back, GB (default {DEFAULT_MAX_GB:g})")
    sw.add_argument("--json", action="store_true",
                    help='print {"cases", "done", "failed", "killed", "skipped", "set_aside", "out"}')
    sw.set_defaults(func=cmd_sweep)

    fa = subparsers.add_parser("faults", help="the labelled fault-signature dataset (Parquet) and its plots",
                               description="Simulate every fault of the library at every severity on Dask and "
                                           "write current, power and toe-position signatures with labels as "
                                           "Parquet, plus closure time against friction and the current "
                                           "signature per fault class.")
    fa.add_argument("--out", metavar="DIR", default="fault_dataset", type=output_dir_arg("--out"),
                    help="output folder (default fault_dataset; created with its parents)")
    fa.add_argument("--rate", type=float, default=200.0, help="sampling rate of the signatures, Hz (default 200)")
    fa.add_argument("--current-noise", type=_noise, default=0.0, help="measurement noise std of the current, A")
    fa.add_argument("--power-noise", type=_noise, default=0.0, help="measurement noise std of the power, W")
    fa.add_argument("--position-noise", type=_noise, default=0.0, help="measurement noise std of the toe position, m")
    fa.add_argument("--seed", type=int, default=0, help="seed of the measurement noise (default 0)")
    fa.add_argument("--t-end", type=float, default=8.0, help="end of each simulated throw, s (default 8)")
    fa.add_argument("--dt", type=float, default=2e-3, help="simulation output interval, s (default 0.002)")
    fa.add_argument("--scheduler", metavar="ADDR", help="an existing Dask scheduler (default: a LocalCluster)")
    fa.add_argument("--workers", type=positive_int, help="worker processes of the LocalCluster (default: CPUs)")
    fa.add_argument("--no-plots", action="store_true", help="skip the friction sweep and the figures")
    fa.add_argument("--json", action="store_true", help="print the dataset report as JSON")
    fa.set_defaults(func=cmd_faults)

