import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchParameters
from switch_casadi.supervisor import (
    LOOKAHEAD,
    NO_LOAD_MARGIN,
    Supervisor,
    VoltageProfile,
    _interpolator,
    as_profile,
    step,
)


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


def test_interpolator_is_linear_between_samples():
    locate = _interpolator(np.array([0.0, 1.0, 2.0]), {"gap_a": np.array([2.0, 1.0, -1.0])})
    assert locate(2, "gap_a", 0.0) == (pytest.approx(1.5), pytest.approx(-2.0))


def test_supervisor_rules():
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    assert sup.watched == ("gap_a", "current")
    assert sup.observe(np.array([3.0, 3.5]), np.array([0.01, 0.003]), np.zeros(2)) is None
    assert sup.events.detected_at == pytest.approx(3.0 + 0.5 * 6 / 7) and sup.events.closed_at is None
    off = sup.observe(np.array([3.5, 4.0]), np.array([0.003, -0.001]), np.zeros(2))
    assert sup.events.closed_at == pytest.approx(3.875) and sup.events.landing_speed_m_s == pytest.approx(0.008)
    assert off == (pytest.approx(3.875 + p.cutoff_delay), "end of stroke")
    trip = Supervisor(p, step(120.0, 1.0))   # inrush inside the blanking time does not trip
    assert trip.observe(np.array([1.0, 1.1]), np.array([0.1, 0.1]), np.array([0.0, 45.0])) is None
    off = trip.observe(np.array([2.0, 2.5]), np.array([0.1, 0.1]), np.array([10.0, 50.0]))
    assert off == (pytest.approx(2.25), "overload trip")
    timeout = Supervisor(p, step(120.0, 1.0)).observe(np.array([10.9, 11.2]), np.array([0.1, 0.1]), np.zeros(2))
    assert timeout == (pytest.approx(1.0 + p.throw_timeout), "timeout")


def test_trip_of_a_current_already_high_when_the_trip_arms():
    """A current above the limit through the blanking time trips the moment the trip arms; a negative
    current (a reverse throw) trips on its magnitude."""
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0), "reverse")
    off = sup.observe(np.array([1.2, 1.7]), np.array([0.1, 0.1]), np.array([-40.0, -40.0]))
    assert off == (pytest.approx(1.0 + p.trip_blanking), "overload trip")


def test_reverse_throw_watches_blade_b():
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0), "reverse")
    assert sup.gap == "gap_b" and sup.events.direction == "reverse"
    sup.observe(np.array([3.9, 4.0]), np.array([0.002, -0.002]), np.zeros(2))
    assert sup.events.closed_at == pytest.approx(3.95)


def test_locate_gives_the_event_times():
    """Where a locate() is given (simulate: the integrator stepped to the event), its times and rates are used."""
    p = SwitchParameters()
    calls = []

    def locate(k, signal, level):
        calls.append((k, signal, level))
        return 3.9 + level, -0.035

    sup = Supervisor(p, step(120.0, 1.0))
    off = sup.observe(np.array([3.8, 4.0]), np.array([0.005, -0.001]), np.zeros(2), locate=locate)
    assert calls == [(1, "gap_a", p.detection_gap), (1, "gap_a", 0.0)]
    assert sup.events.detected_at == 3.9 + p.detection_gap and sup.events.closed_at == 3.9
    assert sup.events.landing_speed_m_s == 0.035 and off == (pytest.approx(3.9 + p.cutoff_delay), "end of stroke")


def test_obstacle_contact_and_its_end():
    """An obstacle in blade A's gap: contact where the gap reaches it, release where the gap opens again,
    also in a reverse throw (the throw back from a blocked normal throw)."""
    p = SwitchParameters(obstruction_gap=0.005)
    sup = Supervisor(p, step(120.0, 1.0))
    sup.observe(np.array([3.0, 3.2, 3.4]), np.array([0.009, 0.004, 0.006]), np.zeros(3))
    assert sup.events.obstruction_contact_at == pytest.approx(3.16)
    assert sup.events.obstruction_released_at == pytest.approx(3.3)
    back = Supervisor(p, step(120.0, 5.0), "reverse")
    assert back.watched == ("gap_b", "current", "gap_a")
    back.observe(np.array([5.0, 5.5]), np.array([0.095, 0.09]), np.zeros(2), others={"gap_a": np.array([0.005, 0.01])})
    assert back.events.obstruction_contact_at == 5.0 and back.events.obstruction_released_at == pytest.approx(5.0)


def test_horizon_predicts_the_cut_off():
    """The supervisor sizes the integrator's calls: a look ahead at switch-on, the closure from the
    no-load speed before the toe moves, then extrapolated from the toe's speed (plus the cut-off delay
    and a margin), then the cut-off itself."""
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    assert sup.horizon() == pytest.approx(1.0 + LOOKAHEAD)
    sup.observe(np.array([0.5, 1.0]), np.array([0.1, 0.1]), np.zeros(2))   # at rest before switch-on
    no_load = 120.0 / p.K_e * p.screw_ratio                                # 35.6 mm/s at the toe
    assert sup.horizon() == pytest.approx(1.0 + 0.1 / no_load * (1 + NO_LOAD_MARGIN) + p.cutoff_delay)
    t = np.linspace(1.5, 2.0, 501)
    sup.observe(t, 0.1 - 0.04 * (t - 1.5), np.zeros_like(t))   # closing at 40 mm/s, 80 mm to go at 2.0 s
    expected = 2.0 + 2.0 * 1.02 + p.cutoff_delay + 5e-3
    assert sup.horizon() == pytest.approx(expected, rel=1e-6)
    sup.observe(np.array([2.0, 4.0]), np.array([0.08, -0.0008]), np.zeros(2))
    assert sup.horizon() == pytest.approx(sup.events.closed_at + p.cutoff_delay)
    ramp = Supervisor(p, VoltageProfile([0.0, 1.0, 2.0], [0.0, 0.0, 120.0]))   # 0 V at switch-on: no prediction
    ramp.observe(np.array([0.5, 1.0]), np.array([0.1, 0.1]), np.zeros(2))
    assert ramp.horizon() == pytest.approx(1.0 + LOOKAHEAD)
    stalled = Supervisor(p, step(120.0, 1.0))
    stalled.observe(np.array([10.0, 10.5]), np.array([0.05, 0.05]), np.zeros(2))
    assert stalled.horizon() == pytest.approx(1.0 + p.throw_timeout)   # never past the timeout
