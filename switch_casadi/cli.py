"""The ``switch-casadi`` command line: simulate, validate, params (and the studies' commands).

Bad input ends with one line on stderr and exit status 2; a solver failure with exit status 3.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys

from .errors import OutputError, ParameterError, SimulationError, SwitchCasadiError

PROG = "switch-casadi"


class UsageError(ParameterError):
    """A command line argparse refused; ``prog`` is the (sub)command it belongs to."""

    def __init__(self, prog: str, message: str):
        self.prog = prog
        super().__init__(message)


class _Parser(argparse.ArgumentParser):
    """argparse that reports bad options in one line (no usage dump)."""

    def error(self, message):
        raise UsageError(self.prog, f"{message} (see --help)")


def output_file_arg(option: str, formats: tuple[str, ...] | None = None):
    """argparse type of ``option``: a file the command will write, checked when the command line is read
    (before any work); errors name the option."""
    def check(text: str) -> str:
        from .io import OutputPath, output_file
        output_file(text, what=option, formats=formats)
        return OutputPath(text, option)
    return check


def plot_file_arg(option: str):
    """argparse type of ``option``: a figure file (png, pdf, svg, ...), checked when the command line is read."""
    def check(text: str) -> str:
        from .io import plot_formats
        return output_file_arg(option, plot_formats())(text)
    return check


def output_dir_arg(option: str):
    """argparse type of ``option``: an output folder, created later with its parents; checked to be creatable."""
    def check(text: str) -> str:
        from .io import output_dir
        output_dir(text, what=option, create=False)
        return text
    return check


class _Quiet:
    """--quiet: no progress bars, status lines or write confirmations (errors are still printed)."""
    on = False


def check_paths(args, argv: list[str]) -> None:
    """No output file of a command may replace an input or another output of it: every output
    option's value (an OutputPath) is compared with the others and with every other path-like
    value the command was given (an existing regular file)."""
    from .io import OutputPath, check_distinct
    outputs, inputs = [], {}
    for dest, value in vars(args).items():
        for item in value if isinstance(value, list) else [value]:
            if isinstance(item, OutputPath):
                outputs.append(item)
            elif isinstance(item, str) and _is_file(item):
                inputs[_option_name(dest, argv)] = item
    check_distinct(outputs, inputs)


def _is_file(text: str) -> bool:
    """True if text names an existing regular file (not: any other text, however long or odd)."""
    from pathlib import Path
    try:
        return bool(text) and Path(text).expanduser().is_file()
    except (OSError, ValueError):   # a name too long, a NUL byte
        return False


def _option_name(dest: str, argv: list[str]) -> str:
    """How the user named an argument: its --option if the command line has it, else its name."""
    option = "--" + dest.replace("_", "-")
    return option if any(a == option or a.startswith(option + "=") for a in argv) else dest.upper()


def write_outputs(*writers) -> int:
    """Run each (write, arguments...) after the results were printed; a failed write is one line on
    stderr (the printed results stay valid). A writer's first str or path argument is the file or
    folder it writes, confirmed in one line on stderr once written (stdout stays the results, pure
    JSON with --json). 0 if all were written, else 2."""
    code = 0
    for write, *arguments in writers:
        try:
            write(*arguments)
        except OutputError as exc:
            print(f"{PROG}: error: {exc}", file=sys.stderr)
            code = 2
        else:
            confirm_written(*[a for a in arguments if isinstance(a, str | os.PathLike)][:1])
    return code


def confirm_written(*paths) -> None:
    """One line on stderr naming the files a command wrote (none with --quiet)."""
    if paths and not _Quiet.on:
        print(f"{PROG}: wrote {', '.join(map(str, paths))}", file=sys.stderr)


def status(message: str, enabled: bool = True) -> None:
    """A status line on stderr for work that takes a while (only on a terminal: logs and pipes stay clean)."""
    if enabled and not _Quiet.on and sys.stderr.isatty():
        print(f"{PROG}: {message}", file=sys.stderr, flush=True)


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
    from .model import SwitchModel, check_mesh_for_tolerances
    from .simulate import _check_times, simulate
    from .supervisor import STEP_RANGE_V, check_supply, step
    params = _load_params(args.params)
    check_supply(args.voltage, "--voltage", STEP_RANGE_V)
    _check_times(args.t_step, args.t_end, args.dt)
    voltage = args.voltage
    if args.t_step >= args.t_end and args.voltage != 0:
        if not args.allow_no_step:
            raise ParameterError(f"--t-step {args.t_step:g} is not before --t-end {args.t_end:g}: the voltage step "
                                 "never happens and no throw would be simulated (--allow-no-step to simulate rest)")
        voltage = step(args.voltage, args.t_step)
    check_mesh_for_tolerances(args.elements, args.rtol, args.atol)
    status(f"building the model ({args.elements} elements per blade)")
    model = SwitchModel(params, n_elements=args.elements)
    if args.driver != "auto" and not args.compiled:
        raise ParameterError(f"--driver {args.driver} drives compiled code: add --compiled")
    integ = Integrator(model, args.solver, args.rtol, args.atol, compiled=args.compiled, energy=args.energy,
                       driver=args.driver)
    status(f"simulating {args.t_end:g} s")
    res = simulate(model, voltage=voltage, t_step=args.t_step, t_end=args.t_end, dt=args.dt, integrator=integ,
                   direction=args.direction)
    summary = res.summary()
    if args.json:
        print_json(summary)
    else:
        print(f"Throw: {res.metadata['voltage_profile']}, {args.elements} elements/blade, {args.solver}")
        print(format_summary({k: v for k, v in summary.items() if k != "energy_balance"}))
        if summary["energy_balance"] is not None:
            print(format_energy_balance(summary["energy_balance"], params))
        if args.compiled:
            print(f"  {'compiled code':24s} {integ.compile_status}")
    return write_outputs(*([(lambda path: res.to_csv(path, nodes=args.nodes), args.out)] if args.out else []),
                         *([(_save_plot, res, args.plot)] if args.plot else []))


def _save_plot(res, path) -> None:
    import matplotlib.pyplot as plt
    fig = res.plot(path)
    plt.close(fig)


# summary key suffix -> SI unit (the summary's keys end in their unit)
_SUFFIX_UNITS = (("_mm", "mm"), ("_m_s", "m/s"), ("_rad_s", "rad/s"), ("_m", "m"), ("_s", "s"), ("_A", "A"),
                 ("_V", "V"), ("_J", "J"), ("_N", "N"), ("_W", "W"))
_UNITLESS = {"realtime_factor": "x"}
_LABELS = {"detected_at": "detection made at", "energy": "energy supplied", "wall_time": "wall time",
           "realtime_factor": "real-time factor", "off_reason": "cut-off reason"}


def format_summary(summary: dict) -> str:
    """A throw's summary as aligned lines, in the units an engineer reads: lengths in mm, speeds in mm/s."""
    from .recording import display_unit
    lines = []
    for key, value in summary.items():
        base, unit = key, ""
        for suffix, si in _SUFFIX_UNITS:
            if key.endswith(suffix):
                base, unit = key[: -len(suffix)], si
                break
        unit = _UNITLESS.get(key, unit)
        label = _LABELS.get(base, " ".join(w.upper() if len(w) == 1 else w for w in base.split("_")))
        shown, factor = display_unit(unit)
        if isinstance(value, bool):
            text = "yes" if value else "no"
        elif isinstance(value, int | float):
            text = f"{value * factor:.6g} {shown}".rstrip()
        elif value is None:
            text = "-"
        else:
            text = str(value) if not isinstance(value, dict | list) else json.dumps(value, default=float)
        lines.append(f"  {label:24s} {text}")
    return "\n".join(lines)


def format_energy_balance(balance: dict, params) -> str:
    """The energy balance as the summary's lines: what went in, where it was lost, what is stored, and
    the residual (zero for the exact solution: it measures the integration error)."""
    stored = {k: balance["stored_end_J"][k] - balance["stored_start_J"][k] for k in balance["stored_end_J"]}
    rows = [("energy in: supply", balance["supply_J"], ""),
            ("  conversion mismatch", balance["conversion_mismatch_J"],
             f"(K_t - K_e) i omega: K_t = {params.K_t:g} N*m/A, K_e = {params.K_e:g} V*s/rad"),
            ("  external work", balance["external_work_J"], "")]
    rows += [(f"lost: {name}", value, "") for name, value in
             sorted(balance["dissipated_J"].items(), key=lambda item: -abs(item[1]))]
    rows += [(f"stored: {name} (change)", value, "") for name, value in stored.items()]
    relative = balance["relative_residual"]
    rows.append(("energy balance residual", balance["residual_J"],
                 f"{relative:.2g} of the supply" if relative is not None else "no supply"))
    return "\n".join(f"  {label:32s} {value:11.5g} J  {note}".rstrip() for label, value, note in rows)


def cmd_validate(args) -> int:
    from .validation import checks_as_dicts, format_table, motor_statement, save_figures, validation_checks
    params = _load_params(args.params)
    bar = progress_bar(4, "validating", disable=args.json)
    checks, figures = validation_checks(params, args.elements, progress=lambda name: bar.update(1))
    bar.close()
    passed = all(c.passed for c in checks)
    if args.json:
        print_json({"checks": checks_as_dicts(checks), "passed": passed, "motor": motor_statement(params)})
    else:
        print(format_table(checks))
        print(motor_statement(params))
    written = write_outputs((save_figures, figures, args.out_dir)) if args.out_dir else 0
    return written or (0 if passed else 1)


def cmd_params(args) -> int:
    from .parameters import describe
    params = _load_params(args.params)
    if args.out:
        params.save(args.out)
        confirm_written(args.out)
    if args.json:
        print_json({row["name"]: {**row, "value": getattr(params, row["name"])} for row in describe()})
    elif not args.out:
        for row in describe():
            print(f"{row['name']:20s} {getattr(params, row['name']):<12.6g} {row['unit']:12s} [{row['group']}] "
                  f"{row['source']}")
    return 0


def cmd_plot(args) -> int:
    import matplotlib.pyplot as plt

    from .plotting import recordings_figure, save_figure
    from .recording import read_recording
    signals = [name.strip() for name in args.signals.split(",") if name.strip()]
    if not signals:
        raise ParameterError("--signals is empty; give signal names separated by commas, e.g. toe_a,current")
    runs = [(_run_label(path, args.runs), read_recording(path)) for path in args.runs]
    for name in signals:
        if not any(name in run for _, run in runs):
            have = sorted({n for _, run in runs for n in run.names})
            raise ParameterError(f"no run has a signal {name!r}; they have: {', '.join(have)}")
    missing = [(label, name) for label, run in runs for name in signals if name not in run]
    fig = recordings_figure(runs, signals)
    code = write_outputs((save_figure, fig, args.out))
    plt.close(fig)
    report = {"out": args.out, "signals": signals, "runs": [run.source for _, run in runs],
              "missing": [{"run": label, "signal": name} for label, name in missing]}
    if args.json:
        print_json(report)
    elif not code:
        print(f"{len(runs)} run(s), {', '.join(signals)}: {args.out}")
        for label, name in missing:
            print(f"  {label} has no {name}")
    return code


def _run_label(path, paths) -> str:
    """A short legend label: the file name, or the path where two runs share a name."""
    from pathlib import Path
    names = [Path(p).name for p in paths]
    return Path(path).name if names.count(Path(path).name) == 1 else str(path)


def cmd_animate(args) -> int:
    from .animation import animate, check_options, frame_times
    from .result import SimulationResult
    check_options(args.fps, args.speed, args.exaggeration)
    res = SimulationResult.from_csv(args.run)
    res.deflection  # noqa: B018 (refuses a CSV without node deflections before any frame is drawn)
    n = len(frame_times(res.t, args.fps, args.speed))
    bar = progress_bar(n, "animating", disable=args.json)
    animate(res, args.out, fps=args.fps, speed=args.speed, exaggeration=args.exaggeration,
            progress=lambda i, total: bar.update(1))
    bar.close()
    if args.json:
        print_json({"out": args.out, "frames": n, "fps": args.fps, "speed": args.speed})
    confirm_written(args.out)
    return 0


def progress_bar(total: int, desc: str, disable: bool = False):
    """The progress bar of every command (tqdm on stderr; gone when done)."""
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, disable=disable or _Quiet.on, file=sys.stderr, leave=False)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Railway track switch dynamics, control and "
                     "optimisation on one symbolic CasADi model (Li et al. 2023, corrected).")
    parser.add_argument("--version", action=_VersionAction, nargs=0,
                        help="print the versions of switch-casadi, CasADi and python-control and exit")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="no progress bars, status lines or write confirmations (errors still print); "
                             "also accepted after the command")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    sim = sub.add_parser("simulate", help="simulate a throw (default: the paper's Fig 7, 120 V at 1 s)",
                         description="Simulate a throw (normal: from rest; reverse: from the normal end) and "
                                     "print its summary, with its energy balance.")
    sim.add_argument("--voltage", type=float, default=120.0,
                     help="supply voltage step, V, in the throw direction, from 0 to 1000 (default 120)")
    sim.add_argument("--direction", choices=("normal", "reverse"), default="normal",
                     help="normal: blade A closes on its rail, from rest (default); reverse: blade B closes on "
                          "its rail, from the normal end (the relay reverses the motor)")
    sim.add_argument("--t-step", type=float, default=1.0, help="time of the voltage step, s (default 1)")
    sim.add_argument("--t-end", type=float, default=6.0, help="end of the simulation, s (default 6)")
    sim.add_argument("--allow-no-step", action="store_true",
                     help="accept --t-step at or after --t-end (the switch rests; no throw happens)")
    sim.add_argument("--dt", type=float, default=1e-3, help="output interval, s (default 0.001)")
    sim.add_argument("--solver", choices=("idas", "cvodes"), default="idas",
                     help="idas: sparse DAE (fast, default); cvodes: ODE with the mass matrix solved")
    sim.add_argument("--elements", type=positive_int, default=20,
                     help="elements per blade (default 20): 2 to 1000 at the default tolerances, 1500 at 1e-3, "
                          "2000 at 1e-2, 200 at 1e-8, 160 at 1e-9, 80 at 1e-10 (the README's mesh range)")
    sim.add_argument("--rtol", type=float, default=1e-6, help="relative tolerance (default 1e-6)")
    sim.add_argument("--atol", type=float, default=1e-6,
                     help="absolute tolerance as a fraction of each variable's nominal size (default 1e-6)")
    sim.add_argument("--compiled", action="store_true",
                     help="run the DAE as generated C (idas; compiled once per model structure, cached in "
                          "~/.cache/switch_casadi or $SWITCH_CASADI_CACHE, a damaged library rebuilt; an unusable "
                          "cache compiles into a temporary folder; without a C compiler it runs as usual)")
    sim.add_argument("--driver", choices=("auto", "idas-klu", "casadi"), default="auto",
                     help="with --compiled, who drives IDAS: auto (default: IDAS with KLU from C where SUNDIALS and "
                          "KLU are installed, else CasADi's IDAS), idas-klu (that driver or an error), casadi")
    sim.add_argument("--energy", choices=("controlled", "uncontrolled", "off"), default="controlled",
                     help="the energy terms of the balance: integrated within the error test (default), "
                          "outside it (no extra steps, as the benchmark's fast configuration), or not at all")
    sim.add_argument("--params", metavar="FILE.toml",
                     help="parameter file (default: the built-in defaults; examples/power_consistent_motor.toml: "
                          "a motor with K_t = K_e)")
    sim.add_argument("--out", metavar="FILE.csv", type=output_file_arg("--out"),
                     help="write the signals as CSV (header: name [unit], one row per sample; any CSV reader takes "
                          "it, SimulationResult.from_csv reads it back); the folder must exist")
    sim.add_argument("--nodes", action="store_true",
                     help="with --out: add every node's deflection (A.w1 ... B.wN, m), what 'animate' draws")
    sim.add_argument("--plot", metavar="FILE.png", type=plot_file_arg("--plot"),
                     help="write toe displacement, supply voltage and current vs time (png, pdf, svg, ...)")
    sim.add_argument("--json", action="store_true",
                     help="print the summary as one JSON object (with the energy balance, every term)")
    sim.set_defaults(func=cmd_simulate)

    val = sub.add_parser("validate", help="reproduce Fig 6(a), Fig 6(b), Table 2 and Fig 7 of the paper",
                         description="Run every validation check and print value, reference, error, "
                                     "limit and pass; exit status 1 if any check fails.")
    val.add_argument("--out-dir", metavar="DIR", type=output_dir_arg("--out-dir"),
                     help="write fig6a.png, fig6b.png, table2.png, fig7.png here (created with its parents)")
    val.add_argument("--elements", type=positive_int, default=20, help="elements per blade (default 20)")
    val.add_argument("--params", metavar="FILE.toml", help="parameter file (default: the built-in defaults)")
    val.add_argument("--json", action="store_true", help='print {"checks": [...]} as JSON')
    val.set_defaults(func=cmd_validate)

    par = sub.add_parser("params", help="list the parameters, or write them as TOML",
                         description="List every parameter with value, unit, group and source.")
    par.add_argument("--out", metavar="FILE.toml", type=output_file_arg("--out"),
                     help="write the parameters (defaults or --params) as TOML (the folder must exist)")
    par.add_argument("--params", metavar="FILE.toml", help="read and check this file instead of the defaults")
    par.add_argument("--json", action="store_true", help="print the parameters as JSON")
    par.set_defaults(func=cmd_params)

    plo = sub.add_parser("plot", help="overlay recorded or simulated runs (CSV or Parquet) in one figure",
                         description="Overlay runs, e.g. a measurement and a simulation: one panel per signal, "
                                     "lengths in mm. Runs are CSV files as 'simulate --out' writes them (columns "
                                     "'name [unit]'; mm, ms, mA, ... are converted) or Parquet files.")
    plo.add_argument("runs", nargs="+", metavar="RUN.csv", help="recordings or simulation results")
    plo.add_argument("--signals", default="toe_a,current",
                     help="signals to plot, separated by commas (default toe_a,current)")
    plo.add_argument("--out", metavar="FILE.png", type=plot_file_arg("--out"), required=True,
                     help="the figure to write (png, pdf, svg, ...; the folder must exist)")
    plo.add_argument("--json", action="store_true", help='print {"out", "signals", "runs", "missing"} as JSON')
    plo.set_defaults(func=cmd_plot)

    ani = sub.add_parser("animate", help="animate a throw: both blades heel to toe, rails, bars, drive (GIF/MP4)",
                         description="Draw a simulated throw as a film: both blades' deflected shapes in plan "
                                     "view from heel to toe, the stock rails, the stretcher bars and the drive, "
                                     "with time and motor current. RUN.csv must hold the node deflections: write "
                                     "it with 'simulate --out RUN.csv --nodes'.")
    ani.add_argument("run", metavar="RUN.csv", help="a throw written by 'simulate --out RUN.csv --nodes'")
    ani.add_argument("--out", metavar="FILE.gif", required=True, type=output_file_arg("--out", ("gif", "mp4")),
                     help="the film to write: .gif (always) or .mp4 (where ffmpeg is installed)")
    ani.add_argument("--fps", type=float, default=20.0, help="frames per second of the film (default 20)")
    ani.add_argument("--speed", type=float, default=1.0,
                     help="film time per real time, e.g. 2 plays the throw twice as fast (default 1)")
    ani.add_argument("--exaggeration", type=float, default=1.0,
                     help="factor on the blades' bending (deflection less the heel-to-toe line; default 1)")
    ani.add_argument("--json", action="store_true", help='print {"out", "frames", "fps", "speed"} as JSON')
    ani.set_defaults(func=cmd_animate)

    for register in _extensions():
        register(sub)
    for command in {id(p): p for p in sub.choices.values()}.values():
        command.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS,
                             help="no progress bars, status lines or write confirmations (errors still print)")
    return parser


class _VersionAction(argparse.Action):
    """--version, with the versions read only when asked (importing CasADi takes a while)."""

    def __call__(self, parser, namespace, values, option_string=None):
        print(_version())
        parser.exit()


def _extensions():
    """Commands of the other parts (analysis, control, studies, benchmarks), if present."""
    import importlib
    found = []
    for module in ("switch_casadi.analysis.cli", "switch_casadi_controllers.cli", "switch_casadi.studies.cli",
                   "switch_casadi.bench_cli", "switch_casadi.fmu.cli", "switch_casadi.calibration.cli",
                   "switch_casadi.monitor.cli"):
        try:
            found.append(importlib.import_module(module).register)
        except ModuleNotFoundError as exc:
            if exc.name is None or not module.startswith(exc.name):
                raise
    return found


def _status_lines() -> logging.Handler:
    """The library's status lines (a first --compiled build, a damaged cache, ...) on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("switch-casadi: %(message)s"))
    logger = logging.getLogger("switch_casadi")
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    return handler


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    import casadi
    try:
        control = version("control")
    except PackageNotFoundError:
        control = "?"
    from . import __version__
    return f"{PROG} {__version__} (casadi {casadi.__version__}, python-control {control})"


def _use_file_backend() -> None:
    """The command line only writes figures to files: a backend that needs no display."""
    import matplotlib
    matplotlib.use("Agg")


def main(argv=None) -> int:
    status = _status_lines()
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        _Quiet.on = args.quiet
        status.setLevel(logging.WARNING if args.quiet else logging.INFO)
        if not getattr(args, "func", None):
            parser.print_help()
            return 2
        check_paths(args, list(sys.argv[1:] if argv is None else argv))
        _use_file_backend()
        return args.func(args)
    except SimulationError as exc:
        print(f"{PROG}: solver failure: {exc}", file=sys.stderr)
        return 3
    except UsageError as exc:
        print(f"{exc.prog}: error: {exc}", file=sys.stderr)
        return 2
    except SwitchCasadiError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:   # a sweep's says what it kept and how to resume
        print(f"{PROG}: interrupted" + (f"; {exc}" if str(exc) else ""), file=sys.stderr)
        return 130
    finally:
        _Quiet.on = False
        logger = logging.getLogger("switch_casadi")
        logger.removeHandler(status)
        logger.setLevel(logging.NOTSET)


if __name__ == "__main__":
    sys.exit(main())
