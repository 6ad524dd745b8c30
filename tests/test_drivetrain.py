import math
from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from switch_casadi.drivetrain import drive_equations


def rates(p, x, u, t=0.0, toe=None, toe_v=None):
    toe = x[4] if toe is None else toe
    toe_v = x[2] * p.lead / (2 * math.pi * p.n_gear) if toe_v is None else toe_v
    d, force, supply = drive_equations(p, ca.DM(x), ca.DM(u), t, toe, toe_v)
    return np.asarray(d).ravel(), float(force), float(supply)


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
    d, force, supply = rates(params, [current, omega, omega, twist, 0.05], [120.0, 0.0, 1.0])
    assert d[:4] == pytest.approx([0, 0, 0, 0], abs=1e-9)
    assert d[4] == pytest.approx(omega * params.lead / (2 * math.pi * params.n_gear))
    assert force == pytest.approx(0.0, abs=1e-9) and supply == 120.0
    # no-load toe speed 35.6 mm/s (physics.md)
    assert d[4] == pytest.approx(0.0356, rel=0.01)


def test_stall_current(params):
    d, _, _ = rates(params, [0.0, 0.0, 0.0, 0.0, 0.0], [120.0, 0.0, 1.0])
    assert d[0] == pytest.approx(120 / params.L_m)
    assert 120 / params.R_m == pytest.approx(46.15, rel=1e-3)  # physics.md: stall current 46 A


def test_ramp_and_off_state(params):
    _, _, supply = rates(params, [0, 0, 0, 0, 0], [10.0, 5.0, 1.0], t=2.0)
    assert supply == 20.0
    d, _, supply = rates(params, [1.0, 100.0, 100.0, 0, 0], [120.0, 0.0, 0.0])
    assert supply == 0.0   # cut off: armature shorted through R_brake, back-EMF drives a braking current
    assert d[0] == pytest.approx((-(params.R_m + params.R_brake) * 1.0 - params.K_e * 100.0) / params.L_m)


def test_linkage_force_eq8(params):
    _, force, _ = rates(params, [0, 0, 0, 0, 0.010], [0, 0, 1.0], toe=0.009, toe_v=0.0)
    assert force == pytest.approx(params.K_b * 1e-3)


def test_lock_resists_only_reverse_rotation(params):
    """The non-back-drivable screw: a reverse screw speed meets c_lock, a forward one does not."""
    p = SimpleNamespace(**{**params.as_dict(), "K_s": 1e3})
    back, fwd = -0.5 * p.n_gear, 0.5 * p.n_gear        # gearbox-input speeds for +-0.5 rad/s at the screw
    inertia = p.J_g + p.J_b / p.n_gear**2
    d_back, _, _ = rates(p, [0, 0, back, 0, 0], [0, 0, 1.0], toe_v=0.0)
    d_fwd, _, _ = rates(p, [0, 0, fwd, 0, 0], [0, 0, 1.0], toe_v=0.0)
    ratio = p.lead / (2 * math.pi * p.n_gear)
    linkage = p.C_b * ratio * np.array([back, fwd]) * p.lead / (2 * math.pi) / p.n_gear
    free = -(p.C_s + p.D_g) * np.array([back, fwd]) - p.D_b * np.array([back, fwd]) / p.n_gear**2 - linkage
    assert d_fwd[2] * inertia == pytest.approx(free[1], rel=1e-6)
    lock = p.c_lock * (-0.5) / p.n_gear
    assert d_back[2] * inertia == pytest.approx(free[0] - lock, rel=1e-3)
