"""``switch-casadi calibrate`` and ``switch-casadi diagnose``: measured throws in, a calibrated
parameter file or a ranked fault diagnosis out.

Bad input (a file without time or current, time not increasing, an unknown parameter, a
parameter with no influence on the data) ends with one line and exit status 2; a fit that does
not converge, or a solver failure, with exit status 3, and nothing is written. A converged fit
that does not explain the recordings within their noise is reported (and written) with exit
status 1 and one line naming the channel and its rms ratio.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..cli import output_file_arg, plot_file_arg, positive_int, print_json
from ..errors import ParameterError


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    if not names:
        raise argparse.ArgumentTypeError("give parameter names separated by commas, e.g. R_m,K_e")
    return names


def _noise(text: str) -> dict[str, float]:
    out = {}
    for item in text.split(","):
        name, _, value = item.partition("=")
        try:
            out[name.strip()] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: write signal=standard deviation in SI units, "
                                             "e.g. current=0.1,toe_a=1e-4") from None
    return out


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value} must be > 0")
    return value


def _status(text: str) -> None:
    """Progress, on stderr (also with --json, whose object alone goes to stdout)."""
    print(f"  {text}", file=sys.stderr, flush=True)


def _columns(text: str) -> dict[str, str]:
    from ..recording import parse_columns
    try:
        return parse_columns(text)
    except ParameterError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _load_params(path):
    from ..parameters import SwitchParameters
    return SwitchParameters.load(path) if path else SwitchParameters()


def _throws(args, model):
    from ..recording import read_recording
    from .replay import measured_throw
    _check_distinct(args.data)
    return [measured_throw(read_recording(path, required=("current",), columns=args.columns), model, args.signals,
                           args.voltage, args.t_step, args.supply_tolerance, args.t_off, args.direction)
            for path in args.data]


def _check_distinct(paths) -> None:
    """Each recording once: the same file (or a copy of it) twice would count its evidence twice."""
    import hashlib
    seen: dict[tuple, str] = {}
    for path in paths:
        file = Path(path)
        if not file.is_file():
            continue                                   # read_recording says what is wrong with it
        digest = hashlib.sha256(file.read_bytes()).hexdigest()
        for (where, other_digest), other in seen.items():
            if where == file.resolve() or other_digest == digest:
                how = "the same file" if where == file.resolve() else "files with identical contents"
                raise ParameterError(f"calibrate: {other} and {path} are {how}; give each recording once (a "
                                     "recording counted twice halves its variance)")
        seen[(file.resolve(), digest)] = path


def _static(spec):
    if spec is None:
        return None
    from .static import read_static, table2_experiment
    return table2_experiment() if spec == "table2" else read_static(spec)


def _fitted_sources(result, args) -> dict[str, str]:
    """The comment of each fitted value in the written file: fitted to what, and how well."""
    data = ", ".join([*args.data, *([args.static] if args.static else [])])
    out = {}
    for name in result.names:
        if ":" in name:                      # a sensor term: not a parameter of the file
            continue
        lo, hi = result.ci95[name]
        known = "unidentifiable from these data" if name in result.unidentifiable else \
            f"95 % [{lo:.6g}, {hi:.6g}]" if result.adequate else "the model did not explain the data: no interval"
        out[name] = f"fitted to {data} by switch-casadi calibrate ({known})"
    return out


def cmd_calibrate(args) -> int:
    from ..model import SwitchModel
    from .estimate import ConvergenceError, Settings, calibrate, profile_likelihood
    if not args.data and args.static is None:
        raise ParameterError("calibrate: give recordings (DATA ...), static data (--static), or both")
    start = _load_params(args.params)
    model = SwitchModel(start, n_elements=args.elements)
    throws = _throws(args, model)
    static = _static(args.static)
    settings = Settings(rtol=args.rtol, atol=args.rtol, max_iterations=args.max_iterations, workers=args.workers)
    try:
        result = calibrate(model, throws, args.fit, start, static, args.noise, settings,
                           progress=_status)
    except ConvergenceError as exc:
        print(f"switch-casadi: {exc}", file=sys.stderr)
        return 3
    if args.profile and len(result.names) >= 1:
        for name in _most_correlated(result):
            _status(f"profile likelihood of {name}")
            result.profiles[name] = profile_likelihood(model, throws, result, name, start, static,
                                                       settings=settings)
    written = []
    if args.out:
        result.params.save(args.out, _fitted_sources(result, args))
        written.append(str(args.out))
    if args.plot:
        written += _plots(result, throws, static, args.plot)
    if args.json:
        print_json({**result.to_json(), "recordings": _recordings_json(throws), "files_written": written})
    else:
        print(report(result, args, throws, written))
    if not result.adequate:
        print(f"switch-casadi: calibrate: {result.inadequacy}", file=sys.stderr)
        return 1
    return 0


def _recordings_json(throws) -> list[dict]:
    return [{"source": th.source, "direction": th.direction, "signals": list(th.signals),
             "unused_columns": th.metadata.get("unused_columns", [])} for th in throws]


def _most_correlated(result) -> list[str]:
    """The two parameters with the largest |correlation| (one if only one was fitted)."""
    import numpy as np
    n = len(result.names)
    if n == 1:
        return list(result.names)
    c = np.abs(result.correlation - np.eye(n))
    i, j = np.unravel_index(int(np.argmax(c)), c.shape)
    return [result.names[i], result.names[j]]


def _plots(result, throws, static, path) -> list[str]:
    """Write the figures; the paths written."""
    from ..plotting import save_figure
    from .plots import correlation_figure, fit_figure, profile_figure
    path = Path(path)
    figures = [(fit_figure(result, throws, static), path),
               (correlation_figure(result), path.with_name(f"{path.stem}_correlation{path.suffix}"))]
    if result.profiles:
        figures.append((profile_figure(result.profiles), path.with_name(f"{path.stem}_profile{path.suffix}")))
    for figure, target in figures:
        save_figure(figure, target)
    return [str(target) for _, target in figures]


def report(result, args, throws=(), written=()) -> str:
    heading = "95 % interval" if result.adequate else "interval IF the model were adequate (not 95 %)"
    lines = [f"Calibration: {result.iterations} iterations, converged, {result.n_data} residuals, "
             f"chi^2 {result.chi2:.6g} ({result.wall_s:.1f} s)",
             "  the model explains every channel within its noise" if result.adequate
             else f"  NOT ADEQUATE: {result.inadequacy}", "",
             f"  {'parameter':16s} {'estimate':>13s} {'std error':>11s}   {heading}"]
    for name in result.names:
        se = result.std_errors[name]
        lo, hi = result.ci95[name]
        flag = "  UNIDENTIFIABLE" if name in result.unidentifiable else ""
        lines.append(f"  {name:16s} {result.estimates[name]:13.6g} {'-' if se is None else f'{se:.3g}':>11s}   "
                     f"[{lo:.6g}, {hi:.6g}]{flag}")
    lines += ["", "  fit quality (RMS residual without outliers / noise level from the recording, whiteness p):"]
    lines += [f"    {s:14s} {c.rms_residual:.4g} / {c.noise:.4g} = {c.ratio:.3g}, "
              + ("p untestable (the noise at its floor)" if c.p_value is None else f"p = {c.p_value:.2g}")
              + (f", {c.outliers} outliers (first at {c.outlier_times[0]:.6g} s)" if c.outliers else "")
              for s, c in result.adequacy.items()]
    for d in result.determined:
        lo, hi = d["ci95"]
        lines.append(f"  {' and '.join(d['parameters'])} correlated {d['correlation']:+.4f}: the data determine "
                     f"{d['expression']} = {d['value']:.6g}, 95 % [{lo:.6g}, {hi:.6g}]")
    lines += [f"  warning: {w}" for w in result.warnings]
    for c in result.combinations:
        se = c["std_error"]
        lines.append(f"  not determined by the data: {c['expression']} (standard error "
                     f"{'infinite' if se is None else f'{se:.3g}'} in ln units)")
    if result.at_bounds:
        lines.append(f"  at a bound of its range: {', '.join(result.at_bounds)}")
    for name, prof in result.profiles.items():
        lo, hi = (f"{b:.6g}" if b is not None else "beyond the grid" for b in prof["ci95"])
        lines.append(f"  profile likelihood of {name}: 95 % [{lo}, {hi}] (Wald [{prof['wald_ci95'][0]:.6g}, "
                     f"{prof['wald_ci95'][1]:.6g}])")
    for th in throws:
        if th.direction != "normal":
            lines.append(f"  {th.source}: a {th.direction} throw")
        if th.metadata.get("unused_columns"):
            lines.append(f"  {th.source}: columns not used: {', '.join(th.metadata['unused_columns'])}")
    lines += [f"  written: {path}" for path in written]
    return "\n".join(lines)


def verdict_line(ranked) -> str:
    """Why a class's fit does not explain the recording (its channels' adequacy), or ''."""
    from .adequacy import verdict
    return verdict(ranked.adequacy)


def cmd_diagnose(args) -> int:
    from ..recording import read_recording
    from ..studies.faults import DUAL_DRIVE, HEALTHY
    from .diagnosis import diagnose
    from .estimate import Settings
    from .replay import unused_columns
    baseline = _load_params(args.params)
    base = (DUAL_DRIVE if args.drives == 2 else HEALTHY).with_elements(args.elements)
    recording = read_recording(args.data, required=("current",), columns=args.columns)
    _status(f"diagnosing {args.data} against every fault class")
    result = diagnose(recording, baseline, base, args.criterion, args.margin, args.rated_voltage,
                      args.regulation, args.voltage, args.t_step, args.t_off,
                      Settings(rtol=args.rtol, atol=args.rtol, workers=args.workers), args.tolerance, progress=_status)
    unused = unused_columns(recording, result.noise)
    if args.json:
        print_json({**result.to_json(), "unused_columns": unused})
        return 0
    if not result.explained:
        closest = result.closest
        verdict = (f"none: no class explains the recording within its noise (closest: {closest.label}; "
                   + (verdict_line(closest) or "its motor constants far off the file") + ")")
    elif result.ambiguous:
        verdict = (f"ambiguous between {' and '.join(result.candidates)} (margin {result.margin:.3g} < "
                   f"{args.margin:g}, or a severity a healthy machine has)")
    else:
        verdict = f"most likely: {result.most_likely} (margin {result.margin:.4g} to the next)"
    lines = [f"Diagnosis of {args.data}: {verdict}", "",
             f"  {'class':16s} {'variant':22s} {result.criterion.upper():>12s} {'probability':>11s} explains   "
             "severity"]
    for r in result.ranking:
        severity = ", ".join(f"{k} = {v:.4g}" for k, v in r.severity.items()) or "-"
        lines.append(f"  {r.label:16s} {r.variant:22s} {r.criterion:12.1f} {result.probabilities[r.label]:11.3g} "
                     f"{'yes' if r.explained else 'no':8s}   {severity}")
    if result.current_inseparable:
        lines.append(f"  the current alone does not separate {result.ranking[0].label} from: "
                     f"{', '.join(result.current_inseparable)}")
    if result.needs_toe:
        lines.append(f"  the toe position is what separates it from: {', '.join(result.needs_toe)}")
    for label, why in result.not_applicable.items():
        lines.append(f"  {label}: not tested ({why})")
    if result.direction != "normal":
        lines.append(f"  a {result.direction} throw")
    if unused:
        lines.append(f"  columns not used: {', '.join(unused)}")
    print("\n".join(lines))
    return 0


def _replay_options(p, params_help: str) -> None:
    """The options of both commands that say how a recording is replayed."""
    p.add_argument("--params", metavar="FILE.toml", help=params_help)
    p.add_argument("--elements", type=positive_int, default=20, help="elements per blade (default 20)")
    p.add_argument("--voltage", type=float, help="supply step, V, for a recording without supply_voltage")
    p.add_argument("--t-step", type=float, help="time of that step, s (default: the first sample)")
    p.add_argument("--t-off", type=float,
                   help="when the motor was cut, s, for a recording without supply_voltage (default: found in the "
                        "current, where it falls fastest after the inrush)")
    p.add_argument("--columns", type=_columns, metavar="S=HEADER,...",
                   help="a logger's column names: signal=header, e.g. 't=Time [ms],current=I_motor [A],toe_a=Toe "
                        "position [mm]' (the unit from the header, or the mapping, or a suffix like time_s)")
    p.add_argument("--rtol", type=_positive, default=1e-6,
                   help="tolerance of the replays' integration (rtol = atol, nominal-scaled; default 1e-6)")


def register(subparsers) -> None:
    cal = subparsers.add_parser(
        "calibrate", help="fit parameters to measured throws and/or static force-displacement data",
        description="Weighted least squares of the --fit parameters against recordings (CSV as simulate --out "
                    "writes them, or Parquet: t [s], current [A], supply_voltage [V], toe_a [m] or [mm], ...; the "
                    "measured supply is replayed as the input) and static data (toe [mm], force [N]), with exact "
                    "derivatives from forward sensitivities. Prints estimates, standard errors, 95 % intervals, "
                    "correlations and the combinations the data cannot determine.")
    cal.add_argument("data", nargs="*", metavar="DATA", help="recordings (.csv or .parquet); they share parameters")
    cal.add_argument("--fit", type=_names, required=True, metavar="NAMES",
                     help="parameters to fit, comma-separated (e.g. R_m,K_e,L_m,mu), and sensor terms "
                          "offset:CHANNEL, gain:CHANNEL (e.g. offset:current,gain:toe_a)")
    cal.add_argument("--static", metavar="F.csv",
                     help="static force-displacement data (toe [mm], force [N]); 'table2' for the paper's "
                          "experimental column")
    cal.add_argument("--signals", type=_names, metavar="NAMES",
                     help="recorded signals to fit (default: those a logger measures that the file has: current, "
                          "toe_a, toe_b, actuator_force; never a contact force or penetration of a simulate --out "
                          "file)")
    cal.add_argument("--noise", type=_noise, metavar="S=STD,...",
                     help="noise standard deviations in SI units, e.g. current=0.1,toe_a=1e-4 (default: each channel's "
                          "own, from its differences and resolution; never from the fit's residuals)")
    cal.add_argument("--out", metavar="FITTED.toml", type=output_file_arg("--out", ("toml",)),
                     help="write the fitted parameters (a file --params accepts)")
    cal.add_argument("--plot", metavar="F.png", type=plot_file_arg("--plot"),
                     help="write measured vs fitted with residuals (F.png), the correlation heat map "
                          "(F_correlation.png) and, with --profile, the profiles (F_profile.png)")
    cal.add_argument("--profile", action="store_true",
                     help="profile likelihood of the two most correlated parameters")
    cal.add_argument("--max-iterations", type=positive_int, default=40,
                     help="iterations of the search before it counts as not converged (default 40)")
    _replay_options(cal, "parameter file: the starting values (default the built-in values)")
    cal.add_argument("--supply-tolerance", type=_positive, metavar="V",
                     help="how far the replayed supply may be from the measured one, V (default: 3 times the "
                          "voltage's noise and at least 0.1 %% of its peak)")
    cal.add_argument("--direction", choices=("normal", "reverse"),
                     help="the throws' direction (default: found in each recording, from where its toes start)")
    cal.add_argument("--workers", type=positive_int, default=1, help="processes: recordings in parallel (default 1)")
    cal.add_argument("--json", action="store_true", help="print the result as one JSON object")
    cal.set_defaults(func=cmd_calibrate)

    dia = subparsers.add_parser(
        "diagnose", help="rank the fault classes of the library as the explanation of a recorded throw",
        description="Fit each fault class's parameters (friction, obstruction gap, bar stiffness, lock, blade "
                    "stiffness, supply level; lost bars and failed drives as structures) to one recording, each "
                    "with the sensor offsets and the motor constants within --tolerance of the file, under the "
                    "recording's own noise; rank the classes by BIC (or AIC) with their probabilities, and report "
                    "the most likely that explains the recording within its noise, 'ambiguous' when others are "
                    "within --margin, or 'none' when no class explains it (a fault outside the library).")
    dia.add_argument("data", metavar="DATA", help="the recording (.csv or .parquet)")
    dia.add_argument("--criterion", choices=("bic", "aic"), default="bic", help="ranking criterion (default bic)")
    dia.add_argument("--margin", type=_positive, default=6.0,
                     help="criterion difference below which two classes count as not separated (default 6)")
    dia.add_argument("--drives", type=int, choices=(1, 2), default=1,
                     help="drives of the machine: 1 at blade A's toe (default), 2 at both toes")
    dia.add_argument("--rated-voltage", type=_positive, default=120.0, help="the supply's rating, V (default 120)")
    dia.add_argument("--tolerance", type=_positive, default=0.05,
                     help="how far a healthy machine's R_m, K_e, K_t may be off the file, relative, one standard "
                          "deviation (default 0.05)")
    dia.add_argument("--regulation", type=_positive, default=0.03,
                     help="standard deviation of a healthy supply about its rating, a fraction (default 0.03)")
    _replay_options(dia, "the healthy machine's parameters (default the built-in values)")
    dia.add_argument("--workers", type=positive_int, default=1, help="processes for the fault classes (default 1)")
    dia.add_argument("--json", action="store_true", help='print {"most_likely", "ambiguous", "ranking", ...} as JSON')
    dia.set_defaults(func=cmd_diagnose)
