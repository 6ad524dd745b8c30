"""``switch-casadi monitor REC.csv``: a recorded throw replayed as a stream through the online monitor.

Writes the timeline (estimates, bands, probabilities, alarm per sample) as CSV, prints the
alarm and the per-sample timing; bad input ends with one line and exit status 2.
"""

from __future__ import annotations

import io

import numpy as np

from ..cli import output_file_arg, plot_file_arg, positive_int, print_json
from ..parameters import describe

COLUMNS = (("toe_a", "toe_a_est [m]"), ("toe_a_sd", "toe_a_sd [m]"), ("toe_b", "toe_b_est [m]"),
           ("toe_b_sd", "toe_b_sd [m]"), ("load", "load_est [N]"))
FLAGS = ("alarm", "outlier")     # 0/1 columns
OFF_FILE_SPREADS = 3.0           # a tracked constant this many healthy spreads from its file is reported off it


def direction_of(recording, requested: str) -> str:
    """The throw direction: as requested, or ("auto") the sign of the largest recorded supply voltage."""
    if requested != "auto":
        return requested
    V = recording["supply_voltage"]
    k = int(np.nanargmax(np.abs(V))) if np.any(np.isfinite(V)) else 0
    return "reverse" if np.isfinite(V[k]) and V[k] < 0 else "normal"


def _unit(name: str) -> str:
    return next(row["unit"] for row in describe() if row["name"] == name)


def timeline_csv(result: dict, classes: list[str]) -> str:
    """The timeline as CSV text: t, the toes and their deviations, the load, the tracked constants
    and their deviations, alarm, outlier (the sample was set aside: no hypothesis explains it), p_<class>."""
    from .filter import PARAMETERS  # here, not at import: --help lists the commands without CasADi
    cols = [("t [s]", result["t"])] + [(header, result[name]) for name, header in COLUMNS]
    cols += [(f"{n}{suffix} [{_unit(n)}]", result[f"{n}{key}"]) for n in PARAMETERS
             for suffix, key in (("_est", ""), ("_sd", "_sd"))]
    cols += [("alarm", result["alarm"].astype(int)), ("outlier", result["outlier"].astype(int))]
    cols += [(f"p_{c}", result[f"p_{c}"]) for c in classes]
    buf = io.StringIO()
    buf.write(",".join(h for h, _ in cols) + "\n")
    for k in range(len(result["t"])):
        buf.write(",".join(str(int(v[k])) if h in FLAGS else f"{v[k]:.9g}" for h, v in cols) + "\n")
    return buf.getvalue()


def summary(result: dict, baseline) -> dict:
    """The JSON summary; ``constants``: each tracked constant at the last sample (its estimate, standard
    deviation and ratio to the machine's file ``baseline``), which says what an unexplained throw moved;
    ``off_file``: the ratios of those beyond OFF_FILE_SPREADS times a healthy machine's spread (TRACKED)."""
    from .filter import PARAMETERS, TRACKED
    per = np.asarray(result["per_sample_s"]) * 1e6
    constants = {n: {"estimate": float(result[n][-1]), "sd": float(result[f"{n}_sd"][-1]),
                     "ratio_to_file": float(result[n][-1] / getattr(baseline, n))} for n in PARAMETERS}
    spread = dict(TRACKED)
    off = {n: round(c["ratio_to_file"], 4) for n, c in constants.items()
           if abs(np.log(c["ratio_to_file"])) > OFF_FILE_SPREADS * spread[n]}
    return {"alarm_at_s": result["alarm_at_s"], "alarm_fault": result["alarm_fault"],
            "ambiguous_with_healthy": result["ambiguous"],
            "per_sample_us_median": float(np.median(per)), "per_sample_us_max": float(np.max(per)),
            "samples": len(per), "outliers": int(np.sum(result["outlier"] > 0.5)), "constants": constants,
            "off_file": off}


def cmd_monitor(args) -> int:
    from ..calibration.cli import _load_params
    from ..cli import write_outputs
    from ..io import write_text_atomic
    from ..model import SwitchModel
    from ..recording import read_recording
    from .online import Monitor
    from .plots import plot_timeline
    recording = read_recording(args.recording, required=("supply_voltage", "current"))
    model = SwitchModel(_load_params(args.params), n_elements=args.elements)
    direction = direction_of(recording, args.direction)
    monitor = Monitor(model, direction, compiled=not args.no_compile)
    result = monitor.replay(recording)
    write_text_atomic(args.out, timeline_csv(result, monitor.classes), make_parents=False)
    code = write_outputs((plot_timeline, recording, result, monitor.classes, args.plot)) if args.plot else 0
    info = {**summary(result, model.params), "direction": direction, "out": args.out}
    if args.json:
        print_json(info)
    else:
        at = info["alarm_at_s"]
        alarm = "no alarm" if at is None else f"alarm at {at:.3f} s: {info['alarm_fault']}"
        if info["ambiguous_with_healthy"]:
            alarm += f" (not told from healthy by these signals: {', '.join(info['ambiguous_with_healthy'])})"
        if info["outliers"]:
            alarm += f"; {info['outliers']} sample(s) set aside as outliers"
        if info["off_file"]:
            alarm += "; off the machine's file: " + ", ".join(f"{n} x{r:.3g}" for n, r in info["off_file"].items())
        print(f"{alarm}; {info['samples']} samples, per sample {info['per_sample_us_median']:.0f} us median, "
              f"{info['per_sample_us_max']:.0f} us max; timeline in {args.out}")
    return code


def register(subparsers) -> None:
    par = subparsers.add_parser("monitor", help="replay a recorded throw through the online monitor",
                                description="Stream a recording (supply voltage and current, and any of toe_a, "
                                            "toe_b, motor_speed, actuator_force) through the online monitor, one "
                                            "sample at a time: both toes with standard deviations, the load, a "
                                            "probability per fault class and the alarm, per sample.")
    par.add_argument("recording", metavar="REC.csv", help="the recording (CSV or Parquet, columns 'name [unit]')")
    par.add_argument("--out", metavar="timeline.csv", type=output_file_arg("--out"), required=True,
                     help="the timeline to write (the folder must exist)")
    par.add_argument("--plot", metavar="F.png", type=plot_file_arg("--plot"),
                     help="a figure of the estimates, their 2-sigma bands, the probabilities and the alarm")
    par.add_argument("--params", metavar="FILE.toml", help="the machine's baseline parameters (default built-in)")
    par.add_argument("--elements", type=positive_int, default=20, help="elements per blade of the model (default 20)")
    par.add_argument("--direction", choices=("auto", "normal", "reverse"), default="auto",
                     help="the throw's direction (default auto: the sign of the recorded supply)")
    par.add_argument("--no-compile", action="store_true", help="run CasADi's virtual machine instead of compiled C")
    par.add_argument("--json", action="store_true",
                     help='print {"alarm_at_s", "alarm_fault", "ambiguous_with_healthy", "outliers", '
                          '"per_sample_us_median", "constants": the tracked constants at the end, "off_file", ...}')
    par.set_defaults(func=cmd_monitor)
