import math
import os
import re
import subprocess
import sys

import pytest

from switch_casadi import ParameterError, SwitchParameters
from switch_casadi.parameters import describe, names


def test_defaults_are_table1_corrected(params):
    assert params.I == 5.6e-6          # printed 5.6e6 (erratum)
    assert params.L_m == 0.0108        # rotor inductance, H
    assert params.mass == 276.58 and params.length == 9.21 and params.n_gear == 15
    # 3EI/L^3 per blade: 4.30 N/mm (physics.md)
    assert 3 * params.E * params.I / params.length**3 == pytest.approx(4297, rel=1e-3)
    assert params.load_positions_from_heel == pytest.approx((6.91, 8.29, 9.21))


def test_every_parameter_documented():
    for row in describe():
        assert row["unit"] and row["source"] and row["group"]
        assert row["lo"] <= row["default"] <= row["hi"], row["name"]


@pytest.mark.parametrize("name,value", [("mass", -1.0), ("E", 0.0), ("length", math.nan), ("K_s", math.inf),
                                        ("mu", 0.9), ("lead", "8 mm")])
def test_nonphysical_values_refused(name, value):
    with pytest.raises(ParameterError, match=name):
        SwitchParameters(**{name: value})


def test_planed_length_longer_than_blade():
    with pytest.raises(ParameterError, match="planed_length"):
        SwitchParameters(planed_length=10.0)


def test_replace_unknown_key():
    with pytest.raises(ParameterError, match="unknown parameter 'muu'"):
        SwitchParameters().replace(muu=0.1)


def test_toml_round_trip(tmp_path):
    p = SwitchParameters().replace(mu=0.35, K_b=2e6)
    path = tmp_path / "p.toml"
    p.save(path)
    assert SwitchParameters.load(path) == p
    assert "[friction]" in path.read_text() and "# [-]" in path.read_text()


def test_toml_partial_file_keeps_defaults():
    p = SwitchParameters.from_toml("[friction]\nmu = 0.3\n")
    assert p.mu == 0.3 and p.mass == 276.58


@pytest.mark.parametrize("text,match", [
    ("[friction]\nmuu = 0.3\n", "unknown key 'muu'"),
    ("[nonsense]\nmu = 0.3\n", "unknown table or key 'nonsense'"),
    ("[friction\nmu = 0.3\n", "not valid TOML"),
    ("[friction]\nmu = 'a lot'\n", "not a number"),
    ("[blade]\nmass = -3.0\n", "mass"),
])
def test_bad_files(text, match):
    with pytest.raises(ParameterError, match=match):
        SwitchParameters.from_toml(text)


def test_missing_file(tmp_path):
    with pytest.raises(ParameterError, match="does not exist"):
        SwitchParameters.load(tmp_path / "nope.toml")


def test_names_order_is_declaration_order():
    assert names()[0] == "R_m" and len(names()) == len(set(names()))


# --- range edges, messages that name what is allowed, TOML details ------------------------------------------


def test_replace_changes_the_value_and_keeps_the_rest():
    p = SwitchParameters().replace(mu=0.35, K_b=2e6)
    assert (p.mu, p.K_b, p.mass) == (0.35, 2e6, 276.58)


@pytest.mark.parametrize("name,value", [("R_m", 1e-3), ("E", 1e9), ("g", 0.1)])
def test_open_lower_edges_are_refused(name, value):
    """An open lower bound (a resistance or a stiffness cannot be 0) refuses the bound itself."""
    with pytest.raises(ParameterError, match=rf"{name} = {value!r} .* is outside the allowed range \("):
        SwitchParameters(**{name: value})


@pytest.mark.parametrize("name,value", [("D_m", 0.0), ("mu", 0.0), ("mu", 0.6), ("E", 1e12), ("n_gear", 1.0),
                                        ("R_brake", 1e6), ("planed_length", 9.21), ("z_p1", 9.21)])
def test_closed_edges_are_allowed(name, value):
    assert getattr(SwitchParameters(**{name: value}), name) == value


def test_range_messages_show_the_interval_with_its_brackets():
    with pytest.raises(ParameterError, match=r"^E = 5000000000000\.0 Pa is outside the allowed range "
                                             r"\(1e\+09, 1e\+12\] Pa$"):
        SwitchParameters(E=5e12)
    with pytest.raises(ParameterError, match=r"^mu = -0\.1 is outside the allowed range \[0, 0\.6\]$"):
        SwitchParameters(mu=-0.1)
    with pytest.raises(ParameterError, match=r"^lead = '8 mm' is not a number \(unit m\)$"):
        SwitchParameters(lead="8 mm")
    with pytest.raises(ParameterError, match="is not a number"):
        SwitchParameters(mu=True)


def test_cross_checks_name_both_values():
    with pytest.raises(ParameterError, match=r"obstruction_gap = 0\.1 m must be smaller than the stroke \(0\.1 m\)"):
        SwitchParameters(obstruction_gap=0.1)
    with pytest.raises(ParameterError, match=r"^z_p1 = 10\.0 m lies beyond the blade \(length = 9\.21 m\)"):
        SwitchParameters(z_p1=10.0)
    with pytest.raises(ParameterError, match=r"^planed_length = 9\.3 m is longer than the blade"):
        SwitchParameters(planed_length=9.3)
    assert SwitchParameters(obstruction_gap=0.099).obstruction_gap == 0.099


def test_unknown_names_list_what_is_known():
    with pytest.raises(ParameterError, match="known: R_m, L_m, K_e, "):
        SwitchParameters().replace(muu=0.1)
    with pytest.raises(ParameterError, match=r"^<string>: unknown table or key 'x'; "
                                             r"allowed tables: motor, drive, blade"):
        SwitchParameters.from_toml("[x]\nmu = 1\n")
    with pytest.raises(ParameterError, match=r"^<string>: unknown key 'muu' in \[friction\]; "
                                             r"allowed: friction_smoothing, mu$"):
        SwitchParameters.from_toml("[friction]\nmuu = 0.3\n")


def test_file_errors_name_the_file(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[friction]\nmu = 0.9\n", encoding="utf-8")
    with pytest.raises(ParameterError, match=r"^mu = 0\.9 is outside"):
        SwitchParameters.load(path)
    path.write_text("[friction]\nmuu = 0.3\n", encoding="utf-8")
    with pytest.raises(ParameterError, match=rf"^{re.escape(str(path))}: unknown key 'muu'"):
        SwitchParameters.load(path)
    missing = re.escape(str(tmp_path / "nope.toml"))
    with pytest.raises(ParameterError, match=rf"^parameter file '{missing}' does not exist$"):
        SwitchParameters.load(tmp_path / "nope.toml")


def test_toml_text_has_a_header_and_one_commented_line_per_parameter():
    text = SwitchParameters().to_toml()
    lines = text.splitlines()
    assert lines[0] == "# switch-casadi parameters (SI units). Defaults: Li et al. 2023, Table 1, corrected."
    assert "R_m = 2.6  # [ohm] Table 1" in lines and "mu = 0.2  # [-] assumed: greased/coated slide chairs " \
        "0.1-0.3 (the paper gives none)" in lines
    assert sum(" = " in line and not line.startswith("#") for line in lines) == len(names())


def test_toml_integers_are_read_as_floats():
    p = SwitchParameters.from_toml("[drive]\nn_gear = 20\n")
    assert p.n_gear == 20.0 and isinstance(p.n_gear, float)


def test_describe_rows():
    rows = describe()
    assert [row["name"] for row in rows] == names()
    first = rows[0]
    assert (first["name"], first["default"], first["unit"], first["lo"], first["hi"], first["group"]) == \
        ("R_m", 2.6, "ohm", 1e-3, 1e3, "motor")
    assert first["lo_open"] is True and next(r for r in rows if r["name"] == "D_m")["lo_open"] is False


def test_files_are_read_as_utf8_whatever_the_locale(tmp_path):
    """A comment in another script (µ, ö) must not depend on the reader's locale: read once here and once
    in a fresh interpreter whose locale encoding is ASCII (C locale, no coercion, no UTF-8 mode)."""
    path = tmp_path / "p.toml"
    path.write_text("# µ of the slide chairs, measured in Köln\n[friction]\nmu = 0.25\n", encoding="utf-8")
    assert SwitchParameters.load(path).mu == 0.25
    env = {**os.environ, "LC_ALL": "C", "LANG": "C", "PYTHONUTF8": "0", "PYTHONCOERCECLOCALE": "0"}
    code = ("import locale, sys; from switch_casadi import SwitchParameters; "
            "print(locale.getpreferredencoding(False), SwitchParameters.load(sys.argv[1]).mu)")
    done = subprocess.run([sys.executable, "-c", code, str(path)], env=env, capture_output=True, text=True,
                          encoding="utf-8", check=False)
    assert done.returncode == 0, done.stderr[-500:]
    assert done.stdout.split() == ["ANSI_X3.4-1968", "0.25"]
