"""Matplotlib figures (Agg backend, nothing shown): the user saves or embeds them."""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from .io import write_bytes_atomic


def save_figure(fig, path) -> None:
    """Save a figure atomically; the format follows the file's extension (png, pdf, svg)."""
    path = Path(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix.lstrip(".") or "png", dpi=120, bbox_inches="tight")
    write_bytes_atomic(path, buf.getvalue())


def throw_figure(res):
    """Toe displacement (both toes) and motor current vs time, events marked (paper Fig 7)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    ax1.plot(res.t, 1e3 * res["toe_a"], label="toe A (closing)")
    ax1.plot(res.t, 1e3 * res["toe_b"], "--", label="toe B (opening)")
    ax1.set_ylabel("toe displacement [mm]")
    ax2.plot(res.t, res["current"], color="C3")
    ax2.set_ylabel("motor current [A]")
    ax2.set_xlabel("time [s]")
    ev = res.events
    for ax in (ax1, ax2):
        for when, label, style in ((ev.closed_at, "closed", ":"), (ev.motor_off_at, "motor off", "-.")):
            if when is not None:
                ax.axvline(when, color="k", ls=style, lw=0.8, label=label if ax is ax1 else None)
        ax.grid(alpha=0.3)
    ax1.legend(loc="lower right")
    ax1.set_title(f"Throw: {res.metadata['voltage_profile']} ({res.metadata['solver']}, "
                  f"{res.metadata['n_elements']} elements/blade)")
    fig.tight_layout()
    return fig


def deflection_figure(curves, title: str):
    """Analytic deflection (lines) against FE steady states (crosses: tapered, dots: uniform)."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    labels = sorted({c[0] for c in curves}, key=[c[0] for c in curves].index)
    for k, label in enumerate(labels):
        color = f"C{k % 10}"
        for name, kind, z, analytic, fe in curves:
            if name != label:
                continue
            if kind == "uniform":
                ax.plot(z, 1e3 * analytic, color=color, lw=1, label=label)
                ax.plot(z, 1e3 * fe, ".", color=color, ms=3)
            else:
                ax.plot(z, 1e3 * fe, "x", color=color, ms=4)
    ax.set_xlabel("distance from the heel [m]")
    ax.set_ylabel("lateral deflection [mm]")
    ax.set_title(f"{title} — lines: analytic (Macaulay), x: tapered FE, dots: uniform FE")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=7, ncol=2)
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
    ax.legend()
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
