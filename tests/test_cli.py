import json
import subprocess
import sys

import pytest

from switch_casadi.cli import main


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
