"""Derivatives of a throw's closure metrics with respect to parameters, from forward sensitivities.

Between simulate()'s supply step and closure the inputs are constant and the switch starts at
rest, x = 0, an exact equilibrium for every parameter value (zero sensitivity there). The DAE and
its forward sensitivities (``forward_sensitivity``) are integrated over [t_step, t_step + h], h
the time to closure, at rtol = atol = 1e-9.

The closure time t_c is where the closing toe's gap vanishes, G(x(t_c; p), p) = 0. It is found by
Newton on h with the same tolerances (dG/dh = -toe velocity at the end, exactly), starting from
simulate()'s interpolated closure; by the implicit function theorem

    dt_c/dp = -(dG/dp) / (dG/dt),

and any output y at closure has the total derivative dy/dp = dy/dp|_t + (dy/dt) dt_c/dp, with
dy/dt from x' = f and the accelerations' own time derivative. Each direction is d/d ln p (d/dp
where p = 0), rescaled from a loose pilot run so that its sensitivities have the size of the
states over the throw (``balanced_seeds``): every direction is then controlled relative to its
own size.

``reference_closure`` is the independent check: CVODES on the ODE form (M solved inside the
right-hand side), no sensitivities, at a much tighter tolerance, Newton on the end time.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ParameterError, SimulationError
from ..forward_sensitivity import OutputSensitivities, SensitivityIntegrator, balanced_seeds, sensitivity_size
from ..integrate import Integrator
from ..parameters import SwitchParameters
from ..simulate import simulate

AT_CLOSURE = ("toe_a_velocity", "current", "actuator_force", "motor_speed")
# m: Newton on the closure time ends with the step from a gap this small; it converges
# quadratically (the step's own error is about (toe acceleration / 2 v) (gap / v)^2, 1e-18 s here)
GAP_TOL = 1e-9
PILOT_RTOL, PILOT_POINTS = 1e-6, 64   # the pilot run that sizes the directions: its tolerance, samples
MAX_NEWTON = 20
SEARCH_POINTS, SEARCH_REACH = 400, 1.2   # the reference brackets the closure on this grid, up to 1.2 h


class ClosureSensitivity:
    """Closure time and outputs at closure, with their derivatives by chosen parameters.

    model: a SwitchModel; names: the parameters to differentiate by (any of model.parameters);
    voltage: the supply step at t_step; rtol, atol: of the sensitivity integration (atol relative
    to each variable's nominal size). integrator: used only for simulate()'s first estimate of the
    closure (any solver, compiled or not). The integrators are built once and evaluated at any
    parameter values.
    """

    def __init__(self, model, names, voltage: float = 120.0, t_step: float = 1.0, rtol: float = 1e-9,
                 atol: float = 1e-9, integrator: Integrator | None = None):
        names = list(names)
        if not names:
            raise ParameterError("names: give at least one parameter to differentiate by")
        for name in names:
            if name not in model.parameters:
                raise ParameterError(f"unknown parameter {name!r}; allowed: {', '.join(model.parameters)}")
        self.model, self.names, self.voltage, self.t_step = model, names, float(voltage), float(t_step)
        self.integ = integrator or Integrator(model, rtol=1e-6, atol=1e-6)
        if self.integ.model is not model:
            raise ParameterError("integrator was built for another model")
        k = len(names)
        self._sens = SensitivityIntegrator(model, k, rtol, atol)
        self._pilot = SensitivityIntegrator(model, k, max(rtol, PILOT_RTOL), max(atol, PILOT_RTOL))
        self._plain = SensitivityIntegrator(model, 0, rtol, atol)
        self._outputs = OutputSensitivities(model, ["gap_a", *AT_CLOSURE], k)
        self._gap = OutputSensitivities(model, ["gap_a"], 0)

    # ------------------------------------------------------------------ closure time
    def closure_time(self, params: SwitchParameters | None = None) -> float:
        """The closure time (gap_a = 0) of the throw, to the sensitivity integrator's precision."""
        params = self.model.params if params is None else params
        return self.t_step + self._duration(self.model.parameter_vector(params), params)

    def _duration(self, p: np.ndarray, params: SwitchParameters) -> float:
        """Time from the step to closure: Newton on h from simulate()'s interpolated closure
        (close enough for Newton: the toe still approaches its rail there)."""
        h = self._simulated_closure(params) - self.t_step
        x0, u = self.model.rest_state(), self.model.input_vector(self.voltage)
        for _ in range(MAX_NEWTON):
            traj = self._plain.run(x0, np.zeros((len(x0), 0)), p, np.zeros((len(p), 0)), 0.0, [h], u)
            gap = self._gap(np.array([h]), traj, u, p, np.zeros((len(p), 0)))[0][0, 0]
            rate = self._gap.rates(h, traj.X[-1], u, p)[0]
            if rate >= 0:
                raise SimulationError(self.t_step + h, "idas", "the toe does not approach the stock rail "
                                      "(no closure to differentiate)")
            h -= gap / rate
            if abs(gap) < GAP_TOL:
                return h
        raise SimulationError(self.t_step + h, "idas", "Newton on the closure time did not converge")

    def _simulated_closure(self, params) -> float:
        res = simulate(self.model, voltage=self.voltage, t_step=self.t_step, t_end=self.t_step + 30.0, dt=1e-2,
                       params=params, integrator=self.integ)
        ev = res.events
        if ev.closed_at is None or (ev.motor_off_at is not None and ev.motor_off_at < ev.closed_at):
            raise SimulationError(res.t[-1], "idas", f"the throw does not close before the motor is cut "
                                  f"({ev.off_reason}); closure has no derivative")
        return ev.closed_at

    # ------------------------------------------------------------------ derivatives
    def _seeds(self, p: np.ndarray) -> np.ndarray:
        """Relative directions d/d ln p (d/dp where p = 0), one column per name."""
        seeds = np.zeros((len(p), len(self.names)))
        for j, name in enumerate(self.names):
            i = self.model.parameters.index(name)
            seeds[i, j] = p[i] if p[i] != 0 else 1.0
        return seeds

    def evaluate(self, params: SwitchParameters | None = None) -> dict:
        """Closure time and outputs at closure with their derivatives by each chosen parameter.

        Returns {"closed_at_s": t_c, "d_closed_at_s": {name: dt_c/dname}, "gap_rate_m_s": dG/dt,
        "<output>": value, "d_<output>": {name: d value/dname}} for the outputs in AT_CLOSURE.
        """
        params = self.model.params if params is None else params
        p = self.model.parameter_vector(params)
        h = self._duration(p, params)
        x0, u = self.model.rest_state(), self.model.input_vector(self.voltage)
        relative = self._seeds(p)
        X0 = np.zeros((len(x0), len(self.names)))
        pilot = self._pilot.run(x0, X0, p, relative, 0.0, h * np.arange(1, PILOT_POINTS + 1) / PILOT_POINTS, u)
        seeds, factors = balanced_seeds(relative, sensitivity_size(self.model, pilot.XS))
        traj = self._sens.run(x0, X0, p, seeds, 0.0, [h], u)
        y, dy = self._outputs(np.array([h]), traj, u, p, seeds)
        y, dy = y[0], dy[0] * factors / np.diag(relative[[self.model.parameters.index(n) for n in self.names]])
        rates = self._outputs.rates(h, traj.X[-1], u, p)
        dt_c = -dy[0] / rates[0]                                       # implicit function theorem
        out = {"closed_at_s": self.t_step + h - y[0] / rates[0],
               "d_closed_at_s": dict(zip(self.names, dt_c, strict=True)), "gap_rate_m_s": float(rates[0])}
        for i, name in enumerate(AT_CLOSURE, start=1):
            out[name] = float(y[i])
            out[f"d_{name}"] = dict(zip(self.names, dy[i] + rates[i] * dt_c, strict=True))
        return out


# ---------------------------------------------------------------------- the independent reference
class ReferenceClosure:
    """Closure time and outputs at closure from CVODES on an ODE form, without sensitivities.

    The DAE's algebraic rows are linear in the accelerations, 0 = M(p) a + r(t, x, u, p), so
    a = -M^-1 r with M = d(alg)/dz inverted numerically for each parameter vector: an ODE of the
    same equations with no algebraic variables, integrated by a different solver (CVODES, BDF,
    its own error control) with no sensitivity equations. The closure time is found by Newton on
    the end time h of one call (dG/dh is minus the toe velocity there). For checking
    ``ClosureSensitivity`` by finite differences at a tolerance far below its own.
    """

    def __init__(self, model, voltage: float = 120.0, t_step: float = 1.0, rtol: float = 1e-12,
                 atol: float = 1e-15):
        self.model, self.voltage, self.t_step = model, float(voltage), float(t_step)
        self.rtol, self.atol = rtol, atol
        m = model
        _, alg = m.dae_function(m.t, m.x, m.z, m.u, m.p)
        self._mass = ca.Function("mass", [m.p], [ca.jacobian(alg, m.z)])
        self._rest = ca.Function("alg_at_zero_acceleration", [m.t, m.x, m.u, m.p],
                                 [ca.substitute(alg, m.z, ca.SX.zeros(m.z.shape))])
        self._integrators: dict[bytes, tuple[ca.Function, ca.Function]] = {}
        self._toe, self._speed = m.output_states["toe_a"], m.output_states["toe_a_velocity"]
        self._stroke = m.parameters.index("stroke")
        self.runs = 0

    def _integrators_for(self, p: np.ndarray) -> tuple[ca.Function, ca.Function]:
        """CVODES on x' = h f(h tau, x, -M(p)^-1 r, u, p), built once per mass matrix: over a grid of
        SEARCH_POINTS (to bracket the closure) and to the end time alone (Newton)."""
        M_inv = np.linalg.inv(np.array(self._mass(p)))
        key = M_inv.tobytes()
        if key not in self._integrators:
            m = self.model
            tau, h = ca.SX.sym("tau"), ca.SX.sym("h")
            a = -ca.mtimes(ca.DM(M_inv), self._rest(h * tau, m.x, m.u, m.p))
            ode = h * m.dae_function(h * tau, m.x, a, m.u, m.p)[0]
            dae = {"t": tau, "x": m.x, "u": m.u, "p": ca.vertcat(m.p, h), "ode": ode}
            opts = {"reltol": self.rtol, "abstol": self.atol, "max_num_steps": 10**7}
            grid = list(np.arange(1, SEARCH_POINTS + 1) / SEARCH_POINTS)
            self._integrators[key] = (ca.integrator("reference_search", "cvodes", dae, 0.0, grid, opts),
                                      ca.integrator("reference_closure", "cvodes", dae, 0.0, [1.0], opts))
        return self._integrators[key]

    def _call(self, F, p, h, u) -> np.ndarray:
        try:
            out = np.asarray(F(x0=self.model.rest_state(), p=np.r_[p, h], u=u)["xf"])
        except RuntimeError as exc:
            raise SimulationError(self.t_step + h, "cvodes", str(exc).splitlines()[-1]) from None
        self.runs += 1
        return out

    def _bracket(self, search, p, h, u) -> float:
        """The first crossing of the gap within SEARCH_REACH * h, by cubic Hermite interpolation of
        the toe between the samples around it (position and velocity at both ends)."""
        reach = SEARCH_REACH * h
        X = self._call(search, p, reach, u)
        t = reach * np.arange(1, SEARCH_POINTS + 1) / SEARCH_POINTS
        gap, speed = p[self._stroke] - X[self._toe], X[self._speed]
        after = np.flatnonzero(gap <= 0)
        if len(after) == 0 or after[0] == 0:
            raise SimulationError(self.t_step + reach, "cvodes", "the toe does not reach the stock rail")
        k = after[0]
        dt = t[k] - t[k - 1]
        s = np.linspace(0.0, 1.0, 2001)
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        g = h00 * gap[k - 1] - h10 * dt * speed[k - 1] + h01 * gap[k] - h11 * dt * speed[k]
        j = np.flatnonzero(g <= 0)[0]
        return float(t[k - 1] + dt * s[j])

    def evaluate(self, p: np.ndarray, h: float) -> dict:
        """{"closed_at_s", "<output>": value at closure} for parameter vector p; h: a guess of the
        time from the step to closure (the closure is searched for up to SEARCH_REACH times it)."""
        m = self.model
        search, single = self._integrators_for(p)
        u = m.input_vector(self.voltage)
        h = self._bracket(search, p, h, u)
        for _ in range(MAX_NEWTON):
            xf = self._call(single, p, h, u).ravel()
            gap, speed = p[self._stroke] - xf[self._toe], xf[self._speed]
            if speed <= 0:
                raise SimulationError(self.t_step + h, "cvodes", "the toe does not approach the stock rail")
            h += gap / speed
            if abs(gap) < GAP_TOL:
                break
        else:
            raise SimulationError(self.t_step + h, "cvodes", "Newton on the closure time did not converge")
        z = -np.linalg.solve(np.array(self._mass(p)), np.array(self._rest(h, xf, u, p)).ravel())
        y = np.asarray(m.output_function(h, xf, z, u, p)).ravel()
        return {"closed_at_s": self.t_step + h, **{n: float(y[m.outputs.index(n)]) for n in AT_CLOSURE}}


def reference_derivatives(reference: ReferenceClosure, p: np.ndarray, name: str, h: float,
                          step: float = 1e-2) -> dict:
    """Finite differences of the reference closure metrics by parameter ``name``: central differences
    at relative steps ``step`` and step/2 (absolute where p = 0), Richardson-extrapolated.

    Returns {metric: (derivative, error estimate)} for "closed_at_s" and the outputs of AT_CLOSURE;
    the estimate is the difference between the extrapolation and the finer central difference.
    """
    i = reference.model.parameters.index(name)
    base = abs(p[i]) if p[i] != 0 else 1.0
    central = []
    for delta in (step * base, step * base / 2):
        sides = []
        for sign in (1.0, -1.0):
            q = p.copy()
            q[i] += sign * delta
            sides.append(reference.evaluate(q, h))
        central.append({key: (sides[0][key] - sides[1][key]) / (2 * delta) for key in sides[0]})
    out = {}
    for key in central[0]:
        coarse, fine = central[0][key], central[1][key]
        extrapolated = (4 * fine - coarse) / 3
        out[key] = (extrapolated, abs(extrapolated - fine))
    return out
