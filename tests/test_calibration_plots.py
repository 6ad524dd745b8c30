"""Figures of a calibration: bounded in size however many recordings and signals, axes in units."""

from types import SimpleNamespace

import numpy as np

from switch_casadi.calibration.plots import MAX_INCHES, correlation_figure, fit_figure, parameter_unit, profile_figure
from switch_casadi.calibration.replay import MeasuredThrow
from switch_casadi.calibration.supply import SupplyProfile

SIGNALS = {"current": "A", "toe_a": "m", "toe_b": "m", "actuator_force": "N"}


def _result_and_throws(recordings: int, parameters: int):
    t = np.linspace(0.0, 1.0, 50)
    throws = [MeasuredThrow(f"rec{r}.csv", t, {s: np.sin(t + r) for s in SIGNALS}, {s: 0.1 for s in SIGNALS},
                            SupplyProfile(np.array([0.0, 1.0]), np.array([0.0, 0.0]), None, 0.1), dict(SIGNALS))
              for r in range(recordings)]
    names = [f"offset:toe_{i}" for i in range(parameters)]             # long names: a long title
    result = SimpleNamespace(fitted=[{s: np.sin(t + r) for s in SIGNALS} for r in range(recordings)],
                             noise={s: 0.1 for s in SIGNALS}, estimates={n: 1.0 for n in names}, names=names,
                             correlation=np.eye(parameters), unidentifiable=[])
    return result, throws


def test_figures_stay_within_the_size_limit(tmp_path):
    from PIL import Image

    from switch_casadi.plotting import save_figure
    result, throws = _result_and_throws(recordings=2, parameters=14)    # uncapped: 8.4 x 18.4 and 19.3 x 15.8 in
    for k, fig in enumerate((fit_figure(result, throws), correlation_figure(result))):
        assert max(fig.get_size_inches()) <= MAX_INCHES
        save_figure(fig, tmp_path / f"{k}.png")
        assert max(Image.open(tmp_path / f"{k}.png").size) <= 2000      # as written, labels and title included


def test_profile_axes_carry_units():
    profiles = {name: {"values": np.array([1.0, 2.0, 3.0]), "delta_chi2": np.array([4.0, 0.0, 4.0]),
                       "wald_ci95": (1.2, 2.8)} for name in ("R_m", "offset:current")}
    fig = profile_figure(profiles)
    assert [ax.get_xlabel() for ax in fig.axes] == ["R_m [ohm]", "offset:current [A]"]
    assert fig.axes[0].get_ylabel() == "delta chi^2 [-]"
    assert parameter_unit("gain:toe_a") == "-" and parameter_unit("I") == "m^4"
