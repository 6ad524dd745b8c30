"""The electro-mechanical actuator: DC motor, flexible shaft, gearbox, ball screw, linkage.

Eqs 1-8 of the paper. The gearbox output drives the screw rigidly (theta_b = theta_g/n, the
plain reading of eqs 5-6), so eqs 5 and 6 combine into one equation on the gearbox input
with inertia J_g + J_b/n^2. The states are chosen so none grows without bound during a throw:
the shaft twist theta_m - theta_g instead of both angles, and the nut position instead of the
screw angle.

The HPSS lead screw is non-back-drivable: modelled as a one-way viscous brake of coefficient
c_lock on the screw, smoothly switched in for reverse rotation, so the blades' bending force
cannot push the toe back once the motor is off. At cut-off the supply is disconnected and the
armature is shorted through R_brake (dynamic braking), which stops the rotor quickly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

STATES = (("current", "A"), ("omega_m", "rad/s"), ("omega_g", "rad/s"),
          ("shaft_twist", "rad"), ("x_nut", "m"))
INPUTS = (("voltage", "V"), ("voltage_rate", "V/s"), ("on", "-"))


@dataclass(frozen=True)
class Actuator:
    """Where a drive acts: the lateral DOF of ``node`` (None: the toe) of ``blade``."""

    blade: str = "A"
    node: int | None = None


def drive_equations(p, x, u, t, toe_position, toe_velocity):
    """(time derivatives of one drive's states, force on the blade, supply voltage).

    x: (current, omega_m, omega_g, shaft_twist, x_nut); u: (voltage, voltage_rate, on);
    t: time within the current segment (the supply is voltage + voltage_rate * t).
    """
    current, omega_m, omega_g, twist, x_nut = (x[k] for k in range(5))
    voltage, voltage_rate, on = (u[k] for k in range(3))
    ratio = p.lead / (2 * math.pi * p.n_gear)           # nut travel per gearbox-input radian
    supply = on * (voltage + voltage_rate * t)
    resistance = p.R_m + (1 - on) * p.R_brake
    di = (supply - resistance * current - p.K_e * omega_m) / p.L_m          # eq 1
    torque_shaft = p.K_s * twist + p.C_s * (omega_m - omega_g)              # eq 4
    d_omega_m = (p.K_t * current - p.D_m * omega_m - torque_shaft) / p.J_m  # eqs 2-3
    force = p.C_b * (omega_g * ratio - toe_velocity) + p.K_b * (x_nut - toe_position)  # eq 8
    omega_b = omega_g / p.n_gear
    torque_load = force * p.lead / (2 * math.pi)                            # eq 7
    torque_lock = p.c_lock * omega_b * (1 - ca.tanh(omega_b / p.lock_smoothing)) / 2
    inertia = p.J_g + p.J_b / p.n_gear**2
    d_omega_g = (torque_shaft - p.D_g * omega_g
                 - (p.D_b * omega_b + torque_load + torque_lock) / p.n_gear) / inertia  # eqs 5-6
    derivatives = ca.vertcat(di, d_omega_m, d_omega_g, omega_m - omega_g, omega_g * ratio)
    return derivatives, force, supply
