import json

from switch_casadi.cli import main


def test_control_json_layout(capsys):
    code = main(["control", "--controllers", "open-loop", "--scenarios", "nominal", "--elements", "8", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert set(out) == {"rows", "mpc_solve_ms_median", "mpc_solve_ms_max"}
    assert set(out["rows"][0]) == {"controller", "scenario", "success", "closed_at_s", "peak_current_A",
                                   "peak_drive_current_A", "energy_J",
                                   "landing_speed_m_s", "peak_contact_force_N"}
    assert out["rows"][0]["success"] and out["mpc_solve_ms_median"] is None


def test_control_bad_scenario(capsys):
    assert main(["control", "--scenarios", "flooded"]) == 2
    assert "flooded" in capsys.readouterr().err
