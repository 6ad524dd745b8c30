"""A three-state control-oriented model of the throw, validated against the full model.

Why three states suffice: the screw and gearbox make the blades nearly invisible to the motor.
With r = lead/(2 pi n_gear) = 8.5e-5 m/rad, the two blades' 553 kg appear at the motor as
553 r^2 = 4e-6 kg m^2 against J_m + J_g + J_b/n^2 = 1.05e-2 kg m^2, and their load (friction
~0.4 x 2 mu m g ~ 0.45 kN plus bending 8.6 N/mm x 0.1 m) as r F ~ 0.17 N m against the motor's 34 N m
stall torque. The blade modes are overdamped (docs/model.md#rayleigh-damping-eqs-25-26) and the shaft mode
sits near 120 Hz, far above a 100 Hz loop's reach. What is left is eqs 1-7 with a rigid shaft,
gearbox and linkage, loaded by the blades' quasi-static force:

    L di/dt     = V - R i - K_e omega                                   (eq 1)
    J dω/dt     = K_t i - D omega - r (F_blades + F_contact + d)         (eqs 2-7, rigid)
    ds/dt       = r omega                                                (nut position s)
    y           = (K_b s + k_pair y_0 - F_f)/(K_b + k_pair)              (toe, quasi-static eq 8)
    F_blades    = k_pair (y - y_0) + F_f,  F_f = 2 mu m g v / sqrt(v^2 + eps^2)   (eq 24 by virtual work, Table 2)
    F_contact   = contact_force(y - stroke) - contact_force(-y)          (eq 9 corrected, K_r and K_b in series)

with J = J_m + J_g + J_b/n^2, D = D_m + D_g + D_b/n^2 (friction of motor, gearbox, screw), and
d an unmodelled load force (N) that an estimator can track (scenarios change mu and E).

The model is written in the throw's own frame, so one model serves both directions: y is the
closing toe's travel towards its stock rail (y = stroke - gap: the rail ahead at y = stroke, the
one the throw leaves behind at y = 0), s, omega, i and V are the nut travel, motor speed, current
and supply in the throw direction (the direction relay reverses the armature), and y_0 is where
the blades are unbent: 0 for a normal throw (they are straight in the reverse end position),
stroke for a reverse one (they spring back as it starts). ``throw_frame`` gives the direction's
sign and y_0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from switch_casadi.blade import element_sections
from switch_casadi.contact import contact_force, smooth_sign
from switch_casadi.model import as_direction
from switch_casadi.parameters import SwitchParameters
from switch_casadi.static import blade_static, toe_stiffness

STATES = ("nut", "omega", "current")
INPUTS = ("voltage", "disturbance", "rest_toe")


def throw_frame(direction, stroke: float) -> tuple[float, float]:
    """(sign, y_0) of a throw direction (a model Direction or its name): the sign that turns the
    plant's motor speed, current and nut travel into the throw's frame, and the toe travel at
    which the blades are unbent in that frame."""
    sign = as_direction(direction).sign
    return float(sign), (0.0 if sign > 0 else stroke)


@dataclass(frozen=True)
class ReducedParameters:
    """The lumped constants of the reduced model (SI units), derived from SwitchParameters."""

    R: float
    L: float
    K_e: float
    K_t: float
    J: float
    D: float
    r: float
    k_pair: float
    friction: float
    friction_smoothing: float
    k_contact: float
    k_b: float
    c_contact: float
    contact_smoothing: float
    stroke: float

    @classmethod
    def from_switch(cls, p: SwitchParameters, n_elements: int = 20, friction_smoothing: float = 2e-3):
        """Lump the full model's parameters. friction_smoothing (m/s) is wider than the full model's
        1 mm/s so that a 5 ms RK4 step stays well inside its stability region near standstill."""
        return cls(R=p.R_m, L=p.L_m, K_e=p.K_e, K_t=p.K_t, J=p.J_m + p.J_g + p.J_b / p.n_gear**2,
                   D=p.D_m + p.D_g + p.D_b / p.n_gear**2, r=p.lead / (2 * math.pi * p.n_gear),
                   k_pair=toe_stiffness(p, n_elements), friction=2 * effective_friction(p, n_elements),
                   friction_smoothing=friction_smoothing, k_contact=p.K_r * p.K_b / (p.K_r + p.K_b), k_b=p.K_b,
                   c_contact=p.C_r, contact_smoothing=p.contact_smoothing, stroke=p.stroke)

    def no_load_speed(self, voltage: float) -> float:
        """Toe speed (m/s) at which the back-EMF balances ``voltage`` (the fastest steady throw)."""
        return voltage / self.K_e * self.r


def effective_friction(p: SwitchParameters, n_elements: int = 20) -> float:
    """Slide-chair friction of one blade as seen at its toe (N), by virtual work.

    Each element's friction mu m_e g (eq 24) is saturated wherever the blade moves faster than
    the smoothing width, but it does work only through the element's share of the toe motion,
    phi = w(z)/w(toe), the static deflected shape under a toe load: sum mu m_e g phi_e, about
    0.4 mu m g (for a uniform cantilever, mean of (3 xi^2 - xi^3)/2 = 3/8).
    """
    shape = blade_static(p, [(p.length, 1.0)], n_elements)
    phi = (shape[:-1] + shape[1:]) / 2 / shape[-1]
    masses = np.array([m_e for _, _, m_e in element_sections(p, n_elements)])
    return float(p.mu * p.g * masses @ phi)


class ReducedModel:
    """The reduced model as CasADi functions of x = (nut, omega, current) and u = (voltage,
    disturbance, rest_toe), in the throw's frame: f(x, u) -> xdot, an RK4 step, outputs (toe,
    omega, current) of (x, rest_toe), linearisation."""

    def __init__(self, params: SwitchParameters | None = None, n_elements: int = 20):
        self.switch_params = params if params is not None else SwitchParameters()
        self.c = ReducedParameters.from_switch(self.switch_params, n_elements)
        x, u, rest = ca.SX.sym("x", 3), ca.SX.sym("u", len(INPUTS)), ca.SX.sym("rest_toe")
        self.f = ca.Function("reduced_ode", [x, u], [self._rhs(x, u)], ["x", "u"], ["xdot"])
        self.output = ca.Function("reduced_outputs", [x, rest], [ca.vertcat(self.toe(x, None, rest), x[1], x[2])],
                                  ["x", "rest_toe"], ["y"])
        self.output_forward = ca.Function("reduced_outputs_forward", [x, rest],
                                          [ca.vertcat(self.toe(x, 1.0, rest), x[1], x[2])], ["x", "rest_toe"], ["y"])

    def frame(self, direction) -> tuple[float, float]:
        """(sign, rest_toe) of a direction in this model (throw_frame)."""
        return throw_frame(direction, self.c.stroke)

    def start_state(self, direction="normal", nut_travel: float | None = None) -> np.ndarray:
        """The state at rest at the start of a throw, in the throw's frame.

        nut_travel: the plant's nut position (m, the full model's ``act0.x_nut``); None for the end
        position the throw leaves, held with the closing toe just on its rail: 0 at the reverse end
        (blades unbent), stroke (1 + k_pair/K_b) at the normal end (the linkage compressed by the
        bent blades' force).
        """
        sign, rest = self.frame(direction)
        nut_travel = self.resting_nut(direction) if nut_travel is None else nut_travel
        return np.array([rest + sign * nut_travel, 0.0, 0.0])

    def resting_nut(self, direction="normal") -> float:
        """The plant's nut position (m) at the end position a throw in ``direction`` leaves, held with
        the toe just on its rail (see start_state)."""
        sign, _ = self.frame(direction)
        return 0.0 if sign > 0 else self.c.stroke * (1 + self.c.k_pair / self.c.k_b)

    def toe(self, x, friction_sign=None, rest_toe=0.0):
        """Toe travel (m): the nut less the linkage's quasi-static compression (eq 8, ~0.4-1 mm).

        friction_sign: None for the friction's smoothed sign at the current speed (the physics);
        1.0 for a toe moving forward (a throw). An optimiser must use 1.0: with the smoothed sign the
        toe seems to gain 0.4 mm when the motor reverses (the linkage unloads), a spurious local optimum.
        rest_toe: y_0, where the blades are unbent (0 normal, stroke reverse).
        """
        c = self.c
        sign = smooth_sign(c.r * x[1], c.friction_smoothing) if friction_sign is None else friction_sign
        return (c.k_b * x[0] + c.k_pair * rest_toe - c.friction * sign) / (c.k_b + c.k_pair)

    def _rhs(self, x, u):
        c = self.c
        omega, current = x[1], x[2]
        voltage, disturbance, rest = u[0], u[1], u[2]
        v, toe = c.r * omega, self.toe(x, None, rest)
        ahead = contact_force(toe - c.stroke, v, c.k_contact, c.c_contact, c.contact_smoothing)
        behind = contact_force(-toe, -v, c.k_contact, c.c_contact, c.contact_smoothing)
        load = (c.k_pair * (toe - rest) + c.friction * smooth_sign(v, c.friction_smoothing)
                + ahead - behind + disturbance)
        di = (voltage - c.R * current - c.K_e * omega) / c.L
        domega = (c.K_t * current - c.D * omega - c.r * load) / c.J
        return ca.vertcat(v, domega, di)

    def rk4(self, dt: float, substeps: int = 2) -> ca.Function:
        """x_next = F(x, u): explicit RK4 over dt with inputs held (the shape an NLP can embed).

        The fastest pole is the electrical one, -R/L = -241 1/s; RK4 is stable for h*|lambda| < 2.78,
        so h = dt/substeps must stay below ~11 ms; the default 5 ms at 100 Hz keeps h*|lambda| = 1.2.
        """
        x, u = ca.SX.sym("x", 3), ca.SX.sym("u", len(INPUTS))
        h, xk = dt / substeps, x
        for _ in range(substeps):
            k1 = self.f(xk, u)
            k2 = self.f(xk + h / 2 * k1, u)
            k3 = self.f(xk + h / 2 * k2, u)
            k4 = self.f(xk + h * k3, u)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("reduced_rk4", [x, u], [xk], ["x", "u"], ["x_next"])

    def simulate(self, voltage, t: np.ndarray, disturbance: float = 0.0, direction="normal",
                 x0=None) -> np.ndarray:
        """States on the grid t (from x0, default rest at the start of the throw) for voltage(t) held
        over each interval (CVODES)."""
        x, u, h = ca.SX.sym("x", 3), ca.SX.sym("u", len(INPUTS)), ca.SX.sym("h")
        step = ca.integrator("reduced_sim", "cvodes", {"x": x, "p": ca.vertcat(u, h), "ode": h * self.f(x, u)},
                             0.0, 1.0, {"reltol": 1e-8, "abstol": 1e-10})
        _, rest = self.frame(direction)
        X = np.zeros((len(t), 3))
        X[0] = self.start_state(direction) if x0 is None else x0
        for k in range(len(t) - 1):
            X[k + 1] = np.asarray(step(x0=X[k], p=[voltage(t[k]), disturbance, rest, t[k + 1] - t[k]])["xf"]).ravel()
        return X

    def linearise(self, x, u):
        """control.StateSpace from voltage to (toe, omega, current) about (x, u)."""
        import control
        xs, us = ca.SX.sym("x", 3), ca.SX.sym("u", len(INPUTS))
        rhs, y = self.f(xs, us), self.output(xs, us[2])
        jac = ca.Function("reduced_jacobians", [xs, us],
                          [ca.jacobian(rhs, xs), ca.jacobian(rhs, us[0]), ca.jacobian(y, xs)])
        A, B, C = (np.asarray(m) for m in jac(x, u))
        return control.ss(A, B, C, np.zeros((3, 1)), inputs=["voltage"], outputs=["toe", "omega", "current"])


def validate(full_model, reduced: ReducedModel, voltage: float = 120.0, t_step: float = 1.0,
             t_end: float = 4.5, dt: float = 1e-3, direction="normal") -> dict:
    """Compare the reduced model with the full one on the paper's throw (120 V step at 1 s), in
    ``direction`` from the end position it leaves.

    The full run is unsupervised up to the closure so that both see the same input. Returns the
    closure times (s), their difference, the largest error of the closing toe's travel before
    closure (m), of the motor speed (rad/s) and the peak currents (A): the figures the reduced
    model is trusted on.
    """
    from switch_casadi.simulate import simulate
    d = as_direction(direction)
    sign, rest = reduced.frame(d)
    res = simulate(full_model, voltage=voltage, t_step=t_step, t_end=t_end, dt=dt, supervise=False, direction=d.name)
    Xr = reduced.simulate(lambda t: voltage if t >= t_step - 1e-12 else 0.0, res.t, direction=d)
    toe = np.asarray(reduced.output(Xr.T, rest))[0]
    stroke = reduced.c.stroke
    travel = stroke - res[d.gap]
    closed_full, closed_red = _crossing(res.t, travel, stroke), _crossing(res.t, toe, stroke)
    before = res.t <= min(closed_full or t_end, closed_red or t_end)
    return {"closed_at_full_s": closed_full, "closed_at_reduced_s": closed_red,
            "closure_error_s": None if closed_full is None or closed_red is None else closed_red - closed_full,
            "max_toe_error_m": float(np.max(np.abs(travel[before] - toe[before]))),
            "peak_current_full_A": float(np.max(np.abs(res["current"]))),
            "peak_current_reduced_A": float(np.max(np.abs(Xr[:, 2]))),
            "max_speed_error_rad_s": float(np.max(np.abs(sign * res["motor_speed"][before] - Xr[before, 1])))}


def _crossing(t, x, level):
    hits = np.flatnonzero(x >= level)
    return None if len(hits) == 0 else float(t[hits[0]])
