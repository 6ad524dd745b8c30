"""Derivatives of a throw's closure metrics with respect to parameters, from forward sensitivities.

Every parameter is a symbolic input p of the model, so the forward sensitivity equations of the
DAE follow from CasADi's directional derivatives: for a direction s of (p, h),

    X_s' = f_x X_s + f_z Z_s + f_P s,   0 = g_x X_s + g_z Z_s + g_P s,

integrated by IDAS together with the DAE itself over [t_step, t_step + h] (the Integrator's
time-scaled form, so the end time h is one more parameter). The sensitivity-enabled integrator
is built here rather than by differentiating a CasADi integrator: on casadi 3.8.2, the
derivative of an IDAS integrator built with a per-variable ``abstolv`` stops at once with
"Some initial ewt component = 0.0 illegal" (the augmented system's tolerances), and with a
single abstol this stiff DAE fails IDAS's error test (both tried). Directions are relative
(d/d ln p), so each sensitivity has the size of its variable and takes the same per-variable
tolerance.

The closure time t_c is where the closing toe's gap vanishes, G(x(t_c; p), p) = 0, so by the
implicit function theorem

    dt_c/dp = -(dG/dp) / (dG/dt)      (dG/dt = -toe velocity at closure),

and any output y at closure has the total derivative dy/dp = dy/dp|_t + (dy/dt) dt_c/dp.
This holds for simulate()'s supply step: before t_step the switch rests at x = 0, an exact
equilibrium for every parameter value (zero sensitivity there), and between the step and
closure the inputs are constant (the supervisor acts only after closure).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..errors import ParameterError, SimulationError
from ..integrate import Integrator
from ..parameters import SwitchParameters
from ..simulate import simulate

AT_CLOSURE = ("toe_a_velocity", "current", "actuator_force", "motor_speed")
GAP_TOL = 1e-10   # m: Newton on the closure time stops when the gap is this small


class ClosureSensitivity:
    """Closure time and outputs at closure, with their derivatives by chosen parameters.

    model: a SwitchModel; names: the parameters to differentiate by (any of model.parameters);
    voltage: the supply step at t_step. The sensitivity integrator is built once and evaluated
    at any parameter values.
    """

    def __init__(self, model, names, voltage: float = 120.0, t_step: float = 1.0,
                 integrator: Integrator | None = None):
        names = list(names)
        if not names:
            raise ParameterError("names: give at least one parameter to differentiate by")
        for name in names:
            if name not in model.parameters:
                raise ParameterError(f"unknown parameter {name!r}; allowed: {', '.join(model.parameters)}")
        self.model, self.names, self.voltage, self.t_step = model, names, float(voltage), float(t_step)
        self.integ = integrator or Integrator(model)
        if self.integ.solver != "idas":
            raise ParameterError(f"sensitivities use the IDAS integrator, not {self.integ.solver!r}")
        if self.integ.compiled:
            raise ParameterError("integrator: sensitivities differentiate the symbolic DAE; give an Integrator "
                                 "built without compiled=True")
        self._sens = self._sensitivity_integrator(len(names) + 1)
        self._plain = self._sensitivity_integrator(1)           # only the h direction (Newton on t_c)
        self._derivative_functions()

    # ------------------------------------------------------------------ build
    def _sensitivity_integrator(self, k: int) -> ca.Function:
        """IDAS on the DAE plus k sensitivity directions; the seeds S (np+1, k) are a parameter."""
        dae = self.integ.scaled_dae
        x, z, P = dae["x"], dae["z"], dae["p"]
        nx, nz = x.numel(), z.numel()
        X, Z, S = ca.SX.sym("X", nx, k), ca.SX.sym("Z", nz, k), ca.SX.sym("S", P.numel(), k)
        args = ca.vertcat(x, z, P)
        ode_s = [ca.jtimes(dae["ode"], args, ca.vertcat(X[:, j], Z[:, j], S[:, j])) for j in range(k)]
        alg_s = [ca.jtimes(dae["alg"], args, ca.vertcat(X[:, j], Z[:, j], S[:, j])) for j in range(k)]
        aug = {"t": dae["t"], "x": ca.vertcat(x, ca.vec(X)), "z": ca.vertcat(z, ca.vec(Z)), "u": dae["u"],
               "p": ca.vertcat(P, ca.vec(S)), "ode": ca.vertcat(dae["ode"], *ode_s),
               "alg": ca.vertcat(dae["alg"], *alg_s)}
        x_nom, z_nom = self.model.nominal_magnitudes()
        atol = self.integ.atol * np.r_[np.tile(x_nom, k + 1), np.tile(z_nom, k + 1)]
        opts = {"reltol": self.integ.rtol, "abstolv": list(atol), "max_num_steps": 200000,
                "linear_solver": "csparse", "calc_ic": False, "suppress_algebraic": True}
        return ca.integrator(f"closure_sens_{k}", "idas", aug, 0.0, [1.0], opts)

    def _scales(self, p: np.ndarray) -> np.ndarray:
        """Direction sizes: each parameter's value (relative directions), 1 where it is zero."""
        idx = [self.model.parameters.index(n) for n in self.names]
        return np.where(p[idx] != 0, np.abs(p[idx]), 1.0)

    def _run(self, p: np.ndarray, h: float, seeds: np.ndarray, F: ca.Function):
        """Integrate DAE + sensitivities to t_step + h: outputs y and dy/ds for each seed column."""
        m, k = self.model, seeds.shape[1]
        x0, u = m.rest_state(), m.input_vector(self.voltage)
        z0 = m.consistent_algebraics(x0, u, p)
        nx, nz = len(x0), len(z0)
        X0 = np.zeros(nx * k)                                         # x0 = 0 for every p (see module doc)
        Z0 = (np.asarray(self._da_dp(0.0, x0, u, p)) @ seeds[:-1]).ravel(order="F")
        try:
            out = F(x0=np.r_[x0, X0], z0=np.r_[z0, Z0], u=u, p=np.r_[p, h, seeds.ravel(order="F")])
        except RuntimeError as exc:
            raise SimulationError(self.t_step, "idas", f"sensitivity integration failed: {exc}") from None
        xf, zf = np.asarray(out["xf"]).ravel(), np.asarray(out["zf"]).ravel()
        x, z = xf[:nx], zf[:nz]
        Xs, Zs = xf[nx:].reshape(nx, k, order="F"), zf[nz:].reshape(nz, k, order="F")
        y = np.asarray(m.output_function(h, x, z, u, p)).ravel()
        jx, jz, jp, jt = (np.asarray(v) for v in self._dy(h, x, z, u, p))
        dy = jx @ Xs + jz @ Zs + jp @ seeds[:-1] + jt @ seeds[-1:]
        return y, dy

    def _derivative_functions(self) -> None:
        """d(accelerations)/dp at the start (the algebraic sensitivities' initial values) and the
        output Jacobians by (x, z, p, t) at closure."""
        m = self.model
        t, x, z, u, p = m.t, m.x, m.z, m.u, m.p
        tm, xm, um, pm = (ca.MX.sym(n, s.numel()) for n, s in (("t", t), ("x", x), ("u", u), ("p", p)))
        self._da_dp = ca.Function("da_dp", [tm, xm, um, pm],
                                  [ca.jacobian(m.acceleration_function(tm, xm, um, pm), pm)])
        y = m.output_function(t, x, z, u, p)
        self._dy = ca.Function("dy", [t, x, z, u, p], [ca.jacobian(y, v) for v in (x, z, p, t)])

    # ------------------------------------------------------------------ use
    def closure_time(self, params: SwitchParameters) -> float:
        """The closure time (gap_a = 0) of the throw, refined by Newton from the simulated one."""
        return self.t_step + self._duration(self.model.parameter_vector(params), params)

    def _duration(self, p, params) -> float:
        """Time from the step to closure: Newton on the gap from simulate()'s interpolated closure
        (close enough for Newton: the toe still approaches its rail there)."""
        h = self._simulated_closure(params) - self.t_step
        g = self.model.outputs.index("gap_a")
        seed = np.zeros((len(p) + 1, 1))
        seed[-1] = 1.0
        for _ in range(20):
            y, dy = self._run(p, h, seed, self._plain)
            gap, rate = y[g], dy[g, 0]
            if abs(gap) < GAP_TOL:
                return h
            if rate >= 0:
                raise SimulationError(self.t_step + h, "idas", "the toe does not approach the stock rail "
                                      "(no closure to differentiate)")
            h -= gap / rate
        raise SimulationError(self.t_step + h, "idas", "Newton on the closure time did not converge")

    def _simulated_closure(self, params) -> float:
        res = simulate(self.model, voltage=self.voltage, t_step=self.t_step, t_end=self.t_step + 30.0, dt=1e-2,
                       params=params, integrator=self.integ)
        ev = res.events
        if ev.closed_at is None or (ev.motor_off_at is not None and ev.motor_off_at < ev.closed_at):
            raise SimulationError(res.t[-1], "idas", f"the throw does not close before the motor is cut "
                                  f"({ev.off_reason}); closure has no derivative")
        return ev.closed_at

    def evaluate(self, params: SwitchParameters | None = None) -> dict:
        """Closure time and outputs at closure with their derivatives by each chosen parameter.

        Returns {"closed_at_s": t_c, "d_closed_at_s": {name: dt_c/dname}, "gap_rate_m_s": dG/dt,
        "<output>": value, "d_<output>": {name: d value/dname}} for the outputs in AT_CLOSURE.
        """
        params = self.model.params if params is None else params
        p = self.model.parameter_vector(params)
        h = self._duration(p, params)
        scales = self._scales(p)
        seeds = np.zeros((len(p) + 1, len(self.names) + 1))
        for j, name in enumerate(self.names):
            seeds[self.model.parameters.index(name), j] = scales[j]
        seeds[-1, -1] = 1.0
        y, dy = self._run(p, h, seeds, self._sens)
        dy[:, :-1] /= scales                                         # back from d/d ln p to d/dp
        g = self.model.outputs.index("gap_a")
        dt_c = -dy[g, :-1] / dy[g, -1]                               # implicit function theorem
        out = {"closed_at_s": self.t_step + h, "d_closed_at_s": dict(zip(self.names, dt_c, strict=True)),
               "gap_rate_m_s": float(dy[g, -1])}
        for name in AT_CLOSURE:
            i = self.model.outputs.index(name)
            out[name] = float(y[i])
            out[f"d_{name}"] = dict(zip(self.names, dy[i, :-1] + dy[i, -1] * dt_c, strict=True))
        return out


def finite_difference(sens: ClosureSensitivity, params: SwitchParameters, name: str, step: float) -> float:
    """Central difference of the (Newton-refined) closure time: the check of the sensitivities."""
    base = getattr(params, name)
    times = [sens.closure_time(params.replace(**{name: base + s})) for s in (step, -step)]
    return (times[0] - times[1]) / (2 * step)
