"""Every script in examples/ runs as a user would run it (on a coarse mesh), and says what it claims."""

import csv
import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def run(script: str, *args: str, timeout: float = 600) -> str:
    done = subprocess.run([sys.executable, str(EXAMPLES / script), *args], capture_output=True, text=True,
                          timeout=timeout)
    assert done.returncode == 0, done.stderr[-2000:] + done.stdout[-2000:]
    return done.stdout


def test_every_script_is_run_by_a_test():
    tested = {"parameter_study.py", "controller_design.py", "calibrate_recording.py", "fmu_cosimulation.py"}
    assert {p.name for p in EXAMPLES.glob("*.py")} == tested


def test_parameter_study_friction_slows_the_throw_and_costs_energy(tmp_path):
    out = tmp_path / "study.csv"
    run("parameter_study.py", "--elements", "4", "--mu", "0.1", "0.4", "--voltage", "100", "120", "--out", str(out))
    rows = list(csv.DictReader(out.open()))
    assert [(float(r["mu"]), float(r["voltage_V"])) for r in rows] == [(0.1, 100), (0.1, 120), (0.4, 100), (0.4, 120)]
    by = {(float(r["mu"]), float(r["voltage_V"])): r for r in rows}
    for volts in (100, 120):
        low, high = by[(0.1, volts)], by[(0.4, volts)]
        assert float(high["closed_at_s"]) > float(low["closed_at_s"])
        assert float(high["energy_J"]) > float(low["energy_J"])
    # no-load toe speed V/K_e / n x l/2 pi: 120 V throws 100 mm faster than 100 V, by about the speed ratio
    ratio = float(by[(0.1, 100)]["throw_time_s"]) / float(by[(0.1, 120)]["throw_time_s"])
    assert ratio == pytest.approx(1.2, rel=0.05)


@pytest.mark.slow
def test_controller_design_lands_softly_on_the_full_plant(tmp_path):
    out = tmp_path / "design.json"
    text = run("controller_design.py", "--elements", "4", "--scenarios", "nominal", "--json", str(out))
    result = json.loads(out.read_text())
    assert result["design"]["phase_margin_deg"] > 45 and result["design"]["gain_margin_dB"] > 6
    row = result["rows"][0]
    assert row["success"] and row["peak_drive_current_A"] <= 20.0 + 1e-6
    assert row["landing_speed_m_s"] < 1.3 * 5e-3            # the target, 5 mm/s, within the harness's 30 %
    assert "succeeded" in text


@pytest.mark.slow
def test_calibration_recovers_the_recorded_motor(tmp_path):
    out = tmp_path / "fitted.toml"
    text = run("calibrate_recording.py", "--elements", "4", "--out", str(out))
    fitted = tomllib.loads(out.read_text())["motor"]
    assert fitted["R_m"] == pytest.approx(2.6 * 1.2, rel=0.01)      # the truth the script recorded
    assert fitted["K_e"] == pytest.approx(0.2865 * 0.9, rel=0.01)
    assert fitted["K_t"] == 0.75                                     # not fitted: Table 1
    assert "converged: True" in text


@pytest.mark.slow
@pytest.mark.skipif(not (shutil.which("cc") or shutil.which("gcc")), reason="no C compiler for the FMU's binary")
def test_fmu_cosimulation_matches_simulate():
    pytest.importorskip("fmpy", reason="the FMU example needs FMPy: pip install 'switch-casadi[fmu]'")
    text = run("fmu_cosimulation.py", "--elements", "4")
    fmu, native = (float(x.split()[0]) for x in text.split("closure: FMU ")[1].split(", simulate() "))
    assert fmu == pytest.approx(native, abs=1e-4)
    assert "Warning" not in text
