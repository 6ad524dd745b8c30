"""The drive's steady state at mid-stroke, derived by hand: the reference of test_simulate and test_energy.

The load on the screw comes from virtual work: chair friction weighted by the blade's static deflection
shape (the heel clamp reacts the rest), the pair's bending k x and the Rayleigh forces a1 k v and a0 m v.
The steady motor equations then give the speed, with the current from the torque balance.
"""

import math
from dataclasses import dataclass

import numpy as np

from switch_casadi.blade import element_sections
from switch_casadi.static import blade_static, toe_stiffness

TOE = 0.05   # m: mid-stroke


@dataclass
class MidStroke:
    sample: int          # the throw's sample nearest toe A = TOE
    toe_speed: float     # m/s, from the throw
    force: float         # N: the load on the toe
    ratio: float         # m/rad: toe travel per motor radian
    damping: float       # N m s/rad: viscous losses referred to the motor
    omega: float         # rad/s: the motor's steady speed
    k_pair: float        # N/m: the pair's toe stiffness


def mid_stroke(throw, params, elements: int = 20) -> MidStroke:
    k = int(np.argmin(np.abs(throw["toe_a"] - TOE)))
    v_toe = throw["toe_a_velocity"][k]
    shape = blade_static(params, [(params.length, 1.0)], elements, True)
    shape = shape / shape[-1]
    mid = (shape[:-1] + shape[1:]) / 2
    m_e = np.array([float(s[2]) for s in element_sections(params, elements, True)])
    k_pair = toe_stiffness(params)
    force = (2 * params.mu * params.g * m_e @ mid + k_pair * TOE + params.a1 * k_pair * v_toe
             + params.a0 * 2 * (m_e @ mid**2) * v_toe)
    ratio = params.lead / (2 * math.pi * params.n_gear)
    damping = params.D_m + params.D_g + params.D_b / params.n_gear**2
    omega = (120 - params.R_m * force * ratio / params.K_t) / (params.K_e + params.R_m * damping / params.K_t)
    return MidStroke(k, v_toe, force, ratio, damping, omega, k_pair)
