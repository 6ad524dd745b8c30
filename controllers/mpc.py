"""Nonlinear MPC of the throw on the reduced model, with an EKF, as one CasADi Function per step.

Prediction model: reduced.py (drive + quasi-static blades + contact, 3 states), discretised by
explicit RK4 inside the NLP (SUNDIALS integrators cannot be code-generated, docs/model.md#numerical-notes), with an
unmodelled load force d that an extended Kalman filter estimates from the measured gap, motor
speed and current (offset-free MPC: friction and stiffness differ per scenario).

Each sample the NLP (direct multiple shooting over N steps of the control period) is

    min   sum_k  w_pos (toe_k - goal)^2 + w_stop omega_k^2 + w_dV (V_k - V_{k-1})^2 + w_s s_k
    s.t.  x_{k+1} = RK4(x_k, V_k, d),  |V_k| <= V_max,  |i_k| <= i_max,
          |V_0 - K_e omega_0| <= R i_max,  |V_0 - K_e omega_1| <= R i_max,
          (r omega_k)^2 <= v_land^2 + 2 a (stroke - toe_k) + s_k,  s_k >= 0,

the landing constraint being the braking envelope (a toe arriving no faster than v_land), soft so
the NLP stays feasible whatever the estimate. The voltage window on the period that is applied
keeps the current within i_max between the prediction points too: with the voltage held over a
period (eq 1),
L di/dt = V - R i - K_e omega, so while (V - K_e omega)/R <= i_max the current cannot rise
through i_max; the window holds at both ends of the period, hence all through it wherever the
motor speed is monotonic within the period (its mechanical time constant is ~50 periods). Once
the toe is measured on the rail the same NLP runs with w_pos = 0, w_stop > 0: bring the rotor to
rest within the current limit. The NLP is solved by SQP (sqpmethod with qrqp QPs, at most 3
iterations of at most 15 QP iterations each: a bounded worst case; IPOPT optional), warm-started
from the previous solution and multipliers shifted by one step; the applied voltage is projected
on the window once more, so the current limit does not depend on the solver converging.

The whole control step (EKF update, NLP solve, EKF predict, warm-start shift) is one CasADi
Function of (measurement, memory) -> (voltage, memory): Python evaluates it, and the same
Function is generated as C (export.py), so both compute the same thing.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from switch_casadi.errors import ParameterError

from .base import StepFunctionController, clip_to_window
from .reduced import ReducedModel


@dataclass(frozen=True)
class MPCSettings:
    """Horizon (steps), RK4 substeps, landing speed (m/s), envelope deceleration (m/s^2), current limit
    (A), goal beyond the rail (m), the weights of the NLP and the solver's iteration limits: SQP
    iterations and QP (qrqp active-set) iterations per SQP iteration, which bound a step's work."""

    horizon: int = 10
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
    sqp_max_iter: int = 3
    qp_max_iter: int = 15
    solver: str = "sqpmethod"

    def __post_init__(self):
        if not (isinstance(self.horizon, int) and 2 <= self.horizon <= 200):
            raise ParameterError(f"horizon = {self.horizon!r} must be a whole number in 2..200")
        for name in ("v_land", "decel", "i_max"):
            if not getattr(self, name) > 0:
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be > 0")
        for name in ("max_iter", "sqp_max_iter", "qp_max_iter"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ParameterError(f"{name} = {getattr(self, name)!r} must be a whole number >= 1")
        if self.solver not in ("ipopt", "sqpmethod"):
            raise ParameterError(f"solver = {self.solver!r}; allowed: ipopt, sqpmethod")


class ExtendedKalmanFilter:
    """EKF on the reduced model augmented with a random-walk load force d (N).

    States (nut m, omega rad/s, current A, d N) and measurements (gap m, omega rad/s, current A) in
    the throw's frame, the toe modelled as in a throw (friction forward, reduced.ReducedModel.toe).
    ``update_function`` (x, P, y, rest_toe) -> (x, P) and ``predict_function`` (x, P, V, rest_toe) ->
    (x, P) are CasADi Functions (SX); ``update`` and ``predict`` apply them to the filter's own x and
    P, for the direction given at construction.
    """

    def __init__(self, reduced: ReducedModel, dt: float, q=(1e-10, 4.0, 1.0, 400.0**2),
                 r=(1e-8, 1.0, 0.25), direction="normal"):
        step = reduced.rk4(dt)
        xa, P, y, v, rest = (ca.SX.sym("x", 4), ca.SX.sym("P", 4, 4), ca.SX.sym("y", 3), ca.SX.sym("V"),
                             ca.SX.sym("rest_toe"))
        f = ca.vertcat(step(xa[:3], ca.vertcat(v, xa[3], rest)), xa[3])
        F = ca.jacobian(f, xa)
        h = ca.vertcat(reduced.c.stroke - reduced.toe(xa[:3], 1.0, rest), xa[1], xa[2])
        H = ca.jacobian(h, xa)
        S = H @ P @ H.T + np.diag(r)
        K = ca.solve(S, H @ P).T
        self.update_function = ca.Function("ekf_update", [xa, P, y, rest],
                                           [xa + K @ (y - h), (ca.DM.eye(4) - K @ H) @ P],
                                           ["x", "P", "y", "rest_toe"], ["x_next", "P_next"])
        self.predict_function = ca.Function("ekf_predict", [xa, P, v, rest], [f, F @ P @ F.T + np.diag(q)],
                                            ["x", "P", "V", "rest_toe"], ["x_next", "P_next"])
        start = reduced.start_state(direction)
        _, self.rest_toe = reduced.frame(direction)
        self.x, self.P = np.r_[start, 0.0], self.prior()

    @staticmethod
    def prior() -> np.ndarray:
        """The covariance at the start: the nut known to 0.1 mm, a wide prior on speed, current and load."""
        return np.diag([1e-8, 1.0, 1.0, 1e4])

    def update(self, y) -> np.ndarray:
        x, P = self.update_function(self.x, self.P, y, self.rest_toe)
        self.x, self.P = np.asarray(x).ravel(), np.asarray(P)
        return self.x

    def predict(self, voltage: float) -> None:
        x, P = self.predict_function(self.x, self.P, voltage, self.rest_toe)
        self.x, self.P = np.asarray(x).ravel(), np.asarray(P)


class _Memory:
    """The controller's memory as one vector (what the C code keeps between steps): EKF state and
    covariance, the last voltage, the NLP's warm start (primal and dual), the throw's rest_toe."""

    def __init__(self, n_w: int, n_g: int):
        sizes = {"x": 4, "P": 16, "v_prev": 1, "w": n_w, "lam_x": n_w, "lam_g": n_g, "rest_toe": 1}
        self.slices, start = {}, 0
        for name, n in sizes.items():
            self.slices[name] = slice(start, start + n)
            start += n
        self.size = start

    def split(self, m):
        """The parts of a symbolic memory vector (P as a 4 x 4 matrix)."""
        parts = {name: m[s] for name, s in self.slices.items()}
        parts["P"] = ca.reshape(parts["P"], 4, 4)
        return parts


class NonlinearMPC(StepFunctionController):
    """Warm-started NMPC (SQP or IPOPT, RK4 multiple shooting) with an EKF; ``solve_times`` per step (s).

    After reset(), ``step_function`` is the control step as a CasADi Function (y, memory) ->
    (voltage, memory_next, status, infeasibility, estimate) with y = (gap, speed, current), behind the
    fail-safe (base.py: a sample not trusted leaves the EKF at its last good estimate);
    ``infeasibility`` is the largest violation of the plan's constraints (the NLP's verdict, which
    code generation cannot carry as a status string), ``estimate`` the EKF's state at the sample,
    the measurement taken in (nut m, omega rad/s, current A, load force N).
    """

    name = "MPC"

    def __init__(self, settings: MPCSettings | None = None):
        super().__init__()
        self.settings = settings or MPCSettings()

    @property
    def infeasibility(self) -> list[float]:
        """Largest constraint violation of each step's plan."""
        return self.diagnostics.get("infeasibility", [])

    # ------------------------------------------------------------------ build
    def build(self, context):
        s = self.settings
        self.reduced = ReducedModel(context.model.params, context.model.n_elements)
        self.dt, self.v_max = context.dt, context.v_max
        self.i_max = min(s.i_max, context.current_limit_A)
        self.solver, n_w, n_g = self._build_nlp()
        self.ekf = ExtendedKalmanFilter(self.reduced, self.dt, direction=context.direction)
        self.memory_layout = _Memory(n_w, n_g)
        return self._build_step(), self._build_start()

    def _build_start(self) -> ca.Function:
        """(direction, nut) -> the memory before switch-on: the EKF at rest at the start of the throw
        with its prior, and the warm start from the plan made there (solved from zeros)."""
        N, c = self.settings.horizon, self.reduced.c
        sign, nut = ca.MX.sym("direction"), ca.MX.sym("nut")
        rest = ca.if_else(sign > 0, 0.0, c.stroke)
        x0 = ca.vertcat(rest + sign * nut, 0.0, 0.0, 0.0)
        sol = self.solver(x0=0, p=ca.vertcat(x0, 0.0, 1.0, 0.0, rest), **self._bounds)
        memory = ca.vertcat(x0, ca.vec(ca.DM(self.ekf.prior())), 0.0, _shift(sol["x"], N), _shift(sol["lam_x"], N),
                            _shift_g(sol["lam_g"], N), rest)
        return ca.Function("mpc_start", [sign, nut], [memory], ["direction", "nut"], ["memory"])

    def _build_nlp(self):
        s, N = self.settings, self.settings.horizon
        U, X, S = ca.MX.sym("U", N), ca.MX.sym("X", 3, N), ca.MX.sym("S", N)
        P = ca.MX.sym("P", 8)   # x0 (3), d, V_prev, w_pos, w_stop, rest_toe
        x0, d, v_prev, w_pos, w_stop, rest = P[:3], P[3], P[4], P[5], P[6], P[7]
        # one stage function, mapped over the horizon: its derivatives are generated once, not N times
        G, cost = self._stage().map(N)(ca.horzcat(x0, X[:, :N - 1]), X, U.T, ca.horzcat(v_prev, U[:N - 1].T), S.T,
                                       ca.repmat(ca.vertcat(d, w_pos, w_stop, rest), 1, N))
        c = self.reduced.c
        window = (U[0] - c.K_e * ca.vertcat(x0[1], X[1, 0])) / (c.R * self.i_max)   # the applied period, both ends
        w = ca.vertcat(U, ca.vec(X), S)
        nlp = {"x": w, "p": P, "f": ca.sum2(cost), "g": ca.vertcat(ca.vec(G), window)}
        if s.solver == "ipopt":
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.max_iter": s.max_iter,
                    "ipopt.tol": 1e-6, "ipopt.acceptable_tol": 1e-4, "ipopt.warm_start_init_point": "yes",
                    "ipopt.mu_init": 1e-3, "ipopt.sb": "yes", "ipopt.max_cpu_time": 0.05}
        else:
            quiet = {"print_iter": False, "print_header": False, "error_on_fail": False, "max_iter": s.qp_max_iter}
            opts = {"qpsol": "qrqp", "max_iter": s.sqp_max_iter, "print_time": False, "print_header": False,
                    "print_iteration": False, "print_status": False, "qpsol_options": quiet, "error_on_fail": False}
        solver = ca.nlpsol("throw_mpc", s.solver, nlp, opts)
        inf = np.inf
        lbx = np.r_[np.full(N, -self.v_max), np.tile([-inf, -inf, -self.i_max], N), np.zeros(N)]
        ubx = np.r_[np.full(N, self.v_max), np.tile([inf, inf, self.i_max], N), np.full(N, inf)]
        lbg = np.r_[np.tile([0.0, 0.0, 0.0, -inf], N), -1.0, -1.0]
        ubg = np.r_[np.tile([0.0, 0.0, 0.0, 0.0], N), 1.0, 1.0]
        self._bounds = {"lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}
        self._constraints = ca.Function("mpc_constraints", [w, P], [nlp["g"]])
        return solver, w.numel(), nlp["g"].numel()

    def _stage(self) -> ca.Function:
        """One step of the horizon: the shooting defect, the braking envelope and the stage cost."""
        s, c = self.settings, self.reduced.c
        step = self.reduced.rk4(self.dt, s.substeps)
        x_prev, x, u, u_prev, slack = (ca.SX.sym(n, k) for n, k in
                                       (("x_prev", 3), ("x", 3), ("u", 1), ("u_prev", 1), ("s", 1)))
        q = ca.SX.sym("q", 4)   # d, w_pos, w_stop, rest_toe
        toe, speed = self.reduced.toe(x, 1.0, q[3]), c.r * x[1]
        defect = step(x_prev, ca.vertcat(u, q[0], q[3])) - x
        envelope = (speed**2 - 2 * s.decel * (c.stroke - toe)) / s.v_land**2 - 1 - slack
        cost = (q[1] * s.w_pos * ((toe - (c.stroke + s.overtravel)) / 0.01) ** 2 + q[2] * s.w_stop * (x[1] / 100) ** 2
                + s.w_dv * ((u - u_prev) / 10) ** 2 + s.w_slack * slack)
        return ca.Function("mpc_stage", [x_prev, x, u, u_prev, slack, q], [ca.vertcat(defect, envelope), cost])

    def _build_step(self) -> ca.Function:
        """EKF update, NLP solve, EKF predict and warm-start shift as one Function."""
        N, layout = self.settings.horizon, self.memory_layout
        y, mem = ca.MX.sym("y", 3), ca.MX.sym("memory", layout.size)
        m = layout.split(mem)
        xa, P = self.ekf.update_function(m["x"], m["P"], y, m["rest_toe"])
        closed = y[0] <= 0
        p = ca.vertcat(xa, m["v_prev"], ca.if_else(closed, 0.0, 1.0), ca.if_else(closed, 1.0, 0.0), m["rest_toe"])
        sol = self.solver(x0=m["w"], p=p, lam_x0=m["lam_x"], lam_g0=m["lam_g"], **self._bounds)
        volts = self._within_window(sol["x"][0], xa[1], sol["x"][N + 1])
        estimate = xa
        xa, P = self.ekf.predict_function(xa, P, volts, m["rest_toe"])
        g = self._constraints(sol["x"], p)
        violation = ca.mmax(ca.vertcat(ca.fmax(g - self._bounds["ubg"], 0), ca.fmax(self._bounds["lbg"] - g, 0)))
        new = ca.vertcat(xa, ca.vec(P), volts, _shift(sol["x"], N), _shift(sol["lam_x"], N), _shift_g(sol["lam_g"], N),
                         m["rest_toe"])
        return ca.Function("mpc_step", [y, mem], [volts, new, violation, estimate], ["y", "memory"],
                           ["voltage", "memory_next", "infeasibility", "estimate"])

    def _within_window(self, volts, omega_now, omega_next):
        """The plan's first voltage, projected on the supply range and on the voltage window at both
        ends of the period: the current limit holds between samples even when the iteration limits
        stop the SQP short of convergence."""
        c, window = self.reduced.c, self.reduced.c.R * self.i_max
        return clip_to_window(volts, c.K_e * ca.fmax(omega_now, omega_next) - window,
                              c.K_e * ca.fmin(omega_now, omega_next) + window, self.v_max)[0]


def _concat(parts):
    return ca.vertcat(*parts) if isinstance(parts[0], ca.MX) else np.concatenate(parts)


def _shift(w, N: int):
    """The decision variables (U, X, S; or their multipliers) one step on, the last step repeated: the
    warm start. Works on numbers and on CasADi symbols."""
    return _concat([w[1:N], w[N - 1:N], w[N + 3:4 * N], w[4 * N - 3:4 * N], w[4 * N + 1:5 * N], w[5 * N - 1:5 * N]])


def _shift_g(lam_g, N: int):
    """The constraints' multipliers one step on: each stage's (defect, envelope) block moves up one
    stage, the last repeated; the applied period's window stays."""
    return _concat([lam_g[4:4 * N], lam_g[4 * N - 4:4 * N], lam_g[4 * N:]])
