import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchParameters
from switch_casadi.supervisor import LOOKAHEAD, Supervisor, VoltageProfile, _first_crossing, as_profile, step


def test_step_profile_pieces():
    prof = step(120.0, 1.0)
    assert prof.pieces(0.0, 3.0) == [(0.0, 1.0, 0.0, 0.0), (1.0, 3.0, 120.0, 0.0)]
    assert prof.value_left(1.0) == 0.0 and prof.value_right(1.0) == 120.0
    assert prof.switch_on_time() == 1.0


def test_ramp_profile():
    prof = VoltageProfile([0.0, 1.0, 2.0], [0.0, 0.0, 100.0])
    assert prof.pieces(0.0, 3.0)[1] == (1.0, 2.0, 0.0, pytest.approx(100.0))
    assert prof.value_right(1.5) == pytest.approx(50.0)
    assert prof.switch_on_time() == 1.0


def test_callable_is_sampled():
    prof = as_profile(lambda t: 10 * t, 0.0, 1.0, 0.25)
    assert prof.times.tolist() == [0, 0.25, 0.5, 0.75, 1.0] and prof.value_right(0.6) == pytest.approx(6.0)


@pytest.mark.parametrize("spec,match", [("120", "give a number"), (float("nan"), "finite"),
                                        ([(1.0, 2.0), (0.5, 1.0)], "must not decrease")])
def test_bad_profiles(spec, match):
    with pytest.raises(ParameterError, match=match):
        as_profile(spec, 1.0, 6.0, 1e-3)


def test_first_crossing_interpolates():
    assert _first_crossing(np.array([0.0, 1.0, 2.0]), np.array([-2.0, -1.0, 1.0])) == pytest.approx(1.5)
    assert _first_crossing(np.array([0.0, 1.0]), np.array([-1.0, -1.0])) is None


def test_supervisor_rules():
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    assert sup.observe(np.array([3.0, 3.5]), np.array([0.01, 0.003]), np.zeros(2)) is None
    assert sup.events.detected_at == pytest.approx(3.0 + 0.5 * 6 / 7) and sup.events.closed_at is None
    off = sup.observe(np.array([3.5, 4.0]), np.array([0.003, -0.001]), np.zeros(2))
    assert sup.events.closed_at == pytest.approx(3.875)
    assert off == (pytest.approx(3.875 + p.cutoff_delay), "end of stroke")
    trip = Supervisor(p, step(120.0, 1.0))   # inrush inside the blanking time does not trip
    assert trip.observe(np.array([1.0, 1.1]), np.array([0.1, 0.1]), np.array([0.0, 45.0])) is None
    off = trip.observe(np.array([2.0, 2.5]), np.array([0.1, 0.1]), np.array([10.0, 50.0]))
    assert off == (pytest.approx(2.25), "overload trip")
    timeout = Supervisor(p, step(120.0, 1.0)).observe(np.array([10.9, 11.2]), np.array([0.1, 0.1]), np.zeros(2))
    assert timeout == (pytest.approx(1.0 + p.throw_timeout), "timeout")


def test_horizon_predicts_the_cut_off():
    """The supervisor sizes the integrator's calls: a look ahead at switch-on, then the closure
    extrapolated from the toe's speed (plus the cut-off delay and a margin), then the cut-off itself."""
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    assert sup.horizon() == pytest.approx(1.0 + LOOKAHEAD)
    t = np.linspace(1.5, 2.0, 501)
    sup.observe(t, 0.1 - 0.04 * (t - 1.5), np.zeros_like(t))   # closing at 40 mm/s, 80 mm to go at 2.0 s
    expected = 2.0 + 2.0 * 1.02 + p.cutoff_delay + 5e-3
    assert sup.horizon() == pytest.approx(expected, rel=1e-6)
    sup.observe(np.array([2.0, 4.0]), np.array([0.08, -0.0008]), np.zeros(2))
    assert sup.horizon() == pytest.approx(sup.events.closed_at + p.cutoff_delay)
    stalled = Supervisor(p, step(120.0, 1.0))
    stalled.observe(np.array([10.0, 10.5]), np.array([0.05, 0.05]), np.zeros(2))
    assert stalled.horizon() == pytest.approx(1.0 + p.throw_timeout)   # never past the timeout
