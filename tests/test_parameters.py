import math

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
