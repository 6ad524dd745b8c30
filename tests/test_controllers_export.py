import json
import subprocess

import numpy as np
import pytest
from switch_casadi_controllers.export import (
    CompiledController,
    MeasurementRecorder,
    build,
    compiler,
    export_controller,
    read_measurements,
    write_measurements,
)
from switch_casadi_controllers.harness import ControlContext, run_closed_loop
from switch_casadi_controllers.mpc import NonlinearMPC
from switch_casadi_controllers.openloop import OpenLoop
from switch_casadi_controllers.pid import CascadePID
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi.cli import main
from switch_casadi.errors import ParameterError

needs_cc = pytest.mark.skipif(compiler() is None, reason="no C compiler (cc, gcc or $CC): the generated C "
                                                         "controllers are not compiled or compared")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path / "cache"))


def context(model):
    return ControlContext(model, 0.01, 120.0, 45.0, 1.0)


def c_equals_python(plant, make, direction="normal"):
    model, integ = plant
    py_controller, c_controller = make(), CompiledController(make())
    python = run_closed_loop(model, py_controller, SCENARIOS["nominal"], integrator=integ, direction=direction)
    compiled = run_closed_loop(model, c_controller, SCENARIOS["nominal"], integrator=integ, direction=direction)
    if "estimate" in py_controller.diagnostics:   # the MPC's EKF, through the C API's diagnostics
        estimates = np.array([d[1:] for d in c_controller.diagnostics])
        assert np.max(np.abs(estimates - np.array(py_controller.diagnostics["estimate"])), axis=0) \
            == pytest.approx(0.0, abs=1e-9)
    assert python.row()["success"] and len(compiled.command_V) == len(python.command_V)
    assert np.max(np.abs(compiled.command_V - python.command_V)) <= 1e-6
    assert compiled.sim.events.closed_at == pytest.approx(python.sim.events.closed_at, abs=1e-9)


@needs_cc
@pytest.mark.parametrize("direction", ["normal", "reverse"])
def test_pid_in_c_gives_the_python_voltages(plant, cache, direction):
    c_equals_python(plant, CascadePID, direction)


@needs_cc
@pytest.mark.slow
def test_mpc_in_c_gives_the_python_voltages(plant, cache):
    for direction in ("normal", "reverse"):   # one library: the direction is set at reset
        c_equals_python(plant, NonlinearMPC, direction)


@needs_cc
def test_standalone_driver_replays_a_recorded_throw(plant, tmp_path):
    model, integ = plant
    recorder = MeasurementRecorder(CascadePID())
    res = run_closed_loop(model, recorder, SCENARIOS["friction_high"], integrator=integ)
    write_measurements(tmp_path / "y.txt", recorder.starts * 2, recorder.throws * 2)   # two throws, a reset each
    starts, throws = read_measurements(tmp_path / "y.txt")
    assert starts == [(1.0, 0.0)] * 2 and [len(t) for t in throws] == [len(res.command_V)] * 2
    exported = export_controller(CascadePID(), context(model), tmp_path / "src")
    driver = build(exported, "driver")
    out = subprocess.run([str(driver), str(tmp_path / "y.txt")], capture_output=True, text=True, check=True)
    volts = np.array(out.stdout.split(), dtype=float)
    assert np.max(np.abs(volts - np.r_[res.command_V, res.command_V])) <= 1e-6
    timed = subprocess.run([str(driver), "--time", str(tmp_path / "y.txt"), "--out", str(tmp_path / "v.txt")],
                           capture_output=True, text=True, check=True)
    summary = json.loads(timed.stdout)
    assert summary["steps"] == 2 * len(res.command_V) and summary["failed_steps"] == 0
    assert summary["wall_us_median"] <= summary["wall_us_max"]
    assert np.array_equal(np.loadtxt(tmp_path / "v.txt"), volts)


def test_export_writes_the_documented_api(plant, tmp_path):
    model, _ = plant
    exported = export_controller(CascadePID(), context(model), tmp_path)
    header = exported.files["api_header"].read_text()
    for name in ("switch_pid_init(void)", "switch_pid_reset(double direction, double nut)",
                 "switch_pid_step(const double y[",
                 "switch_pid_status(void)", "gap to its stock rail, m", "motor speed in the throw direction, rad/s",
                 "motor current in the throw direction, A"):
        assert name in header
    sources = "".join(p.read_text() for p in exported.sources())
    assert "malloc" not in sources and "#include <math.h>" in sources
    assert set(exported.files) == {"api_header", "api_source", "eval_source", "eval_header", "driver", "makefile"}


def test_only_step_function_controllers_export(plant, tmp_path):
    model, _ = plant
    with pytest.raises(ParameterError, match="step Function"):
        export_controller(OpenLoop(), context(model), tmp_path)
    with pytest.raises(ParameterError, match="C identifier"):
        export_controller(CascadePID(), context(model), tmp_path, prefix="2pid")


def test_export_controller_command(tmp_path, capsys):
    assert main(["export-controller", "pid", "--out", str(tmp_path), "--elements", "4", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["prefix"] == "switch_pid"
    assert all((tmp_path / p).exists() for p in out["files"].values())
    assert main(["export-controller", "lqr", "--out", str(tmp_path)]) == 2
    assert "lqr" in capsys.readouterr().err


def export_cli(out, *extra):
    return ["export-controller", "pid", "--out", str(out), "--elements", "4", *extra]


def snapshot(folder):
    """Every file of a folder and its bytes."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_folder_with_the_users_files_is_refused_unless_forced(tmp_path, capsys):
    out = tmp_path / "pid"
    out.mkdir()
    (out / "Makefile").write_text("my own build\n")
    (out / "notes.txt").write_text("mine\n")
    assert main(export_cli(out)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds files switch-casadi did not write (Makefile, notes.txt)" in err[0]
    assert "--force" in err[0] and snapshot(out) == {"Makefile": b"my own build\n", "notes.txt": b"mine\n"}
    assert main(export_cli(out, "--force")) == 0
    assert (out / "notes.txt").read_text() == "mine\n" and "switch_pid_driver" in (out / "Makefile").read_text()
    assert [p.name for p in tmp_path.iterdir()] == ["pid"]            # no staging folder left


def test_a_re_export_replaces_the_old_one_whole(tmp_path, capsys):
    out = tmp_path / "pid"
    assert main(export_cli(out, "--v-max", "120")) == 0
    first = snapshot(out)
    assert main(export_cli(out, "--v-max", "100")) == 0
    second = snapshot(out)
    assert set(first) == set(second) and "#define SWITCH_PID_V_MAX 100.0" in second["switch_pid.h"].decode()
    assert [p.name for p in tmp_path.iterdir()] == ["pid"]


def test_an_export_that_fails_midway_leaves_the_old_one(tmp_path, capsys, monkeypatch):
    """Fault injection: the compiler dies after the sources were written (a Ctrl-C, a full disk)."""
    out = tmp_path / "pid"
    assert main(export_cli(out, "--v-max", "120")) == 0
    before = snapshot(out)

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr("switch_casadi_controllers.export.build", interrupted)
    assert main(export_cli(out, "--v-max", "100", "--build")) == 130
    assert snapshot(out) == before and [p.name for p in tmp_path.iterdir()] == ["pid"]


def wait_for(glob_in, pattern, process, timeout=120.0):
    """The first path matching ``pattern`` in ``glob_in`` while ``process`` runs (None if it ended first)."""
    import time
    end = time.monotonic() + timeout
    while time.monotonic() < end and process.poll() is None:
        found = sorted(glob_in.glob(pattern))
        if found:
            return found[0]
        time.sleep(0.005)
    return None


@pytest.mark.parametrize("signal_name", ["SIGKILL", "SIGTERM"])
def test_a_killed_export_leaves_the_old_export(tmp_path, signal_name):
    """A real kill while the new export is being written: the folder is byte for byte the old one. SIGTERM
    also removes the staging folder and exits 143 with one line; SIGKILL leaves only that hidden folder,
    beside the export, which a later export ignores."""
    import signal
    import sys
    out = tmp_path / "pid"
    assert main(export_cli(out, "--v-max", "120")) == 0
    before = snapshot(out)
    process = subprocess.Popen([sys.executable, "-m", "switch_casadi.cli", *export_cli(out, "--v-max", "100",
                                                                                        "--build")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stage = wait_for(tmp_path, ".pid.*.tmp", process)
    assert stage is not None, process.communicate()
    process.send_signal(getattr(signal, signal_name))
    _, err = process.communicate(timeout=60)
    after = snapshot(out)
    if after != before:   # the signal came after the swap (a loaded machine): then the whole new export
        assert "#define SWITCH_PID_V_MAX 100.0" in after["switch_pid.h"].decode()
        assert set(after) == set(before) | {"switch_pid_driver", "libswitch_pid.so"}
    if signal_name == "SIGTERM":
        assert process.returncode in (0, 143) and err.strip().splitlines()[-1:] in ([], ["switch-casadi: terminated"])
        assert [p.name for p in tmp_path.iterdir()] == ["pid"]
    assert main(export_cli(out, "--v-max", "100")) == 0
    assert "#define SWITCH_PID_V_MAX 100.0" in (out / "switch_pid.h").read_text()


def test_a_read_only_place_is_one_line(tmp_path, capsys, monkeypatch):
    assert main(export_cli("/proc/switch-casadi/pid")) == 2      # read-only even for root
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("switch-casadi: error: --out") and "Traceback" not in err[0]

    def refuse(*args, **kwargs):   # a folder that becomes read-only after the check (root ignores chmod)
        raise PermissionError(13, "Permission denied")
    monkeypatch.setattr("switch_casadi.folders.tempfile.mkdtemp", refuse)
    assert main(export_cli(tmp_path / "pid")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"switch-casadi: error: --out '{tmp_path / 'pid'}': cannot write in '{tmp_path}': Permission denied"]


def test_casadi_unable_to_write_is_one_line(tmp_path, capsys, monkeypatch):
    """CasADi's RuntimeError when the generated C cannot be written (a full disk) was a traceback."""
    import casadi

    def full(self, prefix):
        raise RuntimeError(".../CodeGenerator.cpp:42: Failed to open file 'x_eval.c' for writing")
    monkeypatch.setattr(casadi.CodeGenerator, "generate", full)
    assert main(export_cli(tmp_path / "pid")) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write the generated C into" in err[0] and "Failed to open file" in err[0]
    assert list(tmp_path.iterdir()) == []
