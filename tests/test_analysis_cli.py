"""``switch-casadi linearise``: JSON keys, help, bad input."""

import json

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
