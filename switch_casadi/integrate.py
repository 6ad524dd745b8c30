"""SUNDIALS integration of a SwitchModel on output grids, with no Python in the inner loop.

CasADi integrators have their output grid fixed when they are built, and restart whenever
a piecewise-constant input changes. So one integrator is built per number of output
intervals n (powers of two), over normalised time tau in [0, 1] with the interval length h
as an extra parameter: x' = h f(h tau, ...). Any stretch of a uniform grid is then covered by
a few cached integrators, and inputs stay constant within each call.
"""

from __future__ import annotations

import re
import time

import casadi as ca
import numpy as np

from .errors import ParameterError, SimulationError

SOLVERS = ("idas", "cvodes")
MAX_CHUNK = 256


class Integrator:
    """Integrates a model over stretches of time with constant inputs (idas or cvodes)."""

    def __init__(self, model, solver: str = "idas", rtol: float = 1e-6, atol: float = 1e-6,
                 options: dict | None = None):
        if solver not in SOLVERS:
            raise ParameterError(f"solver = {solver!r} is not available; allowed: {', '.join(SOLVERS)}")
        for name, value in (("rtol", rtol), ("atol", atol)):
            if not (isinstance(value, int | float) and 0 < value < 1):
                raise ParameterError(f"{name} = {value!r} must be a number in (0, 1)")
        self.model, self.solver, self.rtol, self.atol = model, solver, rtol, atol
        self.options = dict(options or {})
        self._cache: dict[int, ca.Function] = {}
        self._scaled = self._scaled_dae()
        self.stats = {"calls": 0, "steps": 0, "build_s": 0.0}

    def _scaled_dae(self) -> dict:
        m = self.model
        tau, h = ca.SX.sym("tau"), ca.SX.sym("h")
        if self.solver == "idas":
            ode, alg = m.dae_function(h * tau, m.x, m.z, m.u, m.p)
            return {"t": tau, "x": m.x, "z": m.z, "u": m.u, "p": ca.vertcat(m.p, h), "ode": h * ode, "alg": alg}
        d = m.ode()
        hm, taum = ca.MX.sym("h"), ca.MX.sym("tau")
        ode = ca.substitute(d["ode"], d["t"], hm * taum)
        return {"t": taum, "x": d["x"], "u": d["u"], "p": ca.vertcat(d["p"], hm), "ode": hm * ode}

    def _function(self, n: int) -> ca.Function:
        if n not in self._cache:
            t0 = time.perf_counter()
            x_nom, z_nom = self.model.nominal_magnitudes()
            opts = {"reltol": self.rtol, "max_num_steps": 200000, "linear_solver": "csparse"}
            if self.solver == "idas":
                # z0 is always consistent (inputs enter only the differential equations), and
                # IDACalcIC is what fails first at fine meshes, so it is not called
                opts.update(calc_ic=False, suppress_algebraic=True, abstolv=list(self.atol * np.r_[x_nom, z_nom]))
            else:  # cvodes takes one absolute tolerance: that of a 0.01-sized variable
                opts.update(abstol=self.atol * 1e-2)
            opts.update(self.options)
            grid = np.arange(1, n + 1) / n
            self._cache[n] = ca.integrator(f"switch_{self.solver}_{n}", self.solver, self._scaled, 0.0, grid, opts)
            self.stats["build_s"] += time.perf_counter() - t0
        return self._cache[n]

    def run(self, x0, z0, u, p, t0: float, t1: float, n: int):
        """States at the n equally spaced times in (t0, t1], inputs constant; local time starts at 0.

        z0 must be consistent with x0 and u (model.consistent_algebraics); atol is relative to
        each variable's nominal magnitude (model.nominal_magnitudes).

        Returns (X, Z): arrays of shape (n, nx) and (n, nz).
        """
        F = self._function(n)
        args = {"x0": x0, "u": u, "p": np.concatenate([p, [t1 - t0]])}
        if self.solver == "idas":
            args["z0"] = z0
        try:
            out = F(**args)
        except RuntimeError as exc:
            raise SimulationError(_time_reached(str(exc), t0, t1 - t0), self.solver, _solver_message(str(exc))) \
                from None
        X = np.asarray(out["xf"]).T
        # cvodes has no algebraic variables: zeros stand in (no output depends on them)
        Z = np.asarray(out["zf"]).T if self.solver == "idas" else np.zeros((n, len(self.model.algebraics)))
        self.stats["calls"] += 1
        self.stats["steps"] += int(F.stats().get("nsteps", 0))
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Z))):
            bad = np.flatnonzero(~np.all(np.isfinite(X), axis=1))[0]
            raise SimulationError(t0 + (t1 - t0) * bad / n, self.solver, "the solution became NaN or infinite")
        return X, Z

    def chunks(self, x0, z0, u, p, t0: float, t1: float, dt: float):
        """Integrate [t0, t1] with outputs on the global grid k*dt and at t1; yields (t, X, Z) chunks.

        u holds at t0 (a voltage ramp continues across chunks).

        A consumer may stop early (an event): nothing past the chunk it has is computed.
        """
        first = np.floor(t0 / dt + 1e-9) + 1
        grid = np.arange(first, np.ceil(t1 / dt - 1e-9)) * dt
        cuts = np.concatenate([[t0], grid, [t1]])
        k, x, z = 0, x0, z0
        while k < len(cuts) - 1:
            spacing = np.diff(cuts[k:k + MAX_CHUNK + 1])
            uniform = int(np.argmax(np.abs(spacing - spacing[0]) > 1e-9 * dt)) or len(spacing)
            n = 1 << int(np.log2(uniform))
            X, Z = self.run(x, z, self.model.shift_inputs(u, cuts[k] - t0), p, cuts[k], cuts[k + n], n)
            yield cuts[k + 1:k + n + 1], X, Z
            x, z = X[-1], Z[-1]
            k += n


def _solver_message(text: str) -> str:
    """The SUNDIALS line of a CasADi error (e.g. 'IDASolve returned "IDA_ERR_FAIL"')."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    for ln in lines:
        match = re.search(r"(\w+ returned .*?)(\. Consult.*)?$", ln)
        if match:
            return match.group(1)
    return lines[-1] if lines else text


def _time_reached(text: str, t0: float, h: float) -> float:
    """The absolute time the solver reached: its normalised time tau maps to t0 + h*tau."""
    match = re.search(r"t\s*=\s*([0-9.eE+-]+)", text)
    if match:
        try:
            return t0 + h * float(match.group(1))
        except ValueError:
            pass
    return t0
