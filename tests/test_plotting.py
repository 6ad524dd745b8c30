"""Figures: no backend chosen at import, what each figure must show, saving refused for unknown formats."""

import subprocess
import sys

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.colors import to_hex

from switch_casadi.plotting import deflection_figure, recordings_figure, save_figure, throw_figure


def test_importing_the_figures_keeps_the_users_backend():
    code = ("import matplotlib; matplotlib.use('svg'); import switch_casadi.plotting, switch_casadi.analysis.plots, "
            "switch_casadi.validation, switch_casadi_controllers.cli, switch_casadi.studies.dataset; "
            "print(matplotlib.get_backend())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "svg"


def test_throw_figure_shows_voltage_and_running_current(throw):
    fig = throw_figure(throw)
    toe, volts, _, zoom = fig.axes
    assert [ax.get_ylabel() for ax in fig.axes] == ["toe displacement [mm]", "supply [V]", "motor current [A]",
                                                     "current, zoom [A]"]
    assert np.max(volts.lines[0].get_ydata()) == 120.0
    peak = np.max(np.abs(throw["current"]))
    travel = (throw.t > 2.0) & (throw.t < 3.5)                      # the blades sliding at speed
    running = np.median(throw["current"][travel])
    lo, hi = zoom.get_ylim()
    assert 0.3 < running < 1.0 and lo < running < hi and hi - lo < 0.05 * peak   # legible beside the 42 A peak
    assert any(abs(line.get_ydata()[0] - 100.0) < 1e-9 for line in toe.lines[2:3])   # the stock rail at 100 mm
    assert zoom.texts[0].get_text().endswith(f"peak {peak:.1f} A off this scale")
    plt.close(fig)


def test_zoom_says_off_scale_only_when_the_peak_is():
    """A controlled throw whose current stays near its limit: the zoom then holds the peak, and says so
    by not calling it off the scale; a spike far above the running current is off it."""
    from types import SimpleNamespace

    from switch_casadi.plotting import _zoom_on_running_current
    t = np.linspace(0.0, 5.0, 501)
    events = SimpleNamespace(closed_at=4.0, motor_off_at=4.05, switched_on_at=1.0)
    for spike, expected in ((19.4, "peak 19.4 A"), (42.0, "peak 42.0 A off this scale")):
        current = np.where(t < 1.0, 0.0, 18.0 + 0.5 * np.sin(7 * t))
        current[110] = spike
        res = type("Run", (), {"t": t, "events": events, "__getitem__": lambda self, name, c=current: c})()
        fig, ax = plt.subplots()
        _zoom_on_running_current(ax, res)
        lo, hi = ax.get_ylim()
        assert (lo <= spike <= hi) == ("off" not in expected)
        assert ax.texts[0].get_text().endswith(expected)
        plt.close(fig)


def test_pole_zero_ticks_read_as_numbers():
    from switch_casadi.analysis.plots import pole_zero_figure, symlog_label
    assert [symlog_label(x) for x in (0.0, -1.0, 10.0, -0.01, 1e3, -1e9, 1e-3)] == [
        "0", "\u22121", "10", "\u22120.01", "1000", "$-10^{9}$", "$10^{-3}$"]
    fig = pole_zero_figure([-2e9, -600.0 + 300j, -600.0 - 300j, -1.0, -1e-5])
    fig.canvas.draw()
    labels = [tick.get_text() for tick in fig.axes[0].get_xticklabels()]
    assert "\u22121" in labels and not any("10^{0}" in text for text in labels)
    plt.close(fig)


def test_reverse_throw_is_labelled_by_its_closing_blade():
    from switch_casadi import SwitchModel, simulate
    res = simulate(SwitchModel(n_elements=4), direction="reverse", t_step=0.2, t_end=4.0, dt=0.01)
    fig = throw_figure(res)
    labels = {line.get_label(): line for line in fig.axes[0].lines}
    assert {"toe A (opening)", "toe B (closing)", "stock rail (toe B)"} <= set(labels)
    assert labels["stock rail (toe B)"].get_ydata()[0] == 0.0 and "toe A (closing)" not in labels
    plt.close(fig)


def test_deflection_figure_eleven_colours_and_visible_markers():
    z = np.linspace(0, 9.21, 21)
    curves = [(f"{P}N", kind, z, P * z**2, P * z**2) for P in range(0, 1001, 100) for kind in ("uniform", "tapered")]
    fig = deflection_figure(curves, "test")
    ax = fig.axes[0]
    case_lines = [line for line in ax.lines if line.get_linestyle() == "-"]
    colours = {to_hex(line.get_color()) for line in case_lines}
    assert len(case_lines) == 11 and len(colours) == 11
    style_legend = ax.get_legend()
    markers = {h.get_marker(): h.get_markersize() for h in style_legend.legend_handles}
    assert markers["."] >= 6 and markers["x"] >= 6
    plt.close(fig)


def test_bode_titles_in_words_and_magnitude_units():
    import control as ct

    from switch_casadi.analysis.plots import bode_figure
    sys_ = ct.ss([[-1.0]], [[1.0]], [[1.0], [2.0]], [[0.0], [0.0]], inputs=["act0_voltage"],
                 outputs=["toe_a", "current"])
    fig = bode_figure(sys_)
    titles = [ax.get_title() for ax in fig.axes[:2]]
    assert titles == ["motor voltage \u2192 toe A position", "motor voltage \u2192 motor current"]
    assert fig.axes[0].get_ylabel() == "magnitude [dB re 1 m/V]" and "A/V" in fig.axes[1].get_ylabel()
    plt.close(fig)


def test_recordings_overlaid(tmp_path):
    from switch_casadi.errors import OutputError
    from switch_casadi.recording import read_recording
    (tmp_path / "a.csv").write_text("t [s],toe_a [m],current [A]\n0,0,0\n1,0.01,1\n")
    (tmp_path / "b.csv").write_text("t [ms],toe_a [mm]\n0,0\n500,4\n1000,9\n")
    runs = [(p.name, read_recording(p)) for p in (tmp_path / "a.csv", tmp_path / "b.csv")]
    fig = recordings_figure(runs, ["toe_a", "current"])
    toe, current = fig.axes
    assert len(toe.lines) == 2 and len(current.lines) == 1 and toe.get_ylabel() == "toe A position [mm]"
    np.testing.assert_allclose(toe.lines[1].get_ydata(), [0, 4, 9])    # mm read, m kept, mm shown
    with pytest.raises(OutputError, match=r"extension '\.xyz'"):
        save_figure(fig, tmp_path / "f.xyz")
    save_figure(fig, tmp_path / "f.svg")
    assert (tmp_path / "f.svg").read_text().lstrip().startswith("<?xml")
    plt.close(fig)
