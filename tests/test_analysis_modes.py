"""Blade natural frequencies against Euler-Bernoulli, and the meaning of the drive's poles."""

import numpy as np
import pytest

from switch_casadi.analysis import analytic_blade_modes, blade_modes, linearise, operating_point_moving, pole_meanings


def test_analytic_cantilever_values(params):
    assert analytic_blade_modes(params) == pytest.approx([1.27, 7.98, 22.4], rel=5e-3)  # docs/model.md


def test_uniform_blade_within_one_percent_at_20_elements(params):
    fe = blade_modes(params, 20, tapered=False, n_modes=3)
    assert np.max(np.abs(fe / analytic_blade_modes(params) - 1)) < 0.01


def test_tapered_blade_reference(params):
    assert blade_modes(params, 20, tapered=True) == pytest.approx([1.34, 8.0, 22.4, 43.7], rel=0.01)


def test_drive_poles_have_their_meaning(model, params):
    sys = linearise(model, operating_point_moving(model))
    rows = pole_meanings(model, sys, params)
    assert len(rows) == sys.nstates
    electrical = [r for r in rows if r["meaning"].startswith("electrical")]
    assert len(electrical) == 1 and electrical[0]["hz"] * 2 * np.pi == pytest.approx(params.R_m / params.L_m,
                                                                                       rel=0.1)
    shaft = [r for r in rows if r["shares"]["shaft"] > 0.2 and r["im"] > 0]
    assert shaft and 80 < shaft[0]["hz"] < 140  # docs/model.md#parameters (K_s): near 120 Hz
    assert all(abs(sum(r["shares"].values()) - 1) < 1e-9 for r in rows)
