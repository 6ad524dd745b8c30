"""``switch-casadi control``: open loop vs PID vs optimal profile vs MPC in every scenario."""

from __future__ import annotations

import numpy as np

from switch_casadi.cli import output_dir_arg, positive_int, print_json, write_outputs
from switch_casadi.errors import ParameterError

CONTROLLERS = ("open-loop", "pid", "optimal", "mpc")
SUCCESS = ("success: the switch closed and was cut off at the end of stroke with the peak current within the "
           "harness's current limit (45 A by default); in the obstruction scenario: the toe reached the obstruction, "
           "did not close, and the stall watchdog stopped the motor, within the limit; drive I: the peak current "
           "before cut-off (the controllers keep 20 A), peak I includes the dynamic braking after it")
OPTIONAL = ("optimal-full",)   # not run by default: designs on the full model (about a minute at 20 elements)
ROW_KEYS = ("controller", "scenario", "direction", "success", "closed_at_s", "peak_current_A", "peak_drive_current_A",
            "energy_J", "landing_speed_m_s", "peak_contact_force_N", "not_run")
DIRECTIONS = {"normal": ("normal",), "reverse": ("reverse",), "both": ("normal", "reverse")}


def make_controller(name: str):
    """A fresh controller by its command-line name."""
    from .mpc import NonlinearMPC
    from .openloop import OpenLoop
    from .optimal import ProfilePlayer
    from .optimal_full import FullProfilePlayer
    from .pid import CascadePID
    makers = {"open-loop": OpenLoop, "pid": CascadePID, "optimal": ProfilePlayer, "mpc": NonlinearMPC,
              "optimal-full": FullProfilePlayer}
    if name not in makers:
        raise ParameterError(f"controller {name!r} is unknown; allowed: {', '.join(CONTROLLERS + OPTIONAL)}")
    return makers[name]()


def compare(controllers=CONTROLLERS, scenarios=None, n_elements: int = 20, progress=None,
            directions=("normal",)) -> dict:
    """Every controller through the harness in every scenario and direction: {"rows", "results", MPC
    solve times}. A throw in each direction starts from the end position the other leaves."""
    from switch_casadi.integrate import Integrator
    from switch_casadi.model import SwitchModel

    from . import scenarios as scenario_mod
    from .base import PlanningError
    from .harness import run_closed_loop
    chosen = scenario_mod.get(scenarios)
    model = SwitchModel(n_elements=n_elements)
    integ = Integrator(model)
    made = [make_controller(name) for name in controllers]
    rows, results, solve = [], [], []
    for controller in made:
        for direction in directions:
            for scenario in chosen:
                try:
                    res = run_closed_loop(model, controller, scenario, integrator=integ, direction=direction)
                except PlanningError as exc:
                    rows.append(not_run_row(controller.name, scenario.name, direction, str(exc)))
                else:
                    results.append(res)
                    rows.append({**{k: res.row()[k] for k in ROW_KEYS if k != "not_run"}, "not_run": None})
                    if controller.name == "MPC":
                        solve.extend(res.solve_times_s)
                if progress:
                    progress()
    ms = np.asarray(solve) * 1e3
    return {"rows": rows, "results": results,
            "mpc_solve_ms_median": float(np.median(ms)) if len(ms) else None,
            "mpc_solve_ms_max": float(np.max(ms)) if len(ms) else None}


def not_run_row(controller: str, scenario: str, direction: str, reason: str) -> dict:
    """The row of a throw the controller could not plan: not succeeded, no figures, the reason."""
    return {**dict.fromkeys(ROW_KEYS), "controller": controller, "scenario": scenario, "direction": direction,
            "success": False, "not_run": reason}


def format_table(out: dict) -> str:
    head = (f"{'controller':10s} {'scenario':14s} {'direction':9s} {'success':7s} {'closed at s':>11s} "
            f"{'peak I A':>9s} {'drive I A':>9s} {'energy J':>9s} {'landing mm/s':>12s} {'contact N':>10s}")
    lines = [head, "-" * len(head)]
    for r in out["rows"]:
        def f(v, fmt):
            return format("-", ">" + fmt.split(".")[0]) if v is None else format(v, fmt)
        ok = "yes" if r["success"] else "NO"
        landing = r["landing_speed_m_s"]
        lines.append(f"{r['controller']:10s} {r['scenario']:14s} {r['direction']:9s} {ok:7s} "
                     f"{f(r['closed_at_s'], '11.3f')} {f(r['peak_current_A'], '9.1f')} "
                     f"{f(r['peak_drive_current_A'], '9.1f')} {f(r['energy_J'], '9.0f')} "
                     f"{f(None if landing is None else landing * 1e3, '12.1f')} {f(r['peak_contact_force_N'], '10.0f')}"
                     + ("  (not run)" if r.get("not_run") else ""))
    failed = sum(not r["success"] for r in out["rows"])
    lines.append(f"{len(out['rows']) - failed} of {len(out['rows'])} throws succeeded ({SUCCESS})")
    lines += [f"not run: {r['controller']} in {r['scenario']} ({r['direction']}): {r['not_run']}"
              for r in out["rows"] if r.get("not_run")]
    if out["mpc_solve_ms_median"] is not None:
        lines.append(f"MPC solve time per step: median {out['mpc_solve_ms_median']:.2f} ms, "
                     f"max {out['mpc_solve_ms_max']:.2f} ms")
    return "\n".join(lines)


def scenario_figure(results, name: str):
    """The closing toe's travel with the stock rail (and obstruction), the controller's voltage (as the
    motor gets it: 0 V before switch-on and after the cut-off) and the motor current of every
    controller in one scenario and direction (voltage and current in the throw direction)."""
    import matplotlib.pyplot as plt

    from switch_casadi.model import as_direction
    fig, (ax_toe, ax_v, ax_i) = plt.subplots(3, 1, sharex=True, figsize=(7.5, 7.5),
                                             gridspec_kw={"height_ratios": (3, 2, 2)})
    params, d = None, as_direction(results[0].direction if results else "normal")
    for k, r in enumerate(results):
        colour = f"C{k % 10}"
        params = r.sim.metadata.get("parameters", {})
        ax_toe.plot(r.sim.t, (params["stroke"] - r.sim[d.gap]) * 1e3, color=colour, label=r.controller)
        ax_v.plot(r.sim.t, d.sign * r.sim["supply_voltage"], color=colour, lw=1)   # the command while on
        ax_i.plot(r.sim.t, d.sign * r.sim["current"], color=colour, lw=1)
    if params:
        ax_toe.axhline(1e3 * params["stroke"], color="0.3", ls=":", lw=1, label="stock rail")
        if params.get(d.obstruction, 0) > 0:
            ax_toe.axhline(1e3 * (params["stroke"] - params[d.obstruction]), color="C3", ls="--", lw=1,
                           label="obstruction")
    limit = results[0].current_limit_A if results else None
    if limit:
        ax_i.axhline(limit, color="0.3", ls=":", lw=1, label=f"current limit {limit:g} A")
        ax_i.legend(fontsize=8, loc="upper right")
    ax_toe.set_ylabel(f"toe {d.closing} travel [mm]")
    ax_v.set_ylabel("controller voltage [V]")
    ax_i.set_ylabel("motor current [A]")
    ax_i.set_xlabel("time [s]")
    ax_toe.set_title(f"{d.name} throw control: {name} ({results[0].scenario.description})" if results else name,
                     fontsize=10)
    ax_toe.legend(fontsize=8, loc="lower right")
    for ax in (ax_toe, ax_v, ax_i):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot(out: dict, directory) -> list:
    """One figure per scenario and direction (control_<scenario>.png, control_<scenario>_reverse.png in
    directory, created with its parents)."""
    import matplotlib.pyplot as plt

    from switch_casadi.io import output_dir
    from switch_casadi.plotting import save_figure
    directory = output_dir(directory, what="--plot folder")
    paths = []
    for name, direction in dict.fromkeys((r.scenario.name, r.direction) for r in out["results"]):
        fig = scenario_figure([r for r in out["results"] if (r.scenario.name, r.direction) == (name, direction)],
                              name)
        path = directory / f"control_{name}{'' if direction == 'normal' else '_' + direction}.png"
        save_figure(fig, path)
        plt.close(fig)
        paths.append(path)
    return paths


def cmd_control(args) -> int:
    from switch_casadi.cli import progress_bar

    from . import scenarios as scenario_mod
    directions = DIRECTIONS[args.direction]
    n = len(args.controllers) * len(scenario_mod.get(args.scenarios)) * len(directions)
    bar = progress_bar(n, "closed-loop throws", disable=args.json)
    out = compare(args.controllers, args.scenarios, args.elements, progress=lambda: bar.update(1),
                  directions=directions)
    bar.close()
    passed = all(r["success"] for r in out["rows"])
    if args.json:
        print_json({**{k: v for k, v in out.items() if k != "results"}, "all_succeeded": passed})
    else:
        print(format_table(out))
    code = write_outputs((plot, out, args.plot)) if args.plot else 0
    return code or (1 if args.strict and not passed else 0)


def cmd_export_controller(args) -> int:
    """Write the controller's C (sources, header, driver, Makefile); with --build compile the driver and
    library; the folder's files are replaced at once, when all of them are ready."""
    if args.controller == "monitor":
        from switch_casadi.monitor.export import cmd_export_monitor
        return cmd_export_monitor(args)
    from switch_casadi.cli import _load_params
    from switch_casadi.model import SwitchModel
    from switch_casadi.signals import terminate_cleanly

    from .export import export_controller
    from .harness import ControlContext, HarnessConfig
    config = HarnessConfig(rate_hz=args.rate_hz, v_max=args.v_max, current_limit_A=args.current_limit)
    model = SwitchModel(_load_params(args.params), n_elements=args.elements)
    context = ControlContext(model, config.dt, config.v_max, config.current_limit_A, config.t_start)
    with terminate_cleanly():
        exported = export_controller(make_controller(args.controller), context, args.out,
                                     build_targets=("driver", "library") if args.build else (), force=args.force,
                                     what="--out")
    files = {role: str(path) for role, path in exported.files.items()}
    if args.json:
        print_json({"prefix": exported.prefix, "files": files})
    else:
        print("\n".join(f"{role:15s} {path}" for role, path in files.items()))
    return 0


def register(subparsers) -> None:
    from .scenarios import SCENARIOS
    par = subparsers.add_parser("control", help="compare throw controllers (open loop, PID, optimal, MPC)",
                                description="Run each controller through the closed-loop harness on the full "
                                            "model in each scenario and print success, closure time, peak "
                                            "current, energy, landing speed and peak contact force. Exit status "
                                            "0 when the comparison ran (some throws are expected to fail, e.g. "
                                            "the optimal profile planned for 120 V at 90 V; a controller that "
                                            "cannot plan a throw, e.g. a 3.4 s profile at 90 V, is reported as "
                                            "not run, with the reason, and the other throws run); with --strict, "
                                            f"1 if any throw did not succeed. {SUCCESS[0].upper()}{SUCCESS[1:]}.")
    par.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS + OPTIONAL,
                     help=f"controllers to run (default: all of {', '.join(CONTROLLERS)}; optimal-full: the "
                          "minimum-energy profile designed on the full model itself instead of the reduced one)")
    par.add_argument("--scenarios", nargs="+", default=None, choices=[*SCENARIOS, "all"],
                     help="scenarios (default: all)")
    par.add_argument("--elements", type=positive_int, default=20,
                     help="elements per blade of the plant (default 20)")
    par.add_argument("--direction", choices=tuple(DIRECTIONS), default="normal",
                     help="throw normal (blade A closes), reverse (blade B closes, from the normal end) or both "
                          "(default normal)")
    par.add_argument("--strict", action="store_true", help="exit status 1 if any throw did not succeed")
    par.add_argument("--json", action="store_true",
                     help='print {"rows": [...], "mpc_solve_ms_median", "mpc_solve_ms_max", "all_succeeded"} as JSON '
                          '(a row\'s "not_run": why the controller could not plan that throw, else null)')
    par.add_argument("--plot", metavar="DIR", type=output_dir_arg("--plot"),
                     help="write control_<scenario>.png (toe A with the rail, controller voltage, current) in DIR "
                          "(created with its parents)")
    par.set_defaults(func=cmd_control)

    exp = subparsers.add_parser("export-controller", help="write a controller (mpc, pid) as self-contained C",
                                description="Generate the controller's step (the MPC with its EKF and SQP solver, "
                                            "or the PID) as C99 behind a small API (<prefix>_init, _reset, _step), "
                                            "with a standalone driver and a Makefile; compiles with cc -std=c99 "
                                            "-O2 and links only libm.")
    exp.add_argument("controller", choices=("mpc", "pid", "monitor"),
                     help="the controller to export (monitor: the online monitor's filter bank, docs/monitor.md)")
    exp.add_argument("--out", metavar="DIR", required=True, type=output_dir_arg("--out"),
                     help="folder for the sources (created with its parents if missing); its files are replaced "
                          "at once when the export is complete; a folder holding files no export wrote is refused")
    exp.add_argument("--force", action="store_true",
                     help="write into a folder that holds other files too (the export's files replace theirs one "
                          "by one; the others stay)")
    exp.add_argument("--elements", type=positive_int, default=20,
                     help="elements per blade of the design model (default 20)")
    exp.add_argument("--params", metavar="FILE.toml", help="design parameters (default: the built-in defaults)")
    exp.add_argument("--rate-hz", type=float, default=100.0, help="control rate, Hz (default 100)")
    exp.add_argument("--v-max", type=float, default=120.0, help="supply limit, V (default 120)")
    exp.add_argument("--current-limit", type=float, default=45.0,
                     help="the drive's protective current limit, A (default 45; the controllers keep 20 A)")
    exp.add_argument("--build", action="store_true", help="also compile the driver and the shared library")
    exp.add_argument("--json", action="store_true", help='print {"prefix", "files": {role: path}} as JSON')
    exp.set_defaults(func=cmd_export_controller)
