import pytest
from switch_casadi_controllers.reduced import ReducedModel, effective_friction, validate

from switch_casadi.model import SwitchModel
from switch_casadi.parameters import SwitchParameters


def test_no_load_speed_is_physics_md_figure():
    # physics.md: 120 V / K_e = 419 rad/s, /15 x 8 mm/2 pi = 35.6 mm/s at the toe
    assert ReducedModel().c.no_load_speed(120.0) == pytest.approx(0.0356, abs=2e-4)


def test_effective_friction_is_a_fraction_of_mu_m_g():
    p = SwitchParameters()
    ratio = effective_friction(p) / (p.mu * p.mass * p.g)
    assert 0.3 < ratio < 0.5       # uniform cantilever 3/8; the taper moves mass toward the heel


def test_reduced_model_matches_the_full_throw():
    model = SwitchModel(n_elements=10)
    v = validate(model, ReducedModel(model.params, 10))
    assert abs(v["closure_error_s"]) < 0.03
    assert v["max_toe_error_m"] < 1e-3
    assert v["peak_current_reduced_A"] == pytest.approx(v["peak_current_full_A"], rel=0.02)
