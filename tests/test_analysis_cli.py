"""``switch-casadi linearise``: JSON keys, help, bad input."""

import json

import numpy as np
import pytest

from switch_casadi.cli import build_parser, main


@pytest.mark.slow
def test_json_report(capsys, tmp_path):
    png = tmp_path / "bode.png"
    assert main(["linearise", "--operating-point", "held", "--json", "--bode", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("n_states", "poles", "blade_modes_hz", "analytic_blade_modes_hz", "reduced_order",
                "reduced_max_error_db", "reduced_max_error_deg", "linear_vs_nonlinear_error"):
        assert key in out
    assert out["n_states"] == len(out["poles"]) == 165
    assert out["reduced_order"] <= 12 and out["reduced_max_error_db"] < 1.0
    assert png.stat().st_size > 1000


def test_help_documents_every_option(capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args(["linearise", "--help"])
    text = capsys.readouterr().out
    for option in ("--operating-point", "--toe", "--speed", "--contact-force", "--friction", "--friction-amplitude",
                   "--form", "--reduce", "--method", "--step", "--elements", "--params", "--bode", "--json"):
        assert option in text


@pytest.mark.parametrize("argv", [["--operating-point", "held", "--toe", "0.3"], ["--reduce", "0"],
                                  ["--operating-point", "open"]])
def test_bad_input_exits_2(capsys, argv):
    assert main(["linearise", *argv]) == 2
    assert "error" in capsys.readouterr().err


def test_save_full_and_reduced_models(capsys, tmp_path):
    pytest.importorskip("scipy")
    from switch_casadi import SwitchModel
    from switch_casadi.analysis import linearise, load_linear_model, operating_point_moving
    argv = ["linearise", "--elements", "6", "--reduce", "6", "--save", str(tmp_path / "full.npz"),
            "--save-reduced", str(tmp_path / "red.mat")]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert f"wrote {tmp_path / 'full.npz'}\n" in err and f"wrote {tmp_path / 'red.mat'}\n" in err
    model = SwitchModel(n_elements=6)
    op = operating_point_moving(model, speed=0.035, toe=0.05)
    expected = linearise(model, op, ("act0.voltage",), ("toe_a", "current"), form="dae")
    full = load_linear_model(tmp_path / "full.npz")
    assert np.array_equal(full.system.A, expected.A) and full.system.output_labels == ["toe_a", "current"]
    assert full.operating_point.description == op.description
    assert load_linear_model(tmp_path / "red.mat").system.nstates <= 6


def test_bad_save_path_refused_before_the_work(capsys, tmp_path):
    assert main(["linearise", "--save", str(tmp_path / "model.json")]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "use one of: .npz, .mat" in err and err.count("\n") == 1


def test_mesh_beyond_the_step_check_refused_up_front(capsys):
    assert main(["linearise", "--elements", "60"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "at most 30 elements per blade" in err
