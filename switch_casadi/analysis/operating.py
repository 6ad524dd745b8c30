"""Operating points of the switch for linear analysis: held, moving mid-throw, closed, or given.

- **held**: the blades at rest, bent to a toe position, the motor stalled by a constant
  voltage. With the chairs' friction at rest the held point is not unique: any force within
  the sticking band (up to mu*m*g per blade on top of the bending force) holds the blades
  still. We take the centre of that band, where friction carries no force (the smoothed
  friction of contact.py is zero at v = 0): the voltage that balances the bending alone.
  The one-way screw lock is at its kink there (see linearise.py).
- **moving**: a point of a real throw. A throw at constant speed is not an equilibrium
  (positions grow), so we linearise about the trajectory point where a throw from rest, at the
  constant voltage that gives the requested speed there, passes the requested toe position.
  Mid-stroke the model's nonlinearities (friction, lock, contact) depend on velocities only,
  which change slowly (the bending load grows), so the linear model holds along the stroke;
  its toe-position output is a near-integrator (the drive is a speed source with a small
  droop under the bending load: a pole near -6e-4 1/s).
  A steady ramp solution (supply V0 + V_rate*t, states affine in time) also exists, but the
  stretcher bars' dampers (b = 1e7 N*s/m on k = 1e4 N/m: a 1000 s time constant) put its
  blade B metres away from blade A: no throw ever reaches it.
- **closed**: toe A against its stock rail with a chosen contact preload, held by a constant
  voltage (the stiff contact K_r of eq 9, corrected, in full contact).

Held and closed points are found by Newton's method on the model's own equations
(model.dae_function: eq 25 and eqs 1-8, all rates zero) with exact CasADi Jacobians, one
output pinned (toe position or contact force) and the supply voltage unknown.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..errors import ParameterError, SwitchCasadiError

MAX_ITERATIONS = 30


@dataclass(frozen=True)
class OperatingPoint:
    """A point (x, z, u, p) of the model to linearise about, at local time t = 0.

    xdot: rate of the states along the operating trajectory (zero for an equilibrium).
    friction: the friction treatment that suits this point (linearise() uses it by default).
    """

    x: np.ndarray
    z: np.ndarray
    u: np.ndarray
    p: np.ndarray
    description: str
    kind: str = "custom"
    xdot: np.ndarray = field(default=None)
    friction: str = "viscous"

    def outputs(self, model) -> dict[str, float]:
        """The model's outputs at this point, {name: value}."""
        y = np.asarray(model.output_function(0.0, self.x, self.z, self.u, self.p)).ravel()
        return dict(zip(model.outputs.names, y.tolist(), strict=True))


def operating_point(model, x, u, params=None, description: str = "custom point") -> OperatingPoint:
    """Any state and input the user gives (consistent accelerations computed from them)."""
    x, u = _vector(x, len(model.states), "x"), _vector(u, len(model.inputs), "u")
    p = model.parameter_vector(params)
    z = model.consistent_algebraics(x, u, p)
    xdot = np.asarray(model.dae_function(0.0, x, z, u, p)[0]).ravel()
    return OperatingPoint(x, z, u, p, description, "custom", xdot, "smoothed")


def operating_point_held(model, toe: float = 0.05, params=None) -> OperatingPoint:
    """Blades at rest with toe A at ``toe`` (m), the motor stalled by a constant voltage."""
    stroke = _params(model, params).stroke
    _check_range("toe", toe, 0.0, stroke, "m (toe A must lie strictly inside the stroke)")
    x, u, p = _held(model, params, "toe_a", toe)
    return OperatingPoint(x, np.zeros(len(model.algebraics)), u, p,
                          f"held at toe = {toe * 1e3:.1f} mm by {u[_voltage(model)]:.3f} V", "held",
                          np.zeros_like(x), "viscous")


def operating_point_closed(model, contact_force: float = 1000.0, params=None) -> OperatingPoint:
    """Toe A pressed against its stock rail with ``contact_force`` (N), held by a constant voltage.

    1 kN is about the pair's bending force at full stroke (8.6 N/mm x 100 mm): a modest preload
    that keeps the contact closed under small disturbances.
    """
    _check_range("contact_force", contact_force, 0.0, 1e6, "N")
    prm = _params(model, params)
    # start in full contact (the contact force has no slope out of contact): toe at the rail
    # plus the penetration of the rail's spring alone
    x0, u0, _ = _held(model, params, "toe_a", prm.stroke + contact_force / prm.K_r + prm.contact_smoothing)
    x, u, p = _held(model, params, "contact_force_a", contact_force, x0, u0)
    return OperatingPoint(x, np.zeros(len(model.algebraics)), u, p,
                          f"closed, {contact_force:.0f} N on the stock rail, {u[_voltage(model)]:.3f} V", "closed",
                          np.zeros_like(x), "viscous")


def operating_point_moving(model, speed: float = 0.035, params=None, toe: float | None = None) -> OperatingPoint:
    """A point of a throw: toe A passing ``toe`` (default mid-stroke) at ``speed`` (m/s).

    The throw is simulated from rest under the constant voltage that gives that speed there
    (found by the secant method); the point is the simulated state at the crossing. xdot is
    the rate of every state there (the toe still decelerates slowly as the bending load grows).
    """
    prm = _params(model, params)
    toe = prm.stroke / 2 if toe is None else toe
    _check_range("toe", toe, 0.0, prm.stroke, "m (toe A must lie strictly inside the stroke)")
    _check_range("speed", speed, 0.0, 0.5, "m/s (the screw lock forbids reverse motion; the no-load speed "
                 "at 120 V is about 0.036 m/s)")
    from ..integrate import Integrator
    p = model.parameter_vector(prm)
    integ = Integrator(model, "idas", rtol=1e-8, atol=1e-8)
    no_load = speed / prm.screw_ratio * prm.K_e            # back-emf at that speed, eq 1
    volts = [no_load, 1.05 * no_load]
    found = [_crossing(model, integ, prm, v, toe, speed) for v in volts]
    for _ in range(MAX_ITERATIONS):
        (v0, (_, s0)), (v1, (x1, s1)) = zip(volts[-2:], found[-2:], strict=True)
        if abs(s1 - speed) < 1e-7 * speed:
            break
        volts.append(v1 + (speed - s1) * (v1 - v0) / (s1 - s0))
        found.append(_crossing(model, integ, prm, volts[-1], toe, speed))
    else:
        raise SwitchCasadiError(f"no constant voltage gives {speed} m/s at toe = {toe} m")
    u = model.input_vector(volts[-1])
    z = model.consistent_algebraics(x1, u, p)
    xdot = np.asarray(model.dae_function(0.0, x1, z, u, p)[0]).ravel()
    return OperatingPoint(x1, z, u, p, f"throw at {volts[-1]:.3f} V passing toe = {toe * 1e3:.1f} mm at "
                          f"{speed * 1e3:.2f} mm/s", "moving", xdot, "sliding")


def _crossing(model, integ, params, voltage, toe, speed):
    """(state, toe speed) where a throw from rest at constant ``voltage`` first reaches ``toe``."""
    from ..simulate import simulate
    res = simulate(model, voltage=voltage, t_step=0.0, t_end=1.5 * toe / speed + 0.5, dt=2e-3,
                   params=params, integrator=integ, supervise=False)
    p = model.parameter_vector(params)
    k = int(np.argmax(res["toe_a"] >= toe)) - 1
    if k < 0:
        raise SwitchCasadiError(f"the throw at {voltage:.3f} V does not reach toe = {toe} m")
    t_cross = np.interp(toe, res["toe_a"][k:k + 2], res.t[k:k + 2])
    u = model.input_vector(voltage)
    X, _ = integ.run(res.X[k], res.Z[k], u, p, res.t[k], t_cross, 1)
    i = model.dof_index("A", model.n_elements)
    return X[-1], X[-1][model.mesh.n_dofs + i]


# ---------------------------------------------------------------------------- solving
def _held(model, params, pin_name, pin_value, x0=None, u0=None):
    """(x, u, p) of a static equilibrium with one output pinned and the voltage free."""
    p = model.parameter_vector(params)
    x0 = model.rest_state() if x0 is None else x0
    u0 = model.input_vector(0.0) if u0 is None else u0
    return (*_solve(model, p, x0, u0, [_voltage(model)], _static_residuals, {pin_name: pin_value},
                    f"{pin_name} = {pin_value}"), p)


def _static_residuals(model, t, x, u, p):
    """Equilibrium: every rate zero (eqs 1-8) and the force balance with a = 0 (eq 25)."""
    ode, alg = model.dae_function(t, x, ca.DM.zeros(len(model.algebraics)), u, p)
    return ca.vertcat(ode, alg)


def _solve(model, p, x0, u0, free: list[int], residuals, pins: dict[str, float], what: str):
    """Gauss-Newton on residuals(x, u) = 0 and the pinned outputs, unknowns x and u[free].

    The systems are consistent (and mostly overdetermined by trivial rows), so least squares
    steps converge quadratically; columns are scaled by the model's nominal magnitudes.
    """
    t = ca.SX.sym("t")
    x, uf = ca.SX.sym("x", len(model.states)), ca.SX.sym("uf", len(free))
    u = ca.SX(ca.DM(u0))
    for k, i in enumerate(free):
        u[i] = uf[k]
    y = model.output_function(t, x, ca.DM.zeros(len(model.algebraics)), u, p)
    pinned = [y[model.outputs.index(name)] - value for name, value in pins.items()]
    res = ca.substitute(ca.vertcat(residuals(model, t, x, u, p), *pinned), t, 0)
    w = ca.vertcat(x, uf)
    F = ca.Function("op_newton", [w], [res, ca.jacobian(res, w)])
    scale = np.r_[model.nominal_magnitudes()[0], [100.0] * len(free)]
    wk = np.r_[x0, u0[free]]
    for _ in range(MAX_ITERATIONS):
        r, J = (np.asarray(v) for v in F(wk))
        r = r.ravel()
        Js = J * scale
        rows = np.linalg.norm(Js, axis=1)
        rows[rows == 0] = 1.0
        step = np.linalg.lstsq(Js / rows[:, None], -r / rows, rcond=None)[0]
        wk = wk + step * scale
        if np.max(np.abs(step)) < 1e-12:
            break
    r = np.asarray(F(wk)[0]).ravel()
    if not np.all(np.isfinite(wk)) or np.max(np.abs(r / rows)) > 1e-8:
        raise SwitchCasadiError(f"no operating point found for {what}: residual {np.max(np.abs(r)):.3g}")
    u = np.array(u0, dtype=float)
    u[free] = wk[len(model.states):]
    return wk[:len(model.states)], u


# ---------------------------------------------------------------------------- checks
def _voltage(model) -> int:
    if len(model.actuators) != 1:
        raise ParameterError(f"operating points need a model with one actuator, this one has "
                             f"{len(model.actuators)}")
    return model.inputs.index("act0.voltage")


def _params(model, params):
    from ..parameters import SwitchParameters
    params = model.params if params is None else params
    if not isinstance(params, SwitchParameters):
        raise ParameterError(f"params must be a SwitchParameters, got {type(params).__name__}")
    return params


def _check_range(name, value, lo, hi, unit):
    if isinstance(value, bool) or not isinstance(value, int | float) or not lo < value < hi:
        raise ParameterError(f"{name} = {value!r} is outside the allowed range ({lo:g}, {hi:g}) {unit}")


def _vector(value, n, name):
    v = np.asarray(value, dtype=float).ravel()
    if v.shape != (n,) or not np.all(np.isfinite(v)):
        raise ParameterError(f"{name} must be {n} finite numbers, got shape {np.shape(value)}")
    return v
