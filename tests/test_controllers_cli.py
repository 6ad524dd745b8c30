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
    assert set(out["rows"][0]) == {"controller", "scenario", "success", "closed_at_s", "peak_current_A", "energy_J",
                                   "landing_speed_m_s", "peak_contact_force_N"}
    assert out["rows"][0]["success"] and out["all_succeeded"] and out["mpc_solve_ms_median"] is None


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
    assert [ax.get_ylabel() for ax in fig.axes] == ["toe A [mm]", "controller voltage [V]", "motor current [A]"]
    levels = {line.get_label(): line.get_ydata()[0] for line in toe.lines[1:]}
    assert levels == {"stock rail": pytest.approx(100.0), "obstruction": pytest.approx(95.0)}
    assert max(volts.lines[0].get_ydata()) == 120.0
    assert all(ax.xaxis.get_gridlines()[0].get_visible() for ax in fig.axes)
    plt.close(fig)
