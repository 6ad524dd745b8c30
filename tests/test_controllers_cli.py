import json

import matplotlib.pyplot as plt
import pytest
import switch_casadi_controllers.cli as control_cli

from switch_casadi.cli import main


@pytest.fixture(scope="module")
def nominal_open_loop():
    return control_cli.compare(["open-loop"], ["nominal", "obstruction"], n_elements=8)


def test_control_json_layout(capsys):
    code = main(["control", "--controllers", "open-loop", "--scenarios", "nominal", "--elements", "8", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0
    assert set(out) == {"rows", "mpc_solve_ms_median", "mpc_solve_ms_max", "all_succeeded"}
    assert set(out["rows"][0]) == {"controller", "scenario", "direction", "success", "closed_at_s", "peak_current_A",
                                   "peak_drive_current_A", "energy_J",
                                   "landing_speed_m_s", "peak_contact_force_N", "not_run"}
    assert out["rows"][0]["success"] and out["all_succeeded"] and out["mpc_solve_ms_median"] is None
    assert out["rows"][0]["not_run"] is None


def test_a_controller_that_cannot_plan_is_a_row_not_an_abort(capsys):
    """At 90 V a 3.4 s profile is impossible (stroke / no-load speed = 100 mm / (90 V / K_e x r) = 3.75 s):
    the optimal row says so and is not succeeded, the open-loop row runs, the exit status follows the help."""
    args = ["control", "--controllers", "optimal", "open-loop", "--scenarios", "supply_90V", "--elements", "4"]
    assert main([*args, "--json", "--strict"]) == 1
    out = json.loads(capsys.readouterr().out)
    optimal, open_loop = out["rows"]
    assert optimal["controller"] == "optimal" and not optimal["success"] and optimal["closed_at_s"] is None
    # 2.81 s at 120 V, x 120/90
    assert "cannot take less than stroke / no-load speed = 3.75 s at 90 V (requested 3.4 s)" in optimal["not_run"]
    assert open_loop["controller"] == "open-loop" and open_loop["success"] and open_loop["not_run"] is None
    assert not out["all_succeeded"]
    text = control_cli.format_table({**out, "mpc_solve_ms_median": None})
    assert "1 of 2 throws succeeded" in text and "not run: optimal in supply_90V (normal): no normal plan" in text
    assert text.splitlines()[2].startswith("optimal ") and text.splitlines()[2].endswith("(not run)")


def test_control_bad_scenario(capsys):
    assert main(["control", "--scenarios", "flooded"]) == 2
    assert "flooded" in capsys.readouterr().err


def test_exit_0_when_the_comparison_ran_strict_checks(capsys, monkeypatch, nominal_open_loop):
    failed = {**nominal_open_loop, "rows": [{**nominal_open_loop["rows"][0], "success": False},
                                            nominal_open_loop["rows"][1]]}
    monkeypatch.setattr(control_cli, "compare", lambda *a, **k: failed)
    assert main(["control", "--controllers", "open-loop", "--scenarios", "nominal", "obstruction"]) == 0
    out = capsys.readouterr().out
    assert "1 of 2 throws succeeded (success: the switch closed and was cut off at the end of stroke" in out
    assert "success " in out.splitlines()[0] and " ok " not in out.splitlines()[0]
    assert main(["control", "--strict", "--scenarios", "nominal", "obstruction"]) == 1


def test_scenario_figure_shows_voltage_rail_obstruction(nominal_open_loop):
    results = [r for r in nominal_open_loop["results"] if r.scenario.name == "obstruction"]
    fig = control_cli.scenario_figure(results, "obstruction")
    toe, volts, _ = fig.axes
    assert [ax.get_ylabel() for ax in fig.axes] == ["toe A travel [mm]", "controller voltage [V]",
                                                    "motor current [A]"]
    levels = {line.get_label(): line.get_ydata()[0] for line in toe.lines[1:]}
    assert levels == {"stock rail": pytest.approx(100.0), "obstruction": pytest.approx(95.0)}
    assert max(volts.lines[0].get_ydata()) == 120.0
    assert all(ax.xaxis.get_gridlines()[0].get_visible() for ax in fig.axes)
    plt.close(fig)


def test_control_both_directions(capsys):
    code = main(["control", "--controllers", "open-loop", "--scenarios", "obstruction", "--elements", "8",
                 "--direction", "both", "--json"])
    rows = json.loads(capsys.readouterr().out)["rows"]
    assert code == 0 and [r["direction"] for r in rows] == ["normal", "reverse"]
    assert all(r["success"] and r["closed_at_s"] is None for r in rows)   # stopped at the obstruction both ways
