import functools
import math

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchParameters
from switch_casadi.supervisor import (
    LOOKAHEAD,
    NO_LOAD_MARGIN,
    PREDICTION_MARGIN,
    PREDICTION_SLACK,
    STEP_RANGE_V,
    SUPPLY_RANGE_V,
    Supervisor,
    VoltageProfile,
    _interpolator,
    as_profile,
    check_supply,
    constant,
    first_crossing,
    sampled,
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


# ------------------------------------------------------------------------------------ supply checks
@pytest.mark.parametrize("value,allowed,message", [
    ("12 V", SUPPLY_RANGE_V, "voltage = '12 V' must be a finite number of volts"),
    (float("inf"), SUPPLY_RANGE_V, "voltage = inf must be a finite number of volts"),
    (1000.5, SUPPLY_RANGE_V, "voltage = 1000.5 V is outside the allowed range [-1000, 1000] V"),
    (-1000.5, SUPPLY_RANGE_V, "voltage = -1000.5 V is outside the allowed range [-1000, 1000] V"),
    (-5.0, STEP_RANGE_V, "voltage = -5 V is outside the allowed range [0, 1000] V"),
])
def test_check_supply_names_the_value_and_the_range(value, allowed, message):
    with pytest.raises(ParameterError) as err:
        check_supply(value, allowed=allowed)
    assert str(err.value) == message


def test_profile_arrays_are_floats():
    profile = VoltageProfile([0, 1, 1], [0, 0, 120])
    assert profile.times.dtype == np.float64 and profile.values.dtype == np.float64


def test_a_knot_at_the_limit_does_not_hide_a_later_bad_one():
    with pytest.raises(ParameterError, match=r"^voltage profile at t = 2 s = 1200 V is outside"):
        VoltageProfile([0.0, 1.0, 2.0], [1000.0, 0.0, 1200.0])
    with pytest.raises(ParameterError, match=r"^voltage profile at t = 2 s = -1200 V is outside"):
        VoltageProfile([0.0, 1.0, 2.0], [-1000.0, 0.0, -1200.0])


def test_supply_range_edges_are_allowed():
    assert [check_supply(v) for v in (-1000, 1000, 0)] == [-1000.0, 1000.0, 0.0]
    assert check_supply(0, "the step", STEP_RANGE_V) == 0.0 and check_supply(1000.0, allowed=STEP_RANGE_V) == 1000.0
    profile = VoltageProfile([0.0, 1.0], [-1000.0, 1000.0])   # both limits as knots
    assert profile.value_right(0.5) == 0.0 and profile.description == "piecewise-linear"


@pytest.mark.parametrize("times,values,message", [
    ([], [], "times and values must be 1-D arrays of the same length"),
    ([[0.0, 1.0]], [[0.0, 1.0]], "times and values must be 1-D arrays of the same length"),
    ([0.0, 1.0], [0.0], "times and values must be 1-D arrays of the same length"),
    ([0.0, np.nan], [0.0, 1.0], "times and values must be finite"),
    ([0.0, 1.0], [0.0, np.inf], "times and values must be finite"),
    ([0.0, 2.0, 1.0], [0.0, 1.0, 1.0], "times must not decrease"),
])
def test_bad_profile_arrays(times, values, message):
    with pytest.raises(ParameterError) as err:
        VoltageProfile(times, values)
    assert str(err.value) == f"voltage profile: {message}"


def test_a_profile_out_of_range_names_its_first_bad_knot():
    with pytest.raises(ParameterError) as err:
        VoltageProfile([0.0, 1.0, 2.0, 3.0], [0.0, 100.0, 1200.0, -1500.0])
    assert str(err.value) == "voltage profile at t = 2 s = 1200 V is outside the allowed range [-1000, 1000] V"
    with pytest.raises(ParameterError, match="at t = 3 s = -1500 V"):
        VoltageProfile([0.0, 3.0], [0.0, -1500.0])


def test_switch_on_time_of_ramps_steps_and_constants():
    """Switch-on is where the supply leaves 0 V: the start of a ramp (its knot at 0 V), a step's jump, the
    first knot of a profile that is never 0 V; never for an all-zero profile."""
    assert VoltageProfile([0.0, 1.0], [0.0, 100.0]).switch_on_time() == 0.0   # a ramp from the first knot
    assert VoltageProfile([0.5, 1.0], [0.0, 100.0]).switch_on_time() == 0.5
    assert VoltageProfile([0.5, 1.0, 3.0], [0.0, 0.0, 100.0]).switch_on_time() == 1.0
    assert VoltageProfile([0.25, 2.0], [30.0, 30.0]).switch_on_time() == 0.25
    assert constant(50.0).switch_on_time() == 0.0 and constant(0.0).switch_on_time() == math.inf
    assert VoltageProfile([0.0, 2.0], [0.0, 0.0]).switch_on_time() == math.inf


def test_constant_step_and_sampled_profiles():
    c = constant(-40.0)
    assert c.times.tolist() == [0.0] and c.values.tolist() == [-40.0] and c.description == "constant -40 V"
    s = step(110.0, 2.5)
    assert s.times.tolist() == [0.0, 2.5, 2.5] and s.values.tolist() == [0.0, 0.0, 110.0]
    assert s.description == "110 V step at 2.5 s"
    assert s.pieces(0.0, 4.0) == [(0.0, 2.5, 0.0, 0.0), (2.5, 4.0, 110.0, 0.0)]

    def ramp(t):
        return 3.0 * t

    r = sampled(ramp, 2.0, 0.5)
    assert r.times.tolist() == [0.0, 0.5, 1.0, 1.5, 2.0] and r.values.tolist() == [0.0, 1.5, 3.0, 4.5, 6.0]
    assert r.description == "sampled ramp"
    assert sampled(functools.partial(max, 2.0), 1.0, 0.5).description == "sampled function"   # no __name__
    assert sampled(lambda t: np.array([7.0]), 1.0, 0.5).values.tolist() == [7.0, 7.0, 7.0]   # a 1-element array


def test_a_voltage_function_must_return_one_number():
    def twin(t):
        return [1.0, 2.0]

    def label(t):
        return "on"

    with pytest.raises(ParameterError) as err:
        sampled(twin, 1.0, 0.5)
    assert str(err.value) == ("voltage function 'twin' returned an array of shape (2,) at t = 0 s; it must return "
                              "one number (V) for one time (s)")
    with pytest.raises(ParameterError, match=r"voltage function 'label' returned 'on' at t = 0 s"):
        sampled(label, 1.0, 0.5)
    with pytest.raises(ParameterError, match=r"returned None at t = 0\.5 s"):
        sampled(lambda t: None if t > 0 else 1.0, 1.0, 0.5)
    nameless = functools.partial(twin)       # no __name__: the message shows the callable itself
    with pytest.raises(ParameterError, match=r"^voltage function functools\.partial\(<function "):
        sampled(nameless, 1.0, 0.5)


def test_as_profile_of_numbers_and_knots():
    """A number is a step at t_step (a constant at t_step = 0) within 0-1000 V; a step that would come at or
    after the end is refused unless it is 0 V; knots of unequal length are refused, not truncated."""
    assert as_profile(120.0, 0.0, 6.0, 1e-3).description == "constant 120 V"
    assert as_profile(120.0, 0.5, 6.0, 1e-3).description == "120 V step at 0.5 s"
    assert as_profile(0.0, 7.0, 6.0, 1e-3).switch_on_time() == math.inf
    with pytest.raises(ParameterError) as err:
        as_profile(120.0, 6.0, 6.0, 1e-3)
    assert str(err.value) == ("t_step = 6 s is not before t_end = 6 s: the 120 V step never happens and no throw is "
                              "simulated (to simulate rest only, use voltage = 0)")
    with pytest.raises(ParameterError, match=r"^voltage = -5 V is outside the allowed range \[0, 1000\] V$"):
        as_profile(-5.0, 1.0, 6.0, 1e-3)
    with pytest.raises(ParameterError) as err:
        as_profile([(0.0, 0.0), (1.0, 100.0, 5.0)], 1.0, 6.0, 1e-3)
    assert str(err.value) == ("voltage = [(0.0, 0.0), (1.0, 100.0, 5.0)]: give a number (V), a VoltageProfile, "
                              "[(t, V), ...] knots, or a function of time")
    knots = as_profile([(0.0, 0.0), (1.0, 100.0)], 1.0, 6.0, 1e-3)
    assert knots.times.tolist() == [0.0, 1.0] and knots.values.tolist() == [0.0, 100.0]
    same = step(5.0, 1.0)
    assert as_profile(same, 3.0, 2.0, 1.0) is same


# ------------------------------------------------------------------------------------ the supervisor
def test_supervisor_defaults_and_obstacles():
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    assert (sup.direction.name, sup.gap, sup.obstacles, sup.events.started_at) == ("normal", "gap_a", {}, 0.0)
    assert sup.scheduled_off == (1.0 + p.throw_timeout, "timeout") and sup.events.direction == "normal"
    both = Supervisor(SwitchParameters(obstruction_gap=0.004, obstruction_gap_b=0.006), step(120.0, 1.0),
                      started_at=0.5)
    assert both.obstacles == {"gap_a": 0.004, "gap_b": 0.006} and both.watched == ("gap_a", "current", "gap_b")
    assert both.events.started_at == 0.5
    # the no-load prediction uses |V| at switch-on: a negative supply predicts the same speed
    neg = Supervisor(p, VoltageProfile([0.0, 1.0, 1.0], [0.0, 0.0, -120.0]))
    assert neg._no_load_speed == pytest.approx(120.0 / p.K_e * p.screw_ratio)
    off = Supervisor(p, constant(0.0))
    assert off._no_load_speed == 0.0 and off.events.switched_on_at == math.inf


def test_the_first_obstacle_met_is_the_one_recorded():
    """Obstacles in both gaps: the contact is the earlier of the two crossings, whichever gap it is in."""
    p = SwitchParameters(obstruction_gap=0.004, obstruction_gap_b=0.006)
    sup = Supervisor(p, step(120.0, 1.0))
    # gap_a reaches 4 mm at 1.75 s; gap_b reaches 6 mm at 1.5 s
    sup.observe(np.array([1.0, 2.0]), np.array([0.01, 0.002]), np.zeros(2), others={"gap_b": np.array([0.008, 0.004])})
    assert sup.events.obstruction_contact_at == pytest.approx(1.5) and sup._blocked_by == "gap_b"
    late = Supervisor(p, step(120.0, 1.0))   # now gap_a first (1.5 s; gap_b at 1.8 s)
    late.observe(np.array([1.0, 2.0]), np.array([0.005, 0.003]), np.zeros(2), others={"gap_b": np.array([0.01, 0.005])})
    assert late.events.obstruction_contact_at == pytest.approx(1.5) and late._blocked_by == "gap_a"


def test_a_toe_resting_on_the_obstacle_is_not_released():
    """Release is the gap opening past the obstacle (gap > its level): a sample exactly at the level is
    still contact."""
    p = SwitchParameters(obstruction_gap=0.005)
    sup = Supervisor(p, step(120.0, 1.0))
    sup.observe(np.array([3.0, 3.25, 3.5, 3.75]), np.array([0.006, 0.005, 0.005, 0.007]), np.zeros(4))
    assert sup.events.obstruction_contact_at == 3.25 and sup.events.obstruction_released_at == 3.5
    stays = Supervisor(p, step(120.0, 1.0))
    stays.observe(np.array([3.0, 3.5]), np.array([0.006, 0.004]), np.zeros(2))
    stays.observe(np.array([3.5, 4.0]), np.array([0.004, 0.005]), np.zeros(2))
    assert stays.events.obstruction_contact_at == pytest.approx(3.25) and stays.events.obstruction_released_at is None


def test_closure_already_reached_at_the_first_sample():
    """The first sample is already closed: closure at that sample, landing speed unknown (NaN)."""
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    off = sup.observe(np.array([4.0, 4.5]), np.array([-0.001, -0.001]), np.zeros(2))
    assert sup.events.closed_at == 4.0 and sup.events.detected_at == 4.0 and math.isnan(sup.events.landing_speed_m_s)
    assert off == (4.0 + p.cutoff_delay, "end of stroke")


def test_cut_off_at_the_last_sample_is_reported():
    """A cut-off exactly at the last sample is inside the samples (<=): the caller stops there."""
    p = SwitchParameters()
    assert Supervisor(p, step(120.0, 1.0)).observe(np.array([10.5, 11.0]), np.array([0.1, 0.1]), np.zeros(2)) \
        == (11.0, "timeout")
    assert Supervisor(p, step(120.0, 1.0)).observe(np.array([10.0, 10.75]), np.array([0.1, 0.1]), np.zeros(2)) \
        is None


def test_events_after_an_earlier_cut_off_are_not_recorded():
    """Samples past the timeout were computed with the motor wrongly on: a detection or closure found only
    there is dropped; one exactly at the cut-off is kept."""
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    off = sup.observe(np.array([10.5, 11.5]), np.array([0.0065, -0.0035]), np.zeros(2))   # 10 mm/s
    assert off == (11.0, "timeout") and sup.events.closed_at is None      # closure at 11.15 s: dropped
    assert sup.events.detected_at == pytest.approx(10.75)
    late = Supervisor(p, step(120.0, 1.0))
    late.observe(np.array([10.5, 11.5]), np.array([0.006, 0.0035]), np.zeros(2))   # detection at 11.3 s
    assert late.events.detected_at is None and late.events.closed_at is None

    def at_cut_off(k, signal, level):   # an integrator putting the detection exactly at the timeout
        return 11.0, -0.01

    edge = Supervisor(p, step(120.0, 1.0))
    edge.observe(np.array([10.5, 11.5]), np.array([0.005, 0.003]), np.zeros(2), locate=at_cut_off)
    assert edge.events.detected_at == 11.0


@pytest.mark.parametrize("direction,sign", [("normal", 1.0), ("reverse", -1.0)])
def test_overload_trip_crossings(direction, sign):
    """The trip acts on |current|: a crossing of the limit inside the samples is interpolated on the
    current's own sign; one before the trip arms (switch-on + blanking = 1.5 s) trips when it arms; a
    current over the limit at the first sample of a call trips there."""
    p = SwitchParameters()

    def trip_of(t, current):
        sup = Supervisor(p, step(120.0, 1.0), direction)
        return sup.observe(np.array(t), np.full(len(t), 0.1), sign * np.array(current))

    assert trip_of([2.0, 2.5], [10.0, 50.0]) == (pytest.approx(2.25), "overload trip")      # 30 A at 2.25 s
    assert trip_of([1.2, 1.7], [10.0, 50.0]) == (1.5, "overload trip")       # crossed at 1.45 s, armed at 1.5 s
    assert trip_of([1.0, 1.5], [45.0, 45.0]) == (1.5, "overload trip")       # a sample exactly at arming
    assert trip_of([2.0, 2.5], [40.0, 10.0]) == (2.0, "overload trip")       # over at the first sample
    assert trip_of([2.0, 2.5], [29.9, 29.9]) is None
    assert trip_of([2.0, 2.5], [-40.0, 0.0]) == (2.0, "overload trip")      # and so does the other sign


def test_trip_before_closure_wins():
    """A trip earlier than closure + cut-off delay is the cut-off; closure is still recorded up to it."""
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    off = sup.observe(np.array([3.0, 3.5]), np.array([0.002, -0.002]), np.array([20.0, 40.0]))
    assert sup.events.closed_at == pytest.approx(3.25) and off == (pytest.approx(3.25), "overload trip")


def test_horizon_branches():
    """Before switch-on the no-load prediction starts at switch-on (not at the last sample); after switch-on
    with the toe still at rest it starts at the last sample; a toe moving away, or already past the rail,
    looks LOOKAHEAD ahead of the last sample; every prediction stops at the timeout; the toe's speed is
    taken over the last RATE_WINDOW (10 ms), and from two samples when they are further apart."""
    p = SwitchParameters()
    no_load = 120.0 / p.K_e * p.screw_ratio
    early = Supervisor(p, step(120.0, 1.0))
    early.observe(np.array([0.2, 0.6]), np.array([0.1, 0.1]), np.zeros(2))
    assert early.horizon() == pytest.approx(1.0 + 0.1 / no_load * (1 + NO_LOAD_MARGIN) + p.cutoff_delay)
    still = Supervisor(p, step(120.0, 1.0))
    still.observe(np.array([1.0, 1.2]), np.array([0.1, 0.1]), np.zeros(2))
    assert still.horizon() == pytest.approx(1.2 + 0.1 / no_load * (1 + NO_LOAD_MARGIN) + p.cutoff_delay)
    away = Supervisor(p, VoltageProfile([0.0, 1.0, 2.0], [0.0, 0.0, 120.0]))   # no no-load prediction (0 V)
    away.observe(np.array([1.0, 1.2]), np.array([0.1, 0.11]), np.zeros(2))
    assert away.horizon() == pytest.approx(1.2 + LOOKAHEAD)
    past = Supervisor(p, step(120.0, 1.0))
    past._motion = (3.0, -0.001, -0.01)    # past the rail without a recorded closure: look ahead
    assert past.horizon() == pytest.approx(3.0 + LOOKAHEAD)
    late = Supervisor(p, VoltageProfile([0.0, 1.0, 2.0], [0.0, 0.0, 120.0]))
    late.observe(np.array([10.7, 10.8]), np.array([0.1, 0.1]), np.zeros(2))
    assert late.horizon() == pytest.approx(1.0 + p.throw_timeout)      # 10.8 + 0.5 capped at 11
    closing = Supervisor(p, step(120.0, 1.0))
    closing.observe(np.array([10.5, 10.9]), np.array([0.1, 0.08]), np.zeros(2))   # 4 s to go at 50 mm/s
    assert closing.horizon() == pytest.approx(1.0 + p.throw_timeout)
    coarse = Supervisor(p, step(120.0, 1.0))
    coarse.observe(np.array([1.5, 2.0]), np.array([0.1, 0.08]), np.zeros(2))   # 40 mm/s between two samples
    assert coarse.horizon() == pytest.approx(2.0 + 2.0 * (1 + PREDICTION_MARGIN) + PREDICTION_SLACK + p.cutoff_delay)
    # decelerating: 60 mm/s until 1.995 s, then 20 mm/s, sampled every 1.5 ms up to 2.0 s; the samples in the
    # last 10 ms start at 1.991 s: (0.004 * 60 + 0.005 * 20) mm / 9 ms (the last two samples alone: 20 mm/s)
    t = 2.0 - 0.0015 * np.arange(70)[::-1]
    gap = 0.1 - 0.06 * (t - 1.9) + 0.04 * np.clip(t - 1.995, 0.0, None)
    fine = Supervisor(p, step(120.0, 1.0))
    fine.observe(t, gap, np.zeros_like(t))
    speed = (0.004 * 0.06 + 0.005 * 0.02) / 0.009
    assert fine.horizon() == pytest.approx(2.0 + gap[-1] / speed * (1 + PREDICTION_MARGIN) + PREDICTION_SLACK
                                           + p.cutoff_delay, rel=1e-9)
    # a cut-off between the samples of a call (not only at its second sample) is reported
    assert Supervisor(p, step(120.0, 1.0)).observe(np.array([10.5, 10.8, 11.2]), np.full(3, 0.1), np.zeros(3)) \
        == (11.0, "timeout")


def test_first_crossing_of_recorded_samples():
    t = np.array([0.0, 1.0, 2.0])
    assert first_crossing(t, np.array([-2.0, -1.0, 1.0])) == pytest.approx(1.5)
    assert first_crossing(t, np.array([0.0, 1.0, 2.0])) == 0.0
    assert first_crossing(t, np.array([0.5, 1.0, 1.5])) == 0.0      # already reached at the first sample
    assert first_crossing(t, np.array([-1.0, -1.0, -0.5])) is None


def test_a_current_exactly_at_the_limit_trips():
    """The trip is |current| >= trip_current: a sample exactly at 30 A trips (at that sample, by
    interpolation), 29.99 A does not."""
    p = SwitchParameters()
    assert Supervisor(p, step(120.0, 1.0)).observe(np.array([2.0, 2.5]), np.full(2, 0.1), np.array([10.0, 30.0])) \
        == (2.5, "overload trip")
    assert Supervisor(p, step(120.0, 1.0)).observe(np.array([2.0, 2.5]), np.full(2, 0.1), np.array([10.0, 29.99])) \
        is None


@pytest.mark.parametrize("current", [30.0, 30.5, 45.0])
def test_locate_is_not_asked_without_a_crossing(current):
    """A current already at or over the limit at the sample before the first armed one has no crossing between
    them to locate: the trip is at the arming (1.5 s), without calling locate."""
    p = SwitchParameters()

    def locate(k, signal, level):
        raise AssertionError(f"locate({k}, {signal!r}, {level}) called without a crossing")

    sup = Supervisor(p, step(120.0, 1.0))
    off = sup.observe(np.array([1.2, 1.7]), np.full(2, 0.1), np.array([current, 50.0]), locate=locate)
    assert off == (1.5, "overload trip")


def test_landing_speed_is_the_approach_speed():
    """A gap that reaches 0 exactly at a sample closes there, and the toe lands with the speed it arrived at
    (the samples before the rail), not the one it rebounds or presses on with."""
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    sup.observe(np.array([3.0, 3.5, 4.0]), np.array([0.02, 0.0, -0.0005]), np.zeros(3))
    assert sup.events.closed_at == 3.5 and sup.events.landing_speed_m_s == pytest.approx(0.04)


@pytest.mark.parametrize("rate", [0.0, -0.01])
def test_horizon_of_a_toe_at_the_rail(rate):
    """A toe exactly at its rail (gap 0) with no closure recorded yet has nothing left to predict: the
    supervisor looks LOOKAHEAD ahead."""
    sup = Supervisor(SwitchParameters(), step(120.0, 1.0))
    sup._motion = (3.0, 0.0, rate)
    assert sup.horizon() == pytest.approx(3.0 + LOOKAHEAD)


def test_events_past_an_earlier_cut_off_include_the_obstacle():
    """An obstacle contact, or its release, found only in samples past the timeout (11 s) is dropped; before
    the contact, samples without one record nothing."""
    p = SwitchParameters(obstruction_gap=0.005)
    sup = Supervisor(p, step(120.0, 1.0))
    sup.observe(np.array([10.0, 10.5]), np.array([0.01, 0.008]), np.zeros(2))    # not yet on the stone
    assert sup.events.obstruction_contact_at is None and sup._blocked_by is None
    sup.observe(np.array([10.5, 11.5]), np.array([0.008, 0.004]), np.zeros(2))   # reaches it at 11.25 s
    assert sup.events.obstruction_contact_at is None
    on = Supervisor(p, step(120.0, 1.0))
    on.observe(np.array([10.0, 10.5]), np.array([0.006, 0.004]), np.zeros(2))    # on the stone at 10.25 s
    on.observe(np.array([10.5, 11.5]), np.array([0.004, 0.0055]), np.zeros(2))   # leaves it at 11.17 s
    assert on.events.obstruction_contact_at == pytest.approx(10.25) and on.events.obstruction_released_at is None
    later = Supervisor(p, step(120.0, 1.0))
    later.observe(np.array([3.0, 3.5]), np.array([0.006, 0.004]), np.zeros(2))
    later.observe(np.array([4.0, 4.5]), np.array([0.006, 0.007]), np.zeros(2))   # already off it at 4.0 s
    assert later.events.obstruction_released_at == 4.0


def test_record_without_locate_interpolates():
    """record() alone (a recording, no integrator): detection and closure by linear interpolation."""
    p = SwitchParameters()
    sup = Supervisor(p, step(120.0, 1.0))
    sup.record(np.array([3.0, 3.5, 4.0]), np.array([0.01, 0.002, -0.002]))
    assert sup.events.detected_at == pytest.approx(3.375) and sup.events.closed_at == pytest.approx(3.75)
    assert sup.events.landing_speed_m_s == pytest.approx(0.008)
