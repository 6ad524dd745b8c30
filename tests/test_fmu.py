"""The plant as an FMU, checked with FMPy (a client this project did not write) against the native model.

The FMU is compiled once per module (skipped with a message where no C compiler exists);
throws simulated by FMPy's CVODE must match simulate() both ways (toe within 0.1 mm over the
whole throw, current within 0.1 A before the cut-off, closure, detection and cut-off within
0.1 ms), its energy terms the native quadratures, its derivatives the model's own ODE form (a
different factorisation: CasADi's MX linear solve), its directional derivatives central finite
differences of its own derivatives.
"""

import json
import os
import shutil

import numpy as np
import pytest

from switch_casadi import Actuator, ParameterError, SwitchModel, SwitchParameters, simulate
from switch_casadi import parameters as params_mod
from switch_casadi.cli import main
from switch_casadi.fmu import FmuBuildError, export_fmu
from switch_casadi.fmu.units import base_exponents, modelica_name
from switch_casadi.result import ENERGY_IN
from switch_casadi.simulate import Throw, throw_sequence

fmpy = pytest.importorskip("fmpy", reason="the FMU tests need FMPy: pip install 'switch-casadi[fmu]'")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMU2Model  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

HAS_CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(not HAS_CC, reason="no C compiler (cc, gcc): the FMU's binary cannot be built here")
NORMAL, REVERSE = 1, -1   # the ThrowDirection enumeration's values (the model's relay sign)
FIG7 = np.array([(0.0, 0.0, True), (1.0, 0.0, True), (1.0, 120.0, True), (6.0, 120.0, True)],
                dtype=[("time", float), ("act0.voltage", float), ("act0.on", bool)])
REVERSE_FIG7 = np.array([(0.0, 0.0, REVERSE), (1.0, 0.0, REVERSE), (1.0, 120.0, REVERSE), (6.0, 120.0, REVERSE)],
                        dtype=[("time", float), ("act0.voltage", float), ("direction", np.int32)])
SIGNALS = ["toe_a", "toe_b", "current", "closed_at", "motor_off_at", "detected_at", "off_reason", "motor_on", "relay"]
BOUNDS = {"toe_m": 1e-4, "current_A": 0.1, "event_s": 1e-4}   # what the FMU must match simulate() to


@pytest.fixture(scope="module")
def fmu_path(model, tmp_path_factory):
    """The default plant (2 x 20 elements) as an FMU, the points starting in the reverse position (rest)."""
    if not HAS_CC:
        pytest.skip("no C compiler (cc, gcc): the FMU's binary cannot be built here")
    path = tmp_path_factory.mktemp("fmu") / "switch.fmu"
    export_fmu(model, path)
    return path


class Opened:
    """An FMU instance through FMPy's low-level API, in continuous-time mode, variables by name.

    start: values set before initialisation, {name: value} (Real, or Integer for the enumerations)."""

    def __init__(self, path, start=None):
        self.md = read_model_description(path)
        self.dir = extract(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        types = {v.name: v.type for v in self.md.modelVariables}
        self.fmu = FMU2Model(guid=self.md.guid, unzipDirectory=self.dir, instanceName="test",
                             modelIdentifier=self.md.modelExchange.modelIdentifier)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        for name, value in (start or {}).items():
            if types[name] == "Enumeration":
                self.fmu.setInteger([self.vr[name]], [value])
            else:
                self.fmu.setReal([self.vr[name]], [value])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        self.fmu.newDiscreteStates()
        self.fmu.enterContinuousTimeMode()
        self.nx = self.md.numberOfContinuousStates

    def vrs(self, names):
        return [self.vr[n] for n in names]

    def derivatives(self):
        dx = np.zeros(self.nx)
        self.fmu.getDerivatives(dx.ctypes.data_as(fmpy.fmi2.POINTER(fmpy.fmi2.fmi2Real)), self.nx)
        return dx

    def states(self):
        x = np.zeros(self.nx)
        self.fmu.getContinuousStates(x.ctypes.data_as(fmpy.fmi2.POINTER(fmpy.fmi2.fmi2Real)), self.nx)
        return x

    def set_state(self, x):
        x = np.ascontiguousarray(x, dtype=float)
        self.fmu.setContinuousStates(x.ctypes.data_as(fmpy.fmi2.POINTER(fmpy.fmi2.fmi2Real)), self.nx)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def _compare(result, native, windows=None):
    """The FMPy result against a native SimulationResult: the largest toe difference over the run, and
    the largest current difference before the cut-off of each throw (windows: (from, cut-off) pairs;
    default: the throw's start to its cut-off)."""
    t = result["time"]
    toe = max(np.max(np.abs(result[k] - np.interp(t, native.t, native[k]))) for k in ("toe_a", "toe_b"))
    if windows is None:
        off = native.summary()["motor_off_at_s"]
        windows = [(0.0, np.inf if off is None else off)]
    before = np.zeros(len(t), dtype=bool)
    for start, off in windows:
        before |= (t >= start) & (t < off - BOUNDS["event_s"])
    current = np.max(np.abs(result["current"] - np.interp(t, native.t, native["current"]))[before])
    return toe, current


def _assert_events_match(result, events, at=-1):
    """The FMU's event-time outputs (sample ``at``) equal a throw's native events within the bound."""
    for fmu_name, native in (("closed_at", events.closed_at), ("detected_at", events.detected_at),
                             ("motor_off_at", events.motor_off_at)):
        assert result[fmu_name][at] == pytest.approx(-1 if native is None else native, abs=BOUNDS["event_s"])


@pytest.mark.slow
@needs_cc
def test_fig7_throw_in_fmpy_matches_simulate(fmu_path, model, throw):
    """The FMU validates clean, and FMPy's CVODE reproduces the native Fig 7 throw, cut-off included; its
    energy terms, integrated from its outputs, are the native quadratures and balance."""
    assert validate_fmu(str(fmu_path)) == []
    powers, stores = [f"power.{n}" for n in model.powers], [f"energy.{n}" for n in model.stored]
    result = simulate_fmu(str(fmu_path), stop_time=6.0, input=FIG7, output=SIGNALS + powers + stores,
                          output_interval=1e-3)
    toe, current = _compare(result, throw)
    assert toe < BOUNDS["toe_m"] and current < BOUNDS["current_A"]
    _assert_events_match(result, throw.events)
    assert result["off_reason"][-1] == 1 and not result["motor_on"][-1]   # 1: end_of_stroke
    assert result["toe_a"][-1] == pytest.approx(throw.summary()["final_toe_a_m"], abs=BOUNDS["toe_m"])
    # the relay: at relay_start (reverse: the end the points start at) until the switch-on, then normal
    assert set(result["relay"][result["time"] < 1.0]) == {REVERSE} and result["relay"][-1] == NORMAL

    # energy: each term's power, integrated from the 1 ms samples (trapezoid), against IDAS's quadrature
    # of it; the sampling costs 0.13 J of the 871 J supplied (measured), the bound is 0.5 J
    t = result["time"]
    fmu_terms = {n: np.trapezoid(result[f"power.{n}"], t) for n in model.powers}
    native = throw.energy_balance()
    native_terms = {**{n: native[f"{n}_J"] for n in ENERGY_IN}, **native["dissipated_J"]}
    for name in model.powers:
        assert fmu_terms[name] == pytest.approx(native_terms[name], abs=0.5), name
    np.testing.assert_allclose([result[s][-1] for s in stores], list(native["stored_end_J"].values()),
                               rtol=1e-4, atol=1e-6)
    # and the balance closes on the FMU's outputs alone: in = lost + change of stored (residual 3e-5 of the
    # supply measured)
    put_in = sum(fmu_terms[n] for n in ENERGY_IN)
    lost = sum(v for n, v in fmu_terms.items() if n not in ENERGY_IN)
    stored = sum(result[s][-1] - result[s][0] for s in stores)
    assert abs(put_in - lost - stored) < 1e-4 * fmu_terms["supply"]


@pytest.mark.slow
@needs_cc
def test_reverse_throw_from_the_normal_end_matches_simulate(fmu_path, model):
    """A reverse throw in FMPy (direction = reverse), the states started at model.end_state("normal") and
    the relay at normal, as simulate(direction="reverse") starts it: blade B closes on its rail."""
    native = simulate(model, direction="reverse")
    x0 = model.end_state("normal")
    start = {**{name: float(x0[i]) for i, name in enumerate(model.states)}, "relay_start": NORMAL}
    result = simulate_fmu(str(fmu_path), stop_time=6.0, input=REVERSE_FIG7, output=[*SIGNALS, "gap_b"],
                          output_interval=1e-3, start_values=start)
    toe, current = _compare(result, native)
    assert toe < BOUNDS["toe_m"] and current < BOUNDS["current_A"]
    _assert_events_match(result, native.events)
    assert native.events.direction == "reverse" and result["off_reason"][-1] == 1
    assert abs(result["gap_b"][-1]) < 1e-3   # B against its rail (its penetration, 0.5 mm)
    before = result["time"] < 1.0    # the relay held at normal (relay_start) until the switch-on
    assert set(result["relay"][before]) == {NORMAL} and result["relay"][-1] == REVERSE


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("changes, reason, code", [
    # a stone 20 mm before the rail: the toe stops on it at 3.44 s and the current rises from its 0.5 A
    # running level through a 0.7 A trip (armed after 1 s, once the inrush has passed)
    ({"obstruction_gap": 0.02, "trip_current": 0.7, "trip_blanking": 1.0}, "overload trip", 2),
    ({"throw_timeout": 2.0}, "timeout", 3),                                  # cut before it closes
])
def test_supervisor_cut_offs_match_simulate(fmu_path, model, changes, reason, code):
    """The other two ways the motor circuit opens, set as tunable parameters, as simulate() has them."""
    native = simulate(model, params=SwitchParameters().replace(**changes))
    result = simulate_fmu(str(fmu_path), stop_time=6.0, input=FIG7, output=SIGNALS, output_interval=1e-3,
                          start_values=changes)
    toe, current = _compare(result, native)
    assert native.events.off_reason == reason and result["off_reason"][-1] == code
    _assert_events_match(result, native.events)
    assert toe < BOUNDS["toe_m"] and current < BOUNDS["current_A"]
    assert result["closed_at"][-1] == -1 and native.events.closed_at is None


@pytest.mark.slow
@needs_cc
def test_without_the_supervisor_the_motor_stays_on(fmu_path, model):
    """supervise = false: the FMU's cut-off logic is off, as simulate(supervise=False) has it."""
    native = simulate(model, supervise=False)
    result = simulate_fmu(str(fmu_path), stop_time=6.0, input=FIG7, output=SIGNALS, output_interval=1e-3,
                          start_values={"supervise": False})
    toe, current = _compare(result, native)
    assert toe < BOUNDS["toe_m"] and current < BOUNDS["current_A"]
    assert result["motor_on"][-1] and native.events.motor_off_at is None
    _assert_events_match(result, native.events)


@pytest.mark.slow
@needs_cc
def test_a_normal_then_a_reverse_throw_in_one_run(fmu_path, model):
    """Supply off after the normal throw, direction set to reverse while it is off, supply on again: the
    relay holds normal until the second switch-on (the lock holds the normal end), the supervisor re-arms
    and watches blade B; the run matches throw_sequence() throw by throw."""
    native = throw_sequence(model, [Throw("normal", 120.0, 1.0, 5.0), Throw("reverse", 120.0, 0.5, 4.0)])
    signal = np.array([(0.0, 0.0, NORMAL), (1.0, 0.0, NORMAL), (1.0, 120.0, NORMAL), (5.0, 120.0, NORMAL),
                       (5.0, 0.0, REVERSE), (5.5, 0.0, REVERSE), (5.5, 120.0, REVERSE), (9.0, 120.0, REVERSE)],
                      dtype=[("time", float), ("act0.voltage", float), ("direction", np.int32)])
    result = simulate_fmu(str(fmu_path), stop_time=9.0, input=signal, output=[*SIGNALS, "switched_on_at"],
                          output_interval=1e-3)
    first, second = native.throws
    toe, current = _compare(result, native, [(0.0, first.motor_off_at), (5.0, second.motor_off_at)])
    assert toe < BOUNDS["toe_m"] and current < BOUNDS["current_A"]
    t = result["time"]
    _assert_events_match(result, first, at=np.searchsorted(t, 5.25))   # the first throw's, before the second's
    _assert_events_match(result, second)
    assert result["switched_on_at"][-1] == pytest.approx(5.5) and result["off_reason"][-1] == 1
    assert set(result["relay"][(t > 1.0) & (t < 5.5)]) == {NORMAL} and result["relay"][-1] == REVERSE


@needs_cc
def test_derivatives_outputs_and_directional_derivatives(fmu_path, model, throw):
    """At a moving state of a normal throw: derivatives, outputs and energy terms equal the model's own
    functions; the directional derivatives equal central differences of the FMU's derivatives, outputs
    and energy terms."""
    fmu = Opened(fmu_path, start={"relay_start": NORMAL})
    try:
        k = np.searchsorted(throw.t, 2.5)
        x, z, u, p = throw.X[k], throw.Z[k], model.input_vector(120.0, direction="normal"), model.parameter_vector()
        fmu.fmu.setTime(2.5)
        fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [120.0])
        fmu.set_state(x)
        ref = np.asarray(model.ode_function(2.5, x, u, p)).ravel()
        np.testing.assert_allclose(fmu.derivatives(), ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))
        y_ref = np.asarray(model.output_function(2.5, x, z, u, p)).ravel()
        y = np.array(fmu.fmu.getReal(fmu.vrs(model.outputs)))
        np.testing.assert_allclose(y, y_ref, rtol=1e-7, atol=1e-9)
        energy = [f"power.{n}" for n in model.powers] + [f"energy.{n}" for n in model.stored]
        e_ref = np.r_[np.asarray(model.power_function(2.5, x, z, u, p)).ravel(),
                      np.asarray(model.stored_energy_function(x, p)).ravel()]
        np.testing.assert_allclose(fmu.fmu.getReal(fmu.vrs(energy)), e_ref, rtol=1e-7, atol=1e-9)

        rng = np.random.default_rng(1)
        nominal, _ = model.nominal_magnitudes()
        seed_x, seed_u = rng.normal(size=len(x)) * nominal, rng.normal() * 10.0
        unknown = fmu.vrs([f"der({s})" for s in model.states] + list(model.outputs) + energy)
        known = fmu.vrs([*model.states, "act0.voltage"])
        ad = np.array(fmu.fmu.getDirectionalDerivative(unknown, known, [*seed_x, seed_u]))

        def evaluate(h):
            fmu.set_state(x + h * seed_x)
            fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [120.0 + h * seed_u])
            return np.r_[fmu.derivatives(), fmu.fmu.getReal(fmu.vrs(list(model.outputs) + energy))]
        h = 1e-6
        fd = (evaluate(h) - evaluate(-h)) / (2 * h)
        n, m = len(x), len(model.outputs)
        for part in (slice(0, n), slice(n, n + m), slice(n + m, None)):   # derivatives, outputs, energy terms
            assert np.max(np.abs(ad[part] - fd[part])) < 1e-7 * np.max(np.abs(ad[part]))
    finally:
        fmu.close()


@needs_cc
def test_fmu_state_round_trip(fmu_path, throw):
    """An FMU state taken, serialised and restored gives back the same derivatives."""
    fmu = Opened(fmu_path)
    try:
        fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [120.0])
        fmu.set_state(throw.X[np.searchsorted(throw.t, 2.0)])
        before = fmu.derivatives()
        state = fmu.fmu.deSerializeFMUstate(fmu.fmu.serializeFMUstate(fmu.fmu.getFMUstate()))
        fmu.set_state(np.zeros(fmu.nx))
        fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [0.0])
        assert not np.array_equal(fmu.derivatives(), before)
        fmu.fmu.setFMUstate(state)
        np.testing.assert_array_equal(fmu.derivatives(), before)
        fmu.fmu.freeFMUstate(state)
    finally:
        fmu.close()


@needs_cc
def test_bad_parameters_are_refused_with_their_range(fmu_path, capsys):
    fmu = Opened(fmu_path)
    try:
        fmu.fmu.enterEventMode()
        with pytest.raises(Exception, match="fmi2SetReal failed"):
            fmu.fmu.setReal(fmu.vrs(["R_m"]), [-1.0])
        assert "R_m = -1 ohm is outside the allowed range (0.001, 1000]" in capsys.readouterr().out
        assert fmu.fmu.getReal(fmu.vrs(["R_m"])) == [2.6]
    finally:
        fmu.close()
    fmu = Opened.__new__(Opened)
    with pytest.raises(Exception, match="fmi2ExitInitializationMode failed"):
        Opened.__init__(fmu, fmu_path, start={"planed_length": 9.0, "length": 8.0})
    assert "planed_length = 9 must be at most length = 8" in capsys.readouterr().out


@needs_cc
def test_bad_directions_are_refused(fmu_path, capsys):
    """direction and relay_start take a ThrowDirection only; relay_start is fixed once initialised; a
    direction set while the supply is off waits for the next switch-on."""
    fmu = Opened(fmu_path)
    try:
        fmu.fmu.enterEventMode()
        with pytest.raises(Exception, match="fmi2SetInteger failed"):
            fmu.fmu.setInteger(fmu.vrs(["direction"]), [0])
        assert "direction = 0 is not a ThrowDirection: allowed 1 (normal) or -1 (reverse)" in capsys.readouterr().out
        with pytest.raises(Exception, match="fmi2SetInteger failed"):
            fmu.fmu.setInteger(fmu.vrs(["relay_start"]), [NORMAL])
        assert "relay_start (a fixed parameter) is not allowed in this state" in capsys.readouterr().out
        with pytest.raises(Exception, match="fmi2SetInteger failed"):
            fmu.fmu.setInteger(fmu.vrs(["relay"]), [NORMAL])
        fmu.fmu.setInteger(fmu.vrs(["direction"]), [NORMAL])
        fmu.fmu.newDiscreteStates()
        assert fmu.fmu.getInteger(fmu.vrs(["direction", "relay"])) == [NORMAL, REVERSE]
    finally:
        fmu.close()
    fmu = Opened.__new__(Opened)
    with pytest.raises(Exception, match="fmi2SetInteger failed"):
        Opened.__init__(fmu, fmu_path, start={"relay_start": 2})
    assert "relay_start = 2 is not a ThrowDirection" in capsys.readouterr().out


def test_model_description_from_the_model_names(tmp_path):
    """Every parameter with its unit, range and source, start values from the parameter set; inputs,
    outputs and states by the model's names, for any drives and load points; dependencies exact."""
    model = SwitchModel(n_elements=4, actuators=(Actuator("A"), Actuator("A", 2)), load_points=(("B", 2),))
    params = SwitchParameters().replace(mu=0.35)
    export_fmu(model, tmp_path / "small.fmu", params, binary=False)
    assert validate_fmu(str(tmp_path / "small.fmu")) == []
    md = read_model_description(str(tmp_path / "small.fmu"))
    variables = {v.name: v for v in md.modelVariables}
    for row in params_mod.describe():
        v = variables[row["name"]]
        assert (v.causality, v.variability) == ("parameter", "tunable")
        assert float(v.start) == getattr(params, row["name"])
        assert v.unit == modelica_name(row["unit"]) and row["source"] in v.description
        assert float(v.min) == row["lo"] and float(v.max) == row["hi"]
    assert [v.name for v in md.modelVariables if v.causality == "input"] == \
        ["act0.voltage", "act1.voltage", "F_B2", "act0.on", "act1.on", "direction"]
    direction = variables["direction"]
    assert (direction.type, direction.declaredType.name, direction.start) == ("Enumeration", "ThrowDirection", "1")
    assert [(item.name, item.value) for item in direction.declaredType.items] == [("normal", "1"), ("reverse", "-1")]
    assert (variables["relay_start"].variability, variables["relay_start"].start) == ("fixed", "-1")
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    energy = [f"power.{n}" for n in model.powers] + [f"energy.{n}" for n in model.stored]
    assert outputs[:len(model.outputs) + len(energy)] == list(model.outputs) + energy and "act1.force" in outputs
    assert {"relay", "off_reason", "closed_at"} <= set(outputs)
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in model.states]
    assert md.numberOfContinuousStates == len(model.states) and md.numberOfEventIndicators == 4
    # toe_a is the state A.w4 alone; the supply voltage feeds through from its input (the relay is latched:
    # no continuous dependency); current is a state sum; the magnetic energy is L i^2/2 of each drive
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps["toe_a"] == ["A.w4"] and deps["supply_voltage"] == ["act0.voltage"] and deps["gap_b"] == ["B.w4"]
    assert deps["current"] == ["act0.current", "act1.current"] == deps["energy.magnetic"] and deps["closed"] == []
    assert deps["power.supply"] == ["act0.current", "act0.voltage", "act1.current", "act1.voltage"]
    # the reverse position (rest) at t = 0 unless asked otherwise
    assert all(float(variables[s].start) == 0.0 for s in model.states)


def test_start_in_the_normal_position(tmp_path):
    """start="normal": the states start at model.end_state("normal") for the export's parameters and the
    relay at normal; refused where that end holds an obstacle, or for a position that does not exist."""
    model = SwitchModel(n_elements=4)
    params = SwitchParameters().replace(E=2.0e11)
    done = export_fmu(model, tmp_path / "n.fmu", params, start="normal", binary=False)
    variables = {v.name: v for v in read_model_description(str(tmp_path / "n.fmu")).modelVariables}
    end = model.end_state("normal", params)
    assert done.start == "normal" and float(variables["A.w4"].start) == pytest.approx(params.stroke, abs=1e-12)
    np.testing.assert_array_equal([float(variables[s].start) for s in model.states], end)
    assert variables["relay_start"].start == "1"
    with pytest.raises(ParameterError, match=r"obstruction_gap = 0\.02 m puts an obstacle where blade A is held"):
        export_fmu(model, tmp_path / "x.fmu", params.replace(obstruction_gap=0.02), start="normal", binary=False)
    with pytest.raises(ParameterError, match="start = 'middle' is not allowed; use 'reverse'"):
        export_fmu(model, tmp_path / "x.fmu", start="middle", binary=False)
    assert not (tmp_path / "x.fmu").exists()


@needs_cc
def test_two_drives_and_a_load_through_the_c_wrapper(tmp_path):
    """Inputs reach the model by name: each drive's voltage and circuit, the relay every drive's direction,
    a point load; derivatives and outputs equal the model's own at a random state (drive 1's circuit open:
    on = 0, as at a cut-off; the relay reverse). Exported to start in the normal position, the binary
    starts there, its relay normal."""
    model = SwitchModel(n_elements=4, actuators=(Actuator("A"), Actuator("A", 2)), load_points=(("B", 2),))
    export_fmu(model, tmp_path / "two.fmu", start="normal")
    fmu = Opened(tmp_path / "two.fmu")
    try:
        np.testing.assert_array_equal(fmu.states(), model.end_state("normal"))
        assert fmu.fmu.getInteger(fmu.vrs(["relay"])) == [NORMAL]
    finally:
        fmu.close()
    fmu = Opened(tmp_path / "two.fmu", start={"relay_start": REVERSE})
    try:
        rng = np.random.default_rng(2)
        nominal, _ = model.nominal_magnitudes()
        x = rng.normal(size=len(model.states)) * nominal
        fmu.fmu.setTime(0.7)
        fmu.fmu.setReal(fmu.vrs(["act0.voltage", "act1.voltage", "F_B2"]), [100.0, -30.0, 250.0])
        fmu.fmu.setBoolean(fmu.vrs(["act1.on"]), [False])
        fmu.set_state(x)
        u = model.inputs.vector({"act0.voltage": 100.0, "act1.voltage": -30.0, "F_B2": 250.0, "act0.on": 1.0,
                                 "act1.on": 0.0, "act0.direction": -1.0, "act1.direction": -1.0})
        p = model.parameter_vector()
        ref = np.asarray(model.ode_function(0.7, x, u, p)).ravel()
        np.testing.assert_allclose(fmu.derivatives(), ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))
        z = model.consistent_algebraics(x, u, p, 0.7)
        y_ref = np.asarray(model.output_function(0.7, x, z, u, p)).ravel()
        np.testing.assert_allclose(fmu.fmu.getReal(fmu.vrs(model.outputs)), y_ref, rtol=1e-8, atol=1e-9)
        assert fmu.fmu.getBoolean(fmu.vrs(["motor_on"])) == [True]   # drive 0's circuit is still closed
    finally:
        fmu.close()


@pytest.mark.slow
@pytest.mark.skipif(not (HAS_CC and shutil.which("cmake")), reason="no C compiler or no cmake for FMPy's build")
def test_sources_alone_build_with_fmpys_cmake(tmp_path, plant):
    """An FMU written without a binary builds with FMPy's own CMake project (as an importer on another
    platform would build it) and then throws like simulate() (10 elements per blade)."""
    from fmpy.build import build_platform_binary
    model, integrator = plant
    export_fmu(model, tmp_path / "src.fmu", binary=False)
    folder = extract(str(tmp_path / "src.fmu"), unzipdir=str(tmp_path / "src"))
    (tmp_path / "build").mkdir()
    build_platform_binary(folder, build_dir=tmp_path / "build")
    result = simulate_fmu(folder, stop_time=6.0, input=FIG7, output=SIGNALS, output_interval=1e-3)
    toe, current = _compare(result, simulate(model, integrator=integrator))
    assert toe < BOUNDS["toe_m"] and current < BOUNDS["current_A"]


def test_export_is_reproducible(tmp_path):
    model = SwitchModel(n_elements=4)
    export_fmu(model, tmp_path / "a.fmu", binary=False)
    export_fmu(model, tmp_path / "b.fmu", binary=False)
    assert (tmp_path / "a.fmu").read_bytes() == (tmp_path / "b.fmu").read_bytes()
    export_fmu(model, tmp_path / "c.fmu", model.params.replace(mu=0.3), binary=False)
    assert read_model_description(str(tmp_path / "c.fmu")).guid != read_model_description(str(tmp_path / "a.fmu")).guid


def test_units_in_si_base_units():
    """Derived units against the relations between them (Ohm's law, P = V I, Faraday), not the table."""
    def product(*units):
        out = {}
        for unit, power in units:
            for base, e in base_exponents(unit).items():
                out[base] = out.get(base, 0) + power * e
        return {b: e for b, e in out.items() if e}
    assert base_exponents("ohm") == product(("V", 1), ("A", -1))
    assert base_exponents("W") == product(("V", 1), ("A", 1))
    assert base_exponents("H") == product(("V", 1), ("s", 1), ("A", -1))
    assert base_exponents("N*m/A") == product(("V*s/rad", 1), ("rad", 1))   # K_t and K_e: one dimension
    assert base_exponents("Pa") == product(("N", 1), ("m", -2))
    assert modelica_name("kg*m^2") == "kg.m2" and modelica_name("N*m*s/rad") == "N.m.s/rad"
    assert modelica_name("m/s^2") == "m/s2" and modelica_name("-") is None and modelica_name("ohm") == "Ohm"
    assert modelica_name("kg/m/s^2") == "kg/(m.s2)"


def test_cli_export_and_its_errors(tmp_path, capsys, monkeypatch):
    out = tmp_path / "cli.fmu"
    assert main(["export-fmu", "--out", str(out), "--elements", "4", "--sources-only", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["platform"] is None and report["states"] == len(SwitchModel(n_elements=4).states) and out.exists()
    assert report["start"] == "reverse" and "direction" in report["inputs"] and "power.supply" in report["outputs"]
    SwitchParameters().replace(mu=0.31).save(tmp_path / "p.toml")
    assert main(["export-fmu", "--out", str(out), "--elements", "4", "--sources-only", "--params",
                 str(tmp_path / "p.toml"), "--start", "normal"]) == 0
    assert "the points start in the normal position" in capsys.readouterr().out
    starts = {v.name: v.start for v in read_model_description(str(out)).modelVariables}
    assert float(starts["mu"]) == 0.31 and starts["relay_start"] == "1" and float(starts["A.w4"]) == 0.1
    assert main(["export-fmu", "--out", str(out), "--start", "sideways"]) == 2
    assert "argument --start: invalid choice: 'sideways'" in capsys.readouterr().err
    assert main(["export-fmu", "--out", str(out), "--params", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err
    assert main(["export-fmu", "--out", str(tmp_path / "no" / "such" / "switch.fmu")]) == 2   # as every --out
    assert "--out" in capsys.readouterr().err and not (tmp_path / "no").exists()
    assert main(["export-fmu", "--out", str(tmp_path / "switch.zip")]) == 2
    assert ".fmu" in capsys.readouterr().err
    monkeypatch.setattr("switch_casadi.fmu.build.resources.files", _no_fmpy)
    assert main(["export-fmu", "--out", str(out), "--elements", "4"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == "switch-casadi: error: the FMU needs the FMI 2.0 headers that FMPy ships: pip install " \
                      "'switch-casadi[fmu]'"


def _no_fmpy(package):
    raise ModuleNotFoundError(f"No module named {package!r}")


def test_missing_compiler_and_bad_parameters_are_clear_errors(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(FmuBuildError, match="could not run"):
        export_fmu(SwitchModel(n_elements=4), tmp_path / "x.fmu")
    assert not (tmp_path / "x.fmu").exists()
    with pytest.raises(ParameterError, match="params must be a SwitchParameters, got dict"):
        export_fmu(SwitchModel(n_elements=4), tmp_path / "x.fmu", {"mu": 0.3}, binary=False)


@needs_cc
def test_inputs_outside_the_command_lines_range_are_refused(fmu_path, capsys):
    """The CLI caps the supply at 1000 V (supervisor.SUPPLY_LIMIT_V); 1e9 V drove toe A 1.4 km "closed"."""
    md = {v.name: v for v in read_model_description(fmu_path).modelVariables}
    assert (float(md["act0.voltage"].min), float(md["act0.voltage"].max)) == (-1000.0, 1000.0)
    fmu = Opened(fmu_path)
    try:
        for value in (1e9, -1000.5, 1000.0 * (1 + 1e-15)):
            with pytest.raises(Exception, match="fmi2SetReal failed"):
                fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [value])
            assert f"input act0.voltage = {value:g} V is outside the allowed range [-1000, 1000]" \
                in capsys.readouterr().out
        with pytest.raises(Exception, match="fmi2SetReal failed"):
            fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [float("nan")])
        assert "input act0.voltage = nan is not finite" in capsys.readouterr().out
        assert fmu.fmu.getReal(fmu.vrs(["act0.voltage"])) == [0.0]     # nothing was taken
        fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [-1000.0])          # the limits themselves are allowed
        assert fmu.fmu.getReal(fmu.vrs(["act0.voltage", "supply_voltage"])) == [-1000.0, 1000.0]
    finally:
        fmu.close()


def test_a_file_that_is_not_our_fmu_is_not_replaced(tmp_path, capsys):
    out = tmp_path / "theirs.fmu"
    out.write_bytes(b"another tool's FMU")
    assert main(["export-fmu", "--out", str(out), "--elements", "2", "--sources-only"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"switch-casadi: error: --out '{out}' exists and is not an FMU switch-casadi wrote; refusing to "
                   "replace it (--force to replace it)"]
    assert out.read_bytes() == b"another tool's FMU"
    assert main(["export-fmu", "--out", str(out), "--elements", "2", "--sources-only", "--force"]) == 0
    assert main(["export-fmu", "--out", str(out), "--elements", "2", "--sources-only"]) == 0   # ours now
    assert read_model_description(str(out)).generationTool.startswith("switch-casadi")


@needs_cc
def test_sigterm_during_export_leaves_nothing_in_tmpdir(tmp_path):
    """Fault injection: SIGTERM while the FMU is being generated and compiled (its build folder in TMPDIR)."""
    import signal
    import subprocess
    import sys
    import time
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    out = tmp_path / "switch.fmu"
    process = subprocess.Popen([sys.executable, "-m", "switch_casadi.cli", "export-fmu", "--out", str(out),
                                "--elements", "4"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "TMPDIR": str(scratch)})
    end = time.monotonic() + 120
    while process.poll() is None and time.monotonic() < end and not any(scratch.glob("*/switch_plant_fmu.c")):
        time.sleep(0.005)
    assert process.poll() is None, process.communicate()
    process.send_signal(signal.SIGTERM)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 143 and err.strip().splitlines()[-1] == "switch-casadi: terminated"
    assert list(scratch.iterdir()) == [] and not out.exists()
