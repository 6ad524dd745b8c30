"""The electro-mechanical actuator: DC motor, flexible shaft, gearbox, ball screw, linkage.

Eqs 1-8 of the paper. The gearbox output drives the screw rigidly (theta_b = theta_g/n, the
plain reading of eqs 5-6), so eqs 5 and 6 combine into one equation on the gearbox input
with inertia J_g + J_b/n^2. The states are chosen so none grows without bound during a throw:
the shaft twist theta_m - theta_g instead of both angles, and the nut position instead of the
screw angle.

A point machine throws both ways: its direction relay reverses the motor's polarity. The
input ``direction`` (+1 normal: the nut travels towards blade A's stock rail, x_nut rising;
-1 reverse) is that relay, and it also tells the screw lock which way it holds (see
``lock_torque``). At cut-off the supply is disconnected and the armature is shorted through
R_brake (dynamic braking), which stops the rotor quickly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

STATES = (("current", "A"), ("omega_m", "rad/s"), ("omega_g", "rad/s"),
          ("shaft_twist", "rad"), ("x_nut", "m"))
INPUTS = (("voltage", "V"), ("voltage_rate", "V/s"), ("on", "-"), ("direction", "-"))
# the power terms of one drive (W) and its stored energies (J), see drive_equations
POWERS = ("supply", "copper_R_m", "copper_R_brake", "conversion_mismatch", "motor_viscous", "gear_viscous",
          "screw_viscous", "shaft_damper", "linkage_damper", "lock")
STORED = ("magnetic", "kinetic_drive", "elastic_drive")


@dataclass(frozen=True)
class Actuator:
    """Where a drive acts: the lateral DOF of ``node`` (None: the toe) of ``blade``."""

    blade: str = "A"
    node: int | None = None


@dataclass(frozen=True)
class Drive:
    """One drive's equations: state derivatives, the force on the blade (N), the armature voltage
    (V), and its power terms (W, by POWERS) and stored energies (J, by STORED)."""

    derivatives: object
    force: object
    supply: object
    powers: dict
    stored: dict


def lock_torque(p, omega_b, direction):
    """Torque of the non-back-drivable screw's lock on the screw (N*m, opposing back-drive).

    The HPSS lead screw is self-locking: the motor turns it either way, but a force on the nut
    cannot turn it. Modelled as a one-way viscous brake c_lock on the screw speed omega_b,
    smoothly switched in (width lock_smoothing) for rotation against ``direction`` (the throw
    direction of the relay, +1 or -1). This is the lock's physics where it matters: during a
    throw the motor drives the screw in the throw direction and the only rotation against it is
    back-drive by the load; at the end position the bent blades and the compressed stock-rail
    contact push the nut back towards where it came from, which is against the direction of
    the throw that brought it there, so the relay's setting (kept after cut-off until the next
    throw) holds that end: blade A against its rail after a normal throw, blade B after a
    reverse one. Left out: a load that aids the motor (the bent blades springing back early in
    a reverse throw) meets no lock; a real self-locking thread would still need motor torque to
    turn, but the motor's back EMF holds the speed, so the throw hardly differs.
    """
    return p.c_lock * omega_b * (1 - ca.tanh(direction * omega_b / p.lock_smoothing)) / 2


def drive_equations(p, x, u, t, toe_position, toe_velocity) -> Drive:
    """One drive: eqs 1-8 and the terms of its energy balance.

    x: (current, omega_m, omega_g, shaft_twist, x_nut); u: (voltage, voltage_rate, on,
    direction); t: time within the current segment (the armature sees direction * on *
    (voltage + voltage_rate * t): the supply is given in the throw direction).

    Energy balance, from the equations multiplied by their flow variable:
    eq 1 x i:      V i = R i^2 + d/dt(L i^2/2) + K_e omega_m i
    eqs 2-3 x omega_m:  d/dt(J_m omega_m^2/2) = K_t i omega_m - D_m omega_m^2 - T_s omega_m
    eq 4:          T_s (omega_m - omega_g) = d/dt(K_s twist^2/2) + C_s (omega_m - omega_g)^2
    eqs 5-6 x omega_g:  d/dt(J omega_g^2/2) = T_s omega_g - D_g omega_g^2 - D_b omega_b^2
                        - T_lock omega_b - F v_nut      (eq 7: T_load omega_b = F v_nut)
    eq 8 x (v_nut - v_toe):  F (v_nut - v_toe) = d/dt(K_b dx^2/2) + C_b (v_nut - v_toe)^2
    Summed: V i + (K_t - K_e) i omega_m = R i^2 + dissipation + d/dt(stored) + F v_toe, where
    the conversion mismatch (K_t - K_e) i omega_m is the mechanical power the motor delivers
    beyond what its back EMF draws from the circuit (zero for a power-consistent motor,
    K_t = K_e in SI units), and F v_toe is the power into the blade.
    """
    current, omega_m, omega_g, twist, x_nut = (x[k] for k in range(5))
    voltage, voltage_rate, on, direction = (u[k] for k in range(4))
    ratio = p.lead / (2 * math.pi * p.n_gear)           # nut travel per gearbox-input radian
    supply = direction * on * (voltage + voltage_rate * t)
    di = (supply - (p.R_m + (1 - on) * p.R_brake) * current - p.K_e * omega_m) / p.L_m   # eq 1
    torque_shaft = p.K_s * twist + p.C_s * (omega_m - omega_g)              # eq 4
    d_omega_m = (p.K_t * current - p.D_m * omega_m - torque_shaft) / p.J_m  # eqs 2-3
    v_nut, stretch = omega_g * ratio, x_nut - toe_position
    force = p.C_b * (v_nut - toe_velocity) + p.K_b * stretch               # eq 8
    omega_b = omega_g / p.n_gear
    torque_load = force * p.lead / (2 * math.pi)                            # eq 7
    torque_lock = lock_torque(p, omega_b, direction)
    inertia = p.J_g + p.J_b / p.n_gear**2
    d_omega_g = (torque_shaft - p.D_g * omega_g
                 - (p.D_b * omega_b + torque_load + torque_lock) / p.n_gear) / inertia  # eqs 5-6
    derivatives = ca.vertcat(di, d_omega_m, d_omega_g, omega_m - omega_g, v_nut)
    powers = {"supply": supply * current, "copper_R_m": p.R_m * current**2,
              "copper_R_brake": (1 - on) * p.R_brake * current**2,
              "conversion_mismatch": (p.K_t - p.K_e) * current * omega_m,
              "motor_viscous": p.D_m * omega_m**2, "gear_viscous": p.D_g * omega_g**2,
              "screw_viscous": p.D_b * omega_b**2, "shaft_damper": p.C_s * (omega_m - omega_g)**2,
              "linkage_damper": p.C_b * (v_nut - toe_velocity)**2, "lock": torque_lock * omega_b}
    stored = {"magnetic": p.L_m * current**2 / 2,
              "kinetic_drive": (p.J_m * omega_m**2 + inertia * omega_g**2) / 2,
              "elastic_drive": (p.K_s * twist**2 + p.K_b * stretch**2) / 2}
    return Drive(derivatives, force, supply, powers, stored)
