"""The model reference's generated tables: the parameters and presets as ``switch_casadi.parameters``
declares them, the mesh limits of ``switch_casadi.model``, and the closed-form reference figures of the
default parameters.

``python benchmarks/readme_numbers.py`` writes them into the ``<!-- numbers: model_tables/NAME -->``
blocks of docs/model.md, like the benchmarks' tables, so no value in those tables is typed by hand.
The reference figures are computed here from the formulas beside them, independently of the model's
code, so that the model's own results (validation, tests) can be compared with them.
"""

from __future__ import annotations

import math

BETA_L = (1.8751, 4.6941, 7.8548)   # first roots of cos(bL) cosh(bL) = -1 (cantilever)


def _number(value: float) -> str:
    return "0" if value == 0 else f"{value:.6g}"


def _range(row: dict) -> str:
    bracket = "(" if row["lo_open"] else "["
    return f"{bracket}{row['lo']:g}, {row['hi']:g}]"


def parameter_table() -> str:
    """Every parameter of SwitchParameters: group, unit, default, allowed range and source."""
    from switch_casadi.parameters import describe
    lines = ["| parameter | group | unit | default | allowed range | source |", "|---|---|---|---|---|---|"]
    for row in describe():
        source = row["source"].replace("|", "/").replace("*", "\\*")     # no emphasis from mu*m*g
        unit = row["unit"].replace("*", "·")
        lines.append(f"| `{row['name']}` | {row['group']} | {unit} | {_number(row['default'])} | "
                     f"{_range(row)} | {source} |")
    return "\n".join(lines)


def preset_table() -> str:
    """The named parameter sets and what each changes."""
    from switch_casadi.parameters import PRESETS
    lines = ["| preset | changes | why |", "|---|---|---|"]
    for name, (changes, why) in PRESETS.items():
        changed = ", ".join(f"`{k}` = {v:g}" for k, v in changes.items()) or "none"
        lines.append(f"| `{name}` | {changed} | {why.replace('*', '·')} |")
    return "\n".join(lines)


def mesh_limit_table() -> str:
    """The finest mesh a throw integrates at each tolerance (``switch_casadi.model.MESH_LIMITS``)."""
    from switch_casadi.model import MESH_LIMITS
    head = " | ".join(f"≥ {bound:g}" if bound > 0 else "below" for bound, _ in MESH_LIMITS)
    limits = " | ".join(str(limit) for _, limit in MESH_LIMITS)
    return "\n".join([f"| tighter of rtol, atol | {head} |", "|---" * (len(MESH_LIMITS) + 1) + "|",
                      f"| most elements per blade | {limits} |"])


def reference_figures(p=None) -> list[tuple[str, str, str]]:
    """(quantity, formula, value) of the closed-form figures the default parameters imply."""
    from switch_casadi.parameters import SwitchParameters
    p = p or SwitchParameters()
    EI = p.E * p.I
    tip = 3 * EI / p.length**3                                      # cantilever tip stiffness
    rho_a = p.mass / p.length
    freqs = [bl**2 * math.sqrt(EI / (rho_a * p.length**4)) / (2 * math.pi) for bl in BETA_L]
    omega_noload = 120.0 / p.K_e
    toe_speed = omega_noload / p.n_gear * p.lead / (2 * math.pi)
    stall = 120.0 / p.R_m
    rows = [
        ("tip stiffness of one uniform blade", "3 E I / L³", f"{tip / 1e3:.3f} N/mm"),
        ("the pair (both toes held together)", "2 × 3 E I / L³", f"{2 * tip / 1e3:.3f} N/mm"),
        ("tip compliance of one uniform blade", "L³ / (3 E I)", f"{1e3 / tip:.4f} mm/N"),
        ("first cantilever modes, uniform blade", "(β_i L)² √(E I / (ρA L⁴)) / 2π, ρA = m/L",
         ", ".join(f"{f:.3g}" for f in freqs) + " Hz"),
        ("electrical time constant", "L_m / R_m", f"{p.L_m / p.R_m * 1e3:.2f} ms"),
        ("stall current at 120 V", "120 V / R_m", f"{stall:.1f} A"),
        ("stall torque at 120 V", "K_t × 120 V / R_m", f"{p.K_t * stall:.1f} N·m"),
        ("no-load motor speed at 120 V", "120 V / K_e", f"{omega_noload:.0f} rad/s"),
        ("no-load toe speed at 120 V", "(120 V / K_e) / n × l / 2π", f"{toe_speed * 1e3:.1f} mm/s"),
        ("stroke at the no-load speed", "stroke / toe speed", f"{p.stroke / toe_speed:.2f} s"),
        ("nut travel per gearbox-input radian", "l / (2π n)", f"{p.lead / (2 * math.pi * p.n_gear):.3g} m/rad"),
        ("blade mass from ρ_steel A L (7850 kg/m³)", "ρ A L", f"{7850 * p.A * p.length:.0f} kg"),
        ("friction of one blade", "μ m g", f"{p.mu * p.mass * p.g:.0f} N"),
        ("stretcher-bar relaxation time", "b / k", f"{p.b_bar / p.k_bar:.0f} s"),
        ("section at the toe (taper, eqs 20–21)", "I × 15/16, A × 3/4",
         f"{p.I * 15 / 16:.4g} m⁴, {p.A * 3 / 4:.4g} m²"),
    ]
    return rows


def reference_table() -> str:
    lines = ["| quantity | formula | value |", "|---|---|---|"]
    lines += [f"| {q} | {f} | {v} |" for q, f, v in reference_figures()]
    return "\n".join(lines)


def markdown_tables() -> dict[str, str]:
    note = "*Generated from `switch_casadi/parameters.py` and `switch_casadi/model.py`.*"
    return {"parameters": parameter_table() + "\n\n" + note, "presets": preset_table() + "\n\n" + note,
            "mesh_limits": mesh_limit_table() + "\n\n" + note,
            "reference": reference_table() + "\n\n*Computed in closed form from the default parameters "
                                             "(`docs/model_tables.py`).*"}
