"""Cascade position / speed / current control of the throw, tuned on the reduced model.

The drive is a speed source (reduced.py): with its force multiplication, the blades barely load
it, and what lands on the stock rail is the rotor's kinetic energy. So the outer loop is a
braking envelope, the square-root position controller of positioning drives: the toe speed
reference is

    v_ref(gap) = min(v_cruise, sqrt(v_land^2 + 2 a gap))      (gap > 0),   0 once closed,

which reaches the rail at v_land after a constant deceleration a from cruise. A PI speed loop
with back-EMF feedforward (V = K_e omega_ref + kp e + ki int e) follows it; the current limit is
a voltage window around the measured back-EMF, K_e omega +- R i_max (eq 1 in steady state), and
the integrator stops while the output sits on a limit (conditional integration: anti-windup).

Tuning (python-control, reduced model linearised mid-throw): the PI zero cancels the mechanical
pole, kp sets the crossover; margins are those of the sampled loop (ZOH plant at the control rate),
checked again on the full model's linearisation (switch_casadi.analysis, full_model_margins).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from switch_casadi.errors import ParameterError

from .base import StepFunctionController, clip_to_window
from .reduced import ReducedModel


@dataclass(frozen=True)
class SpeedLoopDesign:
    """PI gains (V per rad/s, V per rad) and the sampled loop's margins (python-control margin)."""

    kp: float
    ki: float
    dt: float
    gain_margin_dB: float
    phase_margin_deg: float
    crossover_rad_s: float


def speed_plant(reduced: ReducedModel, speed: float = 300.0):
    """Voltage -> motor speed of the reduced model linearised at a steady ``speed`` (rad/s), mid-stroke.

    The nut position is left out: it feeds back only through the bending stiffness, r^2 k_pair/J
    = 6e-3 1/s^2, a pole pair far below the loop's crossover.
    """
    import control
    c = reduced.c
    x = np.array([0.05, speed, 0.0])
    x[2] = float(np.asarray(reduced.f(x, [0.0, 0.0, 0.0]))[1, 0]) * -c.J / c.K_t  # the current that holds the load
    sys = reduced.linearise(x, [c.R * x[2] + c.K_e * speed, 0.0, 0.0])
    return control.ss(sys.A[1:, 1:], sys.B[1:], [[1.0, 0.0]], [[0.0]], inputs=["voltage"], outputs=["omega"])


def sampled_pi(kp: float, ki: float, dt: float):
    """Discrete PI, backward-Euler integrator: kp + ki dt z/(z - 1)."""
    import control
    return control.tf([kp + ki * dt, -kp], [1.0, -1.0], dt)


def tune_speed_loop(reduced: ReducedModel, dt: float, crossover_rad_s: float = 40.0) -> SpeedLoopDesign:
    """PI speed loop: zero on the mechanical pole, gain for the crossover; margins of the sampled loop."""
    import control
    if not 0 < crossover_rad_s < np.pi / dt:
        raise ParameterError(f"crossover_rad_s = {crossover_rad_s!r} must lie in (0, pi/dt = {np.pi / dt:.0f})")
    plant = speed_plant(reduced)
    mech = np.min(np.abs(np.real(control.poles(plant))))   # the mechanical pole, ~8 1/s (electrical ~230)
    kp = 1.0 / abs(control.evalfr(plant * control.tf([1.0, mech], [1.0, 0.0]), 1j * crossover_rad_s))
    ki = kp * mech
    m = margins(sampled_pi(kp, ki, dt) * control.sample_system(plant, dt, "zoh"), dt)
    return SpeedLoopDesign(kp, ki, dt, m["gain_margin_dB"], m["phase_margin_deg"], m["crossover_rad_s"])


def margins(loop, dt: float, w_min: float = 1.0) -> dict:
    """Gain margin (dB), phase margin (deg) and crossover (rad/s) of a sampled loop, from its frequency
    response between w_min and the Nyquist frequency pi/dt.

    An FRD on the band that matters: below ~0.3 rad/s the full model's slow friction and bending
    dynamics swing the phase where the loop gain is ~100-400 (40+ dB of gain reduction margin, not a
    crossover); polynomial or wide-band margins report those crossings instead of the one near Nyquist.
    """
    import control
    omega = np.logspace(np.log10(w_min), np.log10(np.pi / dt * 0.999), 2000)
    gm, pm, _, _, wc, _ = control.stability_margins(control.frd(loop, omega))
    return {"gain_margin_dB": float(20 * np.log10(gm)) if np.isfinite(gm) else float("inf"),
            "phase_margin_deg": float(pm), "crossover_rad_s": float(wc)}


def full_model_margins(model, design: SpeedLoopDesign, toe_speed: float = 0.028, order: int = 12) -> dict:
    """Margins of the same PI speed loop on the full model (165 states) linearised mid-throw.

    switch_casadi.analysis linearises about a steady throw at ``toe_speed`` (m/s) and reduces the
    result (balanced truncation) to ``order`` states, keeping the shaft mode near 100 Hz that the
    reduced model leaves out: the check that the design model's simplifications do not cost margin.
    """
    import control

    from switch_casadi.analysis import linearise, operating_point_moving, reduce_model
    op = operating_point_moving(model, speed=toe_speed)
    plant = reduce_model(linearise(model, op, inputs=("act0.voltage",), outputs=("motor_speed",)), order=order)
    loop = sampled_pi(design.kp, design.ki, design.dt) * control.sample_system(plant, design.dt, "zoh")
    return {**margins(loop, design.dt), "plant_states": plant.nstates}


def envelope_loop_margins(reduced: ReducedModel, design: SpeedLoopDesign, v_land: float, decel: float) -> dict:
    """Margins of the outer (position) loop at the rail, where the envelope's slope a/v_land is steepest.

    Locally v_ref = v_land + (a/v_land) gap, so the position loop is (a/v_land) r T_speed(z) / integrator.
    """
    import control
    plant = control.sample_system(speed_plant(reduced), design.dt, "zoh")
    pi = sampled_pi(design.kp, design.ki, design.dt)
    speed_closed = control.feedback(pi * plant, 1)
    integrator = control.tf([reduced.c.r * design.dt, 0.0], [1.0, -1.0], design.dt)  # toe from motor speed
    return margins(decel / v_land / reduced.c.r * speed_closed * integrator, design.dt)


class CascadePID(StepFunctionController):
    """Braking-envelope position loop, PI speed loop with feedforward, current-limit window, anti-windup.

    v_land: toe speed aimed at on the rail (m/s); decel: the envelope's deceleration (m/s^2);
    i_max: the current the controller allows itself (A; below the supervisor's 30 A overload trip).
    The step is a CasADi Function (base.py) with the speed integrator as its memory.
    """

    name = "PID"

    def __init__(self, v_land: float = 5e-3, decel: float = 0.06, i_max: float = 20.0,
                 crossover_rad_s: float = 40.0):
        super().__init__()
        for label, value in (("v_land", v_land), ("decel", decel), ("i_max", i_max)):
            if not (isinstance(value, int | float) and value > 0):
                raise ParameterError(f"{label} = {value!r} must be a positive number")
        self.v_land, self.decel, self.i_max, self.crossover = v_land, decel, i_max, crossover_rad_s
        self.design: SpeedLoopDesign | None = None

    def build(self, context):
        self.reduced = ReducedModel(context.model.params, context.model.n_elements)
        self.design = tune_speed_loop(self.reduced, context.dt, self.crossover)
        self.dt, self.v_max = context.dt, context.v_max
        self.i_max_now = min(self.i_max, context.current_limit_A)
        y, integral = ca.SX.sym("y", 3), ca.SX.sym("integral")
        volts, integral_next = self._law(y[0], y[1], integral)
        step = ca.Function("pid_step", [y, integral], [volts, integral_next], ["y", "memory"],
                           ["voltage", "memory_next"])
        sign, nut = ca.SX.sym("direction"), ca.SX.sym("nut")
        start = ca.Function("pid_start", [sign, nut], [ca.densify(ca.SX(1, 1))], ["direction", "nut"], ["memory"])
        return step, start

    def speed_reference(self, gap):
        """Motor speed reference (rad/s) from the braking envelope at the measured gap (0 once closed)."""
        c = self.reduced.c
        cruise = c.no_load_speed(self.v_max)
        envelope = ca.sqrt(self.v_land**2 + 2 * self.decel * ca.fmax(gap, 0))
        return ca.if_else(gap <= 0, 0, ca.fmin(cruise, envelope) / c.r)

    def _law(self, gap, speed, integral):
        """The voltage and the next integrator value: PI with back-EMF feedforward, clipped to the
        voltage window that keeps the steady current within i_max (within the supply range: where the
        window lies outside it, the nearest supply limit, base.clip_to_window); the integrator runs only while the
        output is inside the window or the error drives it back (conditional integration)."""
        c, d = self.reduced.c, self.design
        ref = self.speed_reference(gap)
        error = ref - speed
        command = c.K_e * ref + d.kp * error + integral + d.ki * d.dt * error
        volts, lo, hi = clip_to_window(command, c.K_e * speed - c.R * self.i_max_now,
                                       c.K_e * speed + c.R * self.i_max_now, self.v_max)
        integrate = ca.logic_or(ca.logic_and(lo < command, command < hi),
                                ca.logic_or(ca.logic_and(command >= hi, error < 0),
                                            ca.logic_and(command <= lo, error > 0)))
        return volts, integral + ca.if_else(integrate, d.ki * d.dt * error, 0)
