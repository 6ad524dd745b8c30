"""``switch-casadi linearise``: operating point, linear model, poles with meaning, reduction, checks."""

from __future__ import annotations

import sys

import numpy as np

from ..cli import output_file_arg, plot_file_arg, positive_int, print_json, progress_bar, write_outputs

FAST = 1e4   # rad/s: poles faster than this are listed only by count (static in any control band)
CHECK_TOL = 1e-9   # the tolerance of the linear-vs-nonlinear step check (validate.py)
MAX_ELEMENTS = 30  # the finest mesh whose balanced reduction (scipy's sorted Schur form) succeeds, measured: 60 fails


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "linearise", aliases=["linearize"],
        help="linearise (or linearize) about an operating point: poles, DC gains, reduced model, checks",
        description="Linearise the switch (CasADi AD) about an operating point and print its poles with their "
                    "physical meaning, DC gains of voltage -> toe position and current, the blade's natural "
                    "frequencies against Euler-Bernoulli, a reduced model's Bode error up to 50 Hz, and the "
                    "linear vs nonlinear response to a small voltage step.")
    p.add_argument("--operating-point", choices=("moving", "held", "closed"), default="moving",
                   help="moving: a throw passing --toe at --speed (default); held: blades at rest at --toe, the "
                        "motor stalled by a constant voltage; closed: toe A on its stock rail with --contact-force")
    p.add_argument("--toe", type=float, default=0.05, help="toe A position for moving/held, m (default 0.05)")
    p.add_argument("--speed", type=float, default=0.035, help="toe speed of the moving point, m/s (default 0.035)")
    p.add_argument("--contact-force", type=float, default=1000.0,
                   help="stock-rail preload of the closed point, N (default 1000)")
    p.add_argument("--friction", choices=("sliding", "viscous", "smoothed"), default=None,
                   help="friction in the linear model: sliding (no slope; default when moving), viscous "
                        "(describing-function equivalent; default when held/closed), smoothed (the model's own)")
    p.add_argument("--friction-amplitude", type=float, default=0.01,
                   help="velocity amplitude of the viscous describing function, m/s (default 0.01)")
    p.add_argument("--form", choices=("ode", "dae"), default="dae",
                   help="linearise the ODE form or the DAE form with the accelerations eliminated (default dae; "
                        "both give the same model)")
    p.add_argument("--reduce", type=positive_int, default=12, metavar="N",
                   help="order of the reduced model (default 12)")
    p.add_argument("--method", choices=("balanced", "modal"), default="balanced",
                   help="reduction: balanced truncation (slycot) or modal truncation (default balanced)")
    p.add_argument("--step", type=float, default=1.0,
                   help="voltage step of the linear vs nonlinear check, V (default 1)")
    p.add_argument("--elements", type=positive_int, default=20,
                   help="elements per blade, 2 to 30 (default 20): finer meshes fail the balanced reduction")
    p.add_argument("--params", metavar="FILE.toml", help="parameter file (default: the built-in defaults)")
    p.add_argument("--bode", metavar="FILE.png", type=plot_file_arg("--bode"),
                   help="write the Bode plot of the full and reduced models (png, pdf, svg, ...)")
    p.add_argument("--save", metavar="FILE.npz", type=output_file_arg("--save", ("npz", "mat")),
                   help="write the full linear model: A, B, C, D, the names and units of its states, inputs and "
                        "outputs, and the operating point (.npz, or .mat for MATLAB; read back with "
                        "switch_casadi.analysis.load_linear_model)")
    p.add_argument("--save-reduced", metavar="FILE.npz", type=output_file_arg("--save-reduced", ("npz", "mat")),
                   help="write the reduced model the same way")
    p.add_argument("--json", action="store_true", help="print the results as one JSON object")
    p.set_defaults(func=cmd_linearise)


def analyse(args, progress=None) -> dict:
    """Everything the command reports, as a JSON-ready dict (the tests call this too)."""
    return _analyse(args, progress)[0]


STEPS = ("building the model", "finding the operating point", "linearising", "reducing",
         "checking against the nonlinear model", "naming the poles")


def _analyse(args, progress=None):
    """(report, model, operating point, full linear model, reduced model); progress(step) before each step."""
    from ..model import SwitchModel
    from ..parameters import SwitchParameters
    from . import (
        analytic_blade_modes,
        blade_modes,
        frequency_error,
        linearise,
        pole_meanings,
        reduce_model,
        step_validation,
        visible_states,
    )
    from .reduce import controllability_observability
    steps = iter(STEPS)

    def step():
        if progress:
            progress(next(steps))
    step()
    params = SwitchParameters.load(args.params) if args.params else SwitchParameters()
    model = SwitchModel(params, n_elements=args.elements)
    step()
    op = _operating_point(model, args)
    step()
    full = linearise(model, op, ("act0.voltage",), ("toe_a", "current"), form=args.form, friction=args.friction,
                     friction_amplitude=args.friction_amplitude)
    step()
    red = reduce_model(full, args.reduce, args.method)
    err = frequency_error(full, red)
    step()
    check = step_validation(model, op, step=args.step, friction=args.friction)
    step()
    poles = pole_meanings(model, full, params, op)
    sensors = {"toe_a+current": visible_states(full), "current": visible_states(full[1, 0]),
               "toe_a": visible_states(full[0, 0])}
    report = {
        "operating_point": op.description, "friction": args.friction or op.friction, "form": args.form,
        "n_states": full.nstates,
        "poles": [[r["re"], r["im"]] for r in poles],
        "pole_table": poles,
        "dc_gains": {"toe_a_per_V": float(np.real(full[0, 0].dcgain())),
                     "current_per_V": float(np.real(full[1, 0].dcgain()))},
        "zeros": {name: [[float(z.real), float(z.imag)] for z in sorted(full[k, 0].zeros(), key=abs) if abs(z) < FAST]
                  for k, name in enumerate(("toe_a", "current"))},
        "visible_states_by_sensors": sensors,
        "controllability_observability_by_sensors": {
            name: controllability_observability(sub)
            for name, sub in (("toe_a+current", full), ("current", full[1, 0]), ("toe_a", full[0, 0]))},
        "blade_modes_hz": blade_modes(params, 20, tapered=False, n_modes=3).tolist(),
        "tapered_blade_modes_hz": blade_modes(params, 20, tapered=True, n_modes=4).tolist(),
        "analytic_blade_modes_hz": analytic_blade_modes(params).tolist(),
        "reduced_order": red.nstates, "reduced_method": args.method,
        "reduced_max_error_db": err["max_error_db"], "reduced_max_error_deg": err["max_error_deg"],
        "reduced_error_band_hz": [err["f_min_hz"], err["f_max_hz"]], "reduced_error_pairs": err["pairs"],
        "linear_vs_nonlinear_error": check["max_error"], "linear_vs_nonlinear_errors": check["errors"],
        "step_V": args.step,
    }
    return report, model, op, full, red


def cmd_linearise(args) -> int:
    from ..errors import ParameterError
    from ..model import check_mesh_for_tolerances
    check_mesh_for_tolerances(args.elements, CHECK_TOL, CHECK_TOL)
    if args.elements > MAX_ELEMENTS:
        raise ParameterError(f"--elements = {args.elements}: linearise takes at most {MAX_ELEMENTS} elements per "
                             "blade (the balanced reduction of finer meshes fails in scipy's sorted Schur form); "
                             "the API's linearise() takes any mesh a throw integrates")
    bar = progress_bar(len(STEPS), "linearise", disable=args.json)
    started = []

    def progress(step):
        if started:
            bar.update(1)   # the step before is done
        started.append(step)
        bar.set_description(step)
    report, model, op, full, red = _analyse(args, progress)
    bar.update(1)
    bar.close()
    if args.json:
        print_json(report)
    else:
        _print_report(report, sys.stdout)
    from .export import save_linear_model
    writers = [(_save_bode, full, red, args.bode)] if args.bode else []
    for path, system in ((args.save, full), (args.save_reduced, red)):
        if path:
            writers.append((lambda path, system: save_linear_model(path, system, model=model, op=op), path, system))
    return write_outputs(*writers)


def _save_bode(full, red, path) -> None:
    import matplotlib.pyplot as plt

    from .plots import bode_figure
    plt.close(bode_figure(full, red, path))


def _operating_point(model, args):
    from . import operating_point_closed, operating_point_held, operating_point_moving
    if args.operating_point == "moving":
        return operating_point_moving(model, speed=args.speed, toe=args.toe)
    if args.operating_point == "held":
        return operating_point_held(model, toe=args.toe)
    return operating_point_closed(model, contact_force=args.contact_force)


def _is_pair(pole: dict) -> bool:
    """A genuine complex pair (not numerical noise on a real cluster)."""
    return abs(pole["im"]) > 1e-6 * pole["hz"]


def _print_report(r: dict, out) -> None:
    w = out.write
    w(f"Operating point: {r['operating_point']}\n")
    w(f"Linear model: {r['n_states']} states ({r['form']} form, friction {r['friction']})\n")
    w(f"Poles slower than {FAST:g} rad/s, and the drive's at any speed (the other blade poles are the "
      "Rayleigh-damped high FE modes); equal poles counted once:\n")
    w(f"  {'re, 1/s':>13s} {'im, rad/s':>11s} {'|s|/2pi Hz':>11s} {'count':>5s}  meaning\n")
    shown: dict[tuple, list] = {}
    for p in r["pole_table"]:
        if p["hz"] * 2 * np.pi < FAST or not p["meaning"].startswith("blade"):
            im = abs(p["im"]) if abs(p["im"]) > 1e-6 * p["hz"] else 0.0
            key = (float(f"{p['re']:.4g}"), float(f"{im:.4g}"))
            shown.setdefault(key, [p, 0])[1] += 1
    for p, count in shown.values():
        single = count == 1 or (count == 2 and p["im"] != 0 and _is_pair(p))
        meaning = p["meaning"] if single else "slow poles of the stiff blade modes, s = -1/a1 (creep)"
        w(f"  {p['re']:13.6g} {p['im']:11.4g} {p['hz']:11.4g} {count:5d}  {meaning}\n")
    g = r["dc_gains"]
    w(f"DC gains: toe {g['toe_a_per_V']:.4g} m/V, current {g['current_per_V']:.4g} A/V\n")
    for name, zeros in r["zeros"].items():
        distinct = sorted({(float(f"{re:.4g}"), float(f"{abs(im) if abs(im) > 1e-6 * abs(re) else 0:.4g}"))
                           for re, im in zeros}, key=lambda z: abs(complex(*z)))
        w(f"Zeros of voltage -> {name} slower than {FAST:g} rad/s ({len(zeros)}; distinct: "
          + ", ".join(f"{re:g}" + (f"±{im:g}j" if im else "") for re, im in distinct[:8])
          + (", ..." if len(distinct) > 8 else "") + ")\n")
    w(f"States controllable from the voltage and observable (modal residue > 1e-6 of |G| in 0.01-50 Hz) by "
      "sensor set: "
      f"{r['visible_states_by_sensors']}\n")
    w("Blade natural frequencies, Hz (20 elements): uniform "
      + ", ".join(f"{f:.4g}" for f in r["blade_modes_hz"]) + "; Euler-Bernoulli "
      + ", ".join(f"{f:.4g}" for f in r["analytic_blade_modes_hz"]) + "; tapered "
      + ", ".join(f"{f:.4g}" for f in r["tapered_blade_modes_hz"]) + "\n")
    w(f"Reduced model ({r['reduced_method']}, {r['reduced_order']} states): max error "
      f"{r['reduced_max_error_db']:.3g} dB, {r['reduced_max_error_deg']:.3g} deg over "
      f"{r['reduced_error_band_hz'][0]:g}-{r['reduced_error_band_hz'][1]:g} Hz\n")
    w(f"Linear vs nonlinear, {r['step_V']:g} V step, 0.5 s: relative error "
      + ", ".join(f"{k} {v:.3g}" for k, v in r["linear_vs_nonlinear_errors"].items()) + "\n")
