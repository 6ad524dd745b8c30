"""Matplotlib figures of throws, recordings and the validation: returned for the user to show or save.

No backend is chosen here (a notebook keeps its inline figures); the command line picks a file
backend before it plots. Axes are labelled ``quantity [unit]``, lengths shown in mm.
"""

from __future__ import annotations

import io

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

from .io import output_file, plot_formats, write_bytes_atomic
from .recording import display_unit

# signal name -> words for titles and axes (the unit comes from the data)
WORDS = {
    "toe_a": "toe A position", "toe_b": "toe B position", "toe_a_velocity": "toe A speed",
    "toe_b_velocity": "toe B speed", "gap_a": "toe A gap to its stock rail", "current": "motor current",
    "supply_voltage": "supply voltage", "act0_voltage": "motor voltage", "act0.voltage": "motor voltage",
    "motor_speed": "motor speed", "actuator_force": "actuator force", "power": "electrical power",
    "contact_force_a": "stock-rail contact force, blade A", "contact_force_b": "stock-rail contact force, blade B",
    "obstruction_force": "obstruction force", "penetration_a": "rail penetration, blade A",
    "penetration_b": "rail penetration, blade B",
}


def words(name: str) -> str:
    return WORDS.get(name, name)


def save_figure(fig, path) -> None:
    """Save a figure atomically; the format follows the file's extension (png, pdf, svg, ...)."""
    target = output_file(path, what="figure", formats=plot_formats())
    buf = io.BytesIO()
    fig.savefig(buf, format=target.suffix.lstrip(".").lower(), dpi=120, bbox_inches="tight")
    write_bytes_atomic(path, buf.getvalue(), make_parents=False)


def throw_figure(res):
    """A throw as the paper's Fig 7 and more: toe positions with the stock rail, the supply voltage,
    the motor current, and the current again zoomed on the running current while the blades travel
    (about 0.5 A beside the 42 A inrush)."""
    fig, (ax_toe, ax_v, ax_i, ax_run) = plt.subplots(4, 1, figsize=(7.5, 8.5), sharex=True,
                                                     gridspec_kw={"height_ratios": (3, 1.3, 2.2, 1.8)})
    closing = "B" if res.events.direction == "reverse" else "A"
    for blade, style in (("A", "-"), ("B", "--")):
        role = "closing" if blade == closing else "opening"
        ax_toe.plot(res.t, 1e3 * res[f"toe_{blade.lower()}"], style, label=f"toe {blade} ({role})")
    stroke = res.metadata.get("parameters", {}).get("stroke")
    if stroke:
        # a normal throw closes toe A at +stroke; a reverse one closes toe B back at 0 (both from their start)
        rail = 1e3 * stroke if closing == "A" else 0.0
        ax_toe.axhline(rail, color="0.4", lw=0.8, ls=(0, (1, 2)), label=f"stock rail (toe {closing})")
    ax_toe.set_ylabel("toe displacement [mm]")
    ax_v.plot(res.t, res["supply_voltage"], color="C2")
    ax_v.set_ylabel("supply [V]")
    for ax in (ax_i, ax_run):
        ax.plot(res.t, res["current"], color="C3")
    ax_i.set_ylabel("motor current [A]")
    ax_run.set_ylabel("current, zoom [A]")
    ax_run.set_xlabel("time [s]")
    _zoom_on_running_current(ax_run, res)
    ev = res.events
    for ax in (ax_toe, ax_v, ax_i, ax_run):
        for when, label, style in ((ev.closed_at, "closed", ":"), (ev.motor_off_at, "motor off", "-.")):
            if when is not None:
                ax.axvline(when, color="k", ls=style, lw=0.8, label=label if ax is ax_toe else None)
        ax.grid(alpha=0.3)
    ax_toe.legend(loc="center right", fontsize=8)
    ax_toe.set_title(f"Throw: {res.metadata.get('voltage_profile', '')} ({res.metadata.get('solver', '')}, "
                     f"{res.metadata.get('n_elements', '?')} elements/blade)", fontsize=10)
    fig.tight_layout()
    return fig


def _zoom_on_running_current(ax, res) -> None:
    """Limit ``ax`` to the current of the middle of the travel (the blades sliding at speed)."""
    ev = res.events
    end = next((e for e in (ev.closed_at, ev.motor_off_at) if e is not None), res.t[-1])
    if not np.isfinite(ev.switched_on_at) or end <= ev.switched_on_at:
        return
    start = ev.switched_on_at + 0.25 * (end - ev.switched_on_at)
    window = (res.t >= start) & (res.t <= ev.switched_on_at + 0.9 * (end - ev.switched_on_at))
    current = np.asarray(res["current"])[window]
    current = current[np.isfinite(current)]
    if current.size < 5:
        return
    lo, hi = np.percentile(current, (1, 99))
    middle, half = 0.5 * (lo + hi), max(2 * (hi - lo), 0.5 * abs(np.median(current)), 0.2)
    ax.set_ylim(middle - half, middle + half)
    signal = np.asarray(res["current"])
    peak = signal[np.nanargmax(np.abs(signal))]
    off = "" if middle - half <= peak <= middle + half else " off this scale"
    ax.text(0.01, 0.05, f"running current while the blades travel: {np.median(current):.2f} A (median); "
            f"peak {abs(peak):.1f} A{off}", transform=ax.transAxes, fontsize=8, va="bottom")


def recordings_figure(runs, signals):
    """Runs overlaid, one panel per signal: ``runs`` is a list of (label, Recording or SimulationResult)."""
    fig, axes = plt.subplots(len(signals), 1, figsize=(7.5, 2.4 + 2.2 * len(signals)), sharex=True,
                             squeeze=False)
    for ax, name in zip(axes[:, 0], signals, strict=True):
        units = {run.units.get(name) for _, run in runs if name in _names(run)}
        unit = units.pop() if len(units) == 1 else None
        shown, factor = display_unit(unit) if unit else ("", 1.0)
        for k, (label, run) in enumerate(runs):
            if name in _names(run):
                ax.plot(run.t, factor * np.asarray(run[name]), color=f"C{k % 10}", lw=1.2 if k else 1.6,
                        label=label)
        ax.set_ylabel(f"{words(name)} [{shown}]" if shown else words(name))
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return fig


def _names(run) -> list[str]:
    return list(run.signals)


def case_colours(n: int) -> list:
    """n distinguishable colours: the 10-colour cycle while it lasts, else a sequential map."""
    if n <= 10:
        return [f"C{k}" for k in range(n)]
    return list(plt.get_cmap("viridis")(np.linspace(0.0, 0.92, n)))


def deflection_figure(curves, title: str):
    """Analytic deflection (lines) against FE steady states (dots: uniform blade, crosses: tapered)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    labels = list(dict.fromkeys(c[0] for c in curves))
    for label, colour in zip(labels, case_colours(len(labels)), strict=True):
        for name, kind, z, analytic, fe in curves:
            if name != label:
                continue
            if kind == "uniform":
                ax.plot(z, 1e3 * analytic, color=colour, lw=1, label=label)
                ax.plot(z, 1e3 * fe, ".", color=colour, ms=4)
            else:
                ax.plot(z, 1e3 * fe, "x", color=colour, ms=4)
    ax.set_xlabel("distance from the heel [m]")
    ax.set_ylabel("lateral deflection [mm]")
    ax.set_title(title, fontsize=10)
    cases = ax.legend(fontsize=7, ncol=2, loc="upper left", title="load case", title_fontsize=7)
    ax.add_artist(cases)
    keys = [Line2D([], [], color="k", lw=1, label="analytic (Macaulay, uniform)"),
            Line2D([], [], color="k", ls="none", marker=".", ms=8, label="FE, uniform blade"),
            Line2D([], [], color="k", ls="none", marker="x", ms=6, label="FE, tapered blade")]
    ax.legend(handles=keys, fontsize=7, loc="upper center")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def table2_figure(rows):
    """Force holding the toes against displacement: model, experiment, Simpack, paper."""
    d, model, experimental, simpack, paper = (list(col) for col in zip(*rows, strict=True))
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(d, model, "-", label="switch-casadi (static FE, tapered pair)")
    ax.plot(d, experimental, "o", label="experimental (Table 2)")
    ax.plot(d, simpack, "s", mfc="none", label="Simpack (Table 2)")
    ax.plot(d, paper, "x", label="paper's model (Table 2)")
    ax.set_xlabel("toe displacement [mm]")
    ax.set_ylabel("force on both toes [N]")
    ax.set_title("Table 2: force holding both toes", fontsize=10)
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
