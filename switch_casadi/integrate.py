"""SUNDIALS integration of a SwitchModel on output grids, with no Python in the inner loop.

CasADi integrators have their output grid fixed when they are built, and restart whenever
a piecewise-constant input changes. So one integrator is built per number of output
intervals n, over normalised time tau in [0, 1] with the interval length h as an extra
parameter: x' = h f(h tau, ...). Any stretch of a uniform grid is then covered by calls of a
few sizes (call_size: powers of two up to CALL_STEP, then multiples of CALL_STEP up to
MAX_CHUNK), each integrator built once, and inputs stay constant within each call.

What keeps a throw cheap (benchmarks/bench_throw.py and bench_peers.py measure each of these;
docs/performance.md has the numbers):

* compiled=True: IDAS driven from C with KLU (native.py: a whole call in one C function, the
  samples by IDAS's interpolation) where SUNDIALS is installed; else CasADi's IDAS on compiled
  code (compiled.py: the library holds the residual and the Jacobian blocks under the names
  CasADi looks up, "daeF" and "jacF", so no MX wrapper runs per Newton matrix);
* calls as long as the consumer needs: every call restarts IDAS at order 1 with a tiny step
  (many early steps with a new Jacobian and LU), so a consumer that knows when it will
  decide next (the supervisor's predicted cut-off, ``horizon``) gets one call up to just
  past it; a stretch that runs to the end is done in one call past the end, the samples
  beyond it dropped; one-sample calls (to an event time) start with a tenth of their length;
* arrays go in and out through CasADi function buffers, and the integrator writes the
  samples straight into the caller's arrays (``out``, ``space``): no stacking, no copies;
* the algebraic equations 0 = M a + C v + K q - F are divided row by row by their largest
  coefficient, so the sparse LU's partial pivoting keeps the diagonal pivots of the banded
  iteration matrix instead of picking the stiffness entries (which grow as N^3 and fill the
  factors in); in the natural order (interleaved blade DOFs keep the stretcher bars inside
  the band) the factors then stay close to the matrix's own size, linear in N;
* a steady state of time-invariant inputs (the switch at rest before the voltage step) is
  returned as it is, without starting SUNDIALS: the exact solution is constant;
* outputs affine in the state (a toe gap, node deflections) are evaluated in numpy
  (AffineEvaluator), the others block by block through one mapped CasADi function.

What SUNDIALS prints during a call (in normalised time) is collected and turned into real
time: into the SimulationError of a failed call, or a warning of the ``switch_casadi.integrate``
logger otherwise.

The energy terms of the balance (model.powers) ride along as SUNDIALS quadratures: integrated
with the states on the solver's own steps (not a trapezoid over the output grid), written on the
output grid like the states. By default (energy="controlled") they are in IDAS's error test,
with rtol and an absolute tolerance of atol * ENERGY_NOMINAL: the BDF formulas do not conserve
quadratic energies, so without that test the terms carry errors several times the states' own
(over 1e-4 of the supply at rtol = 1e-6 in some throws); energy="uncontrolled" integrates them
without the test (no extra steps; at rtol = 1e-3 the balance is then about 2 % out) and
energy="off" not at all.

Absolute tolerances are per variable: ``atol`` times each state's nominal size. The
accelerations are excluded from IDAS's error test (suppress_algebraic), but their weights still
decide when a Newton iteration has converged; each of them is computed from its equation of
motion, whose terms (K q, up to K_ij q_j ~ 1e8 N at 160 elements) cancel to a net force, so it
carries a rounding error of about eps * sum_j |K_ij| q_j / M_ii. Below that no Newton iteration
can converge (IDA_CONV_FAIL at the voltage step, or a step size that collapses until
IDA_TOO_MUCH_WORK), so an acceleration's absolute tolerance is never below ten times the
rounding error of its own equation (``absolute_tolerances``). This loosens nothing the
solution's accuracy depends on: the differential states keep atol times their nominal sizes.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import math
import re
import sys
import threading
import time
import weakref
from contextlib import contextmanager
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from . import compiled as compiled_code
from . import model_cache, native
from .errors import ParameterError, SimulationError

if TYPE_CHECKING:
    from collections.abc import Iterator

    from .model import SwitchModel

log = logging.getLogger(__name__)

SOLVERS = ("idas", "cvodes")
MAX_CHUNK = 4096
CALL_STEP = 128
SHORT_CALL_FIRST_STEP = 0.1   # of a one-sample call's length at rtol = 1e-3 (a restart: often in stiff contact)
# of a call's length: the first steps of a call retried after a failed start, in turn (1e-12: a start far from
# equilibrium, e.g. a reverse throw from the normal end position, whose blades accelerate at once)
RETRY_FIRST_STEPS = (1e-6, 1e-12)
RETRIED_FAILURES = ("IDA_CONV_FAIL", "IDA_ERR_FAIL", "CV_CONV_FAILURE", "CV_ERR_FAILURE")
EVENT_FIRST_STEP = 1.0   # the same for a step to an event (from a sample on a smooth stretch: one step)
SAMPLE_BLOCK = 64   # samples per mapped evaluation: larger blocks take longer to build and gain little
ROUNDING_MARGIN = 10.0   # an acceleration's absolute tolerance is at least this many times its rounding error
EVENT_ITERATIONS = 8     # steps to an event time (locate) before giving up
ENERGY_NOMINAL = 10.0    # J: the energy terms' absolute tolerance is atol times this
ENERGY_MODES = ("controlled", "uncontrolled", "off")
DRIVERS = ("auto", "idas-klu", "casadi")
EVENT_ACCEPT = 2e-5      # s: a correction this small from the step's own state is final (see locate)
# CasADi's cumulative timers of an integrator -> names in Integrator.stats (per-call shares summed)
_TIMERS = {"n_call_daeF": "residual_evals", "t_wall_daeF": "residual_s",
           "n_call_jacF": "jacobian_evals", "t_wall_jacF": "jacobian_s"}
_EVALUATORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _serialised(method):
    """The method under its object's lock: the CasADi buffers it fills and evaluates are the object's
    own, so a second thread would overwrite the first's inputs and results inside the call."""
    @functools.wraps(method)
    def locked(self, *args, **kwargs):
        with self._lock:
            return method(self, *args, **kwargs)
    return locked


# the per-model caches (Integrator.shared, sample_evaluator, the algebraic Jacobians), even when raced;
# re-entrant: a shared Integrator is built under it and reads the Jacobians' cache
_SHARED_LOCK = threading.RLock()
_ALGEBRAIC_JACOBIANS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def check_tolerances(rtol, atol) -> None:
    """Refuse tolerances outside (0, 1), naming which."""
    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (isinstance(value, int | float) and 0 < value < 1):
            raise ParameterError(f"{name} = {value!r} must be a number in (0, 1)")


class Integrator:
    """Integrates a model over stretches of time with constant inputs (idas or cvodes).

    rtol, atol: relative and absolute tolerances (atol relative to each variable's nominal
    size); options: CasADi integrator options on top; compiled: the DAE as generated C (idas);
    energy: how the energy terms are integrated ("controlled", "uncontrolled", "off": module doc).
    driver: who drives IDAS on the compiled DAE. "auto": IDAS with KLU from C (native.py: the same DAE,
    tolerances and error test, without CasADi's loop) where SUNDIALS' libraries are installed and no
    options are given, else CasADi's integrator; "idas-klu" insists on the former, "casadi" the latter.
    The attribute ``driver`` says which one runs, compile_status why.
    Safe to share between threads: each call reuses the same input and output buffers, so calls
    from several threads take turns (a lock). CasADi releases Python's GIL during a call, so
    threads with an Integrator each run side by side (docs/performance.md, Threads).
    """

    @classmethod
    def shared(cls, model: SwitchModel, solver: str = "idas", rtol: float = 1e-6, atol: float = 1e-6) -> Integrator:
        """The Integrator of these settings that every caller in this thread without one of its own
        shares, kept with the model: built on first use (about 0.25 s at 20 elements), its CasADi
        integrators then serve every later throw. One per thread, so that threads throw side by side
        instead of taking turns (see the class doc)."""
        with _SHARED_LOCK:
            shared = vars(model).setdefault("_shared_integrators", {})
            key = (solver, rtol, atol, threading.get_ident())
            if key not in shared:
                shared[key] = cls(model, solver, rtol, atol)
            return shared[key]

    def __init__(self, model: SwitchModel, solver: str = "idas", rtol: float = 1e-6, atol: float = 1e-6,
                 options: dict | None = None, compiled: bool = False, energy: str = "controlled",
                 driver: str = "auto") -> None:
        if solver not in SOLVERS:
            raise ParameterError(f"solver = {solver!r} is not available; allowed: {', '.join(SOLVERS)}")
        check_tolerances(rtol, atol)
        if options is not None and not (isinstance(options, dict) and all(isinstance(k, str) for k in options)):
            raise ParameterError(f"options = {options!r} must be a dict of CasADi {solver} options by name")
        self.model, self.solver, self.rtol, self.atol = model, solver, rtol, atol
        self.options = dict(options or {})
        if energy not in ENERGY_MODES:
            raise ParameterError(f"energy = {energy!r} is not allowed; use one of: {', '.join(ENERGY_MODES)}")
        self.energy_mode = energy
        if driver not in DRIVERS:
            raise ParameterError(f"driver = {driver!r} is not allowed; use one of: {', '.join(DRIVERS)}")
        if driver == "idas-klu" and (not compiled or solver != "idas" or self.options):
            raise ParameterError("driver = 'idas-klu' needs compiled=True, solver 'idas' and no options")
        self.energy = energy != "off"   # the energy terms (model.powers) are integrated as quadratures
        self._lock = threading.RLock()
        self._cache: dict[int, _Call] = {}
        self._absolute_tolerances = None   # computed on first use, once (it differentiates the equations)
        self._rounding = None   # the accelerations' rounding errors, where the DAE's cache entry holds them
        self._dae_key = None   # the content digests of that entry and the model's (idas): what names the library
        self._scaled = self._scaled_dae()
        self._scratch = np.zeros((0, len(model.powers)))
        # compiled: the DAE as generated C (idas only), built once per model structure and cached
        # on disk; without a C compiler it falls back to CasADi's virtual machine (compile_status says)
        self.compiled, self.compile_status, self.compile_s = False, "not asked", 0.0
        self.driver, self._native = "casadi", None
        residual, accelerations = model.dae_function, model.acceleration_function
        if compiled and solver != "idas":
            self.compile_status = "not compiled: compiled code is for idas only"
        elif compiled:
            start = time.perf_counter()
            points = (_renamed(residual, "point_residual"), _renamed(accelerations, "point_accelerations"))
            library = self._native_library(points) if driver != "casadi" and not self.options else None
            if library is None:
                library, status = compiled_dae(self._scaled, self._dae_key, points)
                self.compile_status = "; ".join(x for x in (status, self.compile_status) if x != "not asked")
                if library is not None:
                    self._scaled = library["switch_dae"]
            if library is not None:
                self._cache.clear()   # integrators built on the virtual machine's DAE
                self.compiled = True
                residual, accelerations = library["point_residual"], library["point_accelerations"]
            self.compile_s = time.perf_counter() - start
        if driver == "idas-klu" and self._native is None:
            raise ParameterError(f"driver = 'idas-klu' is not available: {self.compile_status}")
        self._residual = PointEvaluator(residual)
        self._accelerations = PointEvaluator(accelerations)
        self._events = PointEvaluator(model.event_function)
        # calls, steps, build_s; time inside SUNDIALS (solver_s) and in the residual and
        # Jacobian evaluations it made (residual_s, jacobian_s, with their counts)
        self.stats = {"calls": 0, "steps": 0, "build_s": 0.0, "solver_s": 0.0}
        self._step_log = None
        if self.options:
            self._check_options()

    @contextmanager
    def step_ends(self) -> Iterator[list[float]]:
        """The times (s) at which the integrator's steps end, in every call made within the block, in
        order: where an integration spends its steps. Only the IDAS+KLU driver reports them."""
        if self._native is None:
            raise ParameterError(f"step_ends needs the IDAS+KLU driver; this integrator's is {self.driver!r}")
        with self._lock:
            self._step_log = []
            self._native.record_steps(True)
        try:
            yield self._step_log
        finally:
            with self._lock:
                self._native.record_steps(False)
                self._step_log = None

    def _native_library(self, points: tuple[ca.Function, ...]) -> dict | None:
        """The C driver (native.py) with the point functions compiled beside it, as {name: Function}, its
        Solver set up; or None (compile_status says why) and CasADi's IDAS is to drive the compiled DAE."""
        built, status = native.build(self._scaled, _content_key(self._dae_key, self._scaled, points), points)
        if built is None:
            self.compile_status = f"CasADi's IDAS drives it (the IDAS+KLU driver: {status})"
            return None
        lib, functions = built
        self._native = native.Solver(lib, self._scaled, self.rtol, self.absolute_tolerances(), self.energy_mode,
                                     self.atol * ENERGY_NOMINAL)
        self.driver, self.compile_status = "idas-klu", f"IDAS+KLU driver {status}"
        return functions

    def _check_options(self) -> None:
        """Options CasADi does not know, or of the wrong type, are bad input now rather than a
        solver failure at the first throw: building the one-sample integrator (which events
        need anyway) makes CasADi check them."""
        try:
            self._call(1)
        except RuntimeError as exc:
            raise ParameterError(_option_error(str(exc), self.solver, self.options)) from None

    def _scaled_dae(self) -> dict:
        m = self.model
        tau, h = ca.SX.sym("tau"), ca.SX.sym("h")
        if self.solver == "idas":
            pe = ca.vertcat(m.p, h)
            # the derived DAE and its row scales come from the cache beside the compiled code (model_cache):
            # derived again only for a new model structure, code or default parameters (the scales' point)
            key = model_cache.structure_key(f"{m.cache_key} energy={self.energy} p={m.parameter_vector().tolist()}",
                                            ("integrate.py",))
            dae, extra, digest = model_cache.expressions("switch_dae", key, (tau, m.x, m.z, m.u, pe),
                                               lambda: self._derive_dae(tau, h))
            self._rounding = np.array(extra["rounding_errors"])
            # what compiled_dae compiles: the DAE's content, the model's functions and this code generating them
            self._dae_key = model_cache.structure_key(f"{digest} {m.functions_digest}", ("integrate.py",))
            return {"t": tau, "x": m.x, "z": m.z, "u": m.u, "p": pe, **dae}
        d = m.ode(quadratures=self.energy)
        hm, taum = ca.MX.sym("h"), ca.MX.sym("tau")
        out = {"t": taum, "x": d["x"], "u": d["u"], "p": ca.vertcat(d["p"], hm)}
        for key in ("ode", "quad"):
            if key in d:
                out[key] = hm * ca.substitute(d[key], d["t"], hm * taum)
        return out

    def _derive_dae(self, tau: ca.SX, h: ca.SX) -> tuple[dict, dict]:
        """IDAS's DAE in normalised time tau with the interval length h as the last parameter, its
        algebraic rows scaled (_row_scales); and each acceleration's rounding error (_rounding_errors)."""
        m = self.model
        ode, alg = m.dae_function(h * tau, m.x, m.z, m.u, m.p)
        out = {"ode": h * ode, "alg": alg * ca.DM(_row_scales(m))}
        if self.energy:
            out["quad"] = h * m.power_function(h * tau, m.x, m.z, m.u, m.p)
        # the element matrices' parameter expressions recur across rows and terms: merged once,
        # the residuals take 44 % fewer operations and the energy terms 33 % (the same values)
        return {k: ca.cse(v) for k, v in out.items()}, {"rounding_errors": _rounding_errors(m).tolist()}

    def absolute_tolerances(self) -> np.ndarray:
        """Per-variable absolute tolerances of (x, z): atol times each nominal size, and for each
        acceleration at least ROUNDING_MARGIN times the rounding error of its equation (module doc).
        Computed once per Integrator: every integrator size it builds needs them, and each computation
        differentiates the equations (the larger part of a warm build's first throw when redone per size)."""
        if self._absolute_tolerances is None:
            x_nom, z_nom = self.model.nominal_magnitudes()
            rounding = ROUNDING_MARGIN * (_rounding_errors(self.model) if self._rounding is None else self._rounding)
            self._absolute_tolerances = np.r_[self.atol * x_nom, np.maximum(self.atol * z_nom, rounding)]
        return self._absolute_tolerances.copy()

    def _call(self, n: int, first_step: float = SHORT_CALL_FIRST_STEP, retry: bool = False) -> _Call | _NativeCall:
        """The call for n output intervals: the C driver's (native.py), or CasADi's integrator (built on first
        use, then cached); first_step and retry: see _first_step."""
        if self._native is not None:
            return _NativeCall(self._native, n, self._first_step(n, first_step, retry) or 0.0)
        return self._casadi_call(n, first_step, retry)

    def _first_step(self, n: int, first_step: float, retry: bool) -> float | None:
        """A call's first step as a fraction of its length, or None for IDAS's own choice. first_step: a
        one-sample call's first step at rtol = 1e-3; with retry, the first step of the call at any tolerance.

        The short calls at events: IDAS's own first step, 1/1000 of the call, then needs ~10 doublings, each
        with a new Jacobian and LU. The first step's error estimate is about h |x'|: the step that passes
        scales with the tolerance, and below rtol = 1e-5 IDAS's own choice is the safer one."""
        if retry:
            return first_step
        if n == 1 and self.rtol > 1e-5:
            return first_step * min(1.0, self.rtol / 1e-3)
        return None

    def _casadi_call(self, n: int, first_step: float = SHORT_CALL_FIRST_STEP, retry: bool = False) -> _Call:
        """CasADi's integrator for n output intervals (built on first use, then cached)."""
        key = n if (first_step, retry) == (SHORT_CALL_FIRST_STEP, False) else (n, first_step, retry)
        if key not in self._cache:
            t0 = time.perf_counter()
            opts = {"reltol": self.rtol, "max_num_steps": native.MAX_STEPS, "linear_solver": "csparse"}
            if self.solver == "idas":
                # z0 is always consistent (inputs enter only the differential equations), and
                # IDACalcIC is what fails first at fine meshes, so it is not called
                opts.update(calc_ic=False, suppress_algebraic=True, abstolv=list(self.absolute_tolerances()))
                if self.energy_mode == "controlled":
                    opts.update(quad_err_con=True, abstol=self.atol * ENERGY_NOMINAL)   # abstol: the quadratures'
            else:  # cvodes takes one absolute tolerance: that of a 0.01-sized variable
                opts.update(abstol=self.atol * 1e-2, quad_err_con=self.energy_mode == "controlled")
            step0 = self._first_step(n, first_step, retry)
            if step0 is not None:
                opts["step0"] = step0
            opts.update(self.options)
            grid = np.arange(1, n + 1) / n
            F = ca.integrator(f"switch_{self.solver}_{n}", self.solver, self._scaled, 0.0, grid, opts)
            self._cache[key] = _Call(F, n)
            self.stats["build_s"] += time.perf_counter() - t0
        return self._cache[key]

    @_serialised
    def consistent_algebraics(self, x: np.ndarray, u: np.ndarray, p: np.ndarray, t: float = 0.0) -> np.ndarray:
        """model.consistent_algebraics through a buffer, compiled with the DAE where it is (restarts
        call it, so it avoids a DM call's conversions)."""
        return self._accelerations(t, x, u, p)[0].copy()

    @_serialised
    def function(self, n: int) -> ca.Function:
        """The CasADi integrator for n output intervals (built on first use, then cached)."""
        return self._casadi_call(n).F

    @property
    def scaled_dae(self) -> dict:
        """The DAE this integrator solves (normalised time, interval length as the last parameter,
        rows scaled), for code that builds its own integrator on the same equations."""
        return self._scaled

    @_serialised
    def run(self, x0, z0, u, p, t0: float, t1: float, n: int, out=None, q0=None):
        """States at the n equally spaced times in (t0, t1], inputs constant; local time starts at 0.

        z0 must be consistent with x0 and u (model.consistent_algebraics); atol is relative to
        each variable's nominal magnitude (model.nominal_magnitudes). out: (X, Z) or (X, Z, Q)
        arrays of n rows to write the result into (C-contiguous), e.g. views of a caller's larger
        buffer; Q receives the energy terms (model.powers, J) integrated from t0, plus q0.

        Returns (X, Z): arrays of shape (n, nx) and (n, nz).
        """
        if self._at_steady_state(x0, z0, u, p):   # every power is zero too (at rest): nothing to build
            X, Z, Q = self._out(n, out)
            self.stats["calls"] += 1
            X[:], Z[:], Q[:] = x0, z0, 0.0 if q0 is None else q0
            return X, Z
        try:
            return self._integrate(self._call(n), x0, z0, u, p, t0, t1, out, q0)
        except SimulationError as failed:
            # IDAS starts every call from x' = 0 and picks its own first step; at tight tolerances in
            # stiff contact, or from a state far from equilibrium, that first step can fail down to
            # hmin in a call that a smaller first step integrates: retried, and if every retry fails
            # the first failure is what is reported
            if not any(name in failed.solver_message for name in RETRIED_FAILURES):
                raise
            for first_step in RETRY_FIRST_STEPS:
                try:
                    return self._integrate(self._call(n, first_step, retry=True), x0, z0, u, p, t0, t1, out, q0)
                except SimulationError:
                    continue
            raise failed from None

    def _integrate(self, call: _Call, x0, z0, u, p, t0: float, t1: float, out=None, q0=None):
        """run() with the given integrator, from a state not at rest."""
        n = call.n
        X, Z, Q = self._out(n, out)
        try:
            with solver_output(self.solver, t0, t1 - t0) as printed:
                stats = call(x0, z0, u, p, t1 - t0, X, Z, Q)
        except native.CallFailedError as exc:
            said = f"{exc.flag}: {_in_real_time(exc.said, t0, t1 - t0)}" if exc.said else exc.flag
            raise SimulationError(t0 + (t1 - t0) * exc.reached, self.solver, said) from None
        except RuntimeError as exc:
            raise SimulationError(_time_reached(printed.text, t0, t1 - t0), self.solver,
                                  _solver_message(str(exc), printed.text, t0, t1 - t0)) from None
        said = stats.pop("said", "")
        ends = stats.pop("step_ends", None)
        if ends is not None and self._step_log is not None:
            self._step_log.extend((t0 + (t1 - t0) * ends).tolist())
        if said:   # what IDAS said in a call that succeeded (the C driver's; CasADi's is in solver_output)
            log.warning("%s: %s", self.solver, _in_real_time(said, t0, t1 - t0))
        if self.solver != "idas":   # cvodes has no algebraic variables: zeros stand in (no output needs them)
            Z[:] = 0.0
        if not self.energy:
            Q[:] = np.nan
        elif q0 is not None and np.any(q0):
            Q += q0
        self.stats["calls"] += 1
        for key, value in stats.items():
            self.stats[key] = self.stats.get(key, 0) + value
        # a NaN that IDAS accepts into its history stays in every later value, so the last row tells
        if not (np.all(np.isfinite(X[-1])) and np.all(np.isfinite(Z[-1]))):
            bad = np.flatnonzero(~(np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(Z), axis=1)))[0]
            raise SimulationError(t0 + (t1 - t0) * bad / n, self.solver, "the solution became NaN or infinite")
        return X, Z

    def _out(self, n: int, out):
        """(X, Z, Q) to write a call of n samples into: the caller's, or new arrays (Q: scratch if not asked)."""
        m = self.model
        if out is None:
            out = (np.empty((n, len(m.states))), np.empty((n, len(m.algebraics))))
        if len(out) == 3:
            return out
        if len(self._scratch) < n:
            self._scratch = np.empty((max(n, 2 * len(self._scratch)), len(m.powers)))
        return (*out, self._scratch[:n])

    @_serialised
    def locate(self, x0, z0, u, p, t0: float, t1: float, signal: str, level: float,
               estimate: float | None = None) -> tuple[float, float]:
        """When event signal ``signal`` (model.event_signals) crosses ``level`` in (t0, t1], and its
        rate there: from the integrator's solution at the event, not from interpolation.

        Starts from the state (x0, z0) at t0 (inputs u hold from t0, local time 0 there) and steps
        to an estimate of the time (default: halfway); from the state there, the signal's value,
        rate and curvature (exact: position, velocity and acceleration are states and algebraic
        variables, see model.event_function) give the correction delta to the crossing by a
        second-order Taylor step. A correction below EVENT_ACCEPT is final (the Taylor error is
        then far below a microsecond, and below 1e-4 of the rate); a larger one moves the estimate
        and the step is repeated from (x0, z0), bisecting the bracket where a Taylor step would
        leave it.
        """
        row = self.model.event_signals.index(signal)
        call = self._call(1, EVENT_FIRST_STEP)
        lo, hi, side, rate = t0, t1, 0.0, 0.0
        t_est = 0.5 * (t0 + t1) if estimate is None else min(max(float(estimate), t0), t1)
        for _ in range(EVENT_ITERATIONS):
            if t_est > t0:
                X, Z = self._integrate(call, x0, z0, u, p, t0, t_est)
                x, z = X[0], Z[0]
            else:
                x, z = x0, z0
            y, rate, curvature = (float(v[row]) for v in self._events(t_est - t0, x, z, u, p))
            delta = _taylor_root(y - level, rate, curvature)
            if abs(delta) <= EVENT_ACCEPT:
                return t_est + delta, rate + curvature * delta
            side = side or math.copysign(1.0, float(self._events(0.0, x0, z0, u, p)[0][row]) - level)
            lo, hi = (t_est, hi) if (y - level) * side > 0 else (lo, t_est)   # the side before the crossing
            t_est = t_est + delta if lo < t_est + delta < hi else 0.5 * (lo + hi)
        return t_est, rate

    def _at_steady_state(self, x0, z0, u, p) -> bool:
        """True if the inputs do not change with time and every DAE residual is exactly zero."""
        if not self.model.is_time_invariant(u):
            return False
        ode, alg = self._residual(0.0, x0, z0, u, p)
        # alg too for cvodes: the zeros it is handed as accelerations are right only at rest
        return not (np.any(ode) or np.any(alg))

    def chunks(self, x0, z0, u, p, t0: float, t1: float, dt: float, space=None, horizon=None, q0=None):
        """Integrate [t0, t1] with outputs on the global grid k*dt and at t1; yields (t, X, Z, Q) chunks.

        u holds at t0 (a voltage ramp continues across chunks). space(n): where the next n rows
        of states, algebraics and energy terms go, as (X, Z, Q) arrays (default: new ones); the
        energy terms run on from q0 (J at t0, default 0). horizon(): the time up to which the
        consumer wants the next chunk (its next decision, e.g. a predicted cut-off), or None for
        as far as one call goes.

        A consumer may stop early (an event): nothing past the chunk it has is computed.
        """
        first = np.floor(t0 / dt + 1e-9) + 1
        grid = np.arange(first, np.ceil(t1 / dt - 1e-9)) * dt
        cuts = np.concatenate([[t0], grid, [t1]])
        k, x, z, q = 0, x0, z0, q0
        while k < len(cuts) - 1:
            spacing = np.diff(cuts[k:k + MAX_CHUNK + 1])
            uniform = int(np.argmax(np.abs(spacing - spacing[0]) > 1e-9 * dt)) or len(spacing)
            until = horizon() if horizon is not None else None
            wanted = uniform if until is None else int(np.clip(np.ceil((until - cuts[k]) / spacing[0] - 1e-9),
                                                               1, uniform))
            u_k = self.model.shift_inputs(u, cuts[k] - t0)
            if k and self.solver == "idas":
                # the interpolated Z[-1] is consistent only to the tolerance, which a tight-tolerance
                # restart (tiny first steps) cannot always repair: restart from exact accelerations
                z = self.consistent_algebraics(x, u_k, p)
            X, Z, Q = self._stretch(x, z, u_k, p, cuts[k], spacing[0], uniform, wanted,
                                    k + uniform == len(cuts) - 1, space, q)
            n = len(X)
            yield cuts[k + 1:k + n + 1], X, Z, Q
            x, z, q = X[-1], Z[-1], Q[-1]
            k += n

    def _stretch(self, x, z, u, p, t0: float, h: float, uniform: int, wanted: int, to_end: bool, space, q0):
        """At least ``wanted`` of the first samples of a uniform stretch t0 + h*(1..uniform), in one call.

        Calls come in a few sizes (call_size), each integrator built once. If the size that covers
        ``wanted`` passes the end of the stretch, it is used only where the stretch ends the
        integration (past the end the inputs simply hold and those samples are dropped; should
        the solver fail there, the largest size within the stretch is used instead).
        """
        nq = len(self.model.powers)
        space = space or (lambda rows: (np.empty((rows, len(x))), np.empty((rows, len(z))), np.empty((rows, nq))))
        n = call_size(wanted)
        if n > uniform and to_end:
            try:
                X, Z, Q = out = space(n)
                self.run(x, z, u, p, t0, t0 + n * h, n, out=out, q0=q0)
                return X[:uniform], Z[:uniform], Q[:uniform]
            except SimulationError:
                pass
        if n > uniform:
            n = call_size(uniform, below=True)
        out = space(n)
        self.run(x, z, u, p, t0, t0 + n * h, n, out=out, q0=q0)
        return out


def call_size(n: int, below: bool = False) -> int:
    """The integrator size for n samples: the smallest of CALL_SIZES >= n (below: the largest <= n).

    Powers of two up to CALL_STEP, then multiples of CALL_STEP up to MAX_CHUNK: a call ends at
    most CALL_STEP - 1 samples past where it is wanted, and at most MAX_CHUNK / CALL_STEP + 7
    integrators are ever built.
    """
    if n <= CALL_STEP:
        power = int(np.log2(n)) if below else int(np.ceil(np.log2(n)))
        return 1 << power
    step = (n // CALL_STEP) if below else -(-n // CALL_STEP)
    return min(step * CALL_STEP, MAX_CHUNK)


class _Call:
    """One cached integrator with its buffers: numpy arrays in and out, no DM conversion."""

    def __init__(self, F: ca.Function, n: int):
        self.F, self.n = F, n
        self.buf, self.eval = F.buffer()
        self.args = {name: np.zeros(F.nnz_in(name)) for name in ("x0", "z0", "p", "u")}
        for name, a in self.args.items():
            if a.size:
                self.buf.set_arg(F.index_in(name), memoryview(a))
        # the outputs written: (index, number of values, which of X, Z, Q) of the states and, where
        # the integrator has them, the algebraics (idas) and the quadratures (energy terms)
        self.outputs = [(F.index_out(name), F.nnz_out(name), k) for k, name in enumerate(("xf", "zf", "qf"))
                        if F.nnz_out(name)]
        self._totals = dict.fromkeys(_TIMERS, 0.0)

    def __call__(self, x0, z0, u, p, h: float, X, Z, Q) -> dict:
        """Integrate over an interval of length h, writing the states into X (n, nx), the
        algebraics into Z and the quadratures into Q; the call's stats. u is held over all n intervals.
        """
        a = self.args
        a["x0"][:] = x0
        a["z0"][:] = np.ravel(z0)[:a["z0"].size]
        a["p"][:-1], a["p"][-1] = p, h
        a["u"].reshape(self.n, -1)[:] = u
        for index, size, k in self.outputs:
            r = (X, Z, Q)[k]
            if r.size != size or not r.flags.c_contiguous:
                raise ValueError(f"out: needs C-contiguous arrays of {self.n} rows")
            self.buf.set_res(index, memoryview(r.reshape(-1)))
        wall = time.perf_counter()
        self.eval()
        return self._stats(time.perf_counter() - wall)

    def _stats(self, wall: float) -> dict:
        """Steps of this call, and its share of CasADi's timers (which add up over calls)."""
        raw = self.buf.stats()
        out = {"steps": int(raw.get("nsteps", 0)), "solver_s": wall}
        for key, name in _TIMERS.items():
            total = raw.get(key, 0.0)
            out[name], self._totals[key] = total - self._totals[key], total
        return out


class _NativeCall:
    """A call of the C driver (native.Solver) with _Call's interface."""

    def __init__(self, solver: native.Solver, n: int, first_step: float):
        self.solver, self.n, self.first_step = solver, n, first_step

    def __call__(self, x0, z0, u, p, h: float, X, Z, Q) -> dict:
        for r, width in ((X, self.solver.nx), (Z, self.solver.nz), (Q, self.solver.nq)):
            if r.shape[:1] != (self.n,) or (width and r.size != self.n * width) or not r.flags.c_contiguous:
                raise ValueError(f"out: needs C-contiguous arrays of {self.n} rows")
        wall = time.perf_counter()
        counts = self.solver.run(x0, z0, u, np.r_[p, h], self.n, self.first_step, X, Z, Q)
        return {**counts, "solver_s": time.perf_counter() - wall}


class PointEvaluator:
    """A CasADi Function at one point through buffers: each call copies the inputs into fixed
    arrays and returns the fixed output arrays (overwritten by the next call; copy to keep)."""

    def __init__(self, f: ca.Function):
        self.buf, self.eval = f.buffer()
        self.args = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
        self.res = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self.args):
            self.buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self.buf.set_res(i, memoryview(r))

    def __call__(self, *inputs) -> list[np.ndarray]:
        for a, value in zip(self.args, inputs, strict=True):
            a[:] = value
        self.eval()
        return self.res


class SampleEvaluator:
    """Evaluates a CasADi Function at many samples (columns) through buffers, block by block.

    per_sample[i] says whether input i has one column per sample (given as a (n, rows)
    array, time down) or is shared by all samples (a vector). Returns each output as an
    array (rows, n). A fixed block size keeps the mapped function small; full blocks are
    read and written in place, the last one is padded by repeating its final sample.
    """

    def __init__(self, f: ca.Function, per_sample: tuple[bool, ...], block: int = SAMPLE_BLOCK):
        if len(per_sample) != f.n_in():
            raise ValueError(f"per_sample needs {f.n_in()} entries for {f.name()}")
        shared = [i for i, s in enumerate(per_sample) if not s]
        block = block if any(per_sample) else 1
        g = f.map(f"{f.name()}_block", "serial", block, shared, []) if block > 1 else f
        if block > 1 and f.is_a("SXFunction"):
            g = g.expand()   # one flat SX function: no per-sample call overhead
        self.block, self.per_sample = block, per_sample
        self.rows_in = [f.nnz_in(i) for i in range(f.n_in())]
        self.rows_out = [f.nnz_out(i) for i in range(f.n_out())]
        self.buf, self.eval = g.buffer()
        self.args = [np.zeros(r * (block if s else 1)) for r, s in zip(self.rows_in, per_sample, strict=True)]
        self.res = [np.zeros(r * block) for r in self.rows_out]
        self._lock = threading.Lock()   # evaluators are shared per model (sample_evaluator)

    @_serialised
    def __call__(self, *inputs) -> list[np.ndarray]:
        cols = [np.ascontiguousarray(a, dtype=float).reshape(-1, r) if s else np.asarray(a, dtype=float).ravel()
                for a, r, s in zip(inputs, self.rows_in, self.per_sample, strict=True)]
        n = max([len(c) for c, s in zip(cols, self.per_sample, strict=True) if s], default=1)
        out = [np.empty((n, r)) for r in self.rows_out]
        for i, (c, s) in enumerate(zip(cols, self.per_sample, strict=True)):
            if not s and self.rows_in[i]:
                self.args[i][:] = c
                self.buf.set_arg(i, memoryview(self.args[i]))
        for k in range(0, n, self.block):
            m = min(self.block, n - k)
            # a full block reads and writes the caller's rows in place; a short one goes through padding
            for i, (c, s) in enumerate(zip(cols, self.per_sample, strict=True)):
                if s and self.rows_in[i]:
                    rows = c[k:k + m]
                    self.buf.set_arg(i, memoryview(rows.reshape(-1) if m == self.block else self._pad(i, rows)))
            for j, o in enumerate(out):
                if self.rows_out[j]:
                    self.buf.set_res(j, memoryview(o[k:k + m].reshape(-1) if m == self.block else self.res[j]))
            self.eval()
            if m < self.block:
                for o, r in zip(out, self.res, strict=True):
                    o[k:k + m] = r.reshape(self.block, -1)[:m]
        return [o.T for o in out]

    def _pad(self, i: int, rows: np.ndarray) -> np.ndarray:
        """Input i's scratch block holding rows, the last one repeated to fill it."""
        view = self.args[i].reshape(self.block, -1)
        view[:len(rows)] = rows
        view[len(rows):] = rows[-1]
        return self.args[i]


class AffineEvaluator:
    """Outputs that are affine in the state x alone, y = C(p) x + d(p) (a toe gap, node
    deflections): evaluated at many samples as a gather and a small product in numpy, not a
    CasADi call per block of samples. Called like a SampleEvaluator."""

    def __init__(self, f: ca.Function, cols: np.ndarray, coefficients: ca.Function):
        self.names = f.name_in()
        self.nx, self.cols = f.nnz_in(self.names.index("x")), cols
        self._splits = np.cumsum([f.nnz_out(i) for i in range(f.n_out())])[:-1]
        self._coefficients = PointEvaluator(coefficients)
        self._p, self._C, self._d = None, None, None   # the coefficients at the last p
        self._lock = threading.Lock()

    @classmethod
    def of(cls, f: ca.Function) -> AffineEvaluator | None:
        """The evaluator for f if its outputs are affine in its input "x" and depend otherwise only
        on "p", else None."""
        if "x" not in f.name_in() or not set(f.name_in()) <= {"t", "x", "z", "u", "p"}:
            return None
        sym = {name: ca.SX.sym(name, f.sparsity_in(name)) for name in f.name_in()}
        y = ca.vertcat(*f.call(sym).values()) if f.n_out() > 1 else f.call(sym)[f.name_out(0)]
        x, p = sym["x"], sym.get("p", ca.SX(0, 1))
        others = [v for name, v in sym.items() if name not in ("x", "p")]
        C = ca.jacobian(y, x)
        if ca.depends_on(C, x) or any(ca.depends_on(y, v) for v in others if v.numel()):
            return None
        cols = np.array(sorted(set(C.sparsity().get_triplet()[1])), dtype=int)
        d = ca.substitute(y, x, ca.SX.zeros(x.shape))
        coefficients = ca.Function(f"{f.name()}_affine", [p], [ca.densify(C[:, list(cols)]), ca.densify(d)])
        return cls(f, cols, coefficients)

    @_serialised
    def __call__(self, *inputs) -> list[np.ndarray]:
        args = dict(zip(self.names, inputs, strict=True))
        X = np.asarray(args["x"], dtype=float).reshape(-1, self.nx)
        p = np.asarray(args.get("p", ()), dtype=float)
        if self._p is None or not np.array_equal(p, self._p):
            C, d = self._coefficients(p)
            # CasADi's dense output is column-major: (rows, cols) read as (cols, rows), transposed
            self._p, self._C, self._d = p.copy(), C.reshape(len(self.cols), -1).T.copy(), d[:, None].copy()
        Y = self._C @ X[:, self.cols].T + self._d
        return np.split(Y, self._splits)


def sample_evaluator(model, function: str, per_sample: tuple[bool, ...],
                     rows: tuple[int, ...] | None = None) -> SampleEvaluator:
    """The model's Function ``function`` (e.g. "output_function") as a SampleEvaluator, cached per model.

    rows: only these rows of its (first) output, e.g. the two signals the supervisor watches;
    the rest of the expression graph is then not evaluated at all.
    """
    with _SHARED_LOCK:
        cache = _EVALUATORS.setdefault(model, {})
        key = (function, per_sample, rows)
        if key not in cache:
            f = getattr(model, function)
            if rows is not None:
                sym = f.sx_in()
                f = ca.Function(f"{f.name()}_rows", sym, [f(*sym)[list(rows)]], f.name_in(), [f.name_out(0)])
            cache[key] = AffineEvaluator.of(f) or SampleEvaluator(f, per_sample)
        return cache[key]


def compiled_dae(dae: dict, key: str, point_functions: tuple[ca.Function, ...] = ()) -> tuple[dict | None, str]:
    """The DAE and the functions IDAS calls, compiled into one CasADi external library, as
    {name: Function} ("switch_dae" and each of point_functions by name), or (None, why not).

    IDAS evaluates CasADi's "daeF" (residuals), "jacF" (the x and z blocks of the Jacobian
    that make its Newton matrix) and, where the DAE has quadratures, "quadF" (the energy
    terms). CasADi looks these up by name in an external's library before deriving them
    itself, so the library holds exactly those, generated from the SX functions CasADi would
    build: the solver then calls flat C, with no MX wrapper around it. point_functions are
    evaluated between calls (accelerations at restarts, the steady-state test), compiled too.
    A compiled integrator gives no parameter sensitivities.

    key: the content digests of the DAE's and the model's cache entries (model_cache: the
    serialised expressions the DAE and the point functions are made of; parameters are inputs,
    not constants) with the text of the code that makes functions of them (model.py, this file):
    it names the library, so a second process, or
    another Integrator of the same model, loads it from the cache (compiled.py) instead of
    generating and compiling C again, without serialising the functions to find it.
    """
    oracle = _oracle(dae)

    def functions():
        probe = ca.integrator("switch_dae_probe", "idas", dae, 0.0, [1.0], {"calc_ic": False})
        quad = (probe.get_function("quadF"),) if dae.get("quad") is not None else ()   # the energy terms
        return (oracle, probe.get_function("daeF"), probe.get_function("jacF"), *quad, *point_functions)

    return compiled_code.library("switch_dae", _content_key(key, dae, point_functions).encode(), functions,
                                 [oracle.name(), *(f.name() for f in point_functions)])


def _oracle(dae: dict) -> ca.Function:
    return ca.Function("switch_dae", [dae[k] for k in ca.dyn_in()], [dae.get(k, ca.SX(0, 1)) for k in ca.dyn_out()],
                       ca.dyn_in(), ca.dyn_out())


def _content_key(key: str, dae: dict, point_functions: tuple[ca.Function, ...]) -> str:
    """What names a library of the DAE and the point functions: key, and where there are no cache entries
    (a mutation run: one source text, many mutants) the functions' serialised content too."""
    if model_cache.enabled():
        return key
    content = "".join(f.serialize() for f in (_oracle(dae), *point_functions))
    return f"{key} {hashlib.sha256(content.encode()).hexdigest()}"


def _renamed(f: ca.Function, name: str) -> ca.Function:
    """f under another name (the model's functions share names with the DAE's)."""
    sym = f.mx_in() if f.is_a("MXFunction") else f.sx_in()
    return ca.Function(name, sym, f.call(sym), f.name_in(), f.name_out())


def _taylor_root(g: float, rate: float, curvature: float) -> float:
    """The root nearest 0 of g + rate d + curvature d^2 / 2 (the linear one if the quadratic has none)."""
    if rate == 0:
        return math.inf
    disc = rate**2 - 2 * g * curvature
    if disc < 0:
        return -g / rate
    return -2 * g / (rate + math.copysign(math.sqrt(disc), rate))


def _algebraic_jacobians(model) -> tuple[np.ndarray, np.ndarray]:
    """|d alg / d x| and |d alg / d z| of the algebraic equations at rest with the default parameters
    (dense): what the row scales and the rounding errors are read from, derived once per model (the
    differentiation is the slow part of building an Integrator)."""
    with _SHARED_LOCK:
        if model not in _ALGEBRAIC_JACOBIANS:
            _, alg = model.dae_function(model.t, model.x, model.z, model.u, model.p)
            jac = ca.Function("alg_jac", [model.x, model.z, model.p],
                              [ca.jacobian(alg, model.x), ca.jacobian(alg, model.z)])
            _ALGEBRAIC_JACOBIANS[model] = tuple(np.abs(np.array(J)) for J in jac(
                model.rest_state(), np.zeros(len(model.algebraics)), model.parameter_vector()))
        return _ALGEBRAIC_JACOBIANS[model]


def _rounding_errors(model) -> np.ndarray:
    """The rounding error of each acceleration computed from its equation of motion at the nominal
    state sizes: eps * sum_j |g_x|_ij x_nom_j / |g_z|_ii (default parameters, at rest)."""
    Jx, Jz = _algebraic_jacobians(model)
    x_nom, _ = model.nominal_magnitudes()
    return np.finfo(float).eps * (Jx @ x_nom) / np.diag(Jz)


def _row_scales(model) -> np.ndarray:
    """1 / the largest |coefficient| of each algebraic equation in x, at rest with the default parameters.

    Dividing an equation by a constant changes neither its solution nor the error test (IDAS
    weighs the variables, not the residuals); it only balances the iteration matrix's rows.
    """
    biggest = _algebraic_jacobians(model)[0].max(axis=1)
    return np.where(biggest > 0, 1.0 / np.where(biggest > 0, biggest, 1.0), 1.0)


_OPTION_TYPES = {"OT_INT": "a whole number", "OT_DOUBLE": "a number", "OT_BOOL": "true or false",
                 "OT_STRING": "a string", "OT_DOUBLEVECTOR": "a list of numbers", "OT_INTVECTOR": "a list of whole "
                 "numbers", "OT_DICT": "a dict", "OT_STRINGVECTOR": "a list of strings"}


def _option_error(error: str, solver: str, options: dict) -> str:
    """CasADi's complaint about an integrator option, as one line naming the option and what is allowed."""
    where = f"see casadi.doc_integrator({solver!r}) for the allowed options"
    unknown = re.search(r"Unknown option: (\S+)", error)
    if unknown:
        close = re.findall(r'^> "(\w+)"', error, re.M)
        hint = f" (close: {', '.join(close)})" if close else ""
        return f"options: {unknown.group(1)!r} is not an option of {solver}{hint}; {where}"
    illegal = re.search(r"Illegal type for (\w+): (\w+) cannot be cast to (\w+)", error)
    if illegal:
        name, _, wanted = illegal.groups()
        return (f"options[{name!r}] = {options.get(name)!r}: {solver} needs "
                f"{_OPTION_TYPES.get(wanted, wanted)} there; {where}")
    lines = [ln.strip() for ln in error.splitlines() if ln.strip()]
    return f"options {options!r} are not accepted by {solver}: {lines[-1] if lines else error}"


class _SolverOutput:
    """What SUNDIALS prints during the calls of one thread: CasADi writes it to Python's
    sys.stderr, which a router stands in for while any thread is inside a call."""

    lock = threading.Lock()
    router = None

    def __init__(self):
        self.parts: list[str] = []

    @property
    def text(self) -> str:
        return "".join(self.parts)


class _StderrRouter:
    """sys.stderr while solver calls run: a thread's writes go to its _SolverOutput if it has one."""

    def __init__(self, target):
        self.target, self.outputs = target, {}

    def write(self, text: str) -> int:
        output = self.outputs.get(threading.get_ident())
        if output is None:
            return self.target.write(text) if self.target is not None else len(text)
        output.parts.append(text)
        return len(text)

    def __getattr__(self, name):
        return getattr(self.target, name)


@contextmanager
def solver_output(solver: str, t0: float, h: float):
    """Collect what the solver prints in this thread during the block; a message printed by
    a call that then succeeded is logged as a warning, in real time (t0 + h tau)."""
    output, me = _SolverOutput(), threading.get_ident()
    with _SolverOutput.lock:
        if _SolverOutput.router is None:
            _SolverOutput.router = sys.stderr = _StderrRouter(sys.stderr)
        _SolverOutput.router.outputs[me] = output
    failed = True
    try:
        yield output
        failed = False
    finally:
        with _SolverOutput.lock:
            router = _SolverOutput.router
            del router.outputs[me]
            if not router.outputs:
                if sys.stderr is router:
                    sys.stderr = router.target
                _SolverOutput.router = None
        if output.parts and not failed:
            log.warning("%s: %s", solver, _in_real_time(output.text, t0, h))


def _solver_message(error: str, printed: str, t0: float, h: float) -> str:
    """One message: the SUNDIALS return flag of a CasADi error (e.g. 'IDASolve returned
    "IDA_ERR_FAIL"') and what SUNDIALS printed about it, its times in seconds."""
    lines = [ln.strip() for ln in error.splitlines() if ln.strip()]
    flag = next((m.group(1) for ln in lines if (m := re.search(r"(\w+ returned .*?)(\. Consult.*)?$", ln))),
                lines[-1] if lines else error)
    said = [ln.strip() for ln in printed.splitlines() if ln.strip()]
    return f"{flag}: {_in_real_time(said[-1], t0, h)}" if said else flag


def _in_real_time(text: str, t0: float, h: float) -> str:
    """SUNDIALS' message with its normalised time tau and step read as seconds (t0 + h tau, h dtau)."""
    text = _NUMBER_AFTER["t"].sub(lambda m: f"t = {t0 + h * float(m.group(1)):.6g} s", text.strip())
    text = _NUMBER_AFTER["h"].sub(lambda m: f"h = {h * float(m.group(1)):.3g} s", text)
    text = re.sub(r",(\s*,)+", ",", text).rstrip(".").replace("mxstep", "max_num_steps")
    return text[:1].lower() + text[1:]


def _time_reached(printed: str, t0: float, h: float) -> float:
    """The absolute time the solver reached, from its last 'At t = tau' (t0 + h tau), else t0."""
    found = list(_NUMBER_AFTER["t"].finditer(printed))
    return t0 + h * float(found[-1].group(1)) if found else t0


# "t = 2.97e-06", "h = 1.2e-12" in SUNDIALS' messages (a float literal after the name)
_NUMBER_AFTER = {name: re.compile(rf"\b{name}\s*=\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)") for name in "th"}
