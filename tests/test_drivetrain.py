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
    assert omega == pytest.approx(120 / params.K_e, rel=0.01)   # physics.md: 419 rad/s
    d, force, supply = rates(params, [current, omega, omega, twist, 0.05], [120.0, 0.0, 1.0, 1.0])
    assert d[:4] == pytest.approx([0, 0, 0, 0], abs=1e-9)
    assert d[4] == pytest.approx(omega * params.lead / (2 * math.pi * params.n_gear))
    assert force == pytest.approx(0.0, abs=1e-9) and supply == 120.0
    # no-load toe speed 35.6 mm/s (physics.md)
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
    assert 120 / params.R_m == pytest.approx(46.15, rel=1e-3)  # physics.md: stall current 46 A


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
