import pytest
from switch_casadi_controllers.scenarios import SCENARIOS, get

from switch_casadi.errors import ParameterError
from switch_casadi.parameters import SwitchParameters


def test_scenarios_change_the_named_parameters():
    p = SwitchParameters()
    assert SCENARIOS["friction_low"].params(p).mu == pytest.approx(0.5 * p.mu)
    assert SCENARIOS["friction_high"].params(p).mu == pytest.approx(1.5 * p.mu)
    stiff, soft = SCENARIOS["stiff_blade"].params(p), SCENARIOS["soft_blade"].params(p)
    ratios = (stiff.E / p.E, soft.E / p.E)
    assert ratios == pytest.approx((1.2, 0.8))
    assert SCENARIOS["obstruction"].params(p).obstruction_gap == 0.005
    reverse = SCENARIOS["obstruction"].params(p, "reverse")   # in the closing blade's (B's) gap
    assert (reverse.obstruction_gap, reverse.obstruction_gap_b) == (0.0, 0.005)
    assert SCENARIOS["supply_90V"].supply_V == 90.0
    assert not SCENARIOS["obstruction"].expect_closure


def test_get_all_and_unknown():
    assert [s.name for s in get(None)] == list(SCENARIOS)
    assert [s.name for s in get(["all"])] == list(SCENARIOS)
    with pytest.raises(ParameterError, match="unknown"):
        get(["flooded"])
