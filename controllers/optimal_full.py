"""Optimal supply-voltage profiles designed on the full model itself, replayed on the full model.

optimal.py plans on the 3-state reduced model (fast, a few seconds); this module plans on the
SwitchModel's own semi-explicit DAE (eq 25 with eqs 1-8: every blade node, the stretcher bars, the
shaft, the lock), so the bounds it imposes are bounds on the plant to the accuracy of the
discretisation, which a replay at tight tolerance checks (verify). The same ProfileRequest, the
same piecewise-linear profile through N+1 knots, the same OptimalProfile come out:

    variables   x(t) all states, a(t) the accelerations, V_0..V_N the knots, T (objective "time")
    dynamics    x' = f(x, a, u(V, s)),  0 = g(x, a, u(V, s))       (model.dae_function)
                Radau IIA collocation of degree d on each knot interval (L-stable and stiffly
                accurate: the blades' fast poles, down to about -2e9 1/s, are damped, not resolved)
    start       x(0) = the state at switch-on (switch_on_state),  V_0 = 0
    path        |V_k| <= V_max,  |i| <= (1 - margin) i_max,  s omega_g >= 0,
                0 <= toe_b,  toe_a <= stroke   at every collocation point
                (s omega_g >= 0: the screw does not back-drive; no toe goes into its stock rail)
    closure     the closing toe on its rail at T (normal: toe_a(T) = stroke; reverse: toe_b(T) = 0),
                its speed towards the rail within [0, (1 - margin) v_land],
                |V_N| / R_m <= (1 - margin) i_max
    objective   "energy": int V i dt (Radau quadrature), "peak_current": max |i|, "time": T

Both directions (s = +1 normal, -1 reverse: the drives' relay, model.input_vector) are one NLP:
the direction, the start state and the bounds are solve-time values. V is the supply in the throw
direction, as simulate() and the harness take it. The start is the plant's state at switch-on
(switch_on_state): the end position the throw leaves (rest before a normal throw, the normal end
position before a reverse one) held until switch-on at t_start, as replay() and the harness hold
it. Rest is an equilibrium; the normal end position is not quite one (its bent blades load the
stretcher bars, whose dampers yield at the rate b_bar sets, so blade B's toe creeps towards its
rail while held), and planning from the unheld state would close early on the plant.

Contact and friction are the model's own (C1 contact that is exactly zero out of contact, friction
v/sqrt(v^2 + eps^2) with the model's eps): nothing is smoothed further, because the plan is the
plant. With the toe bounds the closing blade's stock-rail contact is never engaged before closure;
the opening blade leaves its rail at once. The plan ends at closure, as the reduced design does; the profile
then holds V_N until the supervisor cuts the motor off (cutoff_delay later), while the rotor stops
on the rail and the current tends to V_N / R_m: the last closure constraint keeps that stall
current inside the bound too. ``margin`` covers what the collocation points do not see (the
current between them); the replay checks the request's bounds themselves.

Scaling: every variable is divided by its nominal size (model.nominal_magnitudes()), the
differential equations by the same, the algebraic rows by their largest coefficient (as IDAS
gets them). The NLP keeps the DAE's band structure (one mapped interval function), and IPOPT
gets exact first and second derivatives from CasADi; its sparse linear solver is MUMPS or SPRAL.
The warm start is the reduced design's profile, simulated on the full model with IDAS.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from switch_casadi.errors import ParameterError, SimulationError
from switch_casadi.integrate import Integrator, _row_scales
from switch_casadi.model import as_direction
from switch_casadi.simulate import start_state

from .optimal import OptimalProfile, ProfilePlayer, ProfileRequest, below_physical_minimum, optimise, replay
from .reduced import ReducedModel

LINEAR_SOLVERS = ("mumps", "spral")
LIMIT_STATUSES = ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded")
PLAYER_REQUEST = ProfileRequest("energy", 3.4, intervals=16, max_cpu_time=600.0)   # a grid IPOPT converges on


@dataclass(frozen=True)
class CollocationOptions:
    """How the full-model NLP is discretised and solved.

    degree: Radau IIA points per knot interval (1..5); margin: fraction kept free below the
    current and landing-speed bounds for what happens between collocation points; tol: IPOPT's
    tolerance (on the scaled problem); linear_solver: IPOPT's sparse solver (mumps or spral);
    pivot_tolerance: its relative pivot threshold (mumps_pivtol, spral_u). The stiff blade rows make
    the KKT matrix badly conditioned: with the solvers' default thresholds (1e-6, 1e-8) the inertia
    they report is wrong and IPOPT regularises and restores endlessly; 1e-2 keeps it right.
    acceptable_tol, acceptable_iter: IPOPT stops at an acceptable point (Solved_To_Acceptable_Level)
    once acceptable_iter successive iterates meet acceptable_tol (scaled, as tol) with complementarity
    below 1e-4 and the objective changing by less than 1e-6 relatively. At 20 elements roundoff in the
    same KKT system can stall the dual infeasibility near 1e-4 (3e-6 scaled) at the optimum, and the
    iterations that follow end in Error_In_Step_Computation; judge() decides on the plant either way.
    ipopt: further IPOPT options.
    """

    degree: int = 3
    margin: float = 2e-3
    tol: float = 1e-6
    acceptable_tol: float = 1e-5
    acceptable_iter: int = 5
    linear_solver: str = "mumps"
    pivot_tolerance: float = 1e-2
    print_level: int = 0
    ipopt: dict = field(default_factory=dict)

    def __post_init__(self):
        if not (isinstance(self.degree, int) and 1 <= self.degree <= 5):
            raise ParameterError(f"degree = {self.degree!r} must be a whole number in 1..5")
        if not 0 <= self.margin < 0.2:
            raise ParameterError(f"margin = {self.margin!r} must lie in [0, 0.2)")
        if not 0 < self.tol < 1e-2:
            raise ParameterError(f"tol = {self.tol!r} must lie in (0, 1e-2)")
        if not self.tol <= self.acceptable_tol < 1e-2:
            raise ParameterError(f"acceptable_tol = {self.acceptable_tol!r} must lie in [tol = {self.tol!r}, 1e-2)")
        if not (isinstance(self.acceptable_iter, int) and self.acceptable_iter >= 1):
            raise ParameterError(f"acceptable_iter = {self.acceptable_iter!r} must be a whole number >= 1")
        if not 0 < self.pivot_tolerance < 0.5:
            raise ParameterError(f"pivot_tolerance = {self.pivot_tolerance!r} must lie in (0, 0.5)")
        if self.linear_solver not in LINEAR_SOLVERS:
            raise ParameterError(f"linear_solver = {self.linear_solver!r}; allowed: {', '.join(LINEAR_SOLVERS)}")


@dataclass
class FullProfile(OptimalProfile):
    """An OptimalProfile designed on the full model, with the planned trajectory at the collocation
    points (t_points from switch-on, X states, Z accelerations), the state at switch-on it starts
    from (start, after the end position was held for t_start s), IPOPT's figures and whether it
    converged, and the replay on the full model that decides ``success`` (verification: judge)."""

    t_start: float = 1.0
    start: np.ndarray = field(default_factory=lambda: np.zeros(0))
    t_points: np.ndarray = field(default_factory=lambda: np.zeros(0))
    X: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    Z: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    solver_stats: dict = field(default_factory=dict)
    warm_start: OptimalProfile | None = None
    converged: bool = False
    verification: dict = field(default_factory=dict)


def switch_on_state(model, direction, t_start: float = 1.0, params=None) -> np.ndarray:
    """The plant's state at switch-on of a throw in ``direction``: the end position the throw leaves
    (simulate.start_state) held for t_start s with the motor's supply at 0 V and the relay as the last
    throw left it, as simulate(), replay() and the harness hold it before switch-on."""
    from switch_casadi.simulate import simulate
    if not (isinstance(t_start, int | float) and np.isfinite(t_start) and t_start >= 0):
        raise ParameterError(f"t_start = {t_start!r} s must be a number >= 0")
    d = as_direction(direction)
    x0 = start_state(model, params, d)
    if t_start == 0:
        return x0
    held = simulate(model, 0.0, t_step=t_start, t_end=t_start, dt=t_start, params=params, supervise=False,
                    direction=d.name, start=x0)
    return held.final_state()


def radau_coefficients(degree: int):
    """(tau, D, B) of Radau IIA collocation: points tau_0 = 0 < tau_1 .. tau_d = 1, D[j, r] the
    derivative of the j-th Lagrange polynomial at tau_r, B[j] its integral over [0, 1]."""
    tau = np.r_[0.0, ca.collocation_points(degree, "radau")]
    D, B = np.zeros((degree + 1, degree + 1)), np.zeros(degree + 1)
    for j in range(degree + 1):
        basis = np.poly1d([1.0])
        for r in range(degree + 1):
            if r != j:
                basis *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
        D[j] = np.polyder(basis)(tau)
        B[j] = np.polyint(basis)(1.0)
    return tau, D, B


class FullDesigner:
    """The collocation NLP of one model, mesh and objective, built once and solved for any request
    of that shape (bounds, throw time, direction, parameters are solve-time values)."""

    def __init__(self, model, request: ProfileRequest, options: CollocationOptions = CollocationOptions()):
        self.model, self.options = model, options
        self.objective, self.N = request.objective, request.intervals
        self._limits = (request.max_iter, request.max_cpu_time)
        self.tau, self.D, self.B = radau_coefficients(options.degree)
        x_nom, _ = model.nominal_magnitudes()
        self.x_nom = x_nom
        self.nx = len(x_nom)
        self._outputs = [model.outputs.index(n) for n in ("current", "toe_a_velocity", "toe_b_velocity", "power")]
        self._toe_a, self._toe_b = model.output_states["toe_a"], model.output_states["toe_b"]
        drives = range(len(model.actuators))
        self._omega_g = [model.states.index(f"act{j}.omega_g") for j in drives]
        self._currents = [model.states.index(f"act{j}.current") for j in drives]
        self._R_m = model.parameters.index("R_m")
        self._stroke = model.parameters.index("stroke")
        self._velocities, self._integrated = self._split_states()
        start = time.perf_counter()
        self._build()
        self.build_s = time.perf_counter() - start

    # ------------------------------------------------------------------ the NLP
    def _interval(self) -> ca.Function:
        """Residuals, outputs (current, both toes' speeds), accelerations and energy of one knot
        interval (SX, scaled states) with the relay at s (+1 normal, -1 reverse).

        The accelerations are the derivatives of the velocities' collocation polynomials
        (a = v' holds exactly), so the DAE's 0 = M a + C v + K q - F is collocated as the implicit
        ODE M v' + C v + K q = F: no separate algebraic unknowns, whose coupling to the rest
        through the tiny mass terms would make the KKT matrix needlessly ill-conditioned.
        """
        m, d, nx = self.model, self.options.degree, self.nx
        xs, Xc = ca.SX.sym("xs", nx), ca.SX.sym("Xc", nx, d)
        v0, v1, h, s = ca.SX.sym("v0"), ca.SX.sym("v1"), ca.SX.sym("h"), ca.SX.sym("s")
        p = ca.SX.sym("p", m.p.numel())
        u_normal = ca.DM(m.input_vector(0.0, 0.0, on=1.0, direction=1.0))
        u_relay = (u_normal - ca.DM(m.input_vector(0.0, 0.0, on=1.0, direction=-1.0))) / 2   # the relay entries
        u_off = u_normal + (s - 1) * u_relay                                                   # relay at s
        u_sel = ca.DM(m.input_vector(1.0, 0.0, on=1.0)) - u_normal
        sx, rows = ca.DM(self.x_nom), ca.DM(_row_scales(m))
        points = [xs] + [Xc[:, r] for r in range(d)]
        residuals, outputs, accelerations, energy = [], [], [], 0
        for r in range(1, d + 1):
            x = sx * points[r]
            rate = sx * sum(self.D[j, r] * points[j] for j in range(d + 1)) / h     # x'(tau_r)
            z = rate[self._velocities]
            u = u_off + (v0 + (v1 - v0) * self.tau[r]) * u_sel
            ode, alg = m.dae_function(0, x, z, u, p)
            residuals += [h * (rate - ode)[self._integrated] / sx[self._integrated], alg * rows]
            y = m.output_function(0, x, z, u, p)[self._outputs]
            outputs.append(y[:3])
            accelerations.append(z)
            energy += h * self.B[r] * y[3]
        return ca.Function("collocation_interval", [xs, Xc, v0, v1, h, s, p],
                           [ca.vertcat(*residuals), ca.horzcat(*outputs), ca.horzcat(*accelerations), energy],
                           ["xs", "Xc", "v0", "v1", "h", "s", "p"], ["residual", "outputs", "accelerations", "energy"])

    def _split_states(self):
        """Indices of the velocities whose derivatives are the algebraic accelerations (v' = a in the
        model's ODE part, checked symbolically), and of the states integrated from their own ODE."""
        m = self.model
        ode, _ = m.dae_function(m.t, m.x, m.z, m.u, m.p)
        velocities = [m.states.index(name.removesuffix("_ddot") + "_dot") for name in m.algebraics]
        for k, i in enumerate(velocities):
            if not ca.is_equal(ode[i], m.z[k]):
                raise ValueError(f"state {m.states.names[i]!r}: its derivative is not the algebraic "
                                 f"{m.algebraics.names[k]!r}")
        integrated = [i for i in range(self.nx) if i not in set(velocities)]
        return velocities, integrated

    def _build(self):
        m, d, N, nx = self.model, self.options.degree, self.N, self.nx
        X, V = ca.MX.sym("X", nx, d * N), ca.MX.sym("V", N + 1)
        p, s, x0 = ca.MX.sym("p", m.p.numel()), ca.MX.sym("s"), ca.MX.sym("x0", nx)   # x0 scaled
        timed = self.objective == "time"
        T = ca.MX.sym("T") if timed else ca.MX.sym("T_given")
        peak = ca.MX.sym("peak") if self.objective == "peak_current" else None
        starts = ca.horzcat(x0, X[:, [d * k + d - 1 for k in range(N - 1)]])
        h = ca.repmat(T / N, 1, N)
        res, out, acc, energy = self._interval().map(N, "serial")(starts, X, V[:N].T, V[1:].T, h, s, p)
        current = out[0, :].T
        landing = ((1 + s) * out[1, -1] - (1 - s) * out[2, -1]) / 2   # the closing toe's speed towards its rail
        g = [ca.vec(res), current, landing, V[N] / p[self._R_m]]
        if peak is not None:
            g += [current - peak, current + peak]
        self.evaluate = ca.Function("evaluate", [X, V, T, s, x0, p], [acc, ca.sum2(energy)])
        objective = {"energy": ca.sum2(energy) / 100, "peak_current": peak, "time": T}[self.objective]
        w = [ca.vec(X), V] + ([T] if timed else []) + ([peak] if peak is not None else [])
        params = ca.vertcat(p, s, x0, *([] if timed else [T]))
        self.n_res, self.n_pts = res.numel(), d * N
        nlp = {"x": ca.vertcat(*w), "p": params, "f": objective, "g": ca.vertcat(*g)}
        o = self.options
        self.solver = ca.nlpsol("full_profile", "ipopt", nlp, {
            "print_time": o.print_level > 0, "error_on_fail": False,
            "ipopt": {"print_level": o.print_level, "sb": "yes", "tol": o.tol, "linear_solver": o.linear_solver,
                      "mu_strategy": "adaptive", "max_iter": self._limits[0],
                      "acceptable_tol": o.acceptable_tol, "acceptable_iter": o.acceptable_iter,
                      "acceptable_compl_inf_tol": 1e-4, "acceptable_obj_change_tol": 1e-6,
                      "max_cpu_time": self._limits[1],
                      {"mumps": "mumps_pivtol", "spral": "spral_u"}[o.linear_solver]: o.pivot_tolerance, **o.ipopt}})

    # ------------------------------------------------------------------ bounds and solve
    def _bounds(self, rq: ProfileRequest, p: np.ndarray):
        N, nx, npts = self.N, self.nx, self.n_pts
        lim, d = 1 - self.options.margin, as_direction(rq.direction)
        lbX, ubX = np.full((nx, npts), -np.inf), np.full((nx, npts), np.inf)
        stroke = p[self._stroke]
        (lbX if d.sign > 0 else ubX)[self._omega_g] = 0.0   # the screw turns in the throw direction only
        lbX[self._toe_b] = 0.0                    # no toe into its stock rail: the opening blade leaves
        ubX[self._toe_a] = stroke                 # its rail, the closing one reaches its rail at T, not before
        if d.sign > 0:
            lbX[self._toe_a, -1] = stroke
        else:
            ubX[self._toe_b, -1] = 0.0
        lbX, ubX = lbX / self.x_nom[:, None], ubX / self.x_nom[:, None]
        lbV, ubV = np.full(N + 1, -rq.v_max), np.full(N + 1, rq.v_max)
        lbV[0] = ubV[0] = 0.0
        lbx, ubx = [lbX.ravel(order="F"), lbV], [ubX.ravel(order="F"), ubV]
        if self.objective == "time":
            lbx.append([0.1]), ubx.append([60.0])
        if self.objective == "peak_current":
            lbx.append([0.0]), ubx.append([rq.i_max])
        lbg = [np.zeros(self.n_res), np.full(npts, -lim * rq.i_max), [0.0], [-lim * rq.i_max]]
        ubg = [np.zeros(self.n_res), np.full(npts, lim * rq.i_max), [lim * rq.v_land], [lim * rq.i_max]]
        if self.objective == "peak_current":
            lbg += [np.full(npts, -np.inf), np.zeros(npts)]
            ubg += [np.zeros(npts), np.full(npts, np.inf)]
        return np.concatenate(lbx), np.concatenate(ubx), np.concatenate(lbg), np.concatenate(ubg)

    def collocation_times(self, T: float) -> np.ndarray:
        """Times (s from switch-on) of the collocation points, interval by interval."""
        knots = np.linspace(0.0, T, self.N + 1)
        return (knots[:-1, None] + (T / self.N) * self.tau[None, 1:]).ravel()

    def solve(self, rq: ProfileRequest, params=None, warm: OptimalProfile | None = None,
              guess: tuple | None = None, t_start: float = 1.0) -> FullProfile:
        """Solve for request rq (its objective and interval count must be this designer's) in its
        direction, from the state at switch-on after the end position the throw leaves was held for
        t_start s (switch_on_state); guess: (T, V knots, X states at the collocation points), else
        made from warm (a profile in the same direction) by a full-model simulation."""
        if rq.objective != self.objective or rq.intervals != self.N:
            raise ParameterError(f"this designer solves objective {self.objective!r} on {self.N} intervals, "
                                 f"not {rq.objective!r} on {rq.intervals}")
        if guess is None and warm is not None and warm.request.direction != rq.direction:
            raise ParameterError(f"warm start: a {warm.request.direction} profile cannot start a "
                                 f"{rq.direction} design")
        d, p = as_direction(rq.direction), self.model.parameter_vector(params)
        start = switch_on_state(self.model, d, t_start, params)
        T0, V0, X0 = guess if guess is not None else self.initial_guess(warm, start, params)
        w0 = [(X0 / self.x_nom).ravel(), V0]   # X0 is (points, states): its rows are vec's columns
        if self.objective == "time":
            w0.append([T0])
        if self.objective == "peak_current":
            w0.append([np.max(np.abs(X0[:, self._currents].sum(axis=1)))])
        lbx, ubx, lbg, ubg = self._bounds(rq, p)
        clock = time.perf_counter()
        given = np.r_[p, d.sign, start / self.x_nom, [] if self.objective == "time" else [rq.throw_time]]
        sol = self.solver(x0=np.concatenate(w0), p=given, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        wall = time.perf_counter() - clock
        profile = self._profile(rq, sol, p, start, wall, warm)
        profile.t_start = float(t_start)
        return profile

    def _profile(self, rq, sol, p, start, wall, warm) -> FullProfile:
        m, N, nx, npts, d = self.model, self.N, self.nx, self.n_pts, as_direction(rq.direction)
        stats = self.solver.stats()
        w = np.asarray(sol["x"]).ravel()
        Xs, V = w[:nx * npts].reshape(npts, nx), w[nx * npts:nx * npts + N + 1]
        T = float(w[nx * npts + N + 1]) if self.objective == "time" else float(rq.throw_time)
        acc, energy = self.evaluate(Xs.T, V, T, d.sign, start / self.x_nom, p)
        X, Z, V = Xs * self.x_nom, np.asarray(acc).T, np.clip(V, -rq.v_max, rq.v_max)   # IPOPT relaxes bounds by 1e-8
        Y = np.asarray(m.output_function(0, X.T, Z.T, np.zeros((len(m.inputs), 1)), p))
        ok, status = bool(stats["success"]), stats["return_status"]
        its = stats.get("iterations", {})
        solver_stats = {"iterations": int(stats.get("iter_count", 0)), "wall_s": wall, "build_s": self.build_s,
                        "primal_infeasibility": float(its["inf_pr"][-1]) if its.get("inf_pr") else None,
                        "dual_infeasibility": float(its["inf_du"][-1]) if its.get("inf_du") else None,
                        "variables": int(w.size), "constraints": int(np.asarray(sol["g"]).size)}
        predicted = {"peak_current_A": float(np.max(np.abs(Y[m.outputs.index("current")]))),
                     "energy_J": float(energy), "throw_time_s": T,
                     "landing_speed_m_s": d.sign * float(Y[m.outputs.index(f"toe_{d.closing.lower()}_velocity"), -1])}
        message = f"IPOPT on the full model: {status} (not yet replayed: judge)"
        return FullProfile(rq, ok, status, message, T, np.linspace(0.0, T, N + 1), V, predicted, wall,
                           start=start, t_points=self.collocation_times(T), X=X, Z=Z, solver_stats=solver_stats,
                           warm_start=warm, converged=ok)

    def initial_guess(self, warm: OptimalProfile, start: np.ndarray, params=None):
        """(T, V, X): the warm profile's knots on this mesh and this discretisation's own response to
        them, in the warm profile's direction from state ``start`` at switch-on: interval by interval,
        the collocation equations solved by Newton's method from the full model's IDAS response
        (sampled at the collocation points). The start then satisfies the discretised DAE exactly,
        where the samples would not (the shaft's 109 Hz mode, which the collocation damps, rings in
        them)."""
        from switch_casadi.simulate import simulate
        T, d, p = warm.throw_time, self.options.degree, self.model.parameter_vector(params)
        direction = as_direction(warm.request.direction)
        knots = np.linspace(0.0, T, self.N + 1)
        V = np.interp(knots, warm.t, warm.V)
        V[0] = 0.0
        res = simulate(self.model, list(zip(knots, V, strict=True)), t_step=0.0, t_end=T, dt=min(1e-3, T / 1000),
                       params=params, supervise=False, direction=direction.name, start=start)
        tc = self.collocation_times(T)
        X = np.column_stack([np.interp(tc, res.t, col) for col in res.X.T]) / self.x_nom
        step = self._step_solver()
        xs = start / self.x_nom
        for k in range(self.N):
            rows = slice(d * k, d * (k + 1))
            sol = np.asarray(step(X[rows].ravel(), np.r_[xs, V[k], V[k + 1], T / self.N, direction.sign, p]))
            if np.all(np.isfinite(sol)):
                X[rows] = sol.reshape(d, self.nx)
            xs = X[d * k + d - 1]
        return T, V, X * self.x_nom

    def _step_solver(self) -> ca.Function:
        """vec(Xc) = step(vec(guess), [xs, v0, v1, h, s, p]): one interval's collocation equations solved
        for its points (vec: the points' states one after another)."""
        nx, d = self.nx, self.options.degree
        Xc, xs, v0, v1, h, s, p = (ca.SX.sym("Xc", nx, d), ca.SX.sym("xs", nx), ca.SX.sym("v0"), ca.SX.sym("v1"),
                                   ca.SX.sym("h"), ca.SX.sym("s"), ca.SX.sym("p", self.model.p.numel()))
        residual = self._interval()(xs, Xc, v0, v1, h, s, p)[0]
        return ca.rootfinder("collocation_step", "newton", {"x": ca.vec(Xc), "p": ca.vertcat(xs, v0, v1, h, s, p),
                                                            "g": residual},
                             {"linear_solver": "csparse", "error_on_fail": False, "max_iter": 50})


WARM_INTERVALS = 60   # the reduced design's own resolution: its RK4 stays stable and accurate there


def optimise_full(request: ProfileRequest, model, params=None, options: CollocationOptions = CollocationOptions(),
                  warm: OptimalProfile | None = None, designer: FullDesigner | None = None,
                  t_start: float = 1.0) -> FullProfile:
    """Solve the request on the full model in its direction, for a switch-on at t_start (the end
    position held until then: switch_on_state), warm-started from the reduced design (computed here
    unless given). A request the reduced design finds infeasible is returned at once, unsuccessful,
    with the reduced design's reason (a throw faster than the no-load speed allows fails on any model)."""
    start = time.perf_counter()
    reduced = ReducedModel(params if params is not None else model.params, model.n_elements)
    if warm is None:
        warm = optimise(replace(request, intervals=max(request.intervals, WARM_INTERVALS)), reduced)
    if not warm.success:
        return FullProfile(request, False, warm.status, f"warm start on the reduced model failed: {warm.message}",
                           warm.throw_time, warm.t, warm.V, dict(warm.predicted), time.perf_counter() - start,
                           t_start=t_start, warm_start=warm)
    designer = designer or FullDesigner(model, request, options)
    profile = designer.solve(request, params, warm, t_start=t_start)
    judge(model, profile, params, reduced.c)
    profile.solve_s = time.perf_counter() - start
    return profile


def judge(model, profile: FullProfile, params, c) -> None:
    """Decide ``profile.success`` on the plant, not on IPOPT's status alone: the returned iterate is
    replayed on the full model (verify: IDAS at 1e-8, the request's bounds with no allowance) and
    succeeds if it closes within the request's closure tolerance of plan with every bound held,
    whether IPOPT converged (``profile.converged``) or stopped short (roundoff in the stiff KKT
    system can end it with Error_In_Step_Computation at a good point). The message gives IPOPT's
    status, the replay's figures and, for a failure, what failed and why (c: the reduced model's
    constants, for the physical minimum throw time)."""
    rq = profile.request
    ipopt = f"IPOPT: {profile.status} after {profile.solver_stats.get('iterations', '?')} iterations"
    try:
        rep = verify(model, profile, params=params)
    except SimulationError as exc:
        profile.success, profile.verification = False, {}
        profile.message = f"no profile found on the full model ({ipopt}); its last iterate does not replay: {exc}"
        return
    s, delay = rep["summary"], rep["closure_delay_s"]
    checks = {**rep["bounds"], "closure": delay is not None and abs(delay) <= rq.closure_tolerance_s}
    profile.verification = {"checks": checks, "excess": rep["excess"], "closure_delay_s": delay,
                            "peak_current_A": s["peak_current_A"], "landing_speed_m_s": s["landing_speed_m_s"],
                            "solver": rep["solver"], "replay": rep}
    profile.success = all(checks.values())
    if profile.success:
        what = "; the plan" if profile.converged else ", short of its tolerance; its last iterate"
        profile.message = (f"{ipopt}{what}, replayed on the full model ({rep['solver'].upper()}, rtol 1e-8), "
                           f"keeps every bound: {_replay_figures(rq, s, delay)}")
        return
    failed = _failed_checks(rq, rep, checks)
    profile.message = f"no profile found on the full model ({ipopt}); its last iterate, replayed: {failed}"
    if profile.status in LIMIT_STATUSES:
        profile.message += (f"; IPOPT stopped at a limit (max_iter = {rq.max_iter}, "
                            f"max_cpu_time = {rq.max_cpu_time:g} s)")
    reason = below_physical_minimum(rq, c)
    if reason:
        profile.message += f"; {reason}"


def _replay_figures(rq: ProfileRequest, s: dict, delay: float) -> str:
    return (f"peak current {s['peak_current_A']:.2f} A <= {rq.i_max:g} A, landing "
            f"{1e3 * s['landing_speed_m_s']:.2f} mm/s <= {1e3 * rq.v_land:g} mm/s, closed {1e3 * delay:+.1f} ms "
            f"from plan")


def _failed_checks(rq: ProfileRequest, rep: dict, checks: dict) -> str:
    """What the replay of a profile broke, in words with its numbers."""
    s, ex, delay = rep["summary"], rep["excess"], rep["closure_delay_s"]
    if not checks["closed"]:
        return "the closing toe does not reach its stock rail"
    said = {"voltage": f"supply {rq.v_max + ex['voltage_V']:.1f} V > {rq.v_max:g} V",
            "current": f"peak current {s['peak_current_A']:.2f} A > {rq.i_max:g} A",
            "landing_speed": f"landing {1e3 * s['landing_speed_m_s']:.2f} mm/s outside [0, {1e3 * rq.v_land:g}] mm/s",
            "closure": f"closed {1e3 * delay:+.1f} ms from plan (tolerance {1e3 * rq.closure_tolerance_s:g} ms)"}
    return ", ".join(text for name, text in said.items() if not checks[name])




def verify(model, profile: OptimalProfile, t_start: float | None = None, params=None, rtol: float = 1e-8,
           solver: str = "idas") -> dict:
    """Replay a profile on the full model at tolerance rtol (optimal.replay, in the request's direction
    from the end position it leaves, switched on at t_start: default the profile's own, else 1 s) and
    check the request's bounds as they are, with no allowance: {"bounds": {name: held}, "excess":
    {...}, "solver": ..., ...}."""
    rq = profile.request
    t_start = getattr(profile, "t_start", 1.0) if t_start is None else t_start
    rep = replay(model, profile, t_start, params, Integrator(model, solver, rtol, rtol))
    rep["solver"] = solver
    s, res = rep["summary"], rep["result"]
    landing, peak_v = s["landing_speed_m_s"], float(np.max(np.abs(res["supply_voltage"])))
    rep["bounds"] = {"closed": s["closed"], "voltage": peak_v <= rq.v_max, "current": s["peak_current_A"] <= rq.i_max,
                     "landing_speed": landing is not None and 0.0 <= landing <= rq.v_land}
    rep["excess"] = {"voltage_V": max(0.0, peak_v - rq.v_max), "current_A": max(0.0, s["peak_current_A"] - rq.i_max),
                     "landing_speed_m_s": None if landing is None else max(0.0, landing - rq.v_land)}
    return rep


class FullProfilePlayer(ProfilePlayer):
    """ProfilePlayer whose profile for each direction is designed on the harness's full design model
    at the first reset in that direction (one NLP, built once, serves both directions)."""

    name = "optimal-full"

    def __init__(self, request: ProfileRequest | None = None, profile: OptimalProfile | None = None,
                 options: CollocationOptions = CollocationOptions()):
        super().__init__(request or PLAYER_REQUEST, profile)
        self.options, self.designer = options, None

    def _design(self, context) -> FullProfile:
        request = replace(self.request, v_max=min(self.request.v_max, context.v_max), direction=self.direction)
        if self.designer is None or self.designer.model is not context.model:
            self.designer = FullDesigner(context.model, request, self.options)
        return optimise_full(request, context.model, options=self.options, designer=self.designer,
                             t_start=context.t_start)

    def reset(self, context) -> None:
        super().reset(context)
        self.period = context.dt

    def step(self, m) -> float:
        """The profile's mean over the control period ahead, which the harness then holds: every period
        gets the plan's volt-seconds (the profile's value at the period's start lags it by half a period)."""
        pieces = self.voltage.pieces(m.t, m.t + self.period)
        return sum((b - a) * (v + slope * (b - a) / 2) for a, b, v, slope in pieces) / self.period
