"""Bad input through the Python API (parameters, voltage, times, mesh): each refused with a clear message,
and every real scalar accepted. The command-line side of the same faults is in test_cli.py."""

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchModel, SwitchParameters, simulate
from switch_casadi.supervisor import VoltageProfile


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


def test_numpy_scalars_are_numbers(small):
    p = SwitchParameters(mu=np.float32(0.25), R_m=np.int64(3), K_t=np.array(0.75))
    assert type(p.mu) is float and p.mu == pytest.approx(0.25) and p.R_m == 3.0 and p.K_t == 0.75
    assert p.replace(n_gear=np.int32(15)).n_gear == 15.0
    res = simulate(small, voltage=np.int64(120), t_step=np.float32(0.5), t_end=np.float16(1.0), dt=np.float64(1e-3))
    assert res.t[-1] == pytest.approx(1.0) and res.signal_at("supply_voltage", 0.9) == 120.0
    assert SwitchModel(n_elements=np.int64(3)).n_elements == 3
    for bad in (True, np.bool_(True), "0.2", np.array([0.2]), 1j):
        with pytest.raises(ParameterError, match="is not a number"):
            SwitchParameters(mu=bad)


def test_dimensionless_range_message_has_no_dash():
    with pytest.raises(ParameterError) as info:
        SwitchParameters(mu=0.9)
    assert str(info.value) == "mu = 0.9 is outside the allowed range [0, 0.6]"
    with pytest.raises(ParameterError, match=r"^R_m = -1.0 ohm is outside the allowed range \(0.001, 1000\] ohm$"):
        SwitchParameters(R_m=-1)


def test_empty_parameter_file(tmp_path):
    for text in ("", "# only a comment\n\n"):
        (tmp_path / "p.toml").write_text(text)
        with pytest.raises(ParameterError, match="holds no parameters"):
            SwitchParameters.load(tmp_path / "p.toml")
    with pytest.raises(ParameterError, match="is not a file"):
        SwitchParameters.load(tmp_path)


def test_one_supply_range(small):
    from switch_casadi.studies.spec import VOLTAGE_RANGE
    from switch_casadi.supervisor import SUPPLY_LIMIT_V
    assert VOLTAGE_RANGE == (0.0, SUPPLY_LIMIT_V) == (0.0, 1000.0)
    with pytest.raises(ParameterError, match=r"voltage = 1e\+06 V is outside the allowed range \[0, 1000\] V"):
        simulate(small, voltage=1e6)
    with pytest.raises(ParameterError, match=r"at t = 2 s = -2000 V is outside the allowed range \[-1000, 1000\]"):
        VoltageProfile([0, 1, 2], [0, 120, -2000])
    with pytest.raises(ParameterError, match="outside the allowed range"):
        simulate(small, voltage=lambda t: 5e3 * t, t_end=1.0)
    VoltageProfile([0, 1], [0, -120])   # a controller may brake with negative volts


def test_step_after_the_end(small):
    with pytest.raises(ParameterError, match="never happens"):
        simulate(small, voltage=120.0, t_step=5.0, t_end=3.0)
    res = simulate(small, voltage=0.0, t_step=5.0, t_end=1.0)   # rest, asked for
    assert not res.summary()["closed"]


def test_voltage_function_returning_an_array(small):
    with pytest.raises(ParameterError, match=r"returned an array of shape \(3,\) at t = 0 s; it must return one"):
        simulate(small, voltage=lambda t: np.array([120.0, 0.0, 0.0]), t_end=1.0)
    with pytest.raises(ParameterError, match="returned 'high'"):
        simulate(small, voltage=lambda t: "high", t_end=1.0)
    res = simulate(small, voltage=lambda t: np.array([120.0 * (t > 0.5)]), t_end=1.0)   # one element: a number
    assert res.signal_at("supply_voltage", 0.8) == pytest.approx(120.0)


def test_memory_budget(small, monkeypatch):
    monkeypatch.setenv("SWITCH_CASADI_MAX_RESULT_GB", "0.01")
    # 4 elements: 37 states + 16 accelerations + 16 energy terms + 4 inputs + 16 outputs + time and piece
    # start = 91 values a sample; 6 s / 0.1 ms = 60 000 samples (+ 136 of slack): 8 B * 91 * 60 136 = 43.8 MB > 10 MB
    with pytest.raises(ParameterError, match=r"60,136 samples of 91 values: 0.0438 GB, above the 0.01 GB budget"):
        simulate(small, dt=1e-4, t_end=6.0)
    monkeypatch.setenv("SWITCH_CASADI_MAX_RESULT_GB", "lots")
    with pytest.raises(ParameterError, match="SWITCH_CASADI_MAX_RESULT_GB = 'lots'"):
        simulate(small, t_end=1.0)


def test_memory_budget_default_refuses_the_huge_grid(model):
    with pytest.raises(ParameterError, match="above the 2 GB budget per result"):
        simulate(model, dt=1e-6, t_end=6.0)


def test_two_elements_and_the_mesh_range():
    model = SwitchModel(n_elements=2)
    assert [b.node for b in model.mesh.bars] == [2, 1]
    assert simulate(model).summary()["closed"]
    for bad in (1, 2001, 2.5, "20", True):
        with pytest.raises(ParameterError, match=r"n_elements = .* is not allowed; use a whole number from 2"):
            SwitchModel(n_elements=bad)


def test_mesh_finer_than_its_tolerances_is_refused_up_front(capsys):
    from switch_casadi.cli import main
    from switch_casadi.model import check_mesh_for_tolerances, max_elements
    assert (max_elements(1e-6, 1e-6), max_elements(1e-4, 1e-3), max_elements(1e-3, 1e-3)) == (1000, 800, 1500)
    assert (max_elements(1e-8, 1e-6), max_elements(1e-9, 1e-9), max_elements(1e-10, 1e-10)) == (200, 160, 80)
    assert max_elements(1e-12, 1e-3) == 20
    check_mesh_for_tolerances(1000, 1e-6, 1e-6)
    refused = r"n_elements = 1200 .* at most 1000 .*; up to 1500 at rtol = atol = 0.001"
    with pytest.raises(ParameterError, match=refused):
        check_mesh_for_tolerances(1200, 1e-6, 1e-6)
    assert main(["simulate", "--elements", "1200"]) == 2          # refused before the model is built
    out, err = capsys.readouterr()
    assert out == "" and "at most 1000 elements per blade" in err and err.count("\n") == 1
