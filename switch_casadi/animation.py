"""The throw as a moving picture: both blades' deflected shapes in plan view, heel to toe, over time.

Plan view, along the track (m) against the lateral position (mm): blade B's stock rail at the
bottom, blade B, blade A, blade A's stock rail at the top. Deflections are positive towards blade
A's rail (the model's convention: a normal throw moves both toes by +stroke), so a normal throw
lifts both blades and a reverse throw lowers them. The lateral axis is in mm and the track in m,
so the picture magnifies the lateral motion by the ratio of those scales (stated in the figure);
``exaggeration`` multiplies the bending (each node's deflection less the straight line from heel
to toe) further, to show shapes that are nearly straight. The blades are drawn ``spacing`` apart
(the track gauge is not to scale). A lower panel shows the motor current with the time marked.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .errors import ParameterError
from .io import output_file

FORMATS = ("gif", "mp4")


def _positive(name: str, value, upper: float) -> float:
    if not isinstance(value, int | float) or isinstance(value, bool) or not 0 < value <= upper:
        raise ParameterError(f"{name} = {value!r} is not allowed; use a number in (0, {upper:g}]")
    return float(value)


def check_options(fps, speed, exaggeration) -> tuple[float, float, float]:
    """The film's settings, refused outside their ranges (naming which) before any frame is drawn."""
    return _positive("fps", fps, 120), _positive("speed", speed, 1e3), _positive("exaggeration", exaggeration, 1e4)


def frame_times(t: np.ndarray, fps: float, speed: float) -> np.ndarray:
    """Sample times of the frames: ``fps`` frames per second of film at ``speed`` x real time."""
    n = max(2, int(np.floor((t[-1] - t[0]) / speed * fps)) + 1)
    return np.linspace(t[0], t[-1], n)


def animation_figure(res, *, exaggeration: float = 1.0, spacing_mm: float | None = None):
    """The figure and an ``update(time)`` that draws the state at ``time`` (s), for a result with node
    deflections (``res.deflection``: a simulated result, or a CSV with the node columns)."""
    import matplotlib.pyplot as plt

    exaggeration = _positive("exaggeration", exaggeration, 1e4)
    deflection = res.deflection
    params = res.metadata.get("parameters") or {}
    length = float(params.get("length", 9.21))
    stroke_mm = 1e3 * float(params.get("stroke", 0.1))
    n_elements = deflection["A"].shape[1] - 1
    x = np.linspace(0.0, length, n_elements + 1)
    bars = res.metadata.get("bars") or _default_bar_nodes(n_elements)
    drives = res.metadata.get("actuators") or [("A", n_elements)]
    gap = _positive("spacing_mm", spacing_mm, 1e4) if spacing_mm is not None else 2.5 * stroke_mm
    offset = {"A": 0.0, "B": -gap}

    def shape(blade: str, k: int) -> np.ndarray:
        """Lateral position (mm) of every node at sample k, the bending exaggerated."""
        w = 1e3 * deflection[blade][k]
        chord = w[0] + (w[-1] - w[0]) * x / length
        return offset[blade] + chord + exaggeration * (w - chord)

    fig, (ax, ax_i) = plt.subplots(2, 1, figsize=(8.0, 6.0), gridspec_kw={"height_ratios": (3, 1.2)})
    ax.axhline(stroke_mm, color="0.35", lw=3, solid_capstyle="butt", label="stock rails")
    ax.axhline(-gap, color="0.35", lw=3, solid_capstyle="butt")
    line = {b: ax.plot(x, shape(b, 0), lw=2.2, color=c, label=f"blade {b}")[0]
            for b, c in (("A", "C0"), ("B", "C1"))}
    bar_lines = [ax.plot([], [], color="0.15", lw=1.4, label="stretcher bars" if i == 0 else None)[0]
                 for i, _ in enumerate(bars)]
    drive_lines = [ax.plot([], [], color="C3", lw=1.8, ls="--", marker="s", markersize=9, markevery=[0],
                           label="drive and its rod" if i == 0 else None)[0] for i, _ in enumerate(drives)]
    ax.set_xlim(-0.02 * length, 1.04 * length)
    ax.set_ylim(-gap - 0.9 * stroke_mm, stroke_mm + 0.5 * stroke_mm)
    ax.set_xlabel("along the blade from the heel [m]")
    ax.set_ylabel("lateral position [mm]")
    ax.legend(loc="upper left", fontsize=8, ncol=4)
    ax.grid(alpha=0.3)

    ax_i.plot(res.t, res["current"], color="C3", lw=1)
    marker = ax_i.axvline(res.t[0], color="k", lw=1)
    ax_i.set_xlabel("time [s]")
    ax_i.set_ylabel("motor current [A]")
    ax_i.grid(alpha=0.3)
    clock = ax_i.set_title(" ", fontsize=10, family="monospace")
    ax.set_title(" ", fontsize=9)
    fig.tight_layout()
    ax.set_title(f"lateral motion drawn {lateral_magnification(ax):.0f}x larger than the length"
                 + (f", bending x{exaggeration:g}" if exaggeration != 1 else "")
                 + f"; blades drawn {gap:.0f} mm apart (gauge not to scale)", fontsize=9)

    def update(time: float):
        k = min(int(np.searchsorted(res.t, time)), len(res.t) - 1)
        shapes = {b: shape(b, k) for b in ("A", "B")}
        for b in ("A", "B"):
            line[b].set_ydata(shapes[b])
        for artist, node in zip(bar_lines, bars, strict=True):
            artist.set_data([x[node]] * 2, [shapes["B"][node], shapes["A"][node]])
        for artist, (blade, node) in zip(drive_lines, drives, strict=True):
            artist.set_data([x[node] + 0.015 * length] * 2, [-gap - 0.7 * stroke_mm, shapes[blade][node]])
        marker.set_xdata([res.t[k]] * 2)
        clock.set_text(f"t = {res.t[k]:6.3f} s   current {res['current'][k]:6.2f} A   "
                       f"toes A {1e3 * deflection['A'][k, -1]:5.1f} mm, B {1e3 * deflection['B'][k, -1]:5.1f} mm")
        return [*line.values(), *bar_lines, *drive_lines, marker, clock]

    update(res.t[0])
    return fig, update


def lateral_magnification(ax) -> float:
    """How much larger a lateral metre (y, in mm) is drawn than a metre along the track (x, in m)."""
    box = ax.get_position()
    width, height = ax.figure.get_size_inches() * (box.width, box.height)
    x_range = np.ptp(ax.get_xlim())            # m
    y_range = np.ptp(ax.get_ylim()) / 1e3      # m
    return (height / y_range) / (width / x_range)


def _default_bar_nodes(n_elements: int) -> list[int]:
    from .model import default_bars
    return [bar.node for bar in default_bars(n_elements)]


def animate(res, path, *, fps: float = 20.0, speed: float = 1.0, exaggeration: float = 1.0,
            spacing_mm: float | None = None, progress=None) -> Path:
    """Write the throw as an animated GIF (Pillow) or MP4 (ffmpeg, where installed), atomically.

    fps: frames per second of the film; speed: film time per real time (2: twice as fast).
    progress: called with (frame, n_frames) after each frame, e.g. a progress bar.
    """
    import matplotlib.pyplot as plt
    from matplotlib import animation

    target = output_file(path, what="animation", formats=FORMATS)
    fps, speed, exaggeration = check_options(fps, speed, exaggeration)
    suffix = target.suffix.lower().lstrip(".")
    if suffix == "mp4" and not animation.FFMpegWriter.isAvailable():
        raise ParameterError(f"{path}: writing .mp4 needs ffmpeg, which is not installed here; write a .gif")
    times = frame_times(np.asarray(res.t), fps, speed)
    fig, update = animation_figure(res, exaggeration=exaggeration, spacing_mm=spacing_mm)
    writer = animation.PillowWriter(fps=fps) if suffix == "gif" else animation.FFMpegWriter(fps=fps)
    folder = tempfile.mkdtemp(prefix=".animate-", dir=target.parent)
    try:
        partial = Path(folder) / target.name
        with writer.saving(fig, str(partial), dpi=80):
            for i, time in enumerate(times):
                update(time)
                writer.grab_frame()
                if progress is not None:
                    progress(i + 1, len(times))
        mode = target.stat().st_mode & 0o777 if target.exists() else None
        os.replace(partial, target)
        if mode is not None:
            os.chmod(target, mode)
    finally:
        plt.close(fig)
        shutil.rmtree(folder, ignore_errors=True)
    return target
