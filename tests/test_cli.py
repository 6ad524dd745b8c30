import errno
import json
import os
import re
import stat
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

from switch_casadi import SwitchParameters
from switch_casadi.cli import main
from switch_casadi.parameters import describe


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_simulate_json_default_throw(capsys):
    code, out, _ = run(capsys, "simulate", "--json")
    s = json.loads(out)
    assert code == 0
    for key in ("closed_at_s", "motor_off_at_s", "throw_time_s", "peak_current_A", "energy_J", "peak_contact_force_N"):
        assert key in s
    assert 3.4 <= s["closed_at_s"] <= 4.1


def test_simulate_writes_csv_and_plot(capsys, tmp_path):
    code, out, _ = run(capsys, "simulate", "--t-end", "1.5", "--elements", "8", "--out", str(tmp_path / "a.csv"),
                       "--plot", str(tmp_path / "a.png"))
    assert code == 0 and "closed at" in out and (tmp_path / "a.csv").exists() and (tmp_path / "a.png").exists()


def test_simulate_compiled_names_its_code(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path))
    code, out, _ = run(capsys, "simulate", "--t-end", "1.5", "--elements", "4", "--compiled", "--rtol", "1e-3",
                       "--atol", "1e-3")
    assert code == 0 and "compiled code" in out and str(tmp_path) in out
    code, out, _ = run(capsys, "simulate", "--t-end", "1.5", "--elements", "4", "--compiled", "--solver", "cvodes")
    assert code == 0 and "compiled code is for idas only" in out


@pytest.mark.parametrize("argv,match", [
    (["simulate", "--elements", "0"], "--elements"),
    (["simulate", "--solver", "rk4"], "invalid choice: 'rk4'"),
    (["simulate", "--t-end", "-2"], "t_end"),
    (["simulate", "--params", "/no/such.toml"], "does not exist"),
    (["simulate", "--bogus"], "unrecognized arguments: --bogus"),
])
def test_bad_input_one_line_exit_2(capsys, argv, match):
    code, _, err = run(capsys, *argv)
    assert code == 2 and match in err and err.count("\n") == 1 and "Traceback" not in err


def test_bad_parameter_file(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[friction]\nmuu = 0.2\n")
    code, _, err = run(capsys, "simulate", "--params", str(bad))
    assert code == 2 and "unknown key 'muu'" in err


def test_params_round_trip(capsys, tmp_path):
    path = tmp_path / "p.toml"
    assert run(capsys, "params", "--out", str(path))[0] == 0
    code, out, _ = run(capsys, "params", "--params", str(path), "--json")
    assert code == 0 and json.loads(out)["I"]["value"] == 5.6e-6


def test_help_documents_every_option():
    out = subprocess.run([sys.executable, "-m", "switch_casadi.cli", "simulate", "--help"], capture_output=True,
                         text=True, check=True).stdout
    for option in ("--voltage", "--t-step", "--t-end", "--solver", "--elements", "--compiled", "--params", "--out",
                   "--plot", "--json"):
        assert option in out


@pytest.mark.slow
def test_validate_json(capsys, tmp_path):
    code, out, _ = run(capsys, "validate", "--json", "--out-dir", str(tmp_path))
    data = json.loads(out)
    assert code == 0 and data["passed"]
    names = [c["name"] for c in data["checks"]]
    for prefix in ("fig6a", "fig6b", "table2", "fig7"):
        assert any(n.startswith(prefix) for n in names)
    assert {"name", "value", "reference", "limit", "passed"} <= set(data["checks"][0])
    for fig in ("fig6a.png", "fig6b.png", "table2.png", "fig7.png"):
        assert (tmp_path / fig).stat().st_size > 10_000


# --- outputs: refused before the simulation, or after it with the summary kept -------------------------
def fast_throw(*extra):
    return ["simulate", "--t-end", "1.3", "--elements", "4", *extra]


@pytest.mark.parametrize("make,option,match", [
    (lambda d: d, "--out", "is a folder"),
    (lambda d: d / "missing" / "run.csv", "--out", "does not exist"),
    (lambda d: d / "run.xyz", "--plot", r"extension '\.xyz'"),
    (lambda d: d / "run", "--plot", "has no extension"),
    (lambda d: d, "--plot", "is a folder"),
])
def test_bad_output_refused_before_simulating(capsys, tmp_path, make, option, match):
    path = make(tmp_path)
    code, out, err = run(capsys, *fast_throw(option, str(path)))
    assert code == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err
    assert re.search(match, err) and str(path) in err
    assert not (tmp_path / "missing").exists()


def test_no_folder_created_at_the_root(capsys):
    folder = Path(f"/nonexistent_switch_casadi_{uuid.uuid4().hex}")
    code, _, err = run(capsys, *fast_throw("--out", str(folder / "run.csv")))
    assert code == 2 and "does not exist" in err and not folder.exists()


def test_fifo_refused_and_left_alone(capsys, tmp_path):
    fifo = tmp_path / "run.csv"
    os.mkfifo(fifo)
    code, _, err = run(capsys, *fast_throw("--out", str(fifo)))
    assert code == 2 and "not a regular file" in err and stat.S_ISFIFO(fifo.stat().st_mode)


def test_symlink_written_through(capsys, tmp_path):
    target = tmp_path / "defaults.toml"
    target.write_text("# old\n")
    link = tmp_path / "link.toml"
    link.symlink_to(target)
    assert run(capsys, "params", "--out", str(link))[0] == 0
    assert link.is_symlink() and "[motor]" in target.read_text()


def test_full_disk_after_the_run_prints_the_summary_then_the_error(capsys, tmp_path, monkeypatch):
    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "fsync", full)
    code, out, err = run(capsys, *fast_throw("--out", str(tmp_path / "run.csv"), "--json"))
    assert code == 2 and json.loads(out)["closed"] is False          # the result is printed, not lost
    assert err.count("\n") == 1 and "No space left on device" in err and "run.csv" in err
    assert list(tmp_path.iterdir()) == []                             # no half-written file, no temp file


def test_other_commands_check_their_outputs_first(capsys, tmp_path):
    (tmp_path / "file").write_text("")
    for argv in (["validate", "--out-dir", str(tmp_path / "file")],
                 ["control", "--plot", str(tmp_path / "file" / "sub")],
                 ["linearise", "--bode", str(tmp_path / "bode.gif2")],
                 ["linearise", "--save", str(tmp_path / "model.json")],
                 ["sweep", "spec.toml", "--out", str(tmp_path / "file")],
                 ["faults", "--out", str(tmp_path / "file")],
                 ["bench", "--out", str(tmp_path)],
                 ["plot", "run.csv", "--out", str(tmp_path / "f.png" / "x.png")]):
        code, out, err = run(capsys, *argv)
        assert code == 2 and out == "" and err.count("\n") == 1 and "Traceback" not in err, argv


# --- inputs -------------------------------------------------------------------------------------------
def test_step_after_the_end_is_refused(capsys):
    code, out, err = run(capsys, "simulate", "--t-step", "5", "--t-end", "3", "--elements", "4")
    assert code == 2 and out == "" and "never happens" in err and "--allow-no-step" in err
    code, out, _ = run(capsys, "simulate", "--t-step", "5", "--t-end", "3", "--elements", "4", "--allow-no-step",
                       "--json")
    summary = json.loads(out)
    assert code == 0 and not summary["closed"] and summary["peak_current_A"] == 0


@pytest.mark.parametrize("voltage", ["1e6", "-5", "nan"])
def test_voltage_outside_the_supply_range(capsys, voltage):
    code, out, err = run(capsys, "simulate", "--voltage", voltage)
    assert code == 2 and out == "" and err.count("\n") == 1 and "--voltage" in err
    assert ("[0, 1000] V" in err) != (voltage == "nan") and ("finite" in err) == (voltage == "nan")


def test_elements_two_works(capsys):
    code, out, _ = run(capsys, "simulate", "--elements", "2", "--json")
    assert code == 0 and 3.4 <= json.loads(out)["closed_at_s"] <= 4.1


def test_params_pointing_at_a_folder_or_an_empty_file(capsys, tmp_path):
    code, _, err = run(capsys, "simulate", "--params", str(tmp_path))
    assert code == 2 and "is not a file" in err and "does not exist" not in err
    (tmp_path / "empty.toml").write_text("# nothing here\n")
    code, _, err = run(capsys, "simulate", "--params", str(tmp_path / "empty.toml"))
    assert code == 2 and "holds no parameters" in err


def test_usage_errors_name_the_program_once(capsys):
    code, _, err = run(capsys, "simulate", "--bogus")
    assert code == 2 and err.count("switch-casadi") == 1 and err.startswith("switch-casadi: error: unrecognized")
    code, _, err = run(capsys, "simulate", "--solver", "rk4")
    assert code == 2 and err.count("switch-casadi") == 1 and err.startswith("switch-casadi simulate: error:")


def test_version(capsys):
    import casadi

    from switch_casadi import __version__
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    out = capsys.readouterr().out
    assert info.value.code == 0 and out.startswith(f"switch-casadi {__version__}") and casadi.__version__ in out


def test_summary_in_millimetres(capsys):
    code, out, _ = run(capsys, *fast_throw())
    assert code == 0
    assert re.search(r"final toe A\s+[-0-9.e]+ mm", out) and re.search(r"peak penetration\s+[-0-9.e]+ mm", out)
    assert " m\n" not in out and " m/s\n" not in out


def test_plot_overlays_runs(capsys, tmp_path):
    run(capsys, *fast_throw("--out", str(tmp_path / "sim.csv")))
    (tmp_path / "meas.csv").write_text("t [ms],current [mA],toe_a [mm]\n0,0,0\n500,300,0\n1200,500,5\n")
    code, out, _ = run(capsys, "plot", str(tmp_path / "sim.csv"), str(tmp_path / "meas.csv"), "--signals",
                       "toe_a,current,supply_voltage", "--out", str(tmp_path / "f.png"), "--json")
    report = json.loads(out)
    assert code == 0 and (tmp_path / "f.png").stat().st_size > 10_000
    assert report["missing"] == [{"run": "meas.csv", "signal": "supply_voltage"}]
    code, _, err = run(capsys, "plot", str(tmp_path / "meas.csv"), "--signals", "torque", "--out",
                       str(tmp_path / "g.png"))
    assert code == 2 and "no run has a signal 'torque'" in err and not (tmp_path / "g.png").exists()


def test_writes_are_confirmed_on_stderr_and_quiet_silences_them(capsys, tmp_path):
    csv, png = tmp_path / "a.csv", tmp_path / "a.png"
    code, out, err = run(capsys, *fast_throw("--out", str(csv), "--plot", str(png)))
    assert code == 0 and f"switch-casadi: wrote {csv}\n" in err and f"switch-casadi: wrote {png}\n" in err
    assert "wrote" not in out
    for argv in (["-q", *fast_throw("--out", str(csv))], [*fast_throw("--out", str(csv)), "--quiet"]):
        code, out, err = run(capsys, *argv)
        assert code == 0 and err == "" and "closed at" in out
    code, _, err = run(capsys, "params", "--out", str(tmp_path / "p.toml"))
    assert code == 0 and f"wrote {tmp_path / 'p.toml'}" in err


def test_json_stdout_stays_json_when_files_are_written(capsys, tmp_path):
    code, out, err = run(capsys, *fast_throw("--json", "--out", str(tmp_path / "a.csv")))
    assert code == 0 and json.loads(out)["closed"] in (True, False) and "wrote" in err


def test_text_summary_prints_every_energy_term(capsys):
    code, out, _ = run(capsys, "simulate", "--json")
    balance = json.loads(out)["energy_balance"]
    code, out, _ = run(capsys, "simulate")
    assert code == 0
    for name in [*balance["dissipated_J"], *balance["stored_end_J"]]:
        assert re.search(rf"(lost|stored): {name}\b", out), name
    supply = re.search(r"energy in: supply\s+([-0-9.e]+) J", out)
    assert float(supply.group(1)) == pytest.approx(balance["supply_J"], rel=1e-4)
    residual = re.search(r"energy balance residual\s+([-0-9.e]+) J", out)
    assert float(residual.group(1)) == pytest.approx(balance["residual_J"], rel=1e-4)


def test_help_imports_no_numerics():
    """--help lists every command without importing CasADi, python-control or matplotlib (each costs
    0.1-1.4 s): their imports wait for the command that needs them."""
    code = ("import sys\nfrom switch_casadi.cli import main\n"
            "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            "print(sorted(m for m in ('casadi', 'control', 'matplotlib', 'scipy') if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    assert done.stdout.strip().splitlines()[-1] == "[]"
    assert "linearise" in done.stdout and "animate" in done.stdout and "calibrate" in done.stdout


def test_linearize_is_an_alias_of_linearise(capsys):
    code, out, _ = run(capsys, "linearize", "--elements", "4", "--json")
    assert code == 0 and "poles" in json.loads(out)


@pytest.mark.parametrize("argv,match", [
    (["simulate", "--params", "{mine}", "--out", "{mine}"], "--out '{mine}' would overwrite the input --params"),
    (["params", "--params", "{mine}", "--out", "{mine}"], "--out '{mine}' would overwrite the input --params"),
    (["simulate", "--out", "{same}", "--plot", "{same}"], "--plot '{same}' would overwrite the output --out"),
    (["plot", "{run}", "--out", "{run}"], "--out '{run}' would overwrite the input RUNS"),
])
def test_no_output_replaces_an_input_or_another_output(capsys, tmp_path, argv, match):
    """`--params mine.toml --out mine.toml` replaced the parameters with CSV; `--out same.png --plot same.png`
    lost the CSV."""
    paths = {"mine": tmp_path / "mine.toml", "same": tmp_path / "same.png", "run": tmp_path / "run.png"}
    paths["mine"].write_text("[motor]\nR_m = 2.6\n")
    paths["run"].write_bytes(b"not a recording")
    names = {k: str(v) for k, v in paths.items()}
    code, out, err = run(capsys, *[a.format(**names) for a in argv])
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert match.format(**names) in err
    assert paths["mine"].read_text() == "[motor]\nR_m = 2.6\n" and not paths["same"].exists()
    assert paths["run"].read_bytes() == b"not a recording"


def test_parameters_valid_alone_but_not_together_end_with_exit_3_naming_the_energy(capsys, tmp_path):
    """Every parameter at its upper limit (obstacles at half the stroke) gave toe B at 248 mm, a contact force of
    2.5e11 N and a negative supply energy, exit 0."""
    values = {**{row["name"]: row["hi"] for row in describe()}, "obstruction_gap": 0.25, "obstruction_gap_b": 0.25}
    path = tmp_path / "upper.toml"
    SwitchParameters(**values).save(path)                       # each value valid alone, and the set accepted
    code, out, err = run(capsys, "simulate", "--params", str(path), "--elements", "4", "--t-end", "3")
    assert code == 3 and out == "" and len(err.strip().splitlines()) == 1
    supply = float(re.search(r"the supply energy is negative \((-[\d.e+]+) J", err).group(1))
    assert supply < -100 and "residual" in err and "check the parameter set" in err
