"""The calibrate and diagnose commands: results, files, and every bad input's exit status."""

import json
import re
from pathlib import Path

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
    assert result["adequate"] is True and result["inadequacy"] == ""
    for channel in ("current", "toe_a"):
        a = result["adequacy"][channel]
        assert set(a) >= {"rms_residual", "noise", "ratio", "p_value"}
        assert a["ratio"] == pytest.approx(1.0, abs=0.05) and a["p_value"] > 1e-3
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


def test_an_inadequate_fit_exits_1_naming_the_channel(recordings, tmp_path, capsys):
    # the truth's K_e is 6 % below the file's: R_m alone cannot follow the current
    out = tmp_path / "fitted.toml"
    code = main(["calibrate", recordings[0], "--fit", "R_m", "--elements", "4", "--json", "--out", str(out)])
    assert code == 1
    captured = capsys.readouterr()
    result = json.loads(captured.out)
    assert result["adequate"] is False and result["ci95"] == {"R_m": None}
    last = captured.err.strip().splitlines()[-1]
    assert re.match(r"switch-casadi: calibrate: the model does not explain current: rms residual [\d.]+ x its noise",
                    last)
    assert "the model did not explain the data: no interval" in out.read_text()
    assert main(["calibrate", recordings[0], "--fit", "R_m", "--elements", "4"]) == 1
    text = capsys.readouterr().out
    assert "NOT ADEQUATE" in text and "not 95 %" in text


def test_given_noise_and_a_fitted_offset(recordings, capsys):
    code = main(["calibrate", recordings[0], "--fit", "R_m,K_e,offset:current", "--noise", "current=0.1,toe_a=1e-4",
                 "--elements", "4", "--json"])
    assert code == 0
    result = json.loads(capsys.readouterr().out)
    assert result["noise"] == {"current": 0.1, "toe_a": 1e-4}
    lo, hi = result["ci95"]["offset:current"]
    assert lo < 0.0 < hi                                                   # the recording has no offset
    assert main(["calibrate", recordings[0], "--fit", "R_m,offset:nothing", "--elements", "4"]) == 2
    assert "'nothing' is not a fitted channel" in capsys.readouterr().err


@pytest.mark.slow
def test_diagnose_json(recordings, capsys):
    assert main(["diagnose", recordings[0], "--elements", "4", "--workers", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert set(result) >= {"most_likely", "ambiguous", "ranking", "explained", "probabilities"}
    assert sum(result["probabilities"].values()) == pytest.approx(1.0)
    assert "healthy" in result["probabilities"]
    assert {"fault", "severity", "criterion"} <= set(result["ranking"][0])
    assert "healthy" in [r["fault"] for r in result["ranking"]]


def test_a_loggers_file_is_read_through_the_column_mapping(recordings, tmp_path, capsys):
    """Time [ms], I_motor [A], Toe position [mm] and a column the fit does not use, named in the output."""
    data = np.loadtxt(recordings[0], delimiter=",", skiprows=1)
    logger = tmp_path / "logger.csv"
    np.savetxt(logger, np.column_stack([1e3 * data[:, 0], data[:, 1], data[:, 2], data[:, 3], 20 + 0 * data[:, 0]]),
               delimiter=",", header="Time [ms],U [V],I_motor [A],Toe position [mm],Temperature [degC]", comments="",
               fmt="%.10g")
    code = main(["calibrate", str(logger), "--fit", "R_m,K_e", "--elements", "4", "--json", "--columns",
                 "t=Time [ms],supply_voltage=U,current=I_motor [A],toe_a=Toe position [mm]"])
    assert code == 0
    out, err = capsys.readouterr()
    result = json.loads(out)
    assert result["estimates"]["R_m"] == pytest.approx(TRUTH["R_m"], rel=0.02)
    assert result["recordings"][0]["signals"] == ["current", "toe_a"]
    assert result["recordings"][0]["unused_columns"] == ["Temperature [degC]"]
    assert "iteration" in err                                              # progress on stderr, also with --json


def test_the_same_recording_twice_is_refused(recordings, tmp_path, capsys):
    copy = tmp_path / "copy.csv"
    copy.write_bytes(Path(recordings[0]).read_bytes())
    for twice in ([recordings[0], recordings[0]], [recordings[0], str(copy)]):
        assert main(["calibrate", *twice, "--fit", "R_m", "--elements", "4"]) == 2
        assert "give each recording once" in capsys.readouterr().err


def test_figures_are_at_most_2000_px_and_only_files_written_are_listed(recordings, tmp_path, capsys):
    from PIL import Image
    plot = tmp_path / "fit.png"
    assert main(["calibrate", *recordings, "--fit", "R_m,K_e", "--elements", "4", "--plot", str(plot)]) == 0
    text = capsys.readouterr().out
    written = sorted(tmp_path.iterdir())
    assert [p.name for p in written] == ["fit.png", "fit_correlation.png"]
    for path in written:
        assert f"written: {path}" in text
        assert max(Image.open(path).size) <= 2000
    assert "_profile" not in text


@pytest.fixture(scope="module")
def reverse_recording(tmp_path_factory):
    """A reverse throw (blade B closing) of the TRUTH machine, recorded with the relay's polarity."""
    model = SwitchModel(n_elements=4)
    rec = synthetic_recording(model, model.params.replace(**TRUTH), voltage=120.0, t_step=0.3, t_end=3.5, seed=5,
                              direction="reverse")
    return write_csv(tmp_path_factory.mktemp("reverse") / "reverse.csv", rec)


def test_a_reverse_throw_calibrates_like_a_normal_one(reverse_recording, capsys):
    assert main(["calibrate", reverse_recording, "--fit", "R_m,K_e", "--elements", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["recordings"][0]["direction"] == "reverse"
    for name, true in TRUTH.items():
        assert result["ci95"][name][0] < true < result["ci95"][name][1]


@pytest.mark.slow
def test_a_healthy_reverse_throw_is_not_diagnosed_as_a_fault(tmp_path, capsys):
    model = SwitchModel(n_elements=4)
    path = write_csv(tmp_path / "healthy_reverse.csv", synthetic_recording(model, voltage=120.0, t_step=0.3,
                                                                          t_end=3.5, seed=6, direction="reverse"))
    assert main(["diagnose", path, "--elements", "4", "--json"]) == 0
    out, err = capsys.readouterr()
    result = json.loads(out)
    assert "healthy (healthy): chi2" in err and "lock (c_lock): chi2" in err   # progress, also with --json
    assert result["direction"] == "reverse" and result["unused_columns"] == []
    assert result["most_likely"] == "healthy" or (result["ambiguous"] and "healthy" in result["candidates"])


def test_a_recording_that_starts_mid_throw_exits_2_saying_where(recordings, tmp_path, capsys):
    data = np.loadtxt(recordings[0], delimiter=",", skiprows=1)
    late = tmp_path / "late.csv"
    np.savetxt(late, data[data[:, 0] >= 1.5], delimiter=",", header="t [s],supply_voltage [V],current [A],toe_a [mm]",
               comments="", fmt="%.10g")
    assert main(["calibrate", str(late), "--fit", "R_m", "--elements", "4"]) == 2
    err = capsys.readouterr().err.strip()
    assert re.search(r"late.csv: motion at the first sample \(t = 1.5 s\): the current is 0.5\d* A .*; toe_a is "
                     r"3\d\.?\d* mm \(at rest: within 10 mm of 0 mm\)", err)
    assert len(err.splitlines()) == 1


def test_a_realistic_logger_file_calibrates_with_the_truth_inside_its_intervals(tmp_path, capsys):
    """2 kHz, a switch-on between samples, a supply sagging through 0.3 ohm, noise 0.15 A / 0.2 mm,
    a 0.1 A offset, 12 bits, a 0.3 s pre-trigger, one outlier, the logger's own column names."""
    from switch_casadi.calibration.synthetic import degrade, sagging_supply_throw
    model = SwitchModel(n_elements=4)
    truth = model.params.replace(**TRUTH)
    res = sagging_supply_throw(model, 110.0, 0.3, t_step=0.5023, t_end=4.0, dt=5e-4, params=truth)
    rec = degrade(res, rate_hz=2000, current_noise=0.15, toe_noise=2e-4, voltage_noise=0.2, current_offset=0.1,
                  bits=12, pre_trigger_s=0.3, outliers=1, seed=4)
    path = tmp_path / "logger.csv"
    np.savetxt(path, np.column_stack([1e3 * rec.t, rec["supply_voltage"], rec["current"], 1e3 * rec["toe_a"]]),
               delimiter=",", header="Time [ms],U_supply [V],I_motor [A],Toe A [mm]", comments="", fmt="%.8g")
    assert main(["calibrate", str(path), "--fit", "R_m,K_e,offset:current", "--elements", "4", "--json",
                 "--columns", "t=Time [ms],supply_voltage=U_supply,current=I_motor,toe_a=Toe A [mm]"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["adequate"]
    for name, true in {**TRUTH, "offset:current": 0.1}.items():
        assert result["ci95"][name][0] < true < result["ci95"][name][1], name


@pytest.mark.slow
def test_an_obstacle_in_a_reverse_throw_is_found_in_blade_bs_gap(tmp_path, capsys):
    model = SwitchModel(n_elements=4)
    rec = synthetic_recording(model, model.params.replace(obstruction_gap_b=0.005), voltage=120.0, t_step=0.3,
                              t_end=3.5, seed=8, direction="reverse")
    assert main(["diagnose", write_csv(tmp_path / "obstructed.csv", rec), "--elements", "4", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["most_likely"] == "obstruction" and not result["ambiguous"]
    assert result["ranking"][0]["severity"]["obstruction_gap_b"] == pytest.approx(0.005, rel=0.01)


@pytest.fixture(scope="module")
def fine_throw():
    """The TRUTH machine's throw at 10 kHz, its switch-on (0.5023 s) between any slower logger's samples."""
    model = SwitchModel(n_elements=4)
    from switch_casadi import simulate
    return simulate(model, voltage=120.0, t_step=0.5023, t_end=4.0, dt=1e-4, params=model.params.replace(**TRUTH),
                    rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize("rate", [200, pytest.param(10_000, marks=pytest.mark.slow)])
def test_a_logger_at_either_end_of_the_rates_calibrates_adequately(fine_throw, rate, tmp_path, capsys):
    from switch_casadi.calibration.synthetic import degrade
    rec = degrade(fine_throw, rate_hz=rate, current_noise=0.15, toe_noise=2e-4, voltage_noise=0.2, bits=12,
                  pre_trigger_s=0.2, seed=3)
    assert main(["calibrate", write_csv(tmp_path / f"r{rate}.csv", rec), "--fit", "R_m,K_e", "--elements", "4",
                 "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["adequate"]
    for name, true in TRUTH.items():
        assert result["ci95"][name][0] < true < result["ci95"][name][1], name
