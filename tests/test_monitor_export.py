"""The monitor's step as generated C against the same step in Python, and the command line."""

import ctypes
import json
import shutil

import numpy as np
import pytest

from switch_casadi import SwitchModel
from switch_casadi.cli import main
from switch_casadi.errors import ParameterError
from switch_casadi.monitor import FilterBank
from switch_casadi.monitor.export import build_library, export_monitor
from switch_casadi.monitor.hypotheses import Hypothesis

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None, reason="no C compiler")


@pytest.mark.slow
def test_exported_step_computes_what_python_does(tmp_path):
    model = SwitchModel(n_elements=8, bars=None)
    bank = FilterBank(model, bank=[Hypothesis("healthy", "healthy"),
                                   Hypothesis("obstruction", "stone", {"obstruction_gap": 0.007})])
    exported = export_monitor(bank, tmp_path, prefix="mon_test")
    assert "mon_test_step" in exported.files["header"].read_text()
    lib = ctypes.CDLL(str(build_library(exported)))
    real_p = ctypes.POINTER(ctypes.c_double)
    lib.mon_test_step.argtypes = [ctypes.c_double, ctypes.c_double, real_p, real_p, real_p]
    lib.mon_test_reset.argtypes = [ctypes.c_double]
    lib.mon_test_output_name.restype = ctypes.c_char_p
    assert [lib.mon_test_output_name(k).decode() for k in range(len(bank.output_names))] == bank.output_names
    lib.mon_test_reset(0.0)
    memory = bank.start(0.0)
    out_c = np.zeros(len(bank.output_names))
    rng = np.random.default_rng(5)
    for k in range(1, 60):
        t, V = 1e-3 * k, (120.0 if k > 5 else 0.0)
        y, mask = np.array([rng.normal(0.0, 0.1) + (20.0 if k > 6 else 0.0)]), np.array([1.0 if k % 7 else 0.0])
        assert lib.mon_test_step(t, V, y.ctypes.data_as(real_p), mask.ctypes.data_as(real_p),
                                 out_c.ctypes.data_as(real_p)) == 0
        memory, out = bank.step(memory, t, V, y, mask)
        np.testing.assert_allclose(out_c, np.asarray(out).ravel(), rtol=1e-9, atol=1e-12)


def test_export_refuses_a_bad_prefix(tmp_path):
    bank = FilterBank(SwitchModel(n_elements=8, bars=None), bank=[Hypothesis("healthy", "healthy")])
    with pytest.raises(ParameterError, match="prefix"):
        export_monitor(bank, tmp_path, prefix="2bad")


@pytest.mark.slow
def test_cli_export_controller_monitor_writes_the_sources(tmp_path, capsys):
    assert main(["export-controller", "monitor", "--out", str(tmp_path), "--elements", "8", "--json"]) == 0
    files = json.loads(capsys.readouterr().out)["files"]
    assert set(files) == {"header", "api_source", "eval_source", "eval_header"}
    assert "switch_monitor_reset" in (tmp_path / "switch_monitor.h").read_text()
