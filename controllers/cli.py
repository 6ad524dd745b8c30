"""``switch-casadi control``: open loop vs PID vs optimal profile vs MPC in every scenario."""

from __future__ import annotations

import sys

import numpy as np

from switch_casadi.cli import output_dir_arg, positive_int, print_json, write_outputs
from switch_casadi.errors import ParameterError

CONTROLLERS = ("open-loop", "pid", "optimal", "mpc")
SUCCESS = ("success: the switch closed and was cut off at the end of stroke with the peak current within the "
           "harness's current limit (45 A by default); in the obstruction scenario: stopped without reporting "
           "closure, within the limit")
OPTIONAL = ("optimal-full",)   # not run by default: designs on the full model (about a minute at 20 elements)
ROW_KEYS = ("controller", "scenario", "success", "closed_at_s", "peak_current_A", "energy_J",
            "landing_speed_m_s", "peak_contact_force_N")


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


def compare(controllers=CONTROLLERS, scenarios=None, n_elements: int = 20, progress=None) -> dict:
    """Every controller through the harness in every scenario: {"rows", "results", MPC solve times}."""
    from switch_casadi.integrate import Integrator
    from switch_casadi.model import SwitchModel

    from . import scenarios as scenario_mod
    from .harness import run_closed_loop
    chosen = scenario_mod.get(scenarios)
    model = SwitchModel(n_elements=n_elements)
    integ = Integrator(model)
    made = [make_controller(name) for name in controllers]
    results, solve = [], []
    for controller in made:
        for scenario in chosen:
            res = run_closed_loop(model, controller, scenario, integrator=integ)
            results.append(res)
            if controller.name == "MPC":
                solve.extend(res.solve_times_s)
            if progress:
                progress()
    ms = np.asarray(solve) * 1e3
    return {"rows": [{k: r.row()[k] for k in ROW_KEYS} for r in results], "results": results,
            "mpc_solve_ms_median": float(np.median(ms)) if len(ms) else None,
            "mpc_solve_ms_max": float(np.max(ms)) if len(ms) else None}


def format_table(out: dict) -> str:
    head = (f"{'controller':10s} {'scenario':14s} {'success':7s} {'closed at s':>11s} {'peak I A':>9s} "
            f"{'energy J':>9s} {'landing mm/s':>12s} {'contact N':>10s}")
    lines = [head, "-" * len(head)]
    for r in out["rows"]:
        def f(v, fmt):
            return format("-", ">" + fmt.split(".")[0]) if v is None else format(v, fmt)
        lines.append(f"{r['controller']:10s} {r['scenario']:14s} {'yes' if r['success'] else 'NO':7s} "
                     f"{f(r['closed_at_s'], '11.3f')} {r['peak_current_A']:9.1f} {r['energy_J']:9.0f} "
                     f"{f(None if r['landing_speed_m_s'] is None else r['landing_speed_m_s'] * 1e3, '12.1f')} "
                     f"{r['peak_contact_force_N']:10.0f}")
    failed = sum(not r["success"] for r in out["rows"])
    lines.append(f"{len(out['rows']) - failed} of {len(out['rows'])} throws succeeded ({SUCCESS})")
    if out["mpc_solve_ms_median"] is not None:
        lines.append(f"MPC solve time per step: median {out['mpc_solve_ms_median']:.2f} ms, "
                     f"max {out['mpc_solve_ms_max']:.2f} ms")
    return "\n".join(lines)


def scenario_figure(results, name: str):
    """Toe A with the stock rail (and obstruction), the controller's voltage (as the motor gets it: 0 V
    before switch-on and after the cut-off) and the motor current of every controller in one scenario."""
    import matplotlib.pyplot as plt
    fig, (ax_toe, ax_v, ax_i) = plt.subplots(3, 1, sharex=True, figsize=(7.5, 7.5),
                                             gridspec_kw={"height_ratios": (3, 2, 2)})
    params = None
    for k, r in enumerate(results):
        colour = f"C{k % 10}"
        ax_toe.plot(r.sim.t, r.sim["toe_a"] * 1e3, color=colour, label=r.controller)
        ax_v.plot(r.sim.t, r.sim["supply_voltage"], color=colour, lw=1)   # the command while the motor is on
        ax_i.plot(r.sim.t, r.sim["current"], color=colour, lw=1)
        params = r.sim.metadata.get("parameters", {})
    if params:
        ax_toe.axhline(1e3 * params["stroke"], color="0.3", ls=":", lw=1, label="stock rail")
        if params.get("obstruction_gap", 0) > 0:
            ax_toe.axhline(1e3 * (params["stroke"] - params["obstruction_gap"]), color="C3", ls="--", lw=1,
                           label="obstruction")
    limit = results[0].current_limit_A if results else None
    if limit:
        ax_i.axhline(limit, color="0.3", ls=":", lw=1, label=f"current limit {limit:g} A")
        ax_i.legend(fontsize=8, loc="upper right")
    ax_toe.set_ylabel("toe A [mm]")
    ax_v.set_ylabel("controller voltage [V]")
    ax_i.set_ylabel("motor current [A]")
    ax_i.set_xlabel("time [s]")
    ax_toe.set_title(f"throw control: {name} ({results[0].scenario.description})" if results else name,
                     fontsize=10)
    ax_toe.legend(fontsize=8, loc="lower right")
    for ax in (ax_toe, ax_v, ax_i):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot(out: dict, directory) -> list:
    """One figure per scenario (control_<scenario>.png in directory, created with its parents)."""
    import matplotlib.pyplot as plt

    from switch_casadi.io import output_dir
    from switch_casadi.plotting import save_figure
    directory = output_dir(directory, what="--plot folder")
    paths = []
    for name in dict.fromkeys(r.scenario.name for r in out["results"]):
        fig = scenario_figure([r for r in out["results"] if r.scenario.name == name], name)
        path = directory / f"control_{name}.png"
        save_figure(fig, path)
        plt.close(fig)
        paths.append(path)
    return paths


def cmd_control(args) -> int:
    from tqdm import tqdm

    from . import scenarios as scenario_mod
    n = len(args.controllers) * len(scenario_mod.get(args.scenarios))
    bar = tqdm(total=n, desc="closed-loop throws", disable=args.json, file=sys.stderr, leave=False)
    out = compare(args.controllers, args.scenarios, args.elements, progress=lambda: bar.update(1))
    bar.close()
    passed = all(r["success"] for r in out["rows"])
    if args.json:
        print_json({**{k: v for k, v in out.items() if k != "results"}, "all_succeeded": passed})
    else:
        print(format_table(out))
    code = write_outputs((plot, out, args.plot)) if args.plot else 0
    return code or (1 if args.strict and not passed else 0)


def register(subparsers) -> None:
    from .scenarios import SCENARIOS
    par = subparsers.add_parser("control", help="compare throw controllers (open loop, PID, optimal, MPC)",
                                description="Run each controller through the closed-loop harness on the full "
                                            "model in each scenario and print success, closure time, peak "
                                            "current, energy, landing speed and peak contact force. Exit status "
                                            "0 when the comparison ran (some throws are expected to fail, e.g. "
                                            "the optimal profile planned for 120 V at 90 V); with --strict, 1 if "
                                            f"any throw did not succeed. {SUCCESS[0].upper()}{SUCCESS[1:]}.")
    par.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS + OPTIONAL,
                     help=f"controllers to run (default: all of {', '.join(CONTROLLERS)}; optimal-full: the "
                          "minimum-energy profile designed on the full model itself instead of the reduced one)")
    par.add_argument("--scenarios", nargs="+", default=None, choices=[*SCENARIOS, "all"],
                     help="scenarios (default: all)")
    par.add_argument("--elements", type=positive_int, default=20,
                     help="elements per blade of the plant (default 20)")
    par.add_argument("--strict", action="store_true", help="exit status 1 if any throw did not succeed")
    par.add_argument("--json", action="store_true",
                     help='print {"rows": [...], "mpc_solve_ms_median", "mpc_solve_ms_max", "all_succeeded"} as JSON')
    par.add_argument("--plot", metavar="DIR", type=output_dir_arg("--plot"),
                     help="write control_<scenario>.png (toe A with the rail, controller voltage, current) in DIR "
                          "(created with its parents)")
    par.set_defaults(func=cmd_control)
