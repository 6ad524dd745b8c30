"""The energy balance against the fault library, the controllers' scenarios and independent calculations.

Every term is a SUNDIALS quadrature of a power derived from the equations (drivetrain.drive_equations,
model.SwitchModel); the residual (energy in - lost - stored change) is zero for the exact solution, so it
measures the integration: it must stay within 1e-4 of the supply energy in every throw.
"""


import pytest
from steady_state import mid_stroke
from switch_casadi_controllers.harness import HarnessConfig, run_closed_loop
from switch_casadi_controllers.openloop import OpenLoop
from switch_casadi_controllers.pid import CascadePID
from switch_casadi_controllers.scenarios import SCENARIOS

from switch_casadi import Integrator, ParameterError, SwitchParameters, simulate
from switch_casadi.studies.faults import FAULTS, THROW_SETTINGS

LIMIT = 1e-4


@pytest.mark.slow
@pytest.mark.parametrize("name", list(FAULTS))
def test_balance_closes_on_every_fault(name):
    """Every severity of every fault of the library (12 s: the obstructed throws run to the timeout)."""
    fault = FAULTS[name]
    model = fault.structure.build()
    integ = Integrator(model)
    for level in range(1, len(fault.levels) + 1):
        settings = fault.settings(level)
        params = SwitchParameters().replace(**{k: v for k, v in settings.items() if k not in THROW_SETTINGS})
        res = simulate(model, voltage=settings.get("voltage", 120.0), t_end=12.0, params=params, integrator=integ)
        eb = res.energy_balance()
        assert abs(eb["relative_residual"]) < LIMIT, (name, level, eb["residual_J"])
        assert eb["supply_J"] > 400


@pytest.mark.slow
@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_balance_closes_in_every_closed_loop_scenario(plant, scenario):
    """The controllers' scenarios through the 100 Hz closed-loop harness (10 elements), open loop."""
    model, integ = plant
    res = run_closed_loop(model, OpenLoop(), SCENARIOS[scenario], HarnessConfig(t_end=6.0), integ)
    assert abs(res.sim.energy_balance()["relative_residual"]) < LIMIT


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["nominal", "obstruction"])
def test_balance_closes_under_feedback(plant, scenario):
    """A controller's voltage, changed every 10 ms (the harness restarts the integrator each period)."""
    model, integ = plant
    res = run_closed_loop(model, CascadePID(), SCENARIOS[scenario], HarnessConfig(t_end=6.0), integ)
    assert abs(res.sim.energy_balance()["relative_residual"]) < LIMIT


def test_balance_against_a_separate_tight_integration(model, throw):
    """Each term of the default throw (rtol 1e-6) against the same throw integrated at 1e-10: within 1e-5 of
    the supply energy, and the tight run's own residual below 1e-7 of it."""
    tight = simulate(model, integrator=Integrator(model, rtol=1e-10, atol=1e-10)).energy_balance()
    eb = throw.energy_balance()
    assert abs(tight["relative_residual"]) < 1e-7
    scale = tight["supply_J"]
    for key in ("supply_J", "conversion_mismatch_J"):
        assert eb[key] == pytest.approx(tight[key], abs=1e-5 * scale)
    for group in ("dissipated_J", "stored_end_J"):
        for name, value in eb[group].items():
            assert value == pytest.approx(tight[group][name], abs=1e-5 * scale), (group, name)


def test_mid_throw_powers_match_the_hand_derived_steady_state(model, throw, params):
    """Over 40 ms around mid-stroke the drive runs at its steady state (test_simulate derives it by virtual
    work): the quadratures' supply, copper and conversion-mismatch energies there are the hand-derived
    powers V i, R i^2, (K_t - K_e) i omega times the interval, within 0.2 %."""
    ref = mid_stroke(throw, params)
    a, b = ref.sample - 20, ref.sample + 20
    ratio, damping, omega = ref.ratio, ref.damping, ref.omega
    # quasi-steady: the bending load grows at k_pair v_toe, so the motor slows at d omega/dt = -(that r)/(K_t K_e
    # / R_m + damping) and its rotors give back J d omega/dt; the current from the torque balance (120 - K_e
    # omega would be a small difference of large numbers)
    d_omega = -ref.k_pair * ref.toe_speed * ratio / (params.K_t * params.K_e / params.R_m + damping)
    inertia = params.J_m + params.J_g + params.J_b / params.n_gear**2
    current = (ref.force * ratio + damping * omega + inertia * d_omega) / params.K_t
    span = throw.t[b] - throw.t[a]
    dq = throw.quadratures[b] - throw.quadratures[a]
    for name, power in (("supply", 120 * current), ("copper_R_m", params.R_m * current**2),
                        ("conversion_mismatch", (params.K_t - params.K_e) * current * omega)):
        assert dq[model.powers.index(name)] == pytest.approx(power * span, rel=2e-3), name


def test_power_consistent_motor(model):
    """The preset and its TOML file: K_t = K_e, no conversion mismatch, and the Fig 7 throw as measured
    (closure 4.2574 s, pinned from this run: without the table's extra torque the load slows the throw)."""
    from pathlib import Path

    from switch_casadi.validation import motor_statement
    preset = SwitchParameters.preset("power_consistent")
    example = Path(__file__).resolve().parents[1] / "examples" / "power_consistent_motor.toml"
    assert SwitchParameters.load(example) == preset and preset.motor_is_power_consistent
    assert not SwitchParameters().motor_is_power_consistent and SwitchParameters.preset("paper") == SwitchParameters()
    res = simulate(model, params=preset)
    eb = res.energy_balance()
    assert eb["conversion_mismatch_J"] == 0.0 and abs(eb["relative_residual"]) < LIMIT
    assert res.events.closed_at == pytest.approx(4.2574, abs=1e-3) and res.events.off_reason == "end of stroke"
    assert "power-consistent" in motor_statement(preset) and "not power-consistent" in motor_statement(model.params)
    with pytest.raises(ParameterError, match="preset = 'fast'"):
        SwitchParameters.preset("fast")
