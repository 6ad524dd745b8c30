from pathlib import Path

import pytest

from switch_casadi import ParameterError
from switch_casadi.studies.spec import THROW_KEYS, load_spec, parse_spec

GOOD = """
[sweep]
name = "t"
method = "lhs"
samples = 8
seed = 3
scenarios = ["healthy", "bar_loose:2"]

[throw]
t_end = 2.0
dt = 0.01

[parameters.mu]
low = 0.1
high = 0.5

[parameters.voltage]
low = 90
high = 130
"""


def test_a_good_spec_is_read_with_defaults_filled():
    spec = parse_spec(GOOD)
    assert spec.method == "lhs" and spec.samples == 8 and spec.seed == 3
    assert spec.scenarios == ("healthy", "bar_loose:2")
    assert [r.name for r in spec.ranges] == ["mu", "voltage"]
    throw = spec.throw_settings
    assert throw["t_end"] == 2.0 and throw["dt"] == 0.01 and throw["t_step"] == THROW_KEYS["t_step"]
    assert spec.digest == parse_spec(GOOD).digest != parse_spec(GOOD.replace("seed = 3", "seed = 4")).digest


@pytest.mark.parametrize("change,key", [
    (("method = \"lhs\"", "method = \"sobol\""), "sweep.method"),
    (("samples = 8\n", ""), "sweep.samples"),
    (("samples = 8", "samples = 0"), "sweep.samples"),
    (("low = 0.1", "low = 0.9"), "parameters.mu.low"),        # mu allowed up to 0.6
    (("high = 0.5", "high = 0.05"), "parameters.mu"),          # low >= high
    (("[parameters.mu]", "[parameters.nu]"), "nu"),
    (("high = 130", "high = -5"), "parameters.voltage.high"),
    (("bar_loose:2", "bar_loose:7"), "bar_loose"),
    (("\"healthy\",", "\"flooded\","), "flooded"),
    (("dt = 0.01", "dt = 0.01\nsolver = \"rk\""), "throw.solver"),
    (("dt = 0.01", "dt = 0.01\nstep = 1"), "step"),
    (("seed = 3", "seed = 3\nflush = 1"), "flush"),
    (("low = 0.1\nhigh = 0.5", "values = [0.1, 0.2]"), "parameters.mu.values"),  # values need a grid
    (("t_end = 2.0", "t_end = \"long\""), "throw.t_end"),
    (("seed = 3", "seed = 3\ncase_timeout = 0"), "sweep.case_timeout"),
    (("seed = 3", "seed = 3\ncase_timeout = \"1 min\""), "sweep.case_timeout"),
])
def test_bad_specs_name_the_key(change, key):
    with pytest.raises(ParameterError, match=key.replace(".", r"\.")):
        parse_spec(GOOD.replace(*change))


def test_grid_needs_num_or_values_and_refuses_samples():
    grid = GOOD.replace("method = \"lhs\"", "method = \"grid\"").replace("samples = 8\n", "")
    with pytest.raises(ParameterError, match=r"parameters\.mu\.num"):
        parse_spec(grid)
    with_num = grid.replace("high = 0.5", "high = 0.5\nnum = 3").replace("high = 130", "high = 130\nnum = 2")
    with pytest.raises(ParameterError, match=r"sweep\.samples"):
        parse_spec(with_num.replace("seed = 3", "seed = 3\nsamples = 4"))
    spec = parse_spec(with_num)
    assert [r.num for r in spec.ranges] == [3, 2]


def test_invalid_toml_and_missing_file(tmp_path):
    from switch_casadi.studies.spec import load_spec
    with pytest.raises(ParameterError, match="not valid TOML"):
        parse_spec("[sweep\n")
    with pytest.raises(ParameterError, match="does not exist"):
        load_spec(tmp_path / "none.toml")


def test_the_shipped_example_spec_is_valid():
    spec = load_spec(Path(__file__).parent.parent / "examples" / "friction_voltage_sweep.toml")
    assert spec.name == "friction_voltage" and spec.samples == 64


def test_case_timeout_is_generous_by_default_and_set_per_spec():
    assert parse_spec(GOOD).case_timeout == 600.0
    assert parse_spec(GOOD.replace("seed = 3", "seed = 3\ncase_timeout = 2.5")).case_timeout == 2.5


def test_the_digest_covers_what_defines_the_cases_not_how_they_are_run():
    """A run may be resumed with another name, part size or time limit, or a reformatted file;
    not with other cases or other throw settings."""
    digest = parse_spec(GOOD).digest
    same = [GOOD.replace('name = "t"', 'name = "renamed"'), GOOD.replace("seed = 3", "seed = 3\nflush_every = 2"),
            GOOD.replace("seed = 3", "seed = 3\ncase_timeout = 5"), "# a comment\n" + GOOD.replace(" = ", "=")]
    other = [GOOD.replace("high = 0.5", "high = 0.4"), GOOD.replace("dt = 0.01", "dt = 0.02"),
             GOOD.replace('"healthy", ', ""), GOOD.replace("samples = 8", "samples = 9")]
    assert {parse_spec(text).digest for text in same} == {digest}
    assert digest not in {parse_spec(text).digest for text in other} and len({parse_spec(t).digest for t in other}) == 4


def test_a_fault_scenario_that_sets_a_swept_quantity_is_refused():
    """scenarios = ["healthy", "dry_chairs:1"] with a swept mu gave rows labelled chair_friction identical to the
    healthy ones: the swept mu replaced the fault's."""
    text = GOOD.replace('"bar_loose:2"', '"dry_chairs:1"')
    with pytest.raises(ParameterError, match=r"'dry_chairs:1' sets mu, which the sweep also sweeps \(\[parameters"):
        parse_spec(text)
    with pytest.raises(ParameterError, match=r"'low_voltage' sets voltage"):
        parse_spec(GOOD.replace('"bar_loose:2"', '"low_voltage"'))


@pytest.mark.parametrize("change,match", [
    (("dt = 0.01", "dt = 0.01\nn_elements = 100000"), r"\[throw\]: n_elements = 100000 is finer than a throw"),
    (("dt = 0.01", "dt = 1e-9"), r"\[throw\]: dt = 1e-09 s must lie in \[1e-6"),
    (("dt = 0.01", "dt = 1e-6"), r"\[throw\]: dt = 1e-06 s over t_end = 2 s is 2,000,\d+ samples of 283 values"),
    (("dt = 0.01", "dt = 0.01\nn_elements = 4", "bar_loose:2", "drive_failed"),
     r"\[throw\] with scenario 'drive_failed': node = 20 is outside the mesh; allowed nodes: 1..4"),
])
def test_throw_settings_every_case_would_refuse_are_refused_up_front(change, match):
    """throw.n_elements = 100000 or throw.dt = 1e-9 were accepted: every case failed, exit 0 (and so would a
    two-drive scenario on a mesh without its drive's node)."""
    text = GOOD.replace(*change[:2])
    if len(change) > 2:
        text = text.replace(*change[2:])
    with pytest.raises(ParameterError, match=match):
        parse_spec(text)


def test_a_spec_starting_with_a_bom_is_read(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes("\ufeff".encode() + GOOD.encode())
    assert load_spec(path).digest == parse_spec(GOOD).digest


def test_compiled_throws_are_an_optional_setting_outside_the_digest_when_absent():
    plain = parse_spec(GOOD)
    assert "compiled" not in plain.throw_settings          # absent: the digests of earlier specs are unchanged
    fast = parse_spec(GOOD.replace("dt = 0.01", "dt = 0.01\ncompiled = true"))
    assert fast.throw_settings["compiled"] is True and fast.digest != plain.digest
    with pytest.raises(ParameterError, match=r"throw.compiled = 'yes'; allowed: true, false"):
        parse_spec(GOOD.replace("dt = 0.01", 'dt = 0.01\ncompiled = "yes"'))
