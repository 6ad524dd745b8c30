"""Reproduce the paper's results (Fig 6a, Fig 6b, Table 2, Fig 7) and compare them with references.

Each check is a row: name, value, reference, error, limit, passed. Deflection errors are the
largest difference over the nodes as a percentage of the largest analytic deflection (a
pointwise ratio is meaningless near the clamped heel, where both are zero).
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .model import SwitchModel
from .parameters import SwitchParameters
from .simulate import simulate
from .static import blade_dynamic_steady_state, macaulay_deflection, node_positions, pair_toe_force

# Table 2: toe displacement (mm), experimental, Simpack and the paper's model force (N)
TABLE2 = ((57.5, 460, 468, 473.5), (56.5, 454, 460, 465.5), (54, 436, 440, 443.5), (49.8, 402, 406, 408.5),
          (44, 358, 358, 360.3), (37, 298, 302, 302.3), (28.8, 232, 234, 235), (19.7, 158, 160, 159.8),
          (10, 82, 82, 80.2), (0, 0, 0, 2))


@dataclass
class Check:
    name: str
    value: float
    reference: float | None
    error: float | None
    limit: str
    passed: bool
    unit: str = ""
    note: str = ""


def _deflection_error_pct(fe: np.ndarray, analytic: np.ndarray) -> float:
    scale = np.max(np.abs(analytic))
    return 0.0 if scale == 0 else float(100 * np.max(np.abs(fe - analytic)) / scale)


def _deflection_checks(prefix, params, cases, n_elements, curves):
    """Uniform FE (< 1 %) and tapered FE (< 4 %) steady states against the analytic curve."""
    z = node_positions(params, n_elements)
    checks = []
    for label, loads in cases:
        analytic = macaulay_deflection(z, loads, params.E * params.I)
        for tapered, limit in ((False, 1.0), (True, 4.0)):
            fe = blade_dynamic_steady_state(params, loads, n_elements, tapered)
            err = _deflection_error_pct(fe, analytic)
            kind = "tapered" if tapered else "uniform"
            curves.append((label, kind, z, analytic, fe))
            checks.append(Check(f"{prefix}_{kind}_{label}", float(fe[-1]), float(analytic[-1]), err,
                                f"< {limit:g} %", err < limit, "m (toe)",
                                "error: max over nodes, % of max analytic deflection"))
    return checks


def fig6a(params: SwitchParameters, n_elements: int = 20):
    """Fig 6(a): 0-1000 N at P3 (the toe) in 100 N steps."""
    a3 = params.load_positions_from_heel[2]
    cases = [(f"{P}N", [(a3, float(P))]) for P in range(0, 1001, 100)]
    curves: list = []
    return _deflection_checks("fig6a", params, cases, n_elements, curves), curves


def fig6b(params: SwitchParameters, n_elements: int = 20):
    """Fig 6(b): the seven combinations of 500 N at P1, P2, P3."""
    positions = dict(zip(("P1", "P2", "P3"), params.load_positions_from_heel, strict=True))
    combos = [c for r in (1, 2, 3) for c in itertools.combinations(positions, r)]
    cases = [("+".join(c), [(positions[k], 500.0) for k in c]) for c in combos]
    curves: list = []
    return _deflection_checks("fig6b", params, cases, n_elements, curves), curves


def table2(params: SwitchParameters, n_elements: int = 20):
    """Table 2: force holding both toes at each displacement vs the experimental column (< 10 %)."""
    checks, rows = [], []
    for d_mm, experimental, simpack, paper in TABLE2:
        force = pair_toe_force(params, d_mm / 1000, n_elements)
        rows.append((d_mm, force, experimental, simpack, paper))
        if experimental == 0:
            checks.append(Check(f"table2_{d_mm:g}mm", force, 0.0, abs(force), "< 1 N", abs(force) < 1, "N"))
            continue
        err = 100 * (force - experimental) / experimental
        checks.append(Check(f"table2_{d_mm:g}mm", force, float(experimental), err, "|error| < 10 %",
                            abs(err) < 10, "N", f"Simpack {simpack} N, paper {paper} N"))
    return checks, rows


def motor_statement(params: SwitchParameters) -> str:
    """Which motor constants the throw figures used, said plainly."""
    constants = f"K_t = {params.K_t:g} N*m/A, K_e = {params.K_e:g} V*s/rad"
    if params.motor_is_power_consistent:
        return f"Fig 7 motor: {constants}: power-consistent (no conversion mismatch in the energy balance)"
    return (f"Fig 7 motor: {constants}{' (Table 1 as printed)' if (params.K_t, params.K_e) == (0.75, 0.2865) else ''}: "
            f"not power-consistent, the motor delivers K_t/K_e = {params.K_t / params.K_e:.3g} times the mechanical "
            "power its back EMF draws (the energy balance's conversion mismatch); "
            "--params examples/power_consistent_motor.toml for K_t = K_e")


def fig7(params: SwitchParameters, n_elements: int = 20):
    """Fig 7: the 120 V throw; closure, cut-off, hold, IDAS vs CVODES, mesh convergence."""
    model = SwitchModel(params, n_elements)
    res = simulate(model, 120.0, 1.0, 6.0, solver="idas")
    ev = res.events
    closed = ev.closed_at if ev.closed_at is not None else float("nan")
    off = ev.motor_off_at if ev.motor_off_at is not None else float("nan")
    checks = [Check("fig7_closure_time", closed, 3.7, closed - 3.7, "3.4 s .. 4.1 s", 3.4 <= closed <= 4.1, "s",
                    "paper: about 3.7 s; the table's motor and gearing give 2.8-3.0 s of travel after 1 s. "
                    + motor_statement(params)),
              Check("fig7_motor_off_after_closure", off - closed, 0.0, off - closed, "< 0.2 s",
                    0 <= off - closed < 0.2, "s", f"cut-off reason: {ev.off_reason}")]
    hold = (res.t >= off) & (res.t <= off + 2.0)
    drift = float(np.max(np.abs(res["toe_a"][hold] - res.signal_at("toe_a", off)))) if hold.any() else float("nan")
    checks.append(Check("fig7_hold_after_cutoff", drift, 0.0, drift, "< 1 mm for 2 s", drift < 1e-3, "m",
                        "largest toe movement in the 2 s after cut-off (the lock holds)"))
    cv = simulate(model, 120.0, 1.0, 6.0, solver="cvodes")
    throw = (res.t >= 1.0) & (res.t <= closed)
    diff = float(np.max(np.abs(np.interp(res.t[throw], cv.t, cv["toe_a"]) - res["toe_a"][throw])))
    checks.append(Check("fig7_idas_vs_cvodes", diff, 0.0, diff, "< 0.1 mm", diff < 1e-4, "m",
                        "largest toe difference over the throw"))
    fine = simulate(SwitchModel(params, 2 * n_elements), 120.0, 1.0, 6.0).summary()["throw_time_s"]
    coarse = res.summary()["throw_time_s"]
    change = 100 * abs(coarse - fine) / fine
    checks.append(Check(f"fig7_mesh_throw_time_{n_elements}_vs_{2 * n_elements}", coarse, fine, change, "< 1 %",
                        change < 1, "s"))
    k_coarse, k_fine = (pair_toe_force(params, 1e-3, n) / 1e-3 for n in (n_elements, 2 * n_elements))
    change = 100 * abs(k_coarse - k_fine) / k_fine
    checks.append(Check(f"fig7_mesh_toe_stiffness_{n_elements}_vs_{2 * n_elements}", k_coarse, k_fine, change,
                        "< 1 %", change < 1, "N/m"))
    return checks, res


def run_validation(params: SwitchParameters | None = None, out_dir: str | Path | None = None,
                   n_elements: int = 20, progress=None) -> list[Check]:
    """All checks; with out_dir, the figures fig6a.png, fig6b.png, table2.png, fig7.png."""
    checks, figures = validation_checks(params, n_elements, progress)
    if out_dir is not None:
        save_figures(figures, out_dir)
    return checks


def validation_checks(params: SwitchParameters | None = None, n_elements: int = 20, progress=None):
    """(checks, figures): every check, and the data of each figure by name (for save_figures)."""
    params = params or SwitchParameters()
    steps = [("fig6a", fig6a), ("fig6b", fig6b), ("table2", table2), ("fig7", fig7)]
    checks, figures = [], {}
    for name, step in steps:
        rows, data = step(params, n_elements)
        checks += rows
        figures[name] = data
        if progress:
            progress(name)
    return checks, figures


def save_figures(figures: dict, out_dir) -> None:
    """fig6a.png, fig6b.png, table2.png and fig7.png in out_dir (created with its parents)."""
    import matplotlib.pyplot as plt

    from . import plotting
    from .io import output_dir
    out = output_dir(out_dir, what="figure folder")
    made = {"fig6a": plotting.deflection_figure(figures["fig6a"], "Fig 6(a): 0-1000 N at P3 (the toe)"),
            "fig6b": plotting.deflection_figure(figures["fig6b"], "Fig 6(b): 500 N at P1, P2, P3 and their sums"),
            "table2": plotting.table2_figure(figures["table2"]),
            "fig7": figures["fig7"].plot()}
    for name, fig in made.items():
        plotting.save_figure(fig, out / f"{name}.png")
        plt.close(fig)


def checks_as_dicts(checks: list[Check]) -> list[dict]:
    return [asdict(c) for c in checks]


def format_table(checks: list[Check]) -> str:
    """The checks as a table; lengths in mm (the JSON keeps SI), errors in % where the limit is."""
    from .recording import display_unit
    head = f"{'check':44s} {'value':>11s} {'reference':>11s} {'error':>11s}  {'unit':9s} {'limit':18s} pass"
    lines = [head]
    for c in checks:
        base, _, note = c.unit.partition(" ")
        unit, factor = display_unit(base)
        ref = "" if c.reference is None else f"{c.reference * factor:11.5g}"
        if c.error is None:
            err = ""
        elif "%" in c.limit:
            err = f"{c.error:9.3g} %"
        else:
            err = f"{c.error * factor:11.5g}"
        shown = f"{unit} {note}".strip()
        lines.append(f"{c.name:44s} {c.value * factor:11.5g} {ref:>11s} {err:>11s}  {shown:9s} {c.limit:18s} "
                     f"{'yes' if c.passed else 'NO'}")
    n_pass = sum(c.passed for c in checks)
    lines.append(f"{n_pass} of {len(checks)} checks passed")
    return "\n".join(lines)
