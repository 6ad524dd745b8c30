"""Figures of a calibration: measured against fitted signals with their residuals, the correlation
of the estimates, and a likelihood profile (matplotlib figures; the caller saves them)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np

UNIT_SCALE = {"m": (1e3, "mm"), "m/s": (1e3, "mm/s")}
MAX_INCHES = 15.0     # a figure's longest side: 1800 px at the 120 dpi figures are saved at (save_figure)
CHARS_PER_INCH = 11   # characters of a 10-point title per inch of figure width
SIGNAL_UNITS = {"current": "A", "toe_a": "m", "toe_b": "m", "supply_voltage": "V", "actuator_force": "N"}


def _size(width: float, height: float) -> tuple[float, float]:
    """(width, height) in inches, each at most MAX_INCHES (a long figure is squeezed, not cropped)."""
    return min(width, MAX_INCHES), min(height, MAX_INCHES)


def fit_figure(result, throws, static=None):
    """One column per recording (and one for static data): each fitted signal measured and fitted,
    and below it the residual (measured - fitted) against the estimated noise band (+- 2 sigma)."""
    from ..plotting import plt
    signals = list(dict.fromkeys(s for th in throws for s in th.signals))
    columns = len(throws) + (static is not None)
    rows = 2 * max(len(signals), 1)
    fig, axes = plt.subplots(rows, columns, figsize=_size(4.2 * columns, 2.3 * rows),
                             squeeze=False, sharex="col")
    for c, (th, fitted) in enumerate(zip(throws, result.fitted, strict=True)):
        for r, name in enumerate(signals):
            top, bottom = axes[2 * r, c], axes[2 * r + 1, c]
            if name not in th.signals:
                top.set_visible(False)
                bottom.set_visible(False)
                continue
            scale, unit = UNIT_SCALE.get(th.units[name], (1.0, th.units[name]))
            top.plot(th.t, scale * th.signals[name], ".", ms=1.5, color="0.55", label="measured")
            top.plot(th.t, scale * fitted[name], color="C3", lw=1.0, label="fitted")
            top.set_ylabel(f"{name} [{unit}]")
            top.set_title(_short(th.source), fontsize=9)
            residual = scale * (th.signals[name] - fitted[name])
            bottom.plot(th.t, residual, ".", ms=1.0, color="C0")
            band = 2 * scale * result.noise.get(name, 0.0)
            bottom.axhspan(-band, band, color="C2", alpha=0.2, label="+- 2 sigma")
            bottom.set_ylabel(f"residual [{unit}]")
            for ax in (top, bottom):
                ax.grid(alpha=0.3)
            if c == 0 and r == 0:
                top.legend(fontsize=8, loc="best")
                bottom.legend(fontsize=8, loc="best")
        axes[-1, c].set_xlabel("time [s]")
    if static is not None:
        c = columns - 1
        top, bottom = axes[0, c], axes[1, c]
        top.plot(1e3 * static.toe, static.force, "o", color="0.4", label="measured")
        d = np.linspace(0, float(np.max(static.toe)), 50)
        slope = result.static_stiffness
        top.plot(1e3 * d, slope * d, color="C3", label=f"fitted: {slope / 1e3:.3f} N/mm")
        top.set_ylabel("force [N]")
        top.set_title(_short(static.source), fontsize=9)
        top.legend(fontsize=8)
        bottom.plot(1e3 * static.toe, static.force - result.static_stiffness * static.toe, "o", color="C0")
        bottom.set_ylabel("residual [N]")
        bottom.set_xlabel("toe displacement [mm]")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
        for ax in axes[2:, c]:
            ax.set_visible(False)
    title = "Measured and fitted: " + ", ".join(f"{n} = {v:.5g}" for n, v in result.estimates.items())
    fig.suptitle(textwrap.fill(title, int(CHARS_PER_INCH * fig.get_size_inches()[0])), fontsize=10)
    fig.tight_layout()
    return fig


def _short(source: str, width: int = 40) -> str:
    """A recording's file name (or description), shortened to ``width``."""
    name = Path(source).name if ("/" in source or "\\" in source) else source
    return name if len(name) <= width else "..." + name[-width + 3:]


def correlation_figure(result):
    """The correlation matrix of the estimates as a heat map (-1 .. 1), the value in each cell."""
    from ..plotting import plt
    n = len(result.names)
    fig, ax = plt.subplots(figsize=_size(1.2 * n + 2.5, 1.0 * n + 1.8))
    image = ax.imshow(result.correlation, vmin=-1, vmax=1, cmap="RdBu_r")
    ax.set_xticks(range(n), result.names, rotation=45, ha="right")
    ax.set_yticks(range(n), result.names)
    for i in range(n):
        for j in range(n):
            value = result.correlation[i, j]
            ax.text(j, i, f"{value:.2f}", ha="center", va="center", fontsize=9,
                    color="white" if abs(value) > 0.6 else "black")
    fig.colorbar(image, ax=ax, label="correlation")
    flagged = f" (unidentifiable: {', '.join(result.unidentifiable)})" if result.unidentifiable else ""
    ax.set_title("Correlation of the estimates" + flagged, fontsize=10)
    fig.tight_layout()
    return fig


def profile_figure(profiles: dict):
    """Delta chi^2 of each profiled parameter against its value, the 95 % threshold, and the
    profile and Wald intervals."""
    from ..plotting import plt
    from .estimate import CHI2_95
    fig, axes = plt.subplots(1, len(profiles), figsize=_size(4.5 * len(profiles), 3.4), squeeze=False)
    for ax, (name, prof) in zip(axes[0], profiles.items(), strict=True):
        ax.plot(prof["values"], prof["delta_chi2"], "o-", label="profile")
        ax.axhline(CHI2_95, color="k", ls=":", lw=0.8, label="95 % (3.84)")
        for bound in prof["wald_ci95"]:
            ax.axvline(bound, color="C3", ls="--", lw=0.8)
        ax.set_xlabel(f"{name} [{parameter_unit(name)}]")
        ax.set_ylabel("delta chi^2 [-]")
        ax.set_title(f"{name}: Wald interval (dashed) vs profile", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def parameter_unit(name: str) -> str:
    """The unit of a fitted quantity: a model parameter's own; a sensor offset's is its signal's, a
    gain is a ratio."""
    from ..parameters import describe
    kind, _, signal = name.partition(":")
    if signal:
        return SIGNAL_UNITS.get(signal, "-") if kind == "offset" else "-"
    return next((row["unit"] for row in describe() if row["name"] == name), "-")
