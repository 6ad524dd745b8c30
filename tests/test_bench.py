"""A smoke run of the benchmark's code path at tiny sizes (no timing asserted), and its pieces."""

import json

import numpy as np
import pytest

from switch_casadi import bench, native
from switch_casadi.cli import main

TINY = bench.Sizes(repeats=1, scipy_repeats=1, meshes=(4, 6), mesh_repeats=1, batch=2, batch_repeats=1,
                   tolerances=(1e-3,), elements=4, cold_repeats=1, scipy_methods=("BDF",),
                   linear_solvers=("csparse", "qr"))


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    with pytest.MonkeyPatch.context() as mp:   # the compiled DAE goes to a throw-away cache
        mp.setenv("SWITCH_CASADI_CACHE", str(tmp_path_factory.mktemp("cache")))
        return bench.run_all(TINY)


def test_report_has_the_issue_keys(report):
    keys = ("throw_wall_s", "realtime_factor", "scipy_best_wall_s", "speedup_vs_scipy", "max_toe_diff_m",
            "mesh_exponent", "batch_speedup", "build_cold_s", "build_warm_s")
    assert all(np.isfinite(report[k]) for k in keys)
    assert all(report[k] > 0 for k in keys if k != "mesh_exponent")   # at 4 and 6 elements noise may win
    assert report["realtime_factor"] == pytest.approx(TINY.t_end / report["throw_wall_s"])
    assert report["speedup_vs_scipy"] == pytest.approx(report["scipy_best_wall_s"] / report["throw_wall_s"])
    json.dumps(report, default=float)


def test_scipy_and_casadi_agree_on_the_toe(report):
    """Two different integrators on the same equations: the toe paths agree within 0.1 mm."""
    assert report["max_toe_diff_m"] < bench.TOE_LIMIT_M
    assert report["accuracy"][0]["max_toe_diff_m"] < bench.TOE_LIMIT_M
    assert report["summary"]["closed_at_s"] == pytest.approx(4.0, abs=0.1)


def test_batch_and_mesh_rows(report):
    assert [m["elements"] for m in report["mesh"]] == [4, 6]
    assert report["mesh"][1]["variables"] == 2 * 6 * 2 * 3 + 5   # 2 blades x 6 nodes x (w, phi) x (q, v, a) + drive
    lo, hi = report["batch"]["closed_at_s_range"]
    assert 3.0 < lo <= hi < 5.0 and report["batch"]["faster"] in ("processes", "threads")
    assert report["profile"]["steps"] > 0 and report["profile"]["residual_evals"] > 0
    assert report["compiled"] and report["warm_compile_s"] < report["cold_compile_s"]   # the cache was found


def test_linear_solvers_are_compared_on_the_same_throw(report):
    rows = report["linear_solvers"]
    names = ["csparse", "qr"] + (["klu (IDAS+KLU driver)"] if native.compile_flags()[0] is not None else [])
    assert [r["linear_solver"] for r in rows] == names and all(r["wall_s"] > 0 for r in rows)
    assert all(r["closed_at_s"] == pytest.approx(rows[0]["closed_at_s"], abs=1e-3) for r in rows)


def test_fit_exponent_recovers_a_power_law():
    rows = [{"elements": n, "wall_per_sim_s": 3e-4 * n**1.5} for n in (10, 20, 40, 80)]
    assert bench.fit_exponent(rows) == pytest.approx(1.5)
    assert bench.fit_exponent(rows, smallest=0) == pytest.approx(1.5)
    assert np.isnan(bench.fit_exponent(rows[:1]))


def test_batch_cases_vary_within_their_ranges():
    cases = bench.batch_cases(64)
    volts = np.array([v for v, _ in cases])
    mu = np.array([c["mu"] for _, c in cases])
    assert len(cases) == 64 and 100 <= volts.min() < volts.max() <= 140 and 0.1 <= mu.min() < mu.max() <= 0.3
    assert bench.batch_cases(3) == bench.batch_cases(3)   # seeded


def test_report_text(report):
    text = bench.format_report(report)
    assert "scipy best (BDF)" in text and "mesh sweep" in text and "accuracy study" in text


def test_cli_bad_elements(capsys):
    assert main(["bench", "--elements", "1"]) == 2
    assert "--elements = 1" in capsys.readouterr().err


def test_where_a_throws_steps_go_adds_up(monkeypatch, tmp_path):
    """Every step of the throw is in exactly one stretch; the lock engages after the cut-off, when the
    screw has slowed into the lock's band (read from the result, not from the step times)."""
    from switch_casadi import Integrator, SwitchModel, simulate
    if native.compile_flags()[0] is None:
        pytest.skip("no IDAS+KLU driver here")
    monkeypatch.setenv("SWITCH_CASADI_CACHE", str(tmp_path))
    model = SwitchModel(n_elements=4)
    integ = Integrator(model, rtol=1e-3, atol=1e-3, compiled=True)
    before = integ.stats["steps"]
    where = bench.where_steps_go(integ, lambda: simulate(model, integrator=integ))
    counts = [where[k] for k in ("to_cut_off", "braking", "lock", "settled")]
    assert sum(counts) == integ.stats["steps"] - before and min(counts) > 0
    res = simulate(model, integrator=integ)
    screw = np.asarray(res["motor_speed"]) / model.params.n_gear
    k = int(np.searchsorted(res.t, where["lock_at_s"]))
    assert res.events.motor_off_at < res.t[k] and screw[k] > model.params.lock_smoothing >= screw[k + 1]
