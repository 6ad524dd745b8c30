import math
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from switch_casadi.drivetrain import POWERS, STORED, drive_equations, lock_torque


def rates(p, x, u, t=0.0, toe=None, toe_v=None):
    toe = x[4] if toe is None else toe
    toe_v = x[2] * p.lead / (2 * math.pi * p.n_gear) if toe_v is None else toe_v
    drive = drive_equations(p, ca.DM(x), ca.DM(u), t, toe, toe_v)
    return np.asarray(drive.derivatives).ravel(), float(drive.force), float(drive.supply)


def steady_no_load(p, V):
    """Hand-derived steady state with no linkage force: eqs 1-6 with all derivatives zero."""
    damping = p.D_m + p.D_g + p.D_b / p.n_gear**2          # all at motor speed (rigid gear, omega_g = omega_m)
    omega = V / (p.K_e + p.R_m * damping / p.K_t)
    current = damping * omega / p.K_t
    twist = (p.D_g + p.D_b / p.n_gear**2) * omega / p.K_s
    return omega, current, twist


def test_steady_no_load_state_is_an_equilibrium(params):
    omega, current, twist = steady_no_load(params, 120.0)
    assert omega == pytest.approx(120 / params.K_e, rel=0.01)   # docs/model.md#reference-figures: 419 rad/s
    d, force, supply = rates(params, [current, omega, omega, twist, 0.05], [120.0, 0.0, 1.0, 1.0])
    assert d[:4] == pytest.approx([0, 0, 0, 0], abs=1e-9)
    assert d[4] == pytest.approx(omega * params.lead / (2 * math.pi * params.n_gear))
    assert force == pytest.approx(0.0, abs=1e-9) and supply == 120.0
    # no-load toe speed 35.6 mm/s (docs/model.md#reference-figures)
    assert d[4] == pytest.approx(0.0356, rel=0.01)


def test_reverse_relay_mirrors_the_drive(params):
    """direction -1 puts -V on the armature: the mirrored no-load steady state is an equilibrium."""
    omega, current, twist = steady_no_load(params, 120.0)
    d, force, supply = rates(params, [-current, -omega, -omega, -twist, 0.05], [120.0, 0.0, 1.0, -1.0])
    assert supply == -120.0 and force == pytest.approx(0.0, abs=1e-9)
    assert d[:4] == pytest.approx([0, 0, 0, 0], abs=1e-9) and d[4] == pytest.approx(-0.0356, rel=0.01)


def test_stall_current(params):
    d, _, _ = rates(params, [0.0, 0.0, 0.0, 0.0, 0.0], [120.0, 0.0, 1.0, 1.0])
    assert d[0] == pytest.approx(120 / params.L_m)
    assert 120 / params.R_m == pytest.approx(46.15, rel=1e-3)  # docs/model.md#reference-figures: stall current 46 A


def test_ramp_and_off_state(params):
    _, _, supply = rates(params, [0, 0, 0, 0, 0], [10.0, 5.0, 1.0, 1.0], t=2.0)
    assert supply == 20.0
    d, _, supply = rates(params, [1.0, 100.0, 100.0, 0, 0], [120.0, 0.0, 0.0, 1.0])
    assert supply == 0.0   # cut off: armature shorted through R_brake, back-EMF drives a braking current
    assert d[0] == pytest.approx((-(params.R_m + params.R_brake) * 1.0 - params.K_e * 100.0) / params.L_m)


def test_linkage_force_eq8(params):
    _, force, _ = rates(params, [0, 0, 0, 0, 0.010], [0, 0, 1.0, 1.0], toe=0.009, toe_v=0.0)
    assert force == pytest.approx(params.K_b * 1e-3)


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_lock_resists_only_rotation_against_the_throw_direction(params, direction):
    """The non-back-drivable screw: rotation against the relay's direction meets c_lock, along it does not."""
    p = SimpleNamespace(**{**params.as_dict(), "K_s": 1e3})
    back, fwd = -0.5 * p.n_gear * direction, 0.5 * p.n_gear * direction   # gearbox-input speeds, 0.5 rad/s screw
    inertia = p.J_g + p.J_b / p.n_gear**2
    d_back, _, _ = rates(p, [0, 0, back, 0, 0], [0, 0, 1.0, direction], toe_v=0.0)
    d_fwd, _, _ = rates(p, [0, 0, fwd, 0, 0], [0, 0, 1.0, direction], toe_v=0.0)
    ratio = p.lead / (2 * math.pi * p.n_gear)
    linkage = p.C_b * ratio * np.array([back, fwd]) * p.lead / (2 * math.pi) / p.n_gear
    free = -(p.C_s + p.D_g) * np.array([back, fwd]) - p.D_b * np.array([back, fwd]) / p.n_gear**2 - linkage
    assert d_fwd[2] * inertia == pytest.approx(free[1], rel=1e-6)
    lock = p.c_lock * (-0.5 * direction) / p.n_gear
    assert d_back[2] * inertia == pytest.approx(free[0] - lock, rel=1e-3)
    # at standstill the lock is half on either way (the smooth switch's midpoint): a slow creep sees c_lock/2
    assert float(lock_torque(p, 1e-6, direction)) == pytest.approx(p.c_lock * 1e-6 / 2, rel=1e-3)


def test_power_terms_balance_the_drive_equations(params):
    """The drive's energy balance (drive_equations' docstring) holds at any state: the rate of change of
    its stored energies along eqs 1-8, by differentiation, equals supply + mismatch - losses - F v_toe."""
    x, u = ca.SX.sym("x", 5), ca.SX.sym("u", 4)
    toe, toe_v = ca.SX.sym("toe"), ca.SX.sym("toe_v")
    p = SimpleNamespace(**params.replace(R_brake=1.5).as_dict())
    drive = drive_equations(p, x, u, 0.3, toe, toe_v)
    stored = sum(drive.stored.values())
    rate = ca.jacobian(stored, x) @ drive.derivatives + ca.jacobian(stored, toe) * toe_v
    into = drive.powers["supply"] + drive.powers["conversion_mismatch"]
    lost = sum(drive.powers[k] for k in POWERS if k not in ("supply", "conversion_mismatch"))
    balance = ca.Function("balance", [x, u, toe, toe_v], [rate - (into - lost - drive.force * toe_v), rate])
    rng = np.random.default_rng(3)
    for on, direction in ((1.0, 1.0), (0.0, -1.0), (1.0, -1.0)):
        xs = rng.normal(size=5) * [20, 300, 300, 1e-3, 0.05]
        err, scale = (float(v) for v in balance(xs, [110.0, 4.0, on, direction], 0.04, 0.03))
        assert abs(err) <= 1e-12 * max(abs(scale), 1.0)
    assert set(drive.stored) == set(STORED)


def test_conversion_mismatch_is_the_table_constants(params):
    """With Table 1's K_t = 0.75 and K_e = 0.2865 the motor makes (K_t - K_e) i omega from nothing;
    the power-consistent preset (K_t = K_e) makes none."""
    x = ca.DM([10.0, 400.0, 400.0, 0.0, 0.0])
    mismatch = drive_equations(params, x, ca.DM([120.0, 0, 1, 1]), 0.0, 0.0, 0.0).powers["conversion_mismatch"]
    assert float(mismatch) == pytest.approx((0.75 - 0.2865) * 10 * 400)
    consistent = type(params).preset("power_consistent")
    assert float(drive_equations(consistent, x, ca.DM([120.0, 0, 1, 1]), 0.0, 0.0, 0.0)
                 .powers["conversion_mismatch"]) == 0.0


@pytest.mark.parametrize("direction", [1.0, -1.0])
def test_braking_resistor_acts_only_after_cut_off(params, direction):
    """R_brake > 0 (the defaults have 0): with the supply on it is out of the circuit, eq 1 as printed; at
    cut-off (on = 0) the supply is disconnected and the armature is shorted through R_m + R_brake, either
    relay direction. The quasi-steady braking current -K_e omega / (R_m + R_brake) is then an equilibrium of
    eq 1, its torque K_t i decelerates the rotor (eq 2 by hand), and the copper loss splits R_m : R_brake."""
    p = SimpleNamespace(**params.replace(R_brake=2.0).as_dict())
    i, omega = 12.0, 300.0
    x = [i, omega, omega, 0.0, 0.0]
    on, _, supply_on = rates(p, x, [120.0, 0.0, 1.0, direction])
    assert supply_on == 120.0 * direction
    assert on[0] == pytest.approx((120.0 * direction - p.R_m * i - p.K_e * omega) / p.L_m, rel=1e-12)
    off, _, supply_off = rates(p, x, [120.0, 0.0, 0.0, direction])
    assert supply_off == 0.0
    assert off[0] == pytest.approx((-(p.R_m + 2.0) * i - p.K_e * omega) / p.L_m, rel=1e-12)
    braking = -p.K_e * omega / (p.R_m + 2.0)
    d, _, _ = rates(p, [braking, omega, omega, 0.0, 0.0], [120.0, 0.0, 0.0, direction])
    assert d[0] == pytest.approx(0.0, abs=1e-9)
    assert d[1] == pytest.approx((p.K_t * braking - p.D_m * omega) / p.J_m, rel=1e-12)
    drive = drive_equations(p, ca.DM([braking, omega, omega, 0.0, 0.0]), ca.DM([120.0, 0.0, 0.0, direction]),
                            0.0, 0.0, omega * p.lead / (2 * math.pi * p.n_gear))
    assert float(drive.powers["copper_R_m"]) == pytest.approx(p.R_m * braking**2, rel=1e-12)
    assert float(drive.powers["copper_R_brake"]) == pytest.approx(2.0 * braking**2, rel=1e-12)
    assert float(drive.powers["supply"]) == 0.0
    drive_on = drive_equations(p, ca.DM(x), ca.DM([120.0, 0.0, 1.0, direction]), 0.0, 0.0, 0.0)
    assert float(drive_on.powers["copper_R_brake"]) == 0.0
    assert float(drive_on.powers["supply"]) == pytest.approx(120.0 * direction * i, rel=1e-12)


def test_negative_current_powers_and_stores(params):
    """A negative current (reverse relay, or braking) with every state non-zero: each power term and store
    against its formula by hand (drive_equations' docstring), the lock on the screw speed omega_g / n."""
    p = SimpleNamespace(**params.replace(R_brake=0.8).as_dict())
    i, w_m, w_g, twist, x_nut, toe, toe_v = -9.0, -350.0, -340.0, -2e-4, 0.04, 0.041, -0.02
    drive = drive_equations(p, ca.DM([i, w_m, w_g, twist, x_nut]), ca.DM([100.0, 10.0, 1.0, -1.0]), 0.5, toe, toe_v)
    v_nut = w_g * p.lead / (2 * math.pi * p.n_gear)
    w_b = w_g / p.n_gear
    lock = p.c_lock * w_b * (1 - math.tanh(-w_b / p.lock_smoothing)) / 2   # against the reverse relay: none
    expected = {"supply": -105.0 * i, "copper_R_m": p.R_m * i**2, "copper_R_brake": 0.0,
                "conversion_mismatch": (p.K_t - p.K_e) * i * w_m, "motor_viscous": p.D_m * w_m**2,
                "gear_viscous": p.D_g * w_g**2, "screw_viscous": p.D_b * w_b**2,
                "shaft_damper": p.C_s * (w_m - w_g)**2, "linkage_damper": p.C_b * (v_nut - toe_v)**2,
                "lock": lock * w_b}
    assert {k: float(v) for k, v in drive.powers.items()} == pytest.approx(expected, rel=1e-12, abs=1e-12)
    inertia = p.J_g + p.J_b / p.n_gear**2
    stored = {"magnetic": p.L_m * i**2 / 2, "kinetic_drive": (p.J_m * w_m**2 + inertia * w_g**2) / 2,
              "elastic_drive": (p.K_s * twist**2 + p.K_b * (x_nut - toe)**2) / 2}
    assert {k: float(v) for k, v in drive.stored.items()} == pytest.approx(stored, rel=1e-12)
    assert float(drive.force) == pytest.approx(p.C_b * (v_nut - toe_v) + p.K_b * (x_nut - toe), rel=1e-12)
    assert float(drive.supply) == -105.0
