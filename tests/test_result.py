"""SimulationResult: the summary's units, the energy balance's bookkeeping, final states, sequences."""

import copy

import numpy as np
import pytest

from switch_casadi import Integrator, SwitchModel, simulate
from switch_casadi.result import ENERGY_IN
from switch_casadi.simulate import Throw, throw_sequence


def test_summary_keys_are_si_with_the_unit_in_the_name(throw):
    s = throw.summary()
    assert s["final_toe_a_m"] == pytest.approx(throw["toe_a"][-1], rel=1e-15)
    assert s["final_toe_b_m"] == pytest.approx(throw["toe_b"][-1], rel=1e-15)
    peak = max(throw["penetration_a"].max(), throw["penetration_b"].max())
    assert s["peak_penetration_m"] == pytest.approx(peak, rel=1e-15)
    assert 0.100 < s["final_toe_a_m"] < 0.101 and s["direction"] == "normal"
    units = ("_m", "_s", "_m_s", "_A", "_J", "_N", "_W", "_V")
    unitless = {"direction", "closed", "off_reason", "realtime_factor", "solver", "energy_balance"}
    assert all(key.endswith(units) or key in unitless for key in s), sorted(s)
    assert not any(key.endswith("_mm") for key in s)


def test_repr_says_what_the_run_is(throw):
    text = repr(throw)
    assert text.startswith("<SimulationResult: normal throw, 120 V step at 1 s, 20 elements/blade")
    assert f"({len(throw.t)} samples)" in text and "closed at 4.0" in text


def test_to_pandas_has_the_csv_columns_and_the_time_index(throw):
    pd = pytest.importorskip("pandas")
    frame = throw.to_pandas()
    assert isinstance(frame, pd.DataFrame) and frame.index.name == "t [s]"
    assert np.array_equal(frame.index.to_numpy(), throw.t)
    assert np.array_equal(frame["toe_a [m]"].to_numpy(), throw["toe_a"])
    assert frame.attrs["units"]["current"] == "A" and frame.attrs["events"]["closed_at"] == throw.events.closed_at
    assert list(throw.to_pandas(["current"]).columns) == ["current [A]"]


def test_simulation_result_is_exported_from_the_package():
    import switch_casadi
    from switch_casadi.result import SimulationResult
    assert switch_casadi.SimulationResult is SimulationResult and "SimulationResult" in switch_casadi.__all__


def test_a_throw_that_never_touches_a_rail_has_no_penetration():
    """Before closure both penetrations are gaps (negative): the peak penetration is 0, not the smallest gap."""
    s = simulate(SwitchModel(n_elements=4), t_end=2.0).summary()
    assert s["closed"] is False and s["peak_penetration_m"] == 0.0 and str(s["peak_penetration_m"]) == "0.0"


def test_energy_balance_bookkeeping(throw):
    """residual = energy in - every loss - change of every store, term by term from the quadratures."""
    eb = throw.energy_balance()
    put_in = sum(eb[f"{name}_J"] for name in ENERGY_IN)
    stored = sum(eb["stored_end_J"].values()) - sum(eb["stored_start_J"].values())
    assert eb["residual_J"] == pytest.approx(put_in - sum(eb["dissipated_J"].values()) - stored, abs=1e-12)
    assert eb["relative_residual"] == pytest.approx(eb["residual_J"] / eb["supply_J"])
    assert abs(eb["relative_residual"]) < 1e-4
    # the table's motor makes about a third of the supply from nothing (docs/model.md: ~295 J of ~871 J)
    assert eb["conversion_mismatch_J"] == pytest.approx(295, rel=0.01)
    assert eb["supply_J"] == pytest.approx(871, rel=0.01)
    assert set(eb["stored_start_J"]) == set(eb["stored_end_J"]) and sum(eb["stored_start_J"].values()) == 0.0
    assert all(v >= 0 for v in eb["dissipated_J"].values())
    assert throw.summary()["energy_balance"] == eb


def test_final_state_is_a_copy(throw):
    x = throw.final_state()
    assert np.array_equal(x, throw.X[-1]) and not np.shares_memory(x, throw.X)


def test_a_result_without_energy_terms_says_so():
    model = SwitchModel(n_elements=4)
    res = simulate(model, t_end=1.5, integrator=Integrator(model, energy="off"))
    assert res.quadratures is None and res.summary()["energy_balance"] is None
    with pytest.raises(ValueError, match="no energy terms"):
        res.energy_balance()


def test_sequence_windows_add_up():
    """Each throw's window of a sequence has its own summary and balance; the windows' terms add up to the run's."""
    model = SwitchModel(n_elements=6)
    res = throw_sequence(model, [Throw("normal", duration=4.5), Throw("reverse", t_step=0.5, duration=4.0)])
    s = res.summary()
    assert [t["direction"] for t in s["throws"]] == ["normal", "reverse"] and len(res.throws) == 2
    assert s["throws"][1]["started_at_s"] == 4.5 and s["throws"][1]["ended_at_s"] == 8.5 and res.t[-1] == 8.5
    first, second = (res.energy_balance(ev) for ev in res.throws)
    whole = res.energy_balance()
    assert first["supply_J"] + second["supply_J"] == pytest.approx(whole["supply_J"], rel=1e-12)
    for name in whole["dissipated_J"]:
        assert first["dissipated_J"][name] + second["dissipated_J"][name] == pytest.approx(
            whole["dissipated_J"][name], rel=1e-9, abs=1e-12)
    assert first["stored_end_J"] == second["stored_start_J"]     # the second starts where the first ended
    assert s["throws"][0]["energy_J"] == pytest.approx(first["supply_J"])
    assert s["throws"][1]["end_toe_b_m"] == pytest.approx(res["toe_b"][-1])


def test_a_run_whose_energy_balance_is_garbage_is_a_simulation_error(throw):
    """Parameters each valid alone (every one at its upper limit, obstacles at half the stroke) gave a throw
    with a negative supply energy, toe B at 248 mm and 2.5e11 N of contact force, returned as a result."""
    from switch_casadi import SimulationError, SwitchParameters
    from switch_casadi.parameters import describe
    upper = SwitchParameters(**{**{r["name"]: r["hi"] for r in describe()}, "obstruction_gap": 0.25,
                                "obstruction_gap_b": 0.25})
    with pytest.raises(SimulationError, match=r"the supply energy is negative \(-\d+(\.\d+)? J") as err:
        simulate(SwitchModel(upper, n_elements=4), t_end=3.0)
    assert err.value.t_reached == 3.0
    balance = throw.energy_balance()                            # a healthy throw passes the same check
    throw.check_energy()
    assert 0 < abs(balance["residual_J"]) < 1e-3 * balance["supply_J"]
    limit = abs(balance["residual_J"]) / balance["supply_J"] / 2
    tight = copy.copy(throw)                                    # its residual against a tighter limit
    tight.metadata = {**throw.metadata, "rtol": 1e-12}
    with pytest.raises(SimulationError, match=r"the energy balance residual is .* J, .* of the energy at hand"):
        tight.check_energy(tolerance=limit)
    tight.check_energy(tolerance=limit, check_residual=False)   # energy terms outside the error test: supply only
