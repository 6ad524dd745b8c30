"""The IDAS+KLU driver in C (native.py) against CasADi's IDAS on the same compiled DAE and a tight reference.

CI installs SUNDIALS and KLU (.ci/run) and then sets SWITCH_CASADI_REQUIRE_DRIVER: there these tests must
run; elsewhere they are skipped when the libraries are missing, and the fallback is tested by hiding them.
"""

import os

import numpy as np
import pytest

from switch_casadi import Integrator, ParameterError, SimulationError, SwitchModel, native, simulate
from switch_casadi.cli import main

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


@pytest.fixture(scope="module")
def available():
    flags, why = native.compile_flags()
    if flags is None:
        if os.environ.get("SWITCH_CASADI_REQUIRE_DRIVER"):
            pytest.fail(f"SUNDIALS and KLU are installed, yet: {why}")
        pytest.skip(why)


@pytest.fixture(scope="module")
def reference(small):
    return simulate(small, rtol=1e-10, atol=1e-10)


def _toe_error(res, reference) -> float:
    return float(np.max(np.abs(np.interp(reference.t, res.t, res["toe_a"]) - reference["toe_a"])))


@pytest.mark.parametrize("tol", [1e-3, 1e-6])
def test_the_driver_is_as_accurate_as_casadis_idas(small, available, reference, tol):
    """Both against a 1e-10 reference: the driver's toe error is within a factor 2 of CasADi's (plus a
    floor far below either at 1e-3), the throw closes and cuts off at the same time to the tolerance, and
    the energy balance holds to its 1e-4 at 1e-6 (test_energy.py's limit at the default tolerance; at 1e-3
    both drivers' balances are 0.4-2.5e-3 out, measured on 4 and 20 elements)."""
    fast = Integrator(small, rtol=tol, atol=tol, compiled=True)
    casadi = Integrator(small, rtol=tol, atol=tol, compiled=True, driver="casadi")
    assert fast.driver == "idas-klu" and casadi.driver == "casadi"
    a, b = simulate(small, integrator=fast), simulate(small, integrator=casadi)
    assert _toe_error(a, reference) <= 2 * _toe_error(b, reference) + 10 * tol * 1e-3
    for key in ("closed_at_s", "motor_off_at_s"):
        assert a.summary()[key] == pytest.approx(reference.summary()[key], abs=max(1e-5, 20 * tol))
    assert abs(a.energy_balance()["relative_residual"]) < max(1e-4, 5 * tol)


def test_the_driver_writes_every_sample_and_the_energy_terms(small, available):
    """One call of 64 samples against the same call of CasADi's IDAS at 1e-9: states, accelerations and
    energy terms at every sample (the driver's interpolation of each, and the quadratures' own)."""
    p, u = small.parameter_vector(), small.input_vector(120.0)
    x0 = small.rest_state()
    z0 = small.consistent_algebraics(x0, u, p)
    runs = {}
    for driver in ("idas-klu", "casadi"):
        integ = Integrator(small, rtol=1e-9, atol=1e-9, compiled=True, driver=driver)
        out = (np.empty((64, len(x0))), np.empty((64, len(z0))), np.empty((64, len(small.powers))))
        integ.run(x0, z0, u, p, 1.0, 1.32, 64, out=out)
        runs[driver] = out
    x_nom, z_nom = small.nominal_magnitudes()
    (Xa, Za, Qa), (Xb, Zb, Qb) = runs["idas-klu"], runs["casadi"]
    assert np.max(np.abs(Xa - Xb) / x_nom) < 1e-6
    assert np.max(np.abs(Za - Zb) / z_nom) < 1e-5
    supply = small.powers.index("supply")
    assert Qa[-1, supply] > 10.0 and np.max(np.abs(Qa - Qb)) < 1e-6 * Qa[-1, supply]


def test_the_driver_reports_where_its_steps_end(small, available):
    """step_ends: one time per step IDAS counted, increasing through a call, the last one at the call's
    end (its stop time); two calls in order; none once the block is left; CasADi's driver has none."""
    integ = Integrator(small, rtol=1e-6, atol=1e-6, compiled=True)
    p, u = small.parameter_vector(), small.input_vector(120.0)
    x0 = small.rest_state()
    z0 = small.consistent_algebraics(x0, u, p)
    before = integ.stats["steps"]
    with integ.step_ends() as ends:
        X, Z = integ.run(x0, z0, u, p, 1.0, 1.32, 64)
        first = len(ends)
        integ.run(X[-1], Z[-1], u, p, 1.32, 1.4, 8)
    assert len(ends) == integ.stats["steps"] - before and first > 20
    t = np.array(ends)
    assert np.all(np.diff(t[:first]) > 0) and np.all(np.diff(t[first:]) > 0)
    assert t[0] > 1.0 and t[first - 1] == pytest.approx(1.32, abs=1e-12) and t[-1] == pytest.approx(1.4, abs=1e-12)
    integ.run(x0, z0, u, p, 1.0, 1.32, 64)
    assert len(ends) == len(t)                       # left the block: nothing more recorded
    casadi = Integrator(small, compiled=True, driver="casadi")
    with pytest.raises(ParameterError, match=r"step_ends needs the IDAS\+KLU driver"), casadi.step_ends():
        pass


def test_a_failed_call_names_the_time_reached_and_the_flag(small, available, monkeypatch):
    monkeypatch.setattr(native, "MAX_STEPS", 50)
    integ = Integrator(small, rtol=1e-4, atol=1e-4, compiled=True, driver="idas-klu")
    p, u = small.parameter_vector(), small.input_vector(120.0)
    x0 = small.rest_state()
    with pytest.raises(SimulationError) as err:
        integ.run(x0, small.consistent_algebraics(x0, u, p), u, p, 1.0, 3.0, 1)
    t = err.value.t_reached
    assert 1.0 < t < 3.0
    assert str(err.value) == (f"idas failed after t = {t:.6g} s: IDASolve returned \"IDA_TOO_MUCH_WORK\": "
                              f"at t = {t:.6g} s, max_num_steps steps taken before reaching tout")


def test_without_sundials_casadi_drives_and_says_why(small, monkeypatch, tmp_path):
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path))
    monkeypatch.setattr(native, "HEADERS", ("idas/no_such_header.h",))
    integ = Integrator(small, rtol=1e-4, atol=1e-4, compiled=True)
    assert integ.compiled and integ.driver == "casadi"
    assert "CasADi's IDAS drives it" in integ.compile_status and "libsundials-dev" in integ.compile_status
    assert simulate(small, integrator=integ, t_end=1.5).t[-1] == pytest.approx(1.5)
    with pytest.raises(ParameterError, match=r"driver = 'idas-klu' is not available: .*no_such_header"):
        Integrator(small, rtol=1e-4, atol=1e-4, compiled=True, driver="idas-klu")


def test_a_sundials_dir_without_sundials_is_named_not_passed_over(monkeypatch, tmp_path):
    monkeypatch.setenv("SUNDIALS_DIR", str(tmp_path / "nowhere"))
    flags, why = native.compile_flags()
    assert flags is None and f"SUNDIALS_DIR = '{tmp_path / 'nowhere'}' has no include/idas/idas.h" in why


@pytest.mark.parametrize("kwargs,match", [
    (dict(driver="klu"), "driver = 'klu' is not allowed"),
    (dict(driver="idas-klu"), "needs compiled=True"),
    (dict(driver="idas-klu", compiled=True, options={"max_num_steps": 10}), "no options"),
])
def test_bad_driver_choices(small, kwargs, match):
    with pytest.raises(ParameterError, match=match):
        Integrator(small, **kwargs)


def test_the_command_line_chooses_the_driver(available, capsys):
    args = ["simulate", "--compiled", "--elements", "4", "--t-end", "1.5", "--rtol", "1e-4", "--atol", "1e-4"]
    assert main([*args, "--driver", "idas-klu"]) == 0
    assert "IDAS+KLU driver" in capsys.readouterr().out
    assert main([*args, "--driver", "casadi"]) == 0
    assert "IDAS+KLU" not in capsys.readouterr().out
    assert main(["simulate", "--elements", "4", "--driver", "casadi"]) == 2
    assert "--driver casadi drives compiled code: add --compiled" in capsys.readouterr().err


def test_threads_with_a_driver_each_get_the_serial_results(small, available):
    """Each Integrator has its own IDAS memory; ctypes releases the GIL during a call."""
    import threading
    integs = [Integrator(small, rtol=1e-5, atol=1e-5, compiled=True) for _ in range(2)]
    serial = [simulate(small, integrator=i, t_end=2.0)["toe_a"] for i in integs]
    out = [None, None]

    def throw(k):
        for _ in range(3):
            out[k] = simulate(small, integrator=integs[k], t_end=2.0)["toe_a"]
    pool = [threading.Thread(target=throw, args=(k,)) for k in range(2)]
    for th in pool:
        th.start()
    for th in pool:
        th.join()
    assert all(np.array_equal(a, b) for a, b in zip(out, serial, strict=True))
