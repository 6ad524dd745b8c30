"""Saving and loading linear models: the same StateSpace back, with units and the operating point."""

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchModel
from switch_casadi.analysis import (
    linearise,
    load_linear_model,
    operating_point_moving,
    reduce_model,
    save_linear_model,
)
from switch_casadi.errors import OutputError


@pytest.fixture(scope="module")
def linear():
    model = SwitchModel(n_elements=6)
    op = operating_point_moving(model, speed=0.035, toe=0.05)
    return model, op, linearise(model, op, ("act0.voltage",), ("toe_a", "current"), form="dae")


def same_system(a, b):
    assert all(np.array_equal(getattr(a, m), getattr(b, m)) for m in "ABCD")
    assert (a.state_labels, a.input_labels, a.output_labels, a.name, a.dt) == \
           (b.state_labels, b.input_labels, b.output_labels, b.name, b.dt)


@pytest.mark.parametrize("ext", ["npz", "mat"])
def test_round_trip(linear, tmp_path, ext):
    if ext == "mat":
        pytest.importorskip("scipy")
    model, op, sys = linear
    save_linear_model(tmp_path / f"lin.{ext}", sys, model=model, op=op)
    lin = load_linear_model(tmp_path / f"lin.{ext}")
    same_system(sys, lin.system)
    assert lin.units["toe_a"] == "m" and lin.units["current"] == "A" and lin.units["act0_voltage"] == "V"
    assert lin.units["A.w1"] == "m" and lin.units["A.phi1_dot"] == "rad/s" and lin.units["act0.omega_m"] == "rad/s"
    assert lin.system.state_labels[0] == "A.w1"
    assert lin.op_outputs["toe_a"] == pytest.approx(0.05, abs=1e-9)       # the point asked for: 50 mm ...
    assert lin.op_outputs["toe_a_velocity"] == pytest.approx(0.035, rel=1e-6)   # ... at 35 mm/s
    point = lin.operating_point
    assert np.array_equal(point.x, op.x) and np.array_equal(point.u, op.u) and np.array_equal(point.xdot, op.xdot)
    assert (point.description, point.kind, point.friction) == (op.description, op.kind, op.friction)
    assert lin.parameters["mu"] == 0.2 and lin.info["format"] == "switch-casadi linear model"


def test_reduced_model_and_matlab_layout(linear, tmp_path):
    scipy_io = pytest.importorskip("scipy.io")
    model, _, sys = linear
    red = reduce_model(sys, 6)
    save_linear_model(tmp_path / "red.mat", red, model=model)   # units from the model, no operating point
    lin = load_linear_model(tmp_path / "red.mat")
    same_system(red, lin.system)
    assert lin.operating_point is None and lin.units["toe_a"] == "m" and lin.units[red.state_labels[0]] == ""
    raw = scipy_io.loadmat(tmp_path / "red.mat")
    assert raw["A"].shape == (red.nstates, red.nstates) and raw["output_names"].shape == (2, 1)
    assert [str(c[0]) for c in raw["output_names"].ravel()] == ["toe_a", "current"]


def test_bad_files(linear, tmp_path):
    _, op, sys = linear
    with pytest.raises(OutputError, match=r"extension '\.json'; use one of: \.npz, \.mat"):
        save_linear_model(tmp_path / "lin.json", sys)
    with pytest.raises(ParameterError, match="needs the model"):
        save_linear_model(tmp_path / "lin.npz", sys, op=op)
    with pytest.raises(ParameterError, match="does not exist"):
        load_linear_model(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(ParameterError, match="is not a linear model saved by switch-casadi"):
        load_linear_model(tmp_path / "other.npz")
