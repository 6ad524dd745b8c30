import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchParameters, simulate
from switch_casadi.studies.faults import FAULTS, Structure, scenario
from switch_casadi.variants import FailedDriveModel


def _throw(fault, level=None, t_end=8.0):
    settings = fault.settings(level)
    voltage = settings.pop("voltage", 120.0)
    model = fault.structure.build()
    return simulate(model, voltage=voltage, params=SwitchParameters().replace(**settings), t_end=t_end, dt=1e-2)


def test_library_covers_the_issue_and_every_fault_is_documented():
    labels = {f.label for f in FAULTS.values()}
    assert labels == {"healthy", "chair_friction", "obstruction", "stretcher_bar", "actuator", "lock", "supply",
                      "blade_stiffness"}
    for fault in FAULTS.values():
        assert fault.description and len(fault.physics) > 40
        for level in range(1, len(fault.levels) + 1):
            settings = fault.settings(level)          # validated on construction
            assert set(settings) <= set(SwitchParameters().as_dict()) | {"voltage"}


def test_severities_increase_in_the_direction_of_the_fault():
    assert [FAULTS["dry_chairs"].settings(k)["mu"] for k in (1, 2, 3)] == sorted(
        FAULTS["dry_chairs"].settings(k)["mu"] for k in (1, 2, 3))
    assert FAULTS["dry_chairs"].settings(1)["mu"] > SwitchParameters().mu
    assert all(FAULTS["weak_lock"].settings(k)["c_lock"] < SwitchParameters().c_lock for k in (1, 2, 3))
    assert FAULTS["stiff_blade"].settings(1)["E"] > SwitchParameters().E


def test_scenario_references():
    fault, level = scenario("low_voltage:2")
    assert fault.name == "low_voltage" and level == 2 and fault.settings(level) == {"voltage": 95.0}
    assert scenario("healthy") == (FAULTS["healthy"], None)
    for bad, match in (("low_voltage:9", "severities 1..3"), ("low_voltage:x", "whole number"), ("nope", "unknown")):
        with pytest.raises(ParameterError, match=match):
            scenario(bad)


def test_failed_drive_gets_no_supply_and_healthy_ones_do():
    model = Structure(drives=(("A", 20), ("B", 20)), failed=(1,)).build()
    assert isinstance(model, FailedDriveModel)
    u = model.input_vector(120.0, 5.0)
    assert u[model.inputs.index("act0.voltage")] == 120.0 and u[model.inputs.index("act0.voltage_rate")] == 5.0
    assert u[model.inputs.index("act1.voltage")] == 0.0 and u[model.inputs.index("act1.voltage_rate")] == 0.0
    assert u[model.inputs.index("act1.on")] == 1.0        # armature across the dead supply
    with pytest.raises(ParameterError, match="failed"):
        Structure(drives=(("A", 20), ("B", 20)), failed=(0, 1)).build()
    with pytest.raises(ParameterError, match="failed"):
        Structure(failed=(3,)).build()


def test_lost_bar_removes_it_from_the_mesh():
    assert [b.node for b in FAULTS["toe_bar_lost"].structure.build().mesh.bars] == [15]
    assert [b.node for b in Structure().build().mesh.bars] == [20, 15]


def test_low_voltage_slows_the_throw_as_the_no_load_speed():
    """eq 1: the toe speed is ~ V/K_e, so the throw time scales ~ 1/V (friction and inrush aside)."""
    healthy = _throw(FAULTS["healthy"]).summary()["throw_time_s"]
    low = _throw(FAULTS["low_voltage"], 3).summary()["throw_time_s"]
    assert low / healthy == pytest.approx(120.0 / 85.0, rel=0.03)


def test_obstruction_stops_the_toe_at_the_stone_and_never_closes():
    res = _throw(FAULTS["obstruction"], 2)
    summary = res.summary()
    assert not summary["closed"] and summary["detected_at_s"] is None       # 5 mm stone > 4 mm detection
    assert summary["final_toe_a_m"] == pytest.approx(0.100 - 0.005, abs=2e-4)
    assert res.signal_at("current", 7.9) > 5 * res.signal_at("current", 3.0)   # the drive stalls on it


def test_failed_drive_slows_the_throw_and_dry_chairs_raise_the_plateau():
    dual = _throw(FAULTS["healthy_dual_drive"]).summary()
    failed = _throw(FAULTS["drive_failed"]).summary()
    assert failed["closed"] and failed["closed_at_s"] > dual["closed_at_s"] + 1.0
    healthy, dry = _throw(FAULTS["healthy"], t_end=3.5), _throw(FAULTS["dry_chairs"], 3, t_end=3.5)
    plateau = [np.mean(r["current"][(r.t > 2.5) & (r.t < 3.5)]) for r in (healthy, dry)]
    # eq 24 by virtual work: element e's friction reaches the toe weighted by its travel w_e/w_toe, whose
    # mean over a tip-loaded uniform cantilever is 3/8; +0.3 mu on 2 x 276.58 kg, through screw and gearbox, / K_t
    extra = 0.3 * 2 * 276.58 * 9.81 * 3 / 8 * 0.008 / (2 * np.pi * 15) / 0.75
    assert plateau[1] - plateau[0] == pytest.approx(extra, rel=0.15)


def test_lost_toe_bar_leaves_blade_b_short_and_a_weak_lock_lets_the_toe_creep_back():
    healthy = _throw(FAULTS["healthy"])
    assert healthy.summary()["final_toe_b_m"] == pytest.approx(0.100, abs=1e-3)
    assert _throw(FAULTS["toe_bar_lost"]).summary()["final_toe_b_m"] < 0.095
    weak = _throw(FAULTS["weak_lock"], 3)
    # the bending force back-drives the screw: toe A moves off its rail, the shorted armature carries current
    assert weak.summary()["final_toe_a_m"] < healthy.summary()["final_toe_a_m"] - 1e-4
    assert weak["current"][-1] > 0.3 > abs(healthy["current"][-1]) * 10
