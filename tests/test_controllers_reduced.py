import pytest
from switch_casadi_controllers.reduced import ReducedModel, effective_friction, validate

from switch_casadi.model import SwitchModel
from switch_casadi.parameters import SwitchParameters


def test_no_load_speed_is_the_reference_figure():
    # docs/model.md#reference-figures: 120 V / K_e = 419 rad/s, /15 x 8 mm/2 pi = 35.6 mm/s at the toe
    assert ReducedModel().c.no_load_speed(120.0) == pytest.approx(0.0356, abs=2e-4)


def test_effective_friction_is_a_fraction_of_mu_m_g():
    p = SwitchParameters()
    ratio = effective_friction(p) / (p.mu * p.mass * p.g)
    assert 0.3 < ratio < 0.5       # uniform cantilever 3/8; the taper moves mass toward the heel


@pytest.mark.parametrize("direction", ["normal", "reverse"])
def test_reduced_model_matches_the_full_throw(direction):
    model = SwitchModel(n_elements=10)
    v = validate(model, ReducedModel(model.params, 10), direction=direction)
    assert abs(v["closure_error_s"]) < 0.03
    assert v["max_toe_error_m"] < 1e-3
    assert v["peak_current_reduced_A"] == pytest.approx(v["peak_current_full_A"], rel=0.02)


def test_start_states_are_the_end_positions():
    red = ReducedModel()
    c = red.c
    assert red.start_state("normal").tolist() == [0.0, 0.0, 0.0]
    # at the normal end the linkage carries the bent pair's force: K_b (nut - stroke) = k_pair stroke
    assert red.resting_nut("reverse") == pytest.approx(c.stroke + c.k_pair * c.stroke / c.k_b)
    _, rest = red.frame("reverse")
    assert float(red.toe(red.start_state("reverse"), 0.0, rest)) == pytest.approx(0.0, abs=1e-12)


def test_unknown_direction():
    from switch_casadi.errors import ParameterError
    with pytest.raises(ParameterError, match="direction"):
        ReducedModel().frame("sideways")
