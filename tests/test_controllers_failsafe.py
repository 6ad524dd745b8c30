"""The controllers' fail-safe, injected with the faults a sensor gives: NaN, +-inf, +-1e308, values no
drive can produce, and a bad reset.

The compiled libraries are fuzzed by a C harness (fuzz_controller.c, its own classification of each
sample from the header's limits, and a rerun without the rejected samples as the reference for
"the memory was not touched"); the Python controllers must give the C library's voltages and
statuses sample by sample; the cases of the report are checked against numbers derived by hand.
"""

import ctypes
import json
import math
import subprocess
from pathlib import Path

import numpy as np
import pytest
from switch_casadi_controllers.base import BAD_SAMPLE_LIMIT, STATUS, MeasurementLimits
from switch_casadi_controllers.export import CompiledController, compiler, export_controller
from switch_casadi_controllers.harness import ControlContext, Measurement
from switch_casadi_controllers.mpc import NonlinearMPC
from switch_casadi_controllers.pid import CascadePID
from switch_casadi_controllers.reduced import ReducedParameters

from switch_casadi import SwitchModel, SwitchParameters
from switch_casadi.errors import ParameterError

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler: the exported controllers are not fuzzed")
HARNESS = Path(__file__).parent / "fuzz_controller.c"
V_MAX = 120.0
C = ReducedParameters.from_switch(SwitchParameters(), 4)
SPEED_MAX, CURRENT_MAX = 2 * V_MAX / C.K_e, 2 * V_MAX / C.R     # twice no-load speed and stall current


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


def context(model, direction="normal"):
    return ControlContext(model, 0.01, V_MAX, 45.0, 1.0, direction)


def fuzz(make, model, folder: Path, sequences: int, max_length: int, seed: int = 1) -> dict:
    """Export the controller, compile the harness against it and run it; its JSON summary."""
    exported = export_controller(make(), context(model), folder)
    prefix = exported.prefix
    program = folder / "fuzz"
    subprocess.run([compiler(), "-std=c99", "-O2", f"-DPREFIX={prefix}", f"-DMACRO={prefix.upper()}", "-include",
                    str(exported.files["api_header"]), "-o", str(program), str(HARNESS),
                    *map(str, exported.sources()), "-lm"], check=True, capture_output=True)
    done = subprocess.run([str(program), str(sequences), str(seed), str(max_length)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def assert_fuzzed(summary: dict, sequences: int) -> None:
    assert summary["sequences"] == sequences
    assert summary["hostile_samples"] > 0.25 * summary["steps"]     # the harness did inject faults
    assert summary["fail_safe_steps"] > 0 and summary["rerun_steps"] > 0


@needs_cc
def test_pid_library_under_100000_hostile_sequences(small, tmp_path):
    summary = fuzz(CascadePID, small, tmp_path, 100_000, 16)
    assert_fuzzed(summary, 100_000)
    assert summary["steps"] > 500_000


@needs_cc
@pytest.mark.slow
def test_mpc_library_under_5000_hostile_sequences(small, tmp_path):
    summary = fuzz(NonlinearMPC, small, tmp_path, 5_000, 4, seed=7)
    assert_fuzzed(summary, 5_000)


def hostile_sequence():
    """Samples of a throw with faults between them: (gap, speed, current) and the expected range codes."""
    good = [(0.1, 0.0, 0.0), (0.0995, 60.0, 25.0), (0.099, 120.0, 22.0)]
    bad = [((math.nan, 120.0, 20.0), STATUS["GAP"]), ((0.098, -math.inf, 20.0), STATUS["SPEED"]),
           ((0.098, 150.0, 1e308), STATUS["CURRENT"]), ((1e300, -1e20, math.inf), 7),
           ((0.098, -1000.0, 20.0), STATUS["SPEED"]), ((-0.5, 150.0, 20.0), STATUS["GAP"])]
    rows = [(y, 0) for y in good]
    for k, (y, code) in enumerate(bad):
        rows.append((y, code))
        rows.append(((0.097 - 1e-3 * k, 150.0 + 5 * k, 20.0), 0))
    return rows + [(y, code) for y, code in bad[:4]] + [((0.09, 160.0, 19.0), 0)]


def run(controller, rows):
    out = []
    for y, _ in rows:
        v = controller.step(Measurement(0.0, y[0], y[2], y[1]))
        out.append((v, controller.statuses[-1]))
    return out


def check_fail_safe(results, rows):
    """Finite and within +-V_MAX; the range codes as expected; held, then 0 V from the limit-th bad sample."""
    previous, streak = 0.0, 0
    for (v, status), (_, code) in zip(results, rows, strict=True):
        assert math.isfinite(v) and abs(v) <= V_MAX
        assert status & 7 == code
        streak = 0 if status == 0 else streak + 1
        if streak >= BAD_SAMPLE_LIMIT:
            assert v == 0.0 and status & STATUS["FAIL_SAFE"]
        elif streak:
            assert v == previous
        previous = v


@pytest.mark.parametrize("make", [CascadePID, NonlinearMPC], ids=["PID", "MPC"])
def test_python_controllers_reject_hostile_samples_and_forget_them(small, make):
    """The report's cases: MPC current +inf, speed -1e20, gap 1e300, a NaN; PID speed NaN and -1000 rad/s.
    Rejected samples leave no trace: the trusted samples alone give the same voltages."""
    rows = hostile_sequence()
    controller = make()
    controller.reset(context(small))
    results = run(controller, rows)
    check_fail_safe(results, rows)
    if "estimate" in controller.diagnostics:   # NaN where a sample was not trusted, the estimate otherwise
        estimates = np.array(controller.diagnostics["estimate"])
        trusted = np.array([status == 0 for _, status in results])
        assert np.all(np.isfinite(estimates[trusted])) and np.all(np.isnan(estimates[~trusted]))
    controller.reset(context(small))
    clean = [row for row, (_, status) in zip(rows, results, strict=True) if status == 0]
    assert [v for v, _ in run(controller, clean)] == [v for v, status in results if status == 0]


def test_pid_window_never_crosses_the_supply(small):
    """At -700 rad/s (a speed the drive can reach) the current window K_e omega +- R i_max lies wholly below
    -V_MAX: the answer is -V_MAX, not K_e omega + R i_max = -148.5 V; at +700 rad/s it is +V_MAX."""
    pid = CascadePID()
    pid.reset(context(small))
    assert C.K_e * -700 + C.R * 20 < -V_MAX
    assert pid.step(Measurement(0.0, 0.05, 0.0, -700.0)) == -V_MAX and pid.status == 0
    assert pid.step(Measurement(0.0, 0.05, 0.0, 700.0)) == V_MAX and pid.status == 0


def test_limits_are_what_the_drive_can_produce():
    limits = MeasurementLimits.of(C, V_MAX)
    assert limits.speed == pytest.approx(837.696, rel=1e-5) and limits.current == pytest.approx(92.3077, rel=1e-5)
    assert limits.gap == pytest.approx((-0.01, 0.15)) and limits.nut == pytest.approx((-0.1, 0.2))


def test_a_bad_start_nut_is_refused(small):
    pid = CascadePID()
    for nut in (math.nan, math.inf, 5.0):
        with pytest.raises(ParameterError, match="start_nut"):
            pid.reset(ControlContext(small, 0.01, V_MAX, 45.0, 1.0, "normal", nut))


@needs_cc
def test_c_and_python_give_the_same_voltages_and_statuses(small, tmp_path, monkeypatch):
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path / "cache"))
    rows = hostile_sequence()
    python, compiled = CascadePID(), CompiledController(CascadePID())
    python.reset(context(small, "reverse"))
    compiled.reset(context(small, "reverse"))
    assert run(compiled, rows) == run(python, rows)


@needs_cc
def test_a_bad_reset_gives_0_volts_until_a_good_one(small, tmp_path, monkeypatch):
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path / "cache"))
    compiled = CompiledController(CascadePID())
    compiled.reset(context(small))
    lib = ctypes.CDLL(str(compiled.library_path))
    lib.switch_pid_reset.argtypes = [ctypes.c_double, ctypes.c_double]
    lib.switch_pid_step.restype = ctypes.c_double
    lib.switch_pid_step.argtypes = [ctypes.POINTER(ctypes.c_double)]
    y = (ctypes.c_double * 3)(0.0995, 60.0, 25.0)
    for direction, nut in ((0.0, 0.0), (1.0, math.nan), (-1.0, math.inf), (math.nan, 0.0), (1.0, 1.0)):
        lib.switch_pid_reset(direction, nut)
        assert lib.switch_pid_step(y) == 0.0 and lib.switch_pid_status() == STATUS["NOT_EVALUATED"]
    assert lib.switch_pid_step(None) == 0.0 and lib.switch_pid_status() == STATUS["NOT_EVALUATED"]
    lib.switch_pid_reset(1.0, 0.0)
    assert lib.switch_pid_step(y) != 0.0 and lib.switch_pid_status() == 0


def faulty(signal, value, t_from, t_to=math.inf):
    from switch_casadi_controllers.harness import HarnessConfig, SensorFault, Sensors
    return HarnessConfig(sensors=Sensors(faults=(SensorFault(signal, value, t_from, t_to),)))


def dropout(plant, t_from, t_to):
    """The full plant, PID: the speed sensor reads NaN from t_from to t_to; the commands in that window."""
    from switch_casadi_controllers.harness import run_closed_loop
    from switch_casadi_controllers.scenarios import SCENARIOS
    model, integ = plant
    res = run_closed_loop(model, CascadePID(), SCENARIOS["nominal"], faulty("speed", math.nan, t_from, t_to), integ)
    window = np.flatnonzero((res.command_t >= t_from - 1e-9) & (res.command_t <= t_to + 1e-9))
    return res, res.command_V[window], res.command_V[window[0] - 1]


def test_a_closed_loop_rides_through_a_speed_sensor_dropout_while_braking(plant):
    """50 ms of NaN speed on the final approach: two samples hold the voltage, three give 0 V; once the
    sensor is back the throw closes, near the controller's 20 A."""
    res, volts, before = dropout(plant, 4.05, 4.09)
    assert list(volts) == [before, before, 0.0, 0.0, 0.0] and before > 10
    # resuming from 0 V the window (a steady-state bound) lets the current overshoot 20 A by 2.5 %
    assert res.row()["success"] and res.peak_drive_current() <= 20.0 * 1.05


def test_a_speed_sensor_dropout_at_cruise_ends_in_the_overload_trip(plant):
    """At cruise, the fail-safe 0 V brakes the motor through its armature, K_e omega / R ~ 40 A: the
    supervisor's overload trip (30 A) opens the circuit. The throw stops unclosed, a safe state."""
    res, volts, before = dropout(plant, 1.5, 1.595)
    assert list(volts) == [before, before, 0.0] and before == V_MAX
    assert res.row()["off_reason"] == "overload trip" and res.sim.events.closed_at is None
    assert res.peak_drive_current() <= res.sim.metadata["parameters"]["trip_current"] + 1e-6


def test_a_closed_loop_with_a_dead_gap_sensor_stops_the_motor(plant):
    from switch_casadi_controllers.harness import run_closed_loop
    from switch_casadi_controllers.scenarios import SCENARIOS
    model, integ = plant
    res = run_closed_loop(model, CascadePID(), SCENARIOS["nominal"], faulty("gap", math.inf, 1.3), integ)
    late = res.command_t >= 1.3 + 2 * 0.01 - 1e-9
    assert late.sum() > 10 and np.all(res.command_V[late] == 0.0) and np.all(np.isfinite(res.command_V))
    assert res.sim.events.closed_at is None
