"""Figures of the linear analysis: Bode of full vs reduced models, pole-zero map.

Titles name the signals in words ("motor voltage -> toe A position") and magnitudes carry their
units (dB re 1 m/V). No plotting backend is chosen here.
"""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import FuncFormatter

from ..plotting import save_figure, words
from .reduce import frequency_response

# python-control labels of the usual signals -> SI unit (others: pass units=)
UNITS = {"act0_voltage": "V", "toe_a": "m", "toe_b": "m", "current": "A", "supply_voltage": "V",
         "motor_speed": "rad/s", "actuator_force": "N", "toe_a_velocity": "m/s", "toe_b_velocity": "m/s",
         "act0_current": "A", "act0_omega_m": "rad/s", "act0_x_nut": "m"}


def bode_figure(full, reduced=None, path=None, f_min: float = 0.01, f_max: float = 50.0,
                units: dict[str, str] | None = None):
    """Magnitude and phase of every input-output pair of ``full`` (and ``reduced``, dashed).

    units: label -> SI unit of inputs and outputs beyond the usual ones (UNITS); the magnitude is
    in dB re 1 (output unit)/(input unit), e.g. dB re 1 m/V.
    """
    units = {**UNITS, **(units or {})}
    f = np.logspace(np.log10(f_min), np.log10(f_max), 400)
    pairs = [(a, b) for a in range(full.noutputs) for b in range(full.ninputs)]
    fig, axes = plt.subplots(2, len(pairs), figsize=(5.2 * len(pairs), 6), squeeze=False, sharex=True)
    for sys, style, label in ((full, "-", f"full model ({full.nstates} states)"),
                              (reduced, "--", None if reduced is None else f"reduced ({reduced.nstates} states)")):
        if sys is None:
            continue
        G = frequency_response(sys, f)
        for col, (a, b) in enumerate(pairs):
            axes[0, col].semilogx(f, 20 * np.log10(np.abs(G[a, b])), style, label=label)
            axes[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(G[a, b]))), style)
    for col, (a, b) in enumerate(pairs):
        out, inp = full.output_labels[a], full.input_labels[b]
        gain = f"{units.get(out, '?')}/{units.get(inp, '?')}"
        axes[0, col].set_title(f"{words(inp)} \u2192 {words(out)}", fontsize=10)
        axes[0, col].set_ylabel(f"magnitude [dB re 1 {gain}]")
        axes[1, col].set_ylabel("phase [deg]")
        axes[1, col].set_xlabel("frequency [Hz]")
        for row in (0, 1):
            axes[row, col].grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    if path:
        save_figure(fig, path)
    return fig


def symlog_label(x: float, _pos=None) -> str:
    """A decade tick of a symmetric-log axis as a reader writes it: 0, ±0.01 .. ±1000 as plain numbers
    (-1, not -10^0), powers of ten beyond."""
    if x == 0:
        return "0"
    k = int(np.round(np.log10(abs(x))))
    if -2 <= k <= 3:
        return ("\u2212" if x < 0 else "") + f"{10.0**k:g}"
    return f"${'-' if x < 0 else ''}10^{{{k}}}$"


def pole_zero_figure(poles, zeros=(), path=None, title: str = "poles and zeros"):
    """Poles (x) and zeros (o) on symmetric-log axes (they span 1e-6 to 1e9 s^-1)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    poles, zeros = np.asarray(poles), np.asarray(zeros)
    ax.plot(poles.real, poles.imag, "x", label="poles")
    if zeros.size:
        ax.plot(zeros.real, zeros.imag, "o", mfc="none", label="zeros")
    ax.set_xscale("symlog", linthresh=1e-3)
    ax.set_yscale("symlog", linthresh=1e-3)
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_formatter(FuncFormatter(symlog_label))
    ax.set_xlabel("real part [1/s]")
    ax.set_ylabel("imaginary part [rad/s]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    if path:
        save_figure(fig, path)
    return fig
