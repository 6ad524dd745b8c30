"""Nonlinear MPC of the throw on the reduced model, with an EKF.

Prediction model: reduced.py (drive + quasi-static blades + contact, 3 states), discretised by
explicit RK4 inside the NLP (SUNDIALS integrators cannot be code-generated, physics.md), with an
unmodelled load force d that an extended Kalman filter estimates from the measured toe position,
current and motor speed (offset-free MPC: friction and stiffness differ per scenario).

Each sample the NLP (direct multiple shooting over N steps of the control period) is

    min   sum_k  w_pos (toe_k - goal)^2 + w_stop omega_k^2 + w_dV (V_k - V_{k-1})^2 + w_s s_k
    s.t.  x_{k+1} = RK4(x_k, V_k, d),  |V_k| <= V_max,  |i_k| <= i_max,
          (r omega_k)^2 <= v_land^2 + 2 a (stroke - toe_k) + s_k,  s_k >= 0,

the landing constraint being the braking envelope (a toe arriving no faster than v_land), soft so
the NLP stays feasible whatever the estimate. Once the toe is measured on the rail the same NLP
runs with w_pos = 0, w_stop > 0: bring the rotor to rest within the current limit. The NLP is
solved by SQP (sqpmethod with qrqp QPs, at most 5 iterations; IPOPT optional), warm-started
from the previous solution shifted by one step.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from switch_casadi.errors import ParameterError

from .reduced import ReducedModel


@dataclass(frozen=True)
class MPCSettings:
    """Horizon (steps), RK4 substeps, landing speed (m/s), envelope deceleration (m/s^2), current limit
    (A), goal beyond the rail (m) and the weights of the NLP."""

    horizon: int = 15
    substeps: int = 2
    v_land: float = 5e-3
    decel: float = 0.06
    i_max: float = 20.0
    overtravel: float = 1e-3
    w_pos: float = 1.0
    w_stop: float = 1.0
    w_dv: float = 1e-3
    w_slack: float = 1e2
    max_iter: int = 30
    sqp_max_iter: int = 5
    solver: str = "sqpmethod"

    def __post_init__(self):
        if not (isinstance(self.horizon, int) and 2 <= self.horizon <= 200):
            raise ParameterError(f"horizon = {self.horizon!r} must be a whole number in 2..200")
        for name in ("v_land", "decel", "i_max"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be > 0")
        if self.solver not in ("ipopt", "sqpmethod"):
            raise ParameterError(f"solver = {self.solver!r}; allowed: ipopt, sqpmethod")


class ExtendedKalmanFilter:
    """EKF on the reduced model augmented with a random-walk load force d (N).

    States (nut m, omega rad/s, current A, d N); measurements (toe m, omega rad/s, current A), the toe
    modelled as in a throw (friction forward, reduced.ReducedModel.toe).
    """

    def __init__(self, reduced: ReducedModel, dt: float, q=(1e-10, 4.0, 1.0, 400.0**2),
                 r=(1e-8, 1.0, 0.25)):
        step = reduced.rk4(dt)
        xa, v = ca.SX.sym("xa", 4), ca.SX.sym("v")
        f = ca.vertcat(step(xa[:3], ca.vertcat(v, xa[3])), xa[3])
        h = reduced.output_forward(xa[:3])
        self._f = ca.Function("ekf_f", [xa, v], [f, ca.jacobian(f, xa)])
        self._h = ca.Function("ekf_h", [xa], [h, ca.jacobian(h, xa)])
        self.Q, self.R = np.diag(q), np.diag(r)
        self.x, self.P = np.zeros(4), np.diag([1e-8, 1.0, 1.0, 1e4])

    def update(self, y) -> np.ndarray:
        h, H = (np.asarray(a) for a in self._h(self.x))
        S = H @ self.P @ H.T + self.R
        K = np.linalg.solve(S, H @ self.P).T
        self.x = self.x + K @ (np.asarray(y) - h.ravel())
        self.P = (np.eye(4) - K @ H) @ self.P
        return self.x

    def predict(self, voltage: float) -> None:
        f, F = (np.asarray(a) for a in self._f(self.x, voltage))
        self.x, self.P = f.ravel(), F @ self.P @ F.T + self.Q


class NonlinearMPC:
    """Warm-started NMPC (SQP or IPOPT, RK4 multiple shooting) with an EKF; ``solve_times`` per step (s)."""

    name = "MPC"

    def __init__(self, settings: MPCSettings | None = None):
        self.settings = settings or MPCSettings()
        self.solve_times: list[float] = []       # wall clock per step, s
        self.solve_cpu_times: list[float] = []   # CPU time of this thread per step, s (immune to preemption)
        self.statuses: list[str] = []

    # ------------------------------------------------------------------ build
    def reset(self, context) -> None:
        s = self.settings
        self.reduced = ReducedModel(context.model.params, context.model.n_elements)
        self.dt, self.v_max = context.dt, context.v_max
        self.i_max = min(s.i_max, context.current_limit_A)
        self.solver, self.n_w = self._build()
        self.ekf = ExtendedKalmanFilter(self.reduced, self.dt)
        self.w0 = np.zeros(self.n_w)
        self.lam_g0, self.lam_x0 = None, None
        self.v_prev = 0.0
        self._solve(np.r_[np.zeros(4), 0.0, 1.0, 0.0])   # initialise the warm start before switch-on
        self.solve_times, self.solve_cpu_times, self.statuses = [], [], []

    def _build(self):
        s, c, N = self.settings, self.reduced.c, self.settings.horizon
        step = self.reduced.rk4(self.dt, s.substeps)
        U, X, S = ca.SX.sym("U", N), ca.SX.sym("X", 3, N), ca.SX.sym("S", N)
        P = ca.SX.sym("P", 7)   # x0 (3), d, V_prev, w_pos, w_stop
        x0, d, v_prev, w_pos, w_stop = P[:3], P[3], P[4], P[5], P[6]
        goal = c.stroke + s.overtravel
        J, g, xk, vk = 0, [], x0, v_prev
        for k in range(N):
            g.append(step(xk, ca.vertcat(U[k], d)) - X[:, k])
            xk = X[:, k]
            toe, speed = self.reduced.toe(xk, 1.0), c.r * xk[1]
            g.append((speed**2 - 2 * s.decel * (c.stroke - toe)) / s.v_land**2 - 1 - S[k])
            J += (w_pos * s.w_pos * ((toe - goal) / 0.01) ** 2 + w_stop * s.w_stop * (xk[1] / 100) ** 2
                  + s.w_dv * ((U[k] - vk) / 10) ** 2 + s.w_slack * S[k])
            vk = U[k]
        w = ca.vertcat(U, ca.vec(X), S)
        nlp = {"x": w, "p": P, "f": J, "g": ca.vertcat(*g)}
        if s.solver == "ipopt":
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": s.max_iter,
                    "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4, "ipopt.warm_start_init_point": "yes",
                    "ipopt.mu_init": 1e-3, "ipopt.sb": "yes", "ipopt.max_cpu_time": 0.05}
        else:
            quiet = {"print_iter": False, "print_header": False, "error_on_fail": False, "max_iter": 100}
            opts = {"qpsol": "qrqp", "max_iter": s.sqp_max_iter, "print_time": False, "print_header": False,
                    "print_iteration": False, "print_status": False, "qpsol_options": quiet, "error_on_fail": False}
        solver = ca.nlpsol("throw_mpc", s.solver, nlp, opts)
        inf = np.inf
        lbx = np.r_[np.full(N, -self.v_max), np.tile([-inf, -inf, -self.i_max], N), np.zeros(N)]
        ubx = np.r_[np.full(N, self.v_max), np.tile([inf, inf, self.i_max], N), np.full(N, inf)]
        lbg = np.tile([0.0, 0.0, 0.0, -inf], N)
        ubg = np.zeros(4 * N)
        self._bounds = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        return solver, w.numel()

    # ------------------------------------------------------------------ run
    def step(self, m) -> float:
        c = self.reduced.c
        xa = self.ekf.update([m.toe, m.speed, m.current])
        closed = m.toe >= c.stroke
        p = np.r_[xa[:3], xa[3], self.v_prev, 0.0 if closed else 1.0, 1.0 if closed else 0.0]
        volts = self._solve(p)
        self.ekf.predict(volts)
        self.v_prev = volts
        return volts

    def _solve(self, p) -> float:
        """One warm-started NLP solve; the first voltage of the plan, the rest kept as the next guess."""
        N = self.settings.horizon
        args = dict(x0=self.w0, p=p, **self._bounds)
        if self.lam_g0 is not None:
            args.update(lam_g0=self.lam_g0, lam_x0=self.lam_x0)
        t0, c0 = time.perf_counter(), time.thread_time()
        sol = self.solver(**args)
        self.solve_times.append(time.perf_counter() - t0)
        self.solve_cpu_times.append(time.thread_time() - c0)
        self.statuses.append(self.solver.stats()["return_status"])
        w = np.asarray(sol["x"]).ravel()
        volts = float(np.clip(w[0], -self.v_max, self.v_max))
        self.w0 = _shift(w, N)
        self.lam_g0, self.lam_x0 = np.asarray(sol["lam_g"]).ravel(), np.asarray(sol["lam_x"]).ravel()
        return volts


def _shift(w: np.ndarray, N: int) -> np.ndarray:
    """The previous solution one step on (last step repeated): the warm start."""
    U, X, S = w[:N], w[N:4 * N].reshape(N, 3), w[4 * N:]
    return np.r_[U[1:], U[-1], X[1:].ravel(), X[-1], S[1:], S[-1]]
