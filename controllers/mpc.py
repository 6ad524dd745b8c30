"""Nonlinear MPC of the throw on the reduced model, with an EKF, as one CasADi Function per step.

Prediction model: reduced.py (drive + quasi-static blades + contact, 3 states), discretised by
explicit RK4 inside the NLP (SUNDIALS integrators cannot be code-generated, physics.md), with an
unmodelled load force d that an extended Kalman filter estimates from the measured gap, motor
speed and current (offset-free MPC: friction and stiffness differ per scenario).

Each sample the NLP (direct multiple shooting over N steps of the control period) is

    min   sum_k  w_pos (toe_k - goal)^2 + w_stop omega_k^2 + w_dV (V_k - V_{k-1})^2 + w_s s_k
    s.t.  x_{k+1} = RK4(x_k, V_k, d),  |V_k| <= V_max,  |i_k| <= i_max,
          |V_k - K_e omega_k| <= R i_max,  |V_k - K_e omega_{k+1}| <= R i_max,
          (r omega_k)^2 <= v_land^2 + 2 a (stroke - toe_k) + s_k,  s_k >= 0,

the landing constraint being the braking envelope (a toe arriving no faster than v_land), soft so
the NLP stays feasible whatever the estimate. The voltage window keeps the current within i_max
between the prediction points too: with the voltage held over a period (eq 1),
L di/dt = V - R i - K_e omega, so while (V - K_e omega)/R <= i_max the current cannot rise
through i_max; the window holds at both ends of the period, hence all through it wherever the
motor speed is monotonic within the period (its mechanical time constant is ~50 periods). Once
the toe is measured on the rail the same NLP runs with w_pos = 0, w_stop > 0: bring the rotor to
rest within the current limit. The NLP is solved by SQP (sqpmethod with qrqp QPs, at most 5
iterations; IPOPT optional), warm-started from the previous solution shifted by one step.

The whole control step (EKF update, NLP solve, EKF predict, warm-start shift) is one CasADi
Function of (measurement, memory) -> (voltage, memory): Python evaluates it, and the same
Function is generated as C (export.py), so both compute the same thing.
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

    States (nut m, omega rad/s, current A, d N); measurements (gap m, omega rad/s, current A), the
    toe modelled as in a throw (friction forward, reduced.ReducedModel.toe). ``update_function``
    (x, P, y) -> (x, P) and ``predict_function`` (x, P, V) -> (x, P) are CasADi Functions (SX);
    ``update`` and ``predict`` apply them to the filter's own x and P.
    """

    def __init__(self, reduced: ReducedModel, dt: float, q=(1e-10, 4.0, 1.0, 400.0**2),
                 r=(1e-8, 1.0, 0.25)):
        step = reduced.rk4(dt)
        xa, P, y, v = ca.SX.sym("x", 4), ca.SX.sym("P", 4, 4), ca.SX.sym("y", 3), ca.SX.sym("V")
        f = ca.vertcat(step(xa[:3], ca.vertcat(v, xa[3])), xa[3])
        F = ca.jacobian(f, xa)
        h = ca.vertcat(reduced.c.stroke - reduced.toe(xa[:3], 1.0), xa[1], xa[2])
        H = ca.jacobian(h, xa)
        S = H @ P @ H.T + np.diag(r)
        K = ca.solve(S, H @ P).T
        self.update_function = ca.Function("ekf_update", [xa, P, y], [xa + K @ (y - h), (ca.DM.eye(4) - K @ H) @ P],
                                           ["x", "P", "y"], ["x_next", "P_next"])
        self.predict_function = ca.Function("ekf_predict", [xa, P, v], [f, F @ P @ F.T + np.diag(q)],
                                            ["x", "P", "V"], ["x_next", "P_next"])
        self.x, self.P = self.initial_state()

    @staticmethod
    def initial_state() -> tuple[np.ndarray, np.ndarray]:
        """At rest, with a wide prior on the speed, current and load."""
        return np.zeros(4), np.diag([1e-8, 1.0, 1.0, 1e4])

    def update(self, y) -> np.ndarray:
        x, P = self.update_function(self.x, self.P, y)
        self.x, self.P = np.asarray(x).ravel(), np.asarray(P)
        return self.x

    def predict(self, voltage: float) -> None:
        x, P = self.predict_function(self.x, self.P, voltage)
        self.x, self.P = np.asarray(x).ravel(), np.asarray(P)


class _Memory:
    """The controller's memory as one vector (what the C code keeps between steps): EKF state and
    covariance, the last voltage, the NLP's warm start (primal and dual)."""

    def __init__(self, n_w: int, n_g: int):
        sizes = {"x": 4, "P": 16, "v_prev": 1, "w": n_w, "lam_x": n_w, "lam_g": n_g}
        self.slices, start = {}, 0
        for name, n in sizes.items():
            self.slices[name] = slice(start, start + n)
            start += n
        self.size = start

    def pack(self, **parts) -> np.ndarray:
        out = np.zeros(self.size)
        for name, value in parts.items():
            out[self.slices[name]] = np.ravel(np.asarray(value, dtype=float), order="F")
        return out

    def split(self, m):
        """The parts of a symbolic memory vector (P as a 4 x 4 matrix)."""
        parts = {name: m[s] for name, s in self.slices.items()}
        parts["P"] = ca.reshape(parts["P"], 4, 4)
        return parts


class NonlinearMPC:
    """Warm-started NMPC (SQP or IPOPT, RK4 multiple shooting) with an EKF; ``solve_times`` per step (s).

    After reset(), ``step_function`` is the control step as a CasADi Function (y, memory) ->
    (voltage, memory, infeasibility) with y = (gap, speed, current) and ``memory`` its state;
    ``infeasibility`` is the largest violation of the plan's constraints (the NLP's verdict, which
    code generation cannot carry as a status string).
    """

    name = "MPC"

    def __init__(self, settings: MPCSettings | None = None):
        self.settings = settings or MPCSettings()
        self.solve_times: list[float] = []       # wall clock per step, s
        self.solve_cpu_times: list[float] = []   # CPU time of this thread per step, s (immune to preemption)
        self.infeasibility: list[float] = []     # largest constraint violation of each step's plan

    # ------------------------------------------------------------------ build
    def reset(self, context) -> None:
        s = self.settings
        self.reduced = ReducedModel(context.model.params, context.model.n_elements)
        self.dt, self.v_max = context.dt, context.v_max
        self.i_max = min(s.i_max, context.current_limit_A)
        self.solver, n_w, n_g = self._build_nlp()
        self.ekf = ExtendedKalmanFilter(self.reduced, self.dt)
        self.memory_layout = _Memory(n_w, n_g)
        self.step_function = self._build_step()
        # the warm start before switch-on: the plan from rest, with the EKF's prior
        x0, P0 = self.ekf.initial_state()
        sol = self.solver(x0=np.zeros(n_w), p=np.r_[x0, 0.0, 1.0, 0.0], **self._bounds)
        w = _shift(np.asarray(sol["x"]).ravel(), s.horizon)
        self.memory0 = self.memory_layout.pack(x=x0, P=P0, v_prev=0.0, w=w, lam_x=sol["lam_x"], lam_g=sol["lam_g"])
        self.memory = self.memory0.copy()
        self.solve_times, self.solve_cpu_times, self.infeasibility = [], [], []

    def _build_nlp(self):
        s, c, N = self.settings, self.reduced.c, self.settings.horizon
        step = self.reduced.rk4(self.dt, s.substeps)
        U, X, S = ca.SX.sym("U", N), ca.SX.sym("X", 3, N), ca.SX.sym("S", N)
        P = ca.SX.sym("P", 7)   # x0 (3), d, V_prev, w_pos, w_stop
        x0, d, v_prev, w_pos, w_stop = P[:3], P[3], P[4], P[5], P[6]
        goal = c.stroke + s.overtravel
        J, g, xk, vk = 0, [], x0, v_prev
        for k in range(N):
            g.append(step(xk, ca.vertcat(U[k], d)) - X[:, k])
            if k == 0:   # the period that is applied: the voltage window at both ends
                g.append((U[k] - c.K_e * ca.vertcat(xk[1], X[1, k])) / (c.R * self.i_max))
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
        lbg = np.r_[0.0, 0.0, 0.0, -1.0, -1.0, -inf, np.tile([0.0, 0.0, 0.0, -inf], N - 1)]
        ubg = np.r_[0.0, 0.0, 0.0, 1.0, 1.0, 0.0, np.tile([0.0, 0.0, 0.0, 0.0], N - 1)]
        self._bounds = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        self._constraints = ca.Function("mpc_constraints", [w, P], [nlp["g"]])
        return solver, w.numel(), nlp["g"].numel()

    def _build_step(self) -> ca.Function:
        """EKF update, NLP solve, EKF predict and warm-start shift as one Function."""
        N, layout = self.settings.horizon, self.memory_layout
        y, mem = ca.MX.sym("y", 3), ca.MX.sym("memory", layout.size)
        m = layout.split(mem)
        xa, P = self.ekf.update_function(m["x"], m["P"], y)
        closed = y[0] <= 0
        p = ca.vertcat(xa, m["v_prev"], ca.if_else(closed, 0.0, 1.0), ca.if_else(closed, 1.0, 0.0))
        sol = self.solver(x0=m["w"], p=p, lam_x0=m["lam_x"], lam_g0=m["lam_g"], **self._bounds)
        volts = ca.fmin(ca.fmax(sol["x"][0], -self.v_max), self.v_max)
        xa, P = self.ekf.predict_function(xa, P, volts)
        g = self._constraints(sol["x"], p)
        violation = ca.mmax(ca.vertcat(ca.fmax(g - self._bounds["ubg"], 0), ca.fmax(self._bounds["lbg"] - g, 0)))
        w = sol["x"]
        shifted = ca.vertcat(w[1:N], w[N - 1], w[N + 3:4 * N], w[4 * N - 3:4 * N], w[4 * N + 1:], w[-1])
        new = ca.vertcat(xa, ca.vec(P), volts, shifted, sol["lam_x"], sol["lam_g"])
        return ca.Function("mpc_step", [y, mem], [volts, new, violation], ["y", "memory"],
                           ["voltage", "memory_next", "infeasibility"])

    # ------------------------------------------------------------------ run
    def step(self, m) -> float:
        t0, c0 = time.perf_counter(), time.thread_time()
        volts, memory, violation = self.step_function([m.gap, m.speed, m.current], self.memory)
        self.solve_times.append(time.perf_counter() - t0)
        self.solve_cpu_times.append(time.thread_time() - c0)
        self.memory = np.asarray(memory).ravel()
        self.infeasibility.append(float(violation))
        return float(volts)

    @property
    def ekf_state(self) -> np.ndarray:
        """The EKF's estimate (nut m, omega rad/s, current A, load force N) after the last step."""
        return self.memory[self.memory_layout.slices["x"]]


def _shift(w: np.ndarray, N: int) -> np.ndarray:
    """The previous solution one step on (last step repeated): the warm start."""
    U, X, S = w[:N], w[N:4 * N].reshape(N, 3), w[4 * N:]
    return np.r_[U[1:], U[-1], X[1:].ravel(), X[-1], S[1:], S[-1]]
