"""The calibrate and diagnose commands: results, files, and every bad input's exit status."""

import json
import re

import numpy as np
import pytest

from switch_casadi import SwitchModel, SwitchParameters
from switch_casadi.calibration import synthetic_recording
from switch_casadi.cli import main

TRUTH = {"R_m": 2.9, "K_e": 0.27}


def write_csv(path, rec, columns=("supply_voltage", "current", "toe_a"), toe_in_mm=True):
    """A recording as a data logger's CSV: toe in mm (converted on reading)."""
    header, data = ["t [s]"], [rec.t]
    for name in columns:
        if name == "toe_a" and toe_in_mm:
            header.append("toe_a [mm]")
            data.append(1e3 * rec[name])
        else:
            header.append(f"{name} [{rec.units[name]}]")
            data.append(rec[name])
    np.savetxt(path, np.column_stack(data), delimiter=",", header=",".join(header), comments="", fmt="%.10g")
    return str(path)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("recordings")
    model = SwitchModel(n_elements=4)
    truth = model.params.replace(**TRUTH)
    return [write_csv(folder / f"throw_{v:g}V.csv", synthetic_recording(model, truth, voltage=v, t_end=3.0,
                                                                        seed=seed))
            for v, seed in ((120.0, 31), (100.0, 32))]


def test_calibrate_writes_a_parameter_file_and_figures(recordings, tmp_path, capsys):
    out, plot = tmp_path / "fitted.toml", tmp_path / "fit.png"
    code = main(["calibrate", *recordings, "--fit", "R_m,K_e", "--elements", "4", "--out", str(out),
                 "--plot", str(plot), "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= {"estimates", "std_errors", "ci95", "correlation", "rmse", "iterations", "converged",
                           "unidentifiable"}
    for name, true in TRUTH.items():
        assert result["estimates"][name] == pytest.approx(true, rel=0.02)
        assert result["ci95"][name][0] < true < result["ci95"][name][1]
    assert result["rmse"]["toe_a"] == pytest.approx(1e-4, rel=0.05)      # read in mm, fitted in m
    fitted = SwitchParameters.load(out)                                    # a file every --params accepts
    assert fitted.R_m == pytest.approx(result["estimates"]["R_m"])
    lines = {line.split(" = ")[0]: line for line in out.read_text().splitlines() if " = " in line}
    lo, hi = result["ci95"]["R_m"]
    assert f"# [ohm] fitted to {recordings[0]}, {recordings[1]} by switch-casadi calibrate (95 % [{lo:.6g}, " \
           f"{hi:.6g}])" in lines["R_m"]
    assert "fitted" not in lines["L_m"] and "fitted" in lines["K_e"]       # what was not fitted keeps its source
    assert plot.exists() and (tmp_path / "fit_correlation.png").exists()


def test_calibrate_table2_text_report(capsys):
    assert main(["calibrate", "--static", "table2", "--fit", "I", "--elements", "4"]) == 0
    text = capsys.readouterr().out
    assert "I" in text and "95 % interval" in text


@pytest.mark.parametrize("case,match", [
    ("no_current", "required column 'current'"),
    ("backwards", "does not increase"),
    ("unknown", "unknown parameter 'nu'"),
    ("no_influence", "'cutoff_delay' has no influence"),
    ("nothing", "give recordings"),
    ("out_folder", "--out .*folder .* does not exist"),
    ("plot_format", "--plot 'fit.xyz' has extension '.xyz'"),
])
def test_bad_input_exits_2_with_one_line(recordings, tmp_path, capsys, case, match):
    args = {"no_current": None, "backwards": None, "unknown": [recordings[0], "--fit", "nu"],
            "no_influence": [recordings[0], "--fit", "cutoff_delay"], "nothing": ["--fit", "R_m"],
            "out_folder": [recordings[0], "--fit", "R_m", "--out", str(tmp_path / "no" / "fitted.toml")],
            "plot_format": [recordings[0], "--fit", "R_m", "--plot", "fit.xyz"]}[case]
    if case == "no_current":
        bad = tmp_path / "no_current.csv"
        bad.write_text("t [s],supply_voltage [V]\n0,0\n0.001,120\n0.002,120\n")
        args = [str(bad), "--fit", "R_m"]
    if case == "backwards":
        bad = tmp_path / "backwards.csv"
        bad.write_text("t [s],supply_voltage [V],current [A]\n0,0,0\n0.002,120,1\n0.001,120,2\n")
        args = [str(bad), "--fit", "R_m"]
    assert main(["calibrate", *args, "--elements", "4"]) == 2
    out, err = capsys.readouterr()
    assert re.search(match, err.strip()) and len(err.strip().splitlines()) == 1 and out == ""   # before any fit


def test_a_fit_that_does_not_converge_exits_3_and_writes_nothing(recordings, tmp_path, capsys):
    out = tmp_path / "fitted.toml"
    code = main(["calibrate", recordings[0], "--fit", "R_m,K_e", "--elements", "4", "--max-iterations", "1",
                 "--out", str(out), "--plot", str(tmp_path / "fit.png")])
    assert code == 3
    assert "did not converge" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow
def test_diagnose_json(recordings, capsys):
    assert main(["diagnose", recordings[0], "--elements", "4", "--workers", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= {"most_likely", "ambiguous", "ranking"}
    assert {"fault", "severity", "criterion"} <= set(result["ranking"][0])
    assert "healthy" in [r["fault"] for r in result["ranking"]]
