"""The plant as an FMU, checked with FMPy (a client this project did not write) against the native model.

The FMU is compiled once per module (skipped with a message where no C compiler exists);
the Fig 7 throw simulated by FMPy's CVODE must match simulate() (toe within 0.1 mm over the whole
throw, current within 0.1 A before the cut-off, closure and cut-off within 0.1 ms), its derivatives
the model's own ODE form (a different factorisation: CasADi's MX linear solve), its directional
derivatives central finite differences of its own derivatives.
"""

import json
import shutil

import numpy as np
import pytest

from switch_casadi import Actuator, ParameterError, SwitchModel, SwitchParameters, simulate
from switch_casadi import parameters as params_mod
from switch_casadi.cli import main
from switch_casadi.fmu import FmuBuildError, export_fmu
from switch_casadi.fmu.units import base_exponents, modelica_name

fmpy = pytest.importorskip("fmpy", reason="the FMU tests need FMPy: pip install 'switch-casadi[fmu]'")
from fmpy import extract, read_model_description, simulate_fmu  # noqa: E402
from fmpy.fmi2 import FMU2Model  # noqa: E402
from fmpy.validation import validate_fmu  # noqa: E402

HAS_CC = shutil.which("cc") or shutil.which("gcc")
needs_cc = pytest.mark.skipif(not HAS_CC, reason="no C compiler (cc, gcc): the FMU's binary cannot be built here")
FIG7 = np.array([(0.0, 0.0, True), (1.0, 0.0, True), (1.0, 120.0, True), (6.0, 120.0, True)],
                dtype=[("time", float), ("act0.voltage", float), ("act0.on", bool)])
SIGNALS = ["toe_a", "toe_b", "current", "closed_at", "motor_off_at", "detected_at", "off_reason", "motor_on"]


@pytest.fixture(scope="module")
def fmu_path(model, tmp_path_factory):
    """The default plant (2 x 20 elements) as an FMU."""
    if not HAS_CC:
        pytest.skip("no C compiler (cc, gcc): the FMU's binary cannot be built here")
    path = tmp_path_factory.mktemp("fmu") / "switch.fmu"
    export_fmu(model, path)
    return path


class Opened:
    """An FMU instance through FMPy's low-level API, in continuous-time mode, variables by name."""

    def __init__(self, path, start=None):
        self.md = read_model_description(path)
        self.dir = extract(path)
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.fmu = FMU2Model(guid=self.md.guid, unzipDirectory=self.dir, instanceName="test",
                             modelIdentifier=self.md.modelExchange.modelIdentifier)
        self.fmu.instantiate()
        self.fmu.setupExperiment(startTime=0.0)
        for name, value in (start or {}).items():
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

    def set_state(self, x):
        x = np.ascontiguousarray(x, dtype=float)
        self.fmu.setContinuousStates(x.ctypes.data_as(fmpy.fmi2.POINTER(fmpy.fmi2.fmi2Real)), self.nx)

    def close(self):
        self.fmu.terminate()
        self.fmu.freeInstance()
        shutil.rmtree(self.dir, ignore_errors=True)


def _compare(result, native, tol_s=1e-4):
    """The FMPy result against a native SimulationResult: the errors the claims are about."""
    t = result["time"]
    summary = native.summary()
    toe = max(np.max(np.abs(result[k] - np.interp(t, native.t, native[k]))) for k in ("toe_a", "toe_b"))
    off = summary["motor_off_at_s"] if summary["motor_off_at_s"] is not None else np.inf
    before = t < off - tol_s
    current = np.max(np.abs(result["current"] - np.interp(t, native.t, native["current"]))[before])
    return toe, current, summary


@pytest.mark.slow
@needs_cc
def test_fig7_throw_in_fmpy_matches_simulate(fmu_path, throw):
    """The FMU validates clean, and FMPy's CVODE reproduces the native Fig 7 throw, cut-off included."""
    assert validate_fmu(str(fmu_path)) == []
    result = simulate_fmu(str(fmu_path), stop_time=6.0, input=FIG7, output=SIGNALS, output_interval=1e-3)
    toe, current, summary = _compare(result, throw)
    assert toe < 1e-4 and current < 0.1
    assert result["closed_at"][-1] == pytest.approx(summary["closed_at_s"], abs=1e-4)
    assert result["detected_at"][-1] == pytest.approx(summary["detected_at_s"], abs=1e-4)
    assert result["motor_off_at"][-1] == pytest.approx(summary["motor_off_at_s"], abs=1e-4)
    assert result["off_reason"][-1] == 1 and not result["motor_on"][-1]   # 1: end_of_stroke
    assert result["toe_a"][-1] == pytest.approx(summary["final_toe_a_m"], abs=1e-4)


@pytest.mark.slow
@needs_cc
@pytest.mark.parametrize("changes, reason, code", [
    ({"obstruction_gap": 0.02, "trip_current": 8.0}, "overload trip", 2),   # stalls at a stone, trips
    ({"throw_timeout": 2.0}, "timeout", 3),                                  # cut before it closes
])
def test_supervisor_cut_offs_match_simulate(fmu_path, model, changes, reason, code):
    """The other two ways the motor circuit opens, set as tunable parameters, as simulate() has them."""
    native = simulate(model, params=SwitchParameters().replace(**changes))
    result = simulate_fmu(str(fmu_path), stop_time=6.0, input=FIG7, output=SIGNALS, output_interval=1e-3,
                          start_values=changes)
    toe, current, summary = _compare(result, native)
    assert summary["off_reason"] == reason and result["off_reason"][-1] == code
    assert result["motor_off_at"][-1] == pytest.approx(summary["motor_off_at_s"], abs=1e-4)
    assert toe < 1e-4 and current < 0.1
    assert result["closed_at"][-1] == -1 and summary["closed_at_s"] is None


@pytest.mark.slow
@needs_cc
def test_without_the_supervisor_the_motor_stays_on(fmu_path, model):
    """supervise = false: the FMU's cut-off logic is off, as simulate(supervise=False) has it."""
    native = simulate(model, supervise=False)
    result = simulate_fmu(str(fmu_path), stop_time=6.0, input=FIG7, output=SIGNALS, output_interval=1e-3,
                          start_values={"supervise": False})
    toe, current, _ = _compare(result, native)
    assert toe < 1e-4 and current < 0.1 and result["motor_on"][-1] and result["motor_off_at"][-1] == -1
    assert result["closed_at"][-1] == pytest.approx(native.summary()["closed_at_s"], abs=1e-4)


@pytest.mark.slow
@needs_cc
def test_supervisor_rearms_when_the_supply_goes(fmu_path):
    """Supply off after the throw and on again: a second throw starts, finds the toe closed, cuts off."""
    signal = np.array([(0.0, 0.0), (1.0, 0.0), (1.0, 120.0), (5.0, 120.0), (5.0, 0.0), (5.5, 0.0), (5.5, 120.0),
                       (6.0, 120.0)], dtype=[("time", float), ("act0.voltage", float)])
    result = simulate_fmu(str(fmu_path), stop_time=6.0, input=signal, output=[*SIGNALS, "switched_on_at"],
                          output_interval=1e-3)
    assert result["switched_on_at"][-1] == pytest.approx(5.5)
    assert result["closed_at"][-1] == pytest.approx(5.5)
    assert result["motor_off_at"][-1] == pytest.approx(5.5 + SwitchParameters().cutoff_delay)
    assert result["off_reason"][-1] == 1


@needs_cc
def test_derivatives_outputs_and_directional_derivatives(fmu_path, model, throw):
    """At a moving state: derivatives and outputs equal the model's own functions; the directional
    derivatives equal central differences of the FMU's derivatives and outputs."""
    fmu = Opened(fmu_path)
    try:
        k = np.searchsorted(throw.t, 2.5)
        x, z, u, p = throw.X[k], throw.Z[k], model.input_vector(120.0), model.parameter_vector()
        fmu.fmu.setTime(2.5)
        fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [120.0])
        fmu.set_state(x)
        ref = np.asarray(model.ode_function(2.5, x, u, p)).ravel()
        np.testing.assert_allclose(fmu.derivatives(), ref, rtol=1e-9, atol=1e-9 * np.max(np.abs(ref)))
        y_ref = np.asarray(model.output_function(2.5, x, z, u, p)).ravel()
        y = np.array(fmu.fmu.getReal(fmu.vrs(model.outputs)))
        np.testing.assert_allclose(y, y_ref, rtol=1e-7, atol=1e-9)

        rng = np.random.default_rng(1)
        nominal, _ = model.nominal_magnitudes()
        seed_x, seed_u = rng.normal(size=len(x)) * nominal, rng.normal() * 10.0
        unknown = fmu.vrs([f"der({s})" for s in model.states] + list(model.outputs))
        known = fmu.vrs([*model.states, "act0.voltage"])
        ad = np.array(fmu.fmu.getDirectionalDerivative(unknown, known, [*seed_x, seed_u]))

        def evaluate(h):
            fmu.set_state(x + h * seed_x)
            fmu.fmu.setReal(fmu.vrs(["act0.voltage"]), [120.0 + h * seed_u])
            return np.r_[fmu.derivatives(), fmu.fmu.getReal(fmu.vrs(model.outputs))]
        h = 1e-6
        fd = (evaluate(h) - evaluate(-h)) / (2 * h)
        n = len(x)
        for part in (slice(0, n), slice(n, None)):   # derivatives, outputs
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
        ["act0.voltage", "act1.voltage", "F_B2", "act0.on", "act1.on"]
    outputs = [v.name for v in md.modelVariables if v.causality == "output"]
    assert outputs[:len(model.outputs)] == list(model.outputs) and "act1.force" in outputs
    assert [d.variable.name for d in md.derivatives] == [f"der({s})" for s in model.states]
    assert md.numberOfContinuousStates == len(model.states) and md.numberOfEventIndicators == 4
    # toe_a is the state A.w4 alone; the supply voltage feeds through from its input; current is a state sum
    deps = {u.variable.name: sorted(d.name for d in u.dependencies) for u in md.outputs}
    assert deps["toe_a"] == ["A.w4"] and deps["supply_voltage"] == ["act0.voltage"]
    assert deps["current"] == ["act0.current", "act1.current"] and deps["closed"] == []


@needs_cc
def test_two_drives_and_a_load_through_the_c_wrapper(tmp_path):
    """Inputs reach the model by name: each drive's voltage and circuit, a point load; derivatives and
    outputs equal the model's own at a random state (drive 1's circuit open: on = 0, as at a cut-off)."""
    model = SwitchModel(n_elements=4, actuators=(Actuator("A"), Actuator("A", 2)), load_points=(("B", 2),))
    export_fmu(model, tmp_path / "two.fmu")
    fmu = Opened(tmp_path / "two.fmu")
    try:
        rng = np.random.default_rng(2)
        nominal, _ = model.nominal_magnitudes()
        x = rng.normal(size=len(model.states)) * nominal
        fmu.fmu.setTime(0.7)
        fmu.fmu.setReal(fmu.vrs(["act0.voltage", "act1.voltage", "F_B2"]), [100.0, -30.0, 250.0])
        fmu.fmu.setBoolean(fmu.vrs(["act1.on"]), [False])
        fmu.set_state(x)
        u = model.inputs.vector({"act0.voltage": 100.0, "act1.voltage": -30.0, "F_B2": 250.0, "act0.on": 1.0,
                                 "act1.on": 0.0})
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
    toe, current, _ = _compare(result, simulate(model, integrator=integrator))
    assert toe < 1e-4 and current < 0.1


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
    SwitchParameters().replace(mu=0.31).save(tmp_path / "p.toml")
    assert main(["export-fmu", "--out", str(out), "--elements", "4", "--sources-only", "--params",
                 str(tmp_path / "p.toml")]) == 0
    assert "FMU written to" in capsys.readouterr().out
    assert next(float(v.start) for v in read_model_description(str(out)).modelVariables if v.name == "mu") == 0.31
    assert main(["export-fmu", "--out", str(out), "--params", str(tmp_path / "missing.toml")]) == 2
    assert "missing.toml" in capsys.readouterr().err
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
