"""SUNDIALS integration of a SwitchModel on output grids, with no Python in the inner loop.

CasADi integrators have their output grid fixed when they are built, and restart whenever
a piecewise-constant input changes. So one integrator is built per number of output
intervals n, over normalised time tau in [0, 1] with the interval length h as an extra
parameter: x' = h f(h tau, ...). Any stretch of a uniform grid is then covered by a few
cached integrators (long stretches in chunks of MAX_CHUNK samples, the rest in powers of
two), and inputs stay constant within each call.

What keeps a throw cheap (benchmarks/bench_throw.py measures it):

* long calls: every call restarts IDAS at order 1 with a tiny step (about 20 extra steps),
  so chunks are up to MAX_CHUNK = 4096 samples; a consumer that stops at an event (the
  supervisor's cut-off) wastes at most the rest of one chunk, which costs less than the
  restarts of shorter chunks (234 steps per default throw against 379 with 512 samples);
  a stretch that runs to the end is done in one call of the next power of two;
* arrays go in and out through CasADi function buffers, not DM conversions;
* the algebraic equations 0 = M a + C v + K q - F are divided row by row by their largest
  coefficient, so the sparse LU's partial pivoting keeps the diagonal pivots of the banded
  iteration matrix instead of picking the stiffness entries (which grow as N^3 and filled
  the factors in: a solve cost ten times more at 160 elements than at 80 before this);
* a steady state of time-invariant inputs (the switch at rest before the voltage step) is
  returned as it is, without starting SUNDIALS: the exact solution is constant;
* optionally (compiled=True) the DAE and its Jacobian run as generated C, compiled once per
  model structure and cached on disk (compiled_dae): the residuals cost a fifth.
"""

from __future__ import annotations

import hashlib
import os
import re
import shutil
import subprocess
import tempfile
import time
import weakref
from pathlib import Path

import casadi as ca
import numpy as np

from .errors import ParameterError, SimulationError

SOLVERS = ("idas", "cvodes")
MAX_CHUNK = 4096
SAMPLE_BLOCK = 256
# CasADi's cumulative timers of an integrator -> names in Integrator.stats (per-call shares summed)
_TIMERS = {"n_call_daeF": "residual_evals", "t_wall_daeF": "residual_s",
           "n_call_jacF": "jacobian_evals", "t_wall_jacF": "jacobian_s"}
_EVALUATORS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_COMPILE_FLAGS = ("-O1", "-fPIC", "-shared")   # -O1: most of -O2's speed for a fraction of its compile time
_JACOBIAN_VERSION = "xz-blocks-1"               # bump when _state_jacobian changes what it generates


class Integrator:
    """Integrates a model over stretches of time with constant inputs (idas or cvodes).

    Not thread-safe: each call reuses the same input and output buffers (use one Integrator
    per thread or process).
    """

    def __init__(self, model, solver: str = "idas", rtol: float = 1e-6, atol: float = 1e-6,
                 options: dict | None = None, compiled: bool = False):
        if solver not in SOLVERS:
            raise ParameterError(f"solver = {solver!r} is not available; allowed: {', '.join(SOLVERS)}")
        for name, value in (("rtol", rtol), ("atol", atol)):
            if not (isinstance(value, int | float) and 0 < value < 1):
                raise ParameterError(f"{name} = {value!r} must be a number in (0, 1)")
        self.model, self.solver, self.rtol, self.atol = model, solver, rtol, atol
        self.options = dict(options or {})
        self._cache: dict[int, _Call] = {}
        self._scaled = self._scaled_dae()
        # compiled: the DAE as generated C (idas only), built once per model structure and cached
        # on disk; without a C compiler it falls back to CasADi's virtual machine (compile_status says)
        self.compiled, self.compile_status, self.compile_s = False, "not asked", 0.0
        if compiled and solver != "idas":
            self.compile_status = "not compiled: compiled code is for idas only"
        elif compiled:
            start = time.perf_counter()
            oracle, self.compile_status = compiled_dae(self._scaled)
            self.compile_s = time.perf_counter() - start
            if oracle is not None:
                self._scaled, self.compiled = oracle, True
        self._residual = SampleEvaluator(model.dae_function, per_sample=(False,) * 5, block=1)
        self._accelerations = SampleEvaluator(model.acceleration_function, per_sample=(False,) * 4, block=1)
        # calls, steps, build_s; time inside SUNDIALS (solver_s) and in the residual and
        # Jacobian evaluations it made (residual_s, jacobian_s, with their counts)
        self.stats = {"calls": 0, "steps": 0, "build_s": 0.0, "solver_s": 0.0}

    def _scaled_dae(self) -> dict:
        m = self.model
        tau, h = ca.SX.sym("tau"), ca.SX.sym("h")
        if self.solver == "idas":
            ode, alg = m.dae_function(h * tau, m.x, m.z, m.u, m.p)
            return {"t": tau, "x": m.x, "z": m.z, "u": m.u, "p": ca.vertcat(m.p, h), "ode": h * ode,
                    "alg": alg * ca.DM(_row_scales(m))}
        d = m.ode()
        hm, taum = ca.MX.sym("h"), ca.MX.sym("tau")
        ode = ca.substitute(d["ode"], d["t"], hm * taum)
        return {"t": taum, "x": d["x"], "u": d["u"], "p": ca.vertcat(d["p"], hm), "ode": hm * ode}

    def _call(self, n: int) -> _Call:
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
            F = ca.integrator(f"switch_{self.solver}_{n}", self.solver, self._scaled, 0.0, grid, opts)
            self._cache[n] = _Call(F, n)
            self.stats["build_s"] += time.perf_counter() - t0
        return self._cache[n]

    def consistent_algebraics(self, x, u, p, t: float = 0.0) -> np.ndarray:
        """model.consistent_algebraics through a buffer (a fifth of the cost of a DM call)."""
        return self._accelerations(np.array([t]), x, u, p)[0].ravel()

    def function(self, n: int) -> ca.Function:
        """The CasADi integrator for n output intervals (built on first use, then cached)."""
        return self._call(n).F

    @property
    def scaled_dae(self) -> dict:
        """The DAE this integrator solves (normalised time, interval length as the last parameter,
        rows scaled), for code that builds its own integrator on the same equations."""
        return self._scaled

    def run(self, x0, z0, u, p, t0: float, t1: float, n: int):
        """States at the n equally spaced times in (t0, t1], inputs constant; local time starts at 0.

        z0 must be consistent with x0 and u (model.consistent_algebraics); atol is relative to
        each variable's nominal magnitude (model.nominal_magnitudes).

        Returns (X, Z): arrays of shape (n, nx) and (n, nz).
        """
        x0, u, p = (np.asarray(a, dtype=float).ravel() for a in (x0, u, p))
        z0 = np.asarray(z0, dtype=float).ravel()
        if self._at_steady_state(x0, z0, u, p):
            self.stats["calls"] += 1
            return np.tile(x0, (n, 1)), np.tile(z0, (n, 1))
        call = self._call(n)
        try:
            X, Z, stats = call(x0, z0, u, np.r_[p, t1 - t0])
        except RuntimeError as exc:
            raise SimulationError(_time_reached(str(exc), t0, t1 - t0), self.solver, _solver_message(str(exc))) \
                from None
        # cvodes has no algebraic variables: zeros stand in (no output depends on them)
        if self.solver != "idas":
            Z = np.zeros((n, len(self.model.algebraics)))
        self.stats["calls"] += 1
        for key, value in stats.items():
            self.stats[key] = self.stats.get(key, 0) + value
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Z))):
            bad = np.flatnonzero(~np.all(np.isfinite(X), axis=1))[0]
            raise SimulationError(t0 + (t1 - t0) * bad / n, self.solver, "the solution became NaN or infinite")
        return X, Z

    def _at_steady_state(self, x0, z0, u, p) -> bool:
        """True if the inputs do not change with time and every DAE residual is exactly zero."""
        if not np.array_equal(self.model.shift_inputs(u, 1.0), u):
            return False
        ode, alg = self._residual(np.zeros(1), x0, z0, u, p)
        # alg too for cvodes: the zeros it is handed as accelerations are right only at rest
        return not (np.any(ode) or np.any(alg))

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
            u_k = self.model.shift_inputs(u, cuts[k] - t0)
            if k and self.solver == "idas":
                # the interpolated Z[-1] is consistent only to the tolerance, which a tight-tolerance
                # restart (tiny first steps) cannot always repair: restart from exact accelerations
                z = self.consistent_algebraics(x, u_k, p)
            X, Z = self._stretch(x, z, u_k, p, cuts[k], spacing[0], uniform, k + uniform == len(cuts) - 1)
            n = len(X)
            yield cuts[k + 1:k + n + 1], X, Z
            x, z = X[-1], Z[-1]
            k += n

    def _stretch(self, x, z, u, p, t0: float, h: float, uniform: int, to_end: bool):
        """The first samples of a uniform stretch t0 + h*(1..uniform), in one call where possible.

        A power of two of them is integrated exactly. If the stretch runs to the end of the
        integration, the remainder is done in one call of the next power of two instead of up
        to log2(MAX_CHUNK) restarts: past the end the inputs simply hold and those samples are
        dropped (should the solver fail there, the exact split is used instead).
        """
        n = 1 << int(np.log2(uniform))
        if to_end and n < uniform:
            try:
                X, Z = self.run(x, z, u, p, t0, t0 + 2 * n * h, 2 * n)
                return X[:uniform], Z[:uniform]
            except SimulationError:
                pass
        return self.run(x, z, u, p, t0, t0 + n * h, n)


class _Call:
    """One cached integrator with its buffers: numpy arrays in and out, no DM conversion."""

    def __init__(self, F: ca.Function, n: int):
        self.F, self.n = F, n
        self.buf, self.eval = F.buffer()
        self.args = {name: np.zeros(F.nnz_in(name)) for name in ("x0", "z0", "p", "u")}
        for name, a in self.args.items():
            if a.size:
                self.buf.set_arg(F.index_in(name), memoryview(a))
        self._totals = dict.fromkeys(_TIMERS, 0.0)

    def __call__(self, x0, z0, u, p):
        """(X (n, nx), Z (n, nz), stats of this call); u is held over all n intervals."""
        a = self.args
        a["x0"][:] = x0
        a["z0"][:] = z0[:a["z0"].size]
        a["p"][:] = p
        a["u"].reshape(self.n, -1)[:] = u
        res = {name: np.empty(self.F.nnz_out(name)) for name in ("xf", "zf")}   # fresh: returned as they are
        for name, r in res.items():
            if r.size:
                self.buf.set_res(self.F.index_out(name), memoryview(r))
        wall = time.perf_counter()
        self.eval()
        wall = time.perf_counter() - wall
        return res["xf"].reshape(self.n, -1), res["zf"].reshape(self.n, -1), self._stats(wall)

    def _stats(self, wall: float) -> dict:
        """Steps of this call, and its share of CasADi's timers (which add up over calls)."""
        raw = self.buf.stats()
        out = {"steps": int(raw.get("nsteps", 0)), "solver_s": wall}
        for key, name in _TIMERS.items():
            total = raw.get(key, 0.0)
            out[name], self._totals[key] = total - self._totals[key], total
        return out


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
            g = g.expand()   # one flat SX function: no per-sample call overhead (2.5x faster)
        self.block, self.per_sample = block, per_sample
        self.rows_in = [f.nnz_in(i) for i in range(f.n_in())]
        self.rows_out = [f.nnz_out(i) for i in range(f.n_out())]
        self.buf, self.eval = g.buffer()
        self.args = [np.zeros(r * (block if s else 1)) for r, s in zip(self.rows_in, per_sample, strict=True)]
        self.res = [np.zeros(r * block) for r in self.rows_out]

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


def sample_evaluator(model, function: str, per_sample: tuple[bool, ...],
                     rows: tuple[int, ...] | None = None) -> SampleEvaluator:
    """The model's Function ``function`` (e.g. "output_function") as a SampleEvaluator, cached per model.

    rows: only these rows of its (first) output, e.g. the two signals the supervisor watches;
    the rest of the expression graph is then not evaluated at all.
    """
    cache = _EVALUATORS.setdefault(model, {})
    key = (function, per_sample, rows)
    if key not in cache:
        f = getattr(model, function)
        if rows is not None:
            sym = f.sx_in()
            f = ca.Function(f"{f.name()}_rows", sym, [f(*sym)[list(rows)]])
        cache[key] = SampleEvaluator(f, per_sample)
    return cache[key]


def cache_dir() -> Path:
    """Where compiled DAEs are kept: $SWITCH_CASADI_CACHE, else ~/.cache/switch_casadi."""
    return Path(os.environ.get("SWITCH_CASADI_CACHE") or Path.home() / ".cache" / "switch_casadi")


def compiled_dae(dae: dict) -> tuple[ca.Function | None, str]:
    """The DAE and its Jacobian as a compiled CasADi external, or (None, why not).

    The library is named by a hash of the serialised DAE (its whole structure; parameters
    are inputs, not constants), the CasADi version and this code's version, so a second
    process, or another Integrator of the same model structure, loads it instead of
    generating and compiling C again.
    """
    oracle = ca.Function("switch_dae", [dae[k] for k in ca.dyn_in()],
                         [dae.get(k, ca.SX(0, 1)) for k in ca.dyn_out()], ca.dyn_in(), ca.dyn_out())
    key = f"{ca.__version__} {_COMPILE_FLAGS} {_JACOBIAN_VERSION} ".encode() + oracle.serialize().encode()
    library = cache_dir() / f"switch_dae_{hashlib.sha256(key).hexdigest()[:20]}.so"
    if library.exists():
        return ca.external("switch_dae", str(library)), f"loaded {library}"
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        return None, "no C compiler found (set CC): CasADi's virtual machine is used"
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("switch_dae.c")
        gen.add(oracle)
        gen.add(_state_jacobian(oracle))
        gen.generate(tmp + os.sep)
        library.parent.mkdir(parents=True, exist_ok=True)
        partial = library.with_suffix(f".{os.getpid()}.tmp")
        try:
            done = subprocess.run([compiler, *_COMPILE_FLAGS, str(Path(tmp, "switch_dae.c")), "-o", str(partial)],
                                  capture_output=True, text=True)
        except OSError as exc:
            return None, f"compiler {compiler!r} could not run ({exc}): CasADi's virtual machine is used"
        if done.returncode != 0:
            return None, (f"compilation failed ({compiler}: {done.stderr.strip()[:200]}): "
                          "CasADi's virtual machine is used")
        os.replace(partial, library)   # atomic: a concurrent process sees all of it or nothing
    return ca.external("switch_dae", str(library)), f"compiled {library}"


def _state_jacobian(f: ca.Function) -> ca.Function:
    """f's Jacobian under CasADi's name for it (jac_<name>): exact in x and z, zero in t, p and u.

    IDAS needs only the x and z blocks (its Newton matrix); leaving out the others keeps the
    code small. A compiled integrator therefore gives no parameter sensitivities.
    """
    sym = {n: ca.SX.sym(n, f.sparsity_in(i)) for i, n in enumerate(f.name_in())}
    out = f.call(sym)
    names, blocks = [], []
    for o in f.name_out():
        for i in f.name_in():
            names.append(f"jac_{o}_{i}")
            blocks.append(ca.jacobian(out[o], sym[i]) if i in ("x", "z") else ca.SX(out[o].numel(), sym[i].numel()))
    res = [ca.SX.sym(f"out_{o}", f.sparsity_out(k)) for k, o in enumerate(f.name_out())]
    return ca.Function(f"jac_{f.name()}", [*sym.values(), *res], blocks,
                       [*f.name_in(), *(f"out_{o}" for o in f.name_out())], names)


def _row_scales(model) -> np.ndarray:
    """1 / the largest |coefficient| of each algebraic equation in x, at rest with the default parameters.

    Dividing an equation by a constant changes neither its solution nor the error test (IDAS
    weighs the variables, not the residuals); it only balances the iteration matrix's rows.
    """
    _, alg = model.dae_function(model.t, model.x, model.z, model.u, model.p)
    jac = ca.Function("alg_jac_x", [model.x, model.z, model.p], [ca.jacobian(alg, model.x)])
    J = np.abs(np.array(jac(model.rest_state(), np.zeros(len(model.algebraics)), model.parameter_vector())))
    biggest = J.max(axis=1)
    return np.where(biggest > 0, 1.0 / np.where(biggest > 0, biggest, 1.0), 1.0)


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
