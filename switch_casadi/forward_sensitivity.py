"""Forward sensitivities of a throw: IDAS on the model's DAE augmented with k sensitivity directions.

Every scalar parameter is a symbolic input p of the model, so for a direction s of p the
sensitivities X_s = (dx/dp) s and Z_s = (dz/dp) s obey the directional derivative of the DAE
(CasADi's ``jtimes`` of the model's own equations):

    X_s' = f_x X_s + f_z Z_s + f_p s,      0 = g_x X_s + g_z Z_s + g_p s.

They are integrated by IDAS together with the DAE as one augmented DAE of (k+1)(nx+nz) unknowns,
with its exact Newton matrix and every sensitivity in the error test. The augmented DAE is built
here rather than by differentiating a CasADi integrator: casadi 3.8.2 copies the DAE's
per-variable ``abstolv`` unchanged into its derivative integrator, whose vector is k+1 times
longer, and IDAS stops at once ("Some initial ewt component = 0.0 illegal").

One integrator covers n output intervals of any lengths: the physical time T is a state
(dT/dtau = H, dx/dtau = H f(T - T_piece, x, z, u, p) on tau in [0, 1]) and each interval's
length (H = n times it), the start of its supply piece and the model's inputs are CasADi
inputs, constant over an interval. CasADi restarts IDAS where an input changes (a knot of the
supply, a change of spacing) and nowhere else, so a throw's calls need only a few sizes, each
built once (building one costs about as much as integrating a throw).

Three things decide the accuracy of a sensitivity:

* its tolerance. IDAS weighs each unknown by atol_i + rtol |y_i|, and a sensitivity takes the
  absolute tolerance of its variable (atol times the variable's nominal size). A parameter that
  moves the toe by 2 um per unit of ln p then has its toe sensitivity controlled only to
  atol * 0.1 m, 5 % of itself at atol = 1e-6, and how well depends on the step sizes the other
  directions force. So callers scale each direction so that its sensitivities have the size of
  the states (``balanced_seeds``, from a pilot run): every direction is then controlled relative
  to its own size;
* the first step. CasADi starts IDAS with x' = 0, far from the true derivative just after a
  voltage step (di/dt = V/L_m), and at tight tolerances IDAS's first error tests then fail until
  the step is below its minimum. The first step is therefore given, ``FIRST_STEP`` times rtol
  of the call, and IDAS doubles it from there;
* consistent starts. Each call starts from z and Z_s solved from x and X_s (the accelerations
  and their derivative); the algebraic equations contain neither the inputs nor the time, so z
  stays consistent where an input changes within a call.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import ParameterError, SimulationError
from .integrate import _row_scales, _solver_message, _time_reached, check_tolerances

FIRST_STEP = 1e-4   # first IDAS step of a call, as a fraction of the call's length, per unit of rtol
MAX_STEPS = 100000   # IDAS steps of one call: far above a throw's (a few thousand), so a runaway fails fast


@dataclass
class Trajectory:
    """States, algebraics and their sensitivities at the n output times of one call.

    X (n, nx), Z (n, nz), XS (n, nx, k), ZS (n, nz, k): XS[i, :, j] = dx/dp s_j at time i.
    """

    X: np.ndarray
    Z: np.ndarray
    XS: np.ndarray
    ZS: np.ndarray


class SensitivityIntegrator:
    """IDAS on the model's DAE plus ``directions`` forward-sensitivity directions.

    The directions are the columns of a seed matrix S (n_parameters, k) given to each run; the
    augmented DAE is built once, one CasADi integrator per number of output intervals (cached).
    directions = 0 integrates the DAE alone with the same settings.
    """

    def __init__(self, model, directions: int, rtol: float = 1e-9, atol: float = 1e-9):
        if isinstance(directions, bool) or not isinstance(directions, int) or directions < 0:
            raise ParameterError(f"directions = {directions!r} must be a whole number >= 0")
        check_tolerances(rtol, atol)
        self.model, self.k, self.rtol, self.atol = model, directions, rtol, atol
        self._dae = self._augmented(self._timed_dae())
        self._residual = ca.Function("aug_residual", [self._dae[k] for k in ca.dyn_in()],
                                     [self._dae.get(k, ca.SX(0, 1)) for k in ca.dyn_out()], ca.dyn_in(), ca.dyn_out())
        self._start = self._start_function()
        self._cache: dict[int, _Call] = {}
        self.stats = {"calls": 0, "steps": 0}

    # ------------------------------------------------------------------ build
    def _timed_dae(self) -> dict:
        """The model's DAE on tau in [0, 1] with the physical time T as a state, the interval rate H
        = dt/dtau and the supply piece's start T_piece as inputs; algebraic rows scaled as the
        Integrator scales them (balanced Newton matrix; the solution is unchanged)."""
        m = self.model
        tau, T, H, T_piece = (ca.SX.sym(name) for name in ("tau", "T", "H", "T_piece"))
        ode, alg = m.dae_function(T - T_piece, m.x, m.z, m.u, m.p)
        return {"t": tau, "x": ca.vertcat(m.x, T), "z": m.z, "u": ca.vertcat(m.u, H, T_piece), "p": m.p,
                "ode": ca.vertcat(H * ode, H), "alg": alg * ca.DM(_row_scales(m))}

    def _augmented(self, dae: dict) -> dict:
        """The DAE with k sensitivity directions: x_aug = [x; vec(X_s)], z_aug = [z; vec(Z_s)],
        parameters [p; vec(S)]."""
        x, z, p = dae["x"], dae["z"], dae["p"]
        k = self.k
        X, Z, S = (ca.SX.sym(name, n, k) for name, n in (("X", x.numel()), ("Z", z.numel()), ("S", p.numel())))
        wrt = ca.vertcat(x, z, p)
        ode = [dae["ode"]] + [ca.jtimes(dae["ode"], wrt, ca.vertcat(X[:, j], Z[:, j], S[:, j])) for j in range(k)]
        alg = [dae["alg"]] + [ca.jtimes(dae["alg"], wrt, ca.vertcat(X[:, j], Z[:, j], S[:, j])) for j in range(k)]
        # the directions repeat the DAE's partial derivatives: common subexpressions shared (the same
        # arithmetic, about half the instructions)
        return {"t": dae["t"], "x": ca.vertcat(x, ca.vec(X)), "z": ca.vertcat(z, ca.vec(Z)), "u": dae["u"],
                "p": ca.vertcat(p, ca.vec(S)), "ode": ca.cse(ca.vertcat(*ode)), "alg": ca.cse(ca.vertcat(*alg))}

    def _start_function(self) -> ca.Function:
        """(t, x, u, p, X_s, S) -> (z, Z_s): accelerations consistent with x and their sensitivities."""
        m = self.model
        t, x, u, p = (ca.MX.sym(name, s.numel()) for name, s in (("t", m.t), ("x", m.x), ("u", m.u), ("p", m.p)))
        X, S = ca.MX.sym("X", x.numel(), self.k), ca.MX.sym("S", p.numel(), self.k)
        a = m.acceleration_function(t, x, u, p)
        Za = ca.jtimes(a, ca.vertcat(x, p), ca.vertcat(X, S)) if self.k else ca.MX(a.numel(), 0)
        return ca.Function("consistent_start", [t, x, u, p, X, S], [a, Za])

    def _integrator(self, n: int) -> _Call:
        """The augmented integrator over n intervals of [0, 1] (built on first use, then cached)."""
        if n not in self._cache:
            x_nom, z_nom = self.model.nominal_magnitudes()
            x_nom = np.r_[x_nom, 1.0]                       # the time state T, in s
            k = self.k + 1
            opts = {"reltol": self.rtol, "abstolv": list(self.atol * np.r_[np.tile(x_nom, k), np.tile(z_nom, k)]),
                    "max_num_steps": MAX_STEPS, "linear_solver": "csparse", "calc_ic": False,
                    "suppress_algebraic": True, "step0": FIRST_STEP * self.rtol}
            grid = list(np.arange(1, n + 1) / n)
            self._cache[n] = _Call(ca.integrator(f"sensitivity_{self.k}_{n}", "idas", self._dae, 0.0, grid, opts),
                                   self.model, self.k, n)
        return self._cache[n]

    @functools.cached_property
    def _state_rates(self) -> ca.Function:
        m = self.model
        t, x, u, p = (ca.MX.sym(name, s.numel()) for name, s in (("t", m.t), ("x", m.x), ("u", m.u), ("p", m.p)))
        return ca.Function("state_rates", [t, x, u, p],
                           [m.dae_function(t, x, m.acceleration_function(t, x, u, p), u, p)[0]])

    # ------------------------------------------------------------------ use
    def state_rates(self, t: float, x, u, p) -> np.ndarray:
        """x' at one point, the algebraics consistent with x (t: the time within the supply piece)."""
        return np.asarray(self._state_rates(t, x, u, p)).ravel()

    def consistent_start(self, t: float, x, Xs, u, p, S) -> tuple[np.ndarray, np.ndarray]:
        """Accelerations z consistent with state x, and their sensitivities Z_s (nz, k)."""
        z, Zs = self._start(t, x, u, p, np.reshape(Xs, (len(x), self.k)), np.reshape(S, (len(p), self.k)))
        return np.asarray(z).ravel(), np.asarray(Zs).reshape(len(self.model.algebraics), self.k)

    def run(self, x, Xs, p, S, t0: float, times, U, piece_starts=None) -> Trajectory:
        """Integrate from (x, X_s) at time t0 to each of the n output times (increasing, > t0).

        U: the model's inputs over each interval (n, nu), or one row for all; piece_starts: the
        time each interval's supply piece began (n,), default t0 (the supply is voltage +
        voltage_rate * (t - piece start)). x (nx,), Xs (nx, k), S (n_p, k) the seeds. Starts from
        consistent algebraics. A steady state (time-invariant inputs, every residual of the
        augmented DAE zero) is returned as it is, without starting SUNDIALS.
        """
        times = np.asarray(times, dtype=float).ravel()
        n = len(times)
        lengths = np.diff(np.r_[t0, times])
        if n == 0 or not np.all(lengths > 0) or not np.all(np.isfinite(times)):
            raise ParameterError("times must be finite, increasing and after t0")
        x, p = np.asarray(x, dtype=float), np.asarray(p, dtype=float)
        U = np.broadcast_to(np.asarray(U, dtype=float), (n, len(self.model.inputs)))
        starts = np.broadcast_to(np.asarray(t0 if piece_starts is None else piece_starts, dtype=float), (n,))
        Xs, S = np.reshape(Xs, (len(x), self.k)), np.reshape(S, (len(p), self.k))
        z, Zs = self.consistent_start(t0 - starts[0], x, Xs, U[0], p, S)
        nx = len(x)
        xa = np.r_[x, t0, np.r_[Xs, np.zeros((1, self.k))].ravel(order="F")]
        za, pa = np.r_[z, Zs.ravel(order="F")], np.r_[p, S.ravel(order="F")]
        Ua = np.column_stack([U, n * _even(lengths), starts])
        self.stats["calls"] += 1
        if np.all(U[0] == U) and self.model.is_time_invariant(U[0]):
            res = self._residual(t=0.0, x=xa, z=za, u=Ua[0], p=pa)
            if not np.any(np.asarray(res["ode"])[:nx]) and not np.any(np.asarray(res["ode"])[nx + 1:]) \
                    and not np.any(np.asarray(res["alg"])):
                return _hold(x, Xs, z, Zs, n)
        call = self._integrator(n)
        try:
            steps = call(xa, za, Ua, pa)
        except RuntimeError as exc:
            h = times[-1] - t0
            raise SimulationError(_time_reached(str(exc), t0, h), "idas",
                                  "sensitivity integration failed: " + _solver_message(str(exc), str(exc), t0, h)
                                  ) from None
        self.stats["steps"] += steps
        out = call.trajectory()
        finite = np.all(np.isfinite(out.X), axis=1) & np.all(np.isfinite(out.XS), axis=(1, 2))
        if not finite[-1]:
            raise SimulationError(times[int(np.argmin(finite))], "idas",
                                  "the solution or its sensitivities became NaN or infinite")
        return out


def _even(lengths: np.ndarray) -> np.ndarray:
    """Interval lengths with round-off removed: a length within 1e-9 of the one before it is made
    equal to it, so CasADi (which restarts IDAS wherever an input changes) sees no change there."""
    out = lengths.copy()
    for i in range(1, len(out)):
        if abs(out[i] - out[i - 1]) <= 1e-9 * out[i - 1]:
            out[i] = out[i - 1]
    return out


def _hold(x, Xs, z, Zs, n) -> Trajectory:
    return Trajectory(np.tile(x, (n, 1)), np.tile(z, (n, 1)), np.tile(Xs, (n, 1, 1)), np.tile(Zs, (n, 1, 1)))


class _Call:
    """One augmented integrator with numpy buffers in and out (no DM conversion of the
    (k+1)(nx+nz) x n outputs)."""

    def __init__(self, F: ca.Function, model, k: int, n: int):
        self.F, self.n, self.k = F, n, k
        self.nx, self.nz = len(model.states), len(model.algebraics)
        self.buf, self.eval = F.buffer()
        self.args = {name: np.zeros(F.nnz_in(name)) for name in ("x0", "z0", "p", "u")}
        for name, a in self.args.items():
            if a.size:
                self.buf.set_arg(F.index_in(name), memoryview(a))
        self.xf, self.zf = np.zeros(F.nnz_out("xf")), np.zeros(F.nnz_out("zf"))
        self.buf.set_res(F.index_out("xf"), memoryview(self.xf))
        self.buf.set_res(F.index_out("zf"), memoryview(self.zf))

    def __call__(self, xa, za, Ua, pa) -> int:
        a = self.args
        a["x0"][:], a["z0"][:], a["p"][:] = xa, za, pa
        a["u"].reshape(self.n, -1)[:] = Ua
        self.eval()
        return int(self.buf.stats().get("nsteps", 0))

    def trajectory(self) -> Trajectory:
        """The outputs as arrays without the time state (copies: the buffers are reused)."""
        n, k, nx, nz = self.n, self.k, self.nx, self.nz
        xf = self.xf.reshape(n, k + 1, nx + 1)[:, :, :nx]   # column-major (nx_aug, n): a time's values contiguous
        zf = self.zf.reshape(n, k + 1, nz)
        return Trajectory(xf[:, 0].copy(), zf[:, 0].copy(), np.moveaxis(xf[:, 1:], 1, 2).copy(),
                          np.moveaxis(zf[:, 1:], 1, 2).copy())


def balanced_seeds(S: np.ndarray, sizes: np.ndarray, limit: float = 1e8) -> tuple[np.ndarray, np.ndarray]:
    """Seeds whose sensitivities have the size of the states: column j divided by sizes[j].

    sizes: each direction's sensitivity size relative to the states' nominal sizes (``sensitivity_size``
    of a pilot run); a direction with no effect keeps its seed. Returns (scaled seeds, the factors
    that multiply each scaled direction's results back to the original seeds).
    """
    sizes = np.asarray(sizes, dtype=float)
    factors = np.where(sizes > 0, np.clip(sizes, 1.0 / limit, limit), 1.0)
    return S / factors, factors


def sensitivity_size(model, XS: np.ndarray) -> np.ndarray:
    """Largest |X_s| / nominal size over variables (and times) for each direction: XS (..., nx, k)."""
    x_nom, _ = model.nominal_magnitudes()
    k = XS.shape[-1]
    if k == 0 or XS.size == 0:
        return np.zeros(k)
    largest = np.abs(XS.reshape(-1, *XS.shape[-2:])).max(axis=0)      # over times first: (nx, k)
    return (largest / x_nom[:, None]).max(axis=0)


class OutputSensitivities:
    """Chosen outputs y = h(t, x, z, u, p) and their sensitivities h_x X_s + h_z Z_s + h_p S at many
    samples, and their time derivatives at a point. Outputs that are states as they are (the toe
    positions, the current) are read from the trajectory; the others are evaluated by one mapped
    CasADi call."""

    def __init__(self, model, names, directions: int):
        self.model, self.names, self.k = model, list(names), directions
        m = model
        self._states = [(i, m.output_states[n]) for i, n in enumerate(self.names) if n in m.output_states]
        self._derived = [i for i, n in enumerate(self.names) if n not in m.output_states]
        rows = [m.outputs.index(self.names[i]) for i in self._derived]
        t, x, z, u, p = m.t, m.x, m.z, m.u, m.p
        X, Z, S = (ca.SX.sym(name, s.numel(), directions) for name, s in (("X", x), ("Z", z), ("S", p)))
        y = m.output_function(t, x, z, u, p)[rows]
        dy = ca.jtimes(y, ca.vertcat(x, z, p), ca.vertcat(X, Z, S)) if directions else ca.SX(len(rows), 0)
        self._f = ca.Function("output_sensitivities", [t, x, z, u, p, X, Z, S], [y, dy])
        self._mapped: dict[int, ca.Function] = {}
        # time derivative at a point: x' = f(t, x, a(t, x)), and the outputs as functions of (t, x) alone
        rows = [m.outputs.index(n) for n in self.names]
        tm, xm, um, pm = (ca.MX.sym(name, s.numel()) for name, s in (("t", t), ("x", x), ("u", u), ("p", p)))
        a = m.acceleration_function(tm, xm, um, pm)
        xdot = m.dae_function(tm, xm, a, um, pm)[0]
        ym = m.output_function(tm, xm, a, um, pm)[rows]
        self._rate = ca.Function("output_rates", [tm, xm, um, pm], [ca.jtimes(ym, ca.vertcat(tm, xm),
                                                                              ca.vertcat(1, xdot))])

    def __call__(self, t, traj: Trajectory, U, p, S) -> tuple[np.ndarray, np.ndarray]:
        """y (n, m) and dy (n, m, k) at the trajectory's samples; t: each sample's time within its
        supply piece (n,), U: the inputs there (n, nu) or one row for all."""
        n, k = len(t), self.k
        y, dy = np.empty((n, len(self.names))), np.empty((n, len(self.names), k))
        for i, column in self._states:
            y[:, i], dy[:, i] = traj.X[:, column], traj.XS[:, column]
        if self._derived:
            if n not in self._mapped:
                self._mapped[n] = self._f.map(n, "serial")
            U = np.broadcast_to(np.asarray(U, dtype=float), (n, len(self.model.inputs)))
            nx, nz = traj.X.shape[1], traj.Z.shape[1]
            XS = np.moveaxis(traj.XS, 0, 1).reshape(nx, n * k)     # sample i's (nx, k) block in columns i k ..
            ZS = np.moveaxis(traj.ZS, 0, 1).reshape(nz, n * k)
            yd, dyd = self._mapped[n](np.asarray(t, dtype=float)[None, :], traj.X.T, traj.Z.T, U.T, p, XS, ZS,
                                      np.reshape(S, (len(p), k)))
            y[:, self._derived] = np.asarray(yd).T
            if k:
                dy[:, self._derived] = np.asarray(dyd).reshape(len(self._derived), n, k).transpose(1, 0, 2)
        return y, dy

    def rates(self, t: float, x, u, p) -> np.ndarray:
        """dy/dt of the outputs at one point (x' from the DAE, z' from the accelerations)."""
        return np.asarray(self._rate(t, x, u, p)).ravel()
