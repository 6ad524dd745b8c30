"""Figures of the linear analysis: Bode of full vs reduced models, pole-zero map."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from .reduce import frequency_response


def bode_figure(full, reduced=None, path=None, f_min: float = 0.01, f_max: float = 50.0):
    """Magnitude and phase of every input-output pair of ``full`` (and ``reduced``, dashed)."""
    f = np.logspace(np.log10(f_min), np.log10(f_max), 400)
    pairs = [(a, b) for a in range(full.noutputs) for b in range(full.ninputs)]
    fig, axes = plt.subplots(2, len(pairs), figsize=(5 * len(pairs), 6), squeeze=False, sharex=True)
    for sys, style, label in ((full, "-", f"full ({full.nstates} states)"),
                              (reduced, "--", None if reduced is None else f"reduced ({reduced.nstates})")):
        if sys is None:
            continue
        G = frequency_response(sys, f)
        for col, (a, b) in enumerate(pairs):
            axes[0, col].semilogx(f, 20 * np.log10(np.abs(G[a, b])), style, label=label)
            axes[1, col].semilogx(f, np.degrees(np.unwrap(np.angle(G[a, b]))), style)
            axes[0, col].set_title(f"{full.input_labels[b]} -> {full.output_labels[a]}")
    for col in range(len(pairs)):
        axes[0, col].set_ylabel("magnitude, dB")
        axes[1, col].set_ylabel("phase, deg")
        axes[1, col].set_xlabel("frequency, Hz")
        axes[0, col].grid(True, which="both", alpha=0.3)
        axes[1, col].grid(True, which="both", alpha=0.3)
    axes[0, 0].legend()
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig


def pole_zero_figure(poles, zeros=(), path=None):
    """Poles (x) and zeros (o) on symmetric-log axes (they span 1e-6 to 1e9 s^-1)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    poles, zeros = np.asarray(poles), np.asarray(zeros)
    ax.plot(poles.real, poles.imag, "x", label="poles")
    if zeros.size:
        ax.plot(zeros.real, zeros.imag, "o", mfc="none", label="zeros")
    ax.set_xscale("symlog", linthresh=1e-3)
    ax.set_yscale("symlog", linthresh=1e-3)
    ax.set_xlabel("real part, 1/s")
    ax.set_ylabel("imaginary part, rad/s")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    if path:
        fig.savefig(path, dpi=120)
        plt.close(fig)
    return fig
