"""Property-based tests (hypothesis) of the inputs that have structure: parameter files, voltage
profiles, sweep specifications and result CSVs. Each property is checked against a reference
written here (a direct interpolation loop, a TOML writer, numpy's CSV reader), not against the
code under test."""

import dataclasses
import io
import itertools
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from switch_casadi import ParameterError, SwitchParameters
from switch_casadi.parameters import GROUPS, describe
from switch_casadi.studies.faults import scenario
from switch_casadi.studies.spec import THROW_KEYS, parse_spec
from switch_casadi.supervisor import ThrowEvents, VoltageProfile, as_profile

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FIELDS = {f.name: f for f in dataclasses.fields(SwitchParameters)}
# parameters whose allowed values depend on others (parameters.py's cross-checks)
CROSS_CHECKED = ("length", "planed_length", "z_p1", "z_p2", "z_p3", "stroke", "obstruction_gap", "obstruction_gap_b")


# ----------------------------------------------------------------------------------------- parameters
def _in_range(name, lo=None, hi=None):
    meta = FIELDS[name].metadata
    lo = meta["lo"] if lo is None else lo
    hi = meta["hi"] if hi is None else min(hi, meta["hi"])
    return st.floats(lo, hi, exclude_min=meta["lo_open"] and lo == meta["lo"], allow_nan=False)


@st.composite
def parameter_sets(draw):
    """Any valid parameter set: every field in its range, and the cross-checks of parameters.py met
    (planed length and load positions on the blade, an obstruction inside the stroke)."""
    values = {name: draw(_in_range(name)) for name in FIELDS}
    for name in ("planed_length", "z_p1", "z_p2", "z_p3"):
        values[name] = draw(st.floats(0.0, values["length"]))
    for name in ("obstruction_gap", "obstruction_gap_b"):
        values[name] = draw(st.floats(0.0, values["stroke"], exclude_max=True))
    return SwitchParameters(**values)


@FAST
@given(parameter_sets())
def test_any_valid_parameter_set_survives_a_toml_round_trip(p):
    assert SwitchParameters.from_toml(p.to_toml()) == p


@FAST
@given(st.data())
def test_a_partial_file_sets_its_keys_and_leaves_the_defaults(data):
    rows = [r for r in describe() if r["name"] not in CROSS_CHECKED]
    chosen = data.draw(st.lists(st.sampled_from(rows), min_size=1, max_size=6, unique_by=lambda r: r["name"]))
    values = {r["name"]: data.draw(_in_range(r["name"])) for r in chosen}
    tables = {group: {n: v for n, v in values.items() if FIELDS[n].metadata["group"] == group} for group in GROUPS}
    text = "".join(f"[{g}]\n" + "".join(f"{n} = {v!r}\n" for n, v in t.items()) for g, t in tables.items() if t)
    p = SwitchParameters.from_toml(text)
    for row in describe():
        assert getattr(p, row["name"]) == values.get(row["name"], row["default"])


@st.composite
def out_of_range(draw):
    name = draw(st.sampled_from(sorted(FIELDS)))
    meta = FIELDS[name].metadata
    below = st.floats(max_value=meta["lo"], exclude_max=not meta["lo_open"], allow_nan=False, allow_infinity=True)
    above = st.floats(min_value=meta["hi"], exclude_min=True, allow_nan=False, allow_infinity=True)
    return name, draw(st.one_of(below, above, st.just(math.nan)))


@FAST
@given(out_of_range())
def test_any_out_of_range_value_is_refused_by_name(case):
    name, value = case
    with pytest.raises(ParameterError, match=rf"^{name} = "):
        SwitchParameters(**{name: value})


# ----------------------------------------------------------------------------------------- voltage profiles
@st.composite
def profiles(draw):
    """Knots with gaps of 1 ms .. 2 s or 0 (a jump), values often exactly 0 (a supply still off), else
    1 mV .. 200 V of either sign."""
    n = draw(st.integers(1, 7))
    start = draw(st.floats(0.0, 1.0))
    gaps = draw(st.lists(st.one_of(st.just(0.0), st.floats(1e-3, 2.0)), min_size=n - 1, max_size=n - 1))
    times = [start, *(start + np.cumsum(gaps)).tolist()]
    volts = st.one_of(st.just(0.0), st.floats(1e-3, 200.0), st.floats(-200.0, -1e-3))
    values = draw(st.lists(volts, min_size=n, max_size=n))
    return times, values


def _reference(times, values, t, side):
    """V(t+) ('right') or V(t-) ('left') of the piecewise-linear profile, by walking its segments."""
    if side == "right":
        if t < times[0]:
            return values[0]
        i = max(k for k in range(len(times)) if times[k] <= t)
    else:
        if t <= times[0]:
            return values[0]
        i = max(k for k in range(len(times)) if times[k] < t)
    if i == len(times) - 1:
        return values[-1]
    t0, t1, v0, v1 = times[i], times[i + 1], values[i], values[i + 1]
    return v0 + (v1 - v0) * (t - t0) / (t1 - t0)


@FAST
@given(profiles(), st.floats(0.0, 1.0), st.floats(0.01, 12.0))
def test_pieces_cover_the_interval_and_follow_the_knots(knots, t_start, length):
    times, values = knots
    profile = VoltageProfile(times, values)
    t_end = t_start + length
    pieces = profile.pieces(t_start, t_end)
    assert pieces[0][0] == t_start and pieces[-1][1] == t_end
    for (_, end, _, _), (start, _, _, _) in itertools.pairwise(pieces):
        assert end == start
    for a, b, va, slope in pieces:
        assert not any(a < t < b for t in times)          # no knot inside a piece: one linear law each
        assert va == pytest.approx(_reference(times, values, a, "right"), abs=1e-9)
        assert va + slope * (b - a) == pytest.approx(_reference(times, values, b, "left"), abs=1e-7)
        mid = (a + b) / 2
        assert va + slope * (mid - a) == pytest.approx(_reference(times, values, mid, "right"), abs=1e-7)


@FAST
@given(profiles())
def test_left_and_right_values_at_every_knot(knots):
    times, values = knots
    profile = VoltageProfile(times, values)
    for t in times:
        assert profile.value_right(t) == pytest.approx(_reference(times, values, t, "right"), abs=1e-9)
        assert profile.value_left(t) == pytest.approx(_reference(times, values, t, "left"), abs=1e-9)


@FAST
@given(profiles())
def test_the_supply_is_off_before_switch_on(knots):
    """Zero from the first knot up to switch-on; non-zero just after it (unless the first non-zero
    knot is a pulse of zero length, which never switches anything on)."""
    times, values = knots
    profile = VoltageProfile(times, values)
    on = profile.switch_on_time()
    if not any(values):
        assert on == math.inf
        return
    assert on in times
    for t in np.linspace(times[0], on, 25):
        assert t == on or _reference(times, values, t, "right") == 0.0
    k = next(i for i, v in enumerate(values) if v != 0)
    if all(values[j] != 0 for j in range(k, len(times)) if times[j] == times[k]):
        assert any(_reference(times, values, t, "right") != 0.0 for t in on + np.geomspace(1e-9, 1e-4, 5))


@FAST
@given(st.floats(0.0, 1000.0), st.floats(0.0, 5.0), st.floats(6.0, 10.0))
def test_a_number_is_a_step_at_t_step(voltage, t_step, t_end):
    profile = as_profile(voltage, t_step, t_end, 1e-3)
    assert profile.value_right(t_step) == voltage
    assert profile.value_right(t_end) == voltage
    if t_step > 0:
        assert profile.value_left(t_step) == 0.0 and profile.value_right(t_step / 2) == 0.0


@FAST
@given(profiles())
def test_knots_given_as_pairs_are_that_profile(knots):
    times, values = knots
    profile = as_profile(list(zip(times, values, strict=True)), 1.0, 6.0, 1e-3)
    assert profile.times.tolist() == times and profile.values.tolist() == values


@FAST
@given(st.floats(0.5, 50.0), st.floats(-3.0, 3.0), st.sampled_from([0.01, 0.02, 0.05]))
def test_a_function_is_sampled_every_dt(omega, phase, dt):
    def supply(t):
        return 120.0 * math.sin(omega * t + phase)

    profile = as_profile(supply, 1.0, 2.0, dt)
    assert len(profile.times) == round(2.0 / dt) + 1 and profile.times[-1] == 2.0
    for t, v in zip(profile.times, profile.values, strict=True):
        assert v == supply(t)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -1.0, 1000.5, "120 V", [(0.0, 1.0), (1.0,)],
                                 [(1.0, 0.0), (0.5, 1.0)], True, [], {"t": 1.0}])
def test_bad_voltages_are_refused(bad):
    with pytest.raises(ParameterError, match="voltage"):
        as_profile(bad, 1.0, 6.0, 1e-3)


# ----------------------------------------------------------------------------------------- sweep specs
def _toml_value(value):
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(value)


def _toml(tables):
    """A minimal TOML writer for {table: {key: value}} (dotted table names allowed)."""
    return "".join(f"[{name}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in body.items()) + "\n"
                   for name, body in tables.items())


SWEEPABLE = [r for r in describe() if r["name"] not in CROSS_CHECKED]


@st.composite
def sweep_specs(draw):
    method = draw(st.sampled_from(["grid", "random", "lhs"]))
    scenarios = draw(st.lists(st.sampled_from(["healthy", "dry_chairs:2", "obstruction:1"]), min_size=1, max_size=3,
                              unique=True))
    set_by_faults = {name for ref in scenarios for name in scenario(ref)[0].settings(scenario(ref)[1])}
    free = [r for r in SWEEPABLE if r["name"] not in set_by_faults]    # a swept value may not replace a fault's
    rows = draw(st.lists(st.sampled_from(free), min_size=1, max_size=3, unique_by=lambda r: r["name"]))
    tables = {"sweep": {"name": draw(st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True)), "method": method,
                        "seed": draw(st.integers(0, 2**31)), "scenarios": scenarios}}
    if method != "grid":
        tables["sweep"]["samples"] = draw(st.integers(1, 500))
    tables["throw"] = {"t_end": draw(st.floats(2.0, 20.0)), "dt": draw(st.floats(1e-4, 0.1))}
    for row in rows:
        low = draw(_in_range(row["name"], hi=row["hi"] / 2))
        high = draw(st.floats(low, row["hi"], exclude_min=True))
        body = {"low": low, "high": high}
        if method == "grid":
            body["num"] = draw(st.integers(2, 9))
        if low > 0 and draw(st.booleans()):
            body["log"] = True
        tables[f"parameters.{row['name']}"] = body
    return tables


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sweep_specs())
def test_any_valid_spec_is_read_as_written(tables):
    text = _toml(tables)
    spec = parse_spec(text)
    sweep = tables["sweep"]
    assert (spec.name, spec.method, spec.seed, spec.samples) == (sweep["name"], sweep["method"], sweep["seed"],
                                                                 sweep.get("samples"))
    assert spec.scenarios == tuple(sweep["scenarios"])
    assert spec.throw_settings == {**THROW_KEYS, **tables["throw"]}
    written = {k.split(".", 1)[1]: v for k, v in tables.items() if k.startswith("parameters.")}
    assert [r.name for r in spec.ranges] == list(written)
    for r in spec.ranges:
        body = written[r.name]
        assert (r.low, r.high, r.num, r.log) == (body["low"], body["high"], body.get("num"), body.get("log", False))
    assert spec.digest == parse_spec(text).digest and spec.text == text
    renamed = {**tables, "sweep": {**sweep, "name": sweep["name"] + "x", "flush_every": 3}}
    reseeded = {**tables, "sweep": {**sweep, "seed": sweep["seed"] + 1}}
    assert parse_spec(_toml(renamed)).digest == spec.digest          # labels and part sizes are not identity
    assert parse_spec(_toml(reseeded)).digest != spec.digest


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sweep_specs(), st.data())
def test_an_unknown_key_anywhere_is_named(tables, data):
    where = data.draw(st.sampled_from(sorted(tables)))
    tables[where]["bogus_key"] = 1
    with pytest.raises(ParameterError, match="bogus_key"):
        parse_spec(_toml(tables))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sweep_specs(), st.data())
def test_a_bound_outside_its_parameter_range_is_named(tables, data):
    name = data.draw(st.sampled_from([k for k in tables if k.startswith("parameters.")]))
    meta = FIELDS[name.split(".", 1)[1]].metadata
    tables[name]["high"] = meta["hi"] * 2 + 1.0
    with pytest.raises(ParameterError, match=rf"{name.replace('.', '[.]')}\.high"):
        parse_spec(_toml(tables))


# ----------------------------------------------------------------------------------------- result CSV
def _result(t, signals, units):
    from switch_casadi.result import SimulationResult
    return SimulationResult(t, signals, units, None, None, None, None, {}, {})


finite = st.floats(-1e12, 1e12, allow_nan=False).filter(lambda v: v == 0 or abs(v) > 1e-300)


@FAST
@given(st.integers(1, 40).flatmap(lambda n: st.tuples(
    st.lists(finite, min_size=n, max_size=n), st.dictionaries(
        st.sampled_from(["toe_a", "current", "power", "act0.omega_m", "A.w3"]),
        st.lists(finite, min_size=n, max_size=n), min_size=1))))
def test_csv_holds_every_sample_to_ten_digits(tmp_path_factory, case):
    times, columns = case
    signals = {name: np.array(values) for name, values in columns.items()}
    units = {"toe_a": "m", "current": "A", "power": "W", "act0.omega_m": "rad/s"}
    path = tmp_path_factory.mktemp("csv") / "r.csv"
    _result(np.array(times), signals, units).to_csv(path)
    text = path.read_text()
    header = text.splitlines()[0].split(",")
    kept = [n for n in signals if "." not in n or n.startswith("act")]          # blade DOFs are left out
    assert header == ["t [s]"] + [f"{n} [{units.get(n, '-')}]" for n in kept]
    data = np.loadtxt(io.StringIO(text), delimiter=",", skiprows=1, ndmin=2)
    assert data.shape == (len(times), 1 + len(kept))
    expected = np.column_stack([times] + [signals[n] for n in kept])
    assert data == pytest.approx(expected, rel=5e-10, abs=0)


@st.composite
def recorded_throws(draw):
    """A run on a strictly increasing time grid, some signals, and the supervisor's events."""
    n = draw(st.integers(2, 40))
    gaps = draw(st.lists(st.floats(1e-4, 0.5), min_size=n - 1, max_size=n - 1))
    t = np.concatenate([[draw(st.floats(0.0, 2.0))], np.zeros(n - 1)])
    t[1:] = t[0] + np.cumsum(gaps)
    names = draw(st.lists(st.sampled_from(["toe_a", "current", "power", "gap_a", "act0.omega_m"]), min_size=1,
                          max_size=5, unique=True))
    signals = {name: np.array(draw(st.lists(finite, min_size=n, max_size=n))) for name in names}
    maybe_time = st.one_of(st.none(), st.floats(0.0, 30.0))
    events = ThrowEvents(switched_on_at=draw(st.floats(0.0, 5.0)), closed_at=draw(maybe_time),
                         detected_at=draw(maybe_time), motor_off_at=draw(maybe_time),
                         off_reason=draw(st.sampled_from([None, "closed", "overload", "timeout"])))
    return t, signals, events


UNITS = {"toe_a": "m", "current": "A", "power": "W", "gap_a": "m", "act0.omega_m": "rad/s"}


@FAST
@given(recorded_throws())
def test_csv_with_metadata_comes_back_from_csv(tmp_path_factory, run):
    """to_csv(metadata=True) then from_csv: the time grid and every signal to ten digits, the units, and the
    supervisor's events exactly (they travel as JSON)."""
    from switch_casadi.result import SimulationResult
    t, signals, events = run
    path = tmp_path_factory.mktemp("csv") / "r.csv"
    SimulationResult(t, signals, UNITS, None, None, None, events, {"solver": "idas"}, {}).to_csv(path, metadata=True)
    back = SimulationResult.from_csv(path)
    assert back.t == pytest.approx(t, rel=5e-10, abs=0)
    for name, values in signals.items():
        assert back[name] == pytest.approx(values, rel=5e-10, abs=0)
        assert back.units[name] == UNITS[name]
    assert back.events == events


@FAST
@given(st.integers(3, 30), st.floats(0.1, 0.9), st.floats(1e-3, 0.1), st.floats(10.0, 200.0))
def test_events_from_a_csv_without_metadata(tmp_path_factory, n, closing, dt, voltage):
    """Without the events line, from_csv finds switch-on from the supply (the sample before the first
    non-zero one) and closure where gap_a, linear in time here, reaches zero: t0 + closing * (t_end - t0)."""
    from switch_casadi.result import SimulationResult
    t = np.arange(n) * dt
    k_on = n // 3
    supply = np.where(np.arange(n) >= k_on, voltage, 0.0)
    t_close = closing * t[-1]
    gap = 0.1 * (t_close - t) / t[-1]
    path = tmp_path_factory.mktemp("csv") / "r.csv"
    units = {"supply_voltage": "V", "gap_a": "m"}
    SimulationResult(t, {"supply_voltage": supply, "gap_a": gap}, units, None, None, None,
                     ThrowEvents(switched_on_at=0.0), {}, {}).to_csv(path)
    events = SimulationResult.from_csv(path).events
    assert events.switched_on_at == pytest.approx(t[k_on - 1], rel=5e-10, abs=1e-300)   # ten digits in the file
    assert events.motor_off_at is None                               # the supply is still on at the end
    assert events.closed_at == pytest.approx(t_close, rel=1e-8)
