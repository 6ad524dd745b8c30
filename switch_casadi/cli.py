"""The ``switch-casadi`` command line: simulate, validate, params (and the studies' commands).

Bad input ends with one line on stderr and exit status 2; a solver failure with exit status 3.
"""

from __future__ import annotations

import argparse
import json
import sys

from .errors import ParameterError, SimulationError, SwitchCasadiError


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad options in one line (no usage dump)."""

    def error(self, message):
        raise ParameterError(f"{self.prog}: {message} (see --help)")


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1 (shared by every subcommand)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be >= 1")
    return value


def _load_params(path):
    from .parameters import SwitchParameters
    return SwitchParameters.load(path) if path else SwitchParameters()


def print_json(obj) -> None:
    """One JSON object on stdout (numpy scalars as floats), the format of every --json."""
    print(json.dumps(obj, indent=2, default=float))


def cmd_simulate(args) -> int:
    from .integrate import Integrator
    from .model import SwitchModel
    from .simulate import simulate
    params = _load_params(args.params)
    model = SwitchModel(params, n_elements=args.elements)
    integ = Integrator(model, args.solver, args.rtol, args.atol, compiled=args.compiled)
    res = simulate(model, voltage=args.voltage, t_step=args.t_step, t_end=args.t_end, dt=args.dt, integrator=integ)
    if args.out:
        res.to_csv(args.out)
    if args.plot:
        res.plot(args.plot)
    summary = res.summary()
    if args.json:
        print_json(summary)
        return 0
    print(f"Throw: {res.metadata['voltage_profile']}, {args.elements} elements/blade, {args.solver}")
    rows = [("closed at", "closed_at_s", "s"), ("detection made at", "detected_at_s", "s"),
            ("motor off at", "motor_off_at_s", "s"), ("throw time", "throw_time_s", "s"),
            ("peak current", "peak_current_A", "A"), ("energy supplied", "energy_J", "J"),
            ("peak contact force", "peak_contact_force_N", "N"), ("peak penetration", "peak_penetration_m", "m"),
            ("landing speed", "landing_speed_m_s", "m/s"), ("final toe A", "final_toe_a_m", "m"),
            ("final toe B", "final_toe_b_m", "m"), ("wall time (first throw)", "wall_time_s", "s"),
            ("real-time factor", "realtime_factor", "x")]
    for label, key, unit in rows:
        value = summary[key]
        print(f"  {label:24s} {'-' if value is None else f'{value:.6g}'} {unit}")
    print(f"  {'cut-off reason':24s} {summary['off_reason'] or '-'}")
    if args.compiled:
        print(f"  {'compiled code':24s} {integ.compile_status}")
    return 0


def cmd_validate(args) -> int:
    from .validation import checks_as_dicts, format_table, run_validation
    params = _load_params(args.params)
    bar = _progress(4, "validating", disable=args.json)
    checks = run_validation(params, args.out_dir, args.elements, progress=lambda name: bar.update(1))
    bar.close()
    if args.json:
        print_json({"checks": checks_as_dicts(checks), "passed": all(c.passed for c in checks)})
    else:
        print(format_table(checks))
        if args.out_dir:
            print(f"figures written to {args.out_dir}/ (fig6a.png, fig6b.png, table2.png, fig7.png)")
    return 0 if all(c.passed for c in checks) else 1


def cmd_params(args) -> int:
    from .parameters import describe
    params = _load_params(args.params)
    if args.out:
        params.save(args.out)
    if args.json:
        print_json({row["name"]: {**row, "value": getattr(params, row["name"])} for row in describe()})
    elif not args.out:
        for row in describe():
            print(f"{row['name']:20s} {getattr(params, row['name']):<12.6g} {row['unit']:12s} [{row['group']}] "
                  f"{row['source']}")
    else:
        print(f"parameters written to {args.out}")
    return 0


def _progress(total: int, desc: str, disable: bool = False):
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, disable=disable, file=sys.stderr, leave=False)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="switch-casadi", description="Railway track switch dynamics, control and "
                     "optimisation on one symbolic CasADi model (Li et al. 2023, corrected).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    sim = sub.add_parser("simulate", help="simulate a throw (default: the paper's Fig 7, 120 V at 1 s)",
                         description="Simulate a throw from rest and print its summary.")
    sim.add_argument("--voltage", type=float, default=120.0, help="supply voltage step, V (default 120)")
    sim.add_argument("--t-step", type=float, default=1.0, help="time of the voltage step, s (default 1)")
    sim.add_argument("--t-end", type=float, default=6.0, help="end of the simulation, s (default 6)")
    sim.add_argument("--dt", type=float, default=1e-3, help="output interval, s (default 0.001)")
    sim.add_argument("--solver", choices=("idas", "cvodes"), default="idas",
                     help="idas: sparse DAE (fast, default); cvodes: ODE with the mass matrix solved")
    sim.add_argument("--elements", type=positive_int, default=20, help="elements per blade (default 20)")
    sim.add_argument("--rtol", type=float, default=1e-6, help="relative tolerance (default 1e-6)")
    sim.add_argument("--atol", type=float, default=1e-6,
                     help="absolute tolerance as a fraction of each variable's nominal size (default 1e-6)")
    sim.add_argument("--compiled", action="store_true",
                     help="run the DAE as generated C (idas; compiled once per model structure, cached in "
                          "~/.cache/switch_casadi or $SWITCH_CASADI_CACHE; without a C compiler it runs as usual)")
    sim.add_argument("--params", metavar="FILE.toml", help="parameter file (default: the built-in defaults)")
    sim.add_argument("--out", metavar="FILE.csv", help="write the signals as CSV (header: name [unit])")
    sim.add_argument("--plot", metavar="FILE.png", help="write toe displacement and current vs time")
    sim.add_argument("--json", action="store_true", help="print the summary as one JSON object")
    sim.set_defaults(func=cmd_simulate)

    val = sub.add_parser("validate", help="reproduce Fig 6(a), Fig 6(b), Table 2 and Fig 7 of the paper",
                         description="Run every validation check and print value, reference, error, "
                                     "limit and pass; exit status 1 if any check fails.")
    val.add_argument("--out-dir", metavar="DIR", help="write fig6a.png, fig6b.png, table2.png, fig7.png here")
    val.add_argument("--elements", type=positive_int, default=20, help="elements per blade (default 20)")
    val.add_argument("--params", metavar="FILE.toml", help="parameter file (default: the built-in defaults)")
    val.add_argument("--json", action="store_true", help='print {"checks": [...]} as JSON')
    val.set_defaults(func=cmd_validate)

    par = sub.add_parser("params", help="list the parameters, or write them as TOML",
                         description="List every parameter with value, unit, group and source.")
    par.add_argument("--out", metavar="FILE.toml", help="write the parameters (defaults or --params) as TOML")
    par.add_argument("--params", metavar="FILE.toml", help="read and check this file instead of the defaults")
    par.add_argument("--json", action="store_true", help="print the parameters as JSON")
    par.set_defaults(func=cmd_params)

    for register in _extensions():
        register(sub)
    return parser


def _extensions():
    """Commands of the other parts (analysis, control, studies, benchmarks), if present."""
    import importlib
    found = []
    for module in ("switch_casadi.analysis.cli", "switch_casadi_controllers.cli", "switch_casadi.studies.cli",
                   "switch_casadi.bench", "switch_casadi.fmu.cli"):
        try:
            found.append(importlib.import_module(module).register)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module.startswith(exc.name):
                raise
    return found


def main(argv=None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        return args.func(args)
    except SimulationError as exc:
        print(f"switch-casadi: solver failure: {exc}", file=sys.stderr)
        return 3
    except SwitchCasadiError as exc:
        print(f"switch-casadi: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("switch-casadi: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
