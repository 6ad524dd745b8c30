import math
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchParameters
from switch_casadi.parameters import describe, names, real_scalar


def test_defaults_are_table1_corrected(params):
    assert params.I == 5.6e-6          # printed 5.6e6 (erratum)
    assert params.L_m == 0.0108        # rotor inductance, H
    assert params.mass == 276.58 and params.length == 9.21 and params.n_gear == 15
    # 3EI/L^3 per blade: 4.30 N/mm (docs/model.md#reference-figures)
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


def test_a_saved_file_keeps_the_sources_it_is_given(tmp_path):
    """What a fit writes beside its values (calibrate's --out) replaces the default source comment."""
    path = tmp_path / "fitted.toml"
    SwitchParameters(mu=0.31).save(path, {"mu": "fitted to log.csv"})
    lines = path.read_text().splitlines()
    assert "mu = 0.31  # [-] fitted to log.csv" in lines and "R_m = 2.6  # [ohm] Table 1" in lines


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


def test_presets():
    """'paper' is Table 1 (corrected) as it stands; 'power_consistent' sets K_t = K_e and keeps the rest."""
    assert SwitchParameters.preset("paper") == SwitchParameters()
    consistent = SwitchParameters.preset("power_consistent")
    assert consistent.K_t == consistent.K_e == 0.2865 and consistent.replace(K_t=0.75) == SwitchParameters()
    assert consistent.motor_is_power_consistent and not SwitchParameters().motor_is_power_consistent
    assert SwitchParameters.preset("power_consistent", mu=0.3).mu == 0.3
    assert SwitchParameters.preset("paper", K_t=0.2865) == consistent
    with pytest.raises(ParameterError, match=r"^preset = 'fast' is unknown; known: paper, power_consistent$"):
        SwitchParameters.preset("fast")


def test_numbers_of_every_kind_and_what_is_not_one():
    """numpy scalars and 0-d arrays are numbers; booleans, complex, strings and object arrays are not."""
    assert real_scalar(np.float32(2.5)) == 2.5 and real_scalar(np.int64(3)) == 3.0
    assert real_scalar(np.array(2.5)) == 2.5 and isinstance(real_scalar(np.array(7)), float)
    for value in (True, np.bool_(True), 1j, np.complex128(1), "2.5", np.array("2.5"), np.array(2.5, dtype=object),
                  np.array([2.5]), None):
        assert real_scalar(value) is None, value
    assert SwitchParameters(mu=np.float64(0.3)).mu == 0.3 and type(SwitchParameters(mu=np.float64(0.3)).mu) is float


def test_not_a_number_messages_name_the_unit_unless_dimensionless():
    with pytest.raises(ParameterError, match=r"^mu = 'a lot' is not a number$"):
        SwitchParameters(mu="a lot")
    with pytest.raises(ParameterError, match=r"^K_r = array\(\[1\., 2\.\]\) is not a number \(unit N/m\)$"):
        SwitchParameters(K_r=np.array([1.0, 2.0]))


def test_files_that_cannot_be_parameters(tmp_path, monkeypatch):
    with pytest.raises(ParameterError, match=r"^<string> holds no parameters \(empty, or comments only\); write a "
                                             r"complete file with 'switch-casadi params --out FILE\.toml'$"):
        SwitchParameters.from_toml("# nothing here\n")
    with pytest.raises(ParameterError, match=rf"^parameter file '{re.escape(str(tmp_path))}' is not a file "
                                             r"\(a folder\?\); give a \.toml file$"):
        SwitchParameters.load(tmp_path)
    latin1 = tmp_path / "latin1.toml"
    latin1.write_bytes("# Köln\n[friction]\nmu = 0.3\n".encode("latin-1"))
    with pytest.raises(ParameterError, match=rf"^cannot read parameter file '{re.escape(str(latin1))}': 'utf-8' "
                                             r"codec can't decode byte 0xf6"):
        SwitchParameters.load(latin1)

    def denied(self, *args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(type(latin1), "read_text", denied)
    with pytest.raises(ParameterError, match=rf"^cannot read parameter file '{re.escape(str(latin1))}': "
                                             r"Permission denied$"):
        SwitchParameters.load(latin1)


def test_save_refuses_a_missing_folder(tmp_path):
    """A mistyped folder is an error, not a new folder."""
    from switch_casadi.errors import OutputError
    with pytest.raises(OutputError, match=r"folder '.*no_such_folder' does not exist$"):
        SwitchParameters().save(tmp_path / "no_such_folder" / "p.toml")
    assert not (tmp_path / "no_such_folder").exists()


def test_a_parameter_file_starting_with_a_bom_is_read(tmp_path):
    """Windows editors save UTF-8 with a byte-order mark: it was refused as 'Invalid statement (line 1, column 1)'."""
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf[motor]\nR_m = 3.1\n")
    assert SwitchParameters.load(path).R_m == 3.1
    with pytest.raises(ParameterError, match="not valid TOML"):       # a BOM anywhere else is still an error
        SwitchParameters.from_toml("[motor]\n\ufeffR_m = 3.1\n")
