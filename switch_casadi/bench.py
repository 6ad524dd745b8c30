"""Performance benchmark: the throw, a scipy baseline, a mesh sweep, a batch, build times.

Everything is measured in one run on the machine at hand, as medians over repeats, and every
ratio is between two figures of the same run, so a machine shared with other work slows both
sides alike. ``switch-casadi bench [--quick] [--json]`` and ``benchmarks/bench_throw.py`` run it.

* throw: the paper's Fig 7 throw (2 blades x 20 elements, 120 V at 1 s, 6 s, 1 ms output)
  with the fastest configuration (FAST, chosen by the accuracy study below), and its
  real-time factor; a profile of where its time goes.
* accuracy: the same throw at a range of tolerances against a tight reference (REFERENCE):
  wall time and the largest toe difference, the figure FAST must keep under 0.1 mm, and the
  energy balance's residual (a measure of the integration error: FAST integrates the energy
  terms outside the error test).
* linear solvers: the FAST throw with each of CasADi's linear solvers for IDAS's Newton
  matrix (CSparse, sparse QR, dense LAPACK LU).
* scipy: the same equations, the model's own CasADi ODE right-hand side and its sparse
  Jacobian (model.ode_function), integrated by solve_ivp (BDF, Radau, LSODA) at FAST's
  tolerances, through the same input pieces as the CasADi run (the cut-off time is handed
  over, which spares scipy the event search); speed-up and largest toe difference.
* mesh: 10 ... 160 elements per blade, wall time per simulated second and the fitted
  exponent of cost against N (from 20 elements up, as the issue asks).
* batch: throws with varied friction, voltage and blade stiffness, one after the other on
  one core, then on two cores by warm forked worker processes (timed alternately; the pool's
  start-up apart); and CasADi map with threads over one integrator call of the batch, to see
  which parallelises better.
* build: imports, model construction, integrator set-up and compilation (plus the first
  throw's extra time over a warm throw), each in a fresh Python process: cold with an empty
  compiled-code cache, warm with the cache the cold one left.
"""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .integrate import Integrator, PointEvaluator
from .model import SwitchModel, as_direction
from .parameters import SwitchParameters
from .simulate import simulate

# fastest configuration: tolerances from the accuracy study (toe well within 0.1 mm), the DAE compiled,
# the energy terms integrated but outside the error test (their balance then shows the tolerance's error)
FAST = {"rtol": 1e-3, "atol": 1e-3, "compiled": True, "energy": "uncontrolled"}
REFERENCE = {"rtol": 1e-9, "atol": 1e-9}   # the tight reference of the accuracy study
TOE_LIMIT_M = 1e-4
WARM_UPS = 5   # untimed calls before the timed repeats (median_time)


@dataclass(frozen=True)
class Sizes:
    """How much to measure: repeats, meshes, batch size, the throw itself."""

    repeats: int = 9
    scipy_repeats: int = 5
    meshes: tuple[int, ...] = (10, 20, 40, 80, 160)
    mesh_repeats: int = 5
    batch: int = 64
    batch_repeats: int = 5
    tolerances: tuple[float, ...] = (1e-6, 1e-5, 1e-4, 1e-3, 3e-3, 1e-2)
    elements: int = 20
    t_end: float = 6.0
    dt: float = 1e-3
    cold_repeats: int = 3
    scipy_methods: tuple[str, ...] = ("BDF", "Radau", "LSODA")
    linear_solvers: tuple[str, ...] = ("csparse", "qr", "lapacklu")


FULL = Sizes()
QUICK = Sizes(repeats=5, scipy_repeats=1, mesh_repeats=2, batch=16, batch_repeats=1,
              tolerances=(1e-6, 1e-4, 1e-3, 3e-3), cold_repeats=1, linear_solvers=("csparse", "qr"))


def median_time(run, repeats: int, warm_up: int = WARM_UPS) -> tuple[float, object]:
    """Median wall time of run() over repeats, after warm_up untimed calls, and the last result.

    The first calls build integrators and evaluators, and the first few after that still pay
    for fresh memory (a process's first 10 MB arrays are new pages; later ones reuse freed
    heap): 69, 20, 16, 14 ms against 11 ms for the fifth and later default throws.
    """
    out = None
    for _ in range(warm_up):
        out = run()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = run()
        times.append(time.perf_counter() - start)
    return statistics.median(times), out


def toe_difference(a, b) -> float:
    """Largest |toe_a| or |toe_b| difference (m) between two results on the same sample times."""
    return float(max(np.max(np.abs(a["toe_a"] - b["toe_a"])), np.max(np.abs(a["toe_b"] - b["toe_b"]))))


def throw_case(model, integ, sizes: Sizes, **kwargs):
    return simulate(model, t_end=sizes.t_end, dt=sizes.dt, integrator=integ, **kwargs)


# ---------------------------------------------------------------- throw, profile, accuracy
def bench_throw(model, sizes: Sizes) -> dict:
    """FAST against simulate()'s defaults (rtol = atol = 1e-6, no compiled code) in the same run.

    A throw is simulate() and the toe trajectories read from its result (the states on the
    output grid and the events); the other outputs are evaluated when first read, timed apart.
    """
    integ = Integrator(model, **FAST)
    wall, res = median_time(lambda: toe_trajectories(throw_case(model, integ, sizes)), sizes.repeats)
    default = Integrator(model)
    wall_default, _ = median_time(lambda: toe_trajectories(throw_case(model, default, sizes)), sizes.repeats)
    outputs, _ = median_time(lambda: all_outputs(throw_case(model, integ, sizes)), sizes.repeats)
    return {"throw_wall_s": wall, "realtime_factor": sizes.t_end / wall, "result": res,
            "default_config_wall_s": wall_default, "speedup_vs_default_config": wall_default / wall,
            "throw_with_all_outputs_wall_s": outputs, "profile": profile_throw(model, integ, sizes)}


def toe_trajectories(res):
    """The result, with its toe trajectories read (what the accuracy study compares)."""
    _ = (res["toe_a"], res["toe_b"])
    return res


def all_outputs(res):
    """The result, with every output and state read."""
    _ = [res[name] for name in res.signals]
    return res


def profile_throw(model, integ, sizes: Sizes) -> dict:
    """Where one warm throw's time goes: inside SUNDIALS (residuals, Jacobians, the rest) and outside."""
    rows = []
    for _ in range(max(3, sizes.repeats // 2)):
        before = dict(integ.stats)
        start = time.perf_counter()
        throw_case(model, integ, sizes)
        wall = time.perf_counter() - start
        rows.append({"wall_s": wall, **{k: integ.stats.get(k, 0) - before.get(k, 0) for k in integ.stats}})
    med = {k: statistics.median(r[k] for r in rows) for k in rows[0]}
    return {"wall_s": med["wall_s"], "steps": med["steps"], "integrator_calls": med["calls"],
            "residual_evals": med.get("residual_evals", 0), "jacobian_evals": med.get("jacobian_evals", 0),
            "residual_s": med.get("residual_s", 0.0), "jacobian_s": med.get("jacobian_s", 0.0),
            "linear_algebra_and_sundials_s": med["solver_s"] - med.get("residual_s", 0.0) - med.get("jacobian_s", 0.0),
            "outside_sundials_s": med["wall_s"] - med["solver_s"]}


def bench_accuracy(model, sizes: Sizes) -> tuple[list[dict], object]:
    reference = throw_case(model, Integrator(model, **REFERENCE), sizes)
    rows = []
    for tol in sizes.tolerances:
        integ = Integrator(model, rtol=tol, atol=tol, compiled=FAST["compiled"], energy=FAST["energy"])
        wall, res = median_time(lambda integ=integ: throw_case(model, integ, sizes), max(1, sizes.repeats // 2))
        s, s0 = res.summary(), reference.summary()
        rows.append({"rtol": tol, "atol": tol, "wall_s": wall, "max_toe_diff_m": toe_difference(res, reference),
                     "closure_diff_s": _diff(s["closed_at_s"], s0["closed_at_s"]),
                     "peak_current_diff_A": s["peak_current_A"] - s0["peak_current_A"],
                     "energy_residual": s["energy_balance"]["relative_residual"]})
    return rows, reference


def bench_linear_solvers(model, sizes: Sizes) -> list[dict]:
    """The FAST throw with each of CasADi's sparse and dense linear solvers for IDAS's Newton matrix (CasADi's
    IDAS drives them), and with KLU in the project's own driver (native.py) where it is built."""
    integs = {solver: Integrator(model, **FAST, options={"linear_solver": solver}) for solver in sizes.linear_solvers}
    native = Integrator(model, **FAST)
    if native.driver == "idas-klu":
        integs["klu (IDAS+KLU driver)"] = native
    rows = []
    for solver, integ in integs.items():
        wall, res = median_time(lambda integ=integ: throw_case(model, integ, sizes), max(1, sizes.repeats // 3), 2)
        rows.append({"linear_solver": solver, "wall_s": wall, "closed_at_s": res.summary()["closed_at_s"]})
    return rows


def _diff(a, b):
    return None if a is None or b is None else a - b


# ---------------------------------------------------------------- scipy baseline
class ScipyODE:
    """The model's ODE right-hand side and sparse Jacobian (CasADi, through buffers) for solve_ivp."""

    def __init__(self, model):
        import scipy.sparse as sp
        f = model.ode_function
        t, x, u, p = (ca.MX.sym(n, f.sparsity_in(i)) for i, n in enumerate("txup"))
        jac = ca.Function("ode_jac", [t, x, u, p], [ca.jacobian(f(t, x, u, p), x)])
        self.rows, self.cols = jac.sparsity_out(0).get_triplet()
        self.shape = jac.sparsity_out(0).shape
        self._f = PointEvaluator(f)
        self._jac = PointEvaluator(jac)
        self._csc = sp.csc_matrix

    def rhs(self, u, p, t_piece):
        return lambda t, x: self._f(t - t_piece, x, u, p)[0].copy()

    def jacobian(self, u, p, t_piece, dense: bool):
        def jac(t, x):
            values = self._jac(t - t_piece, x, u, p)[0]
            m = self._csc((values, (self.rows, self.cols)), shape=self.shape)
            return m.toarray() if dense else m
        return jac


def scipy_throw(model, ode: ScipyODE, res, method: str, sizes: Sizes):
    """The CasADi run's input pieces replayed with solve_ivp; toe positions at the same sample times."""
    from scipy.integrate import solve_ivp
    p = model.parameter_vector()
    x_nom, _ = model.nominal_magnitudes()
    ev = res.events
    t_on = 1.0
    t_off = ev.motor_off_at if ev.motor_off_at is not None else sizes.t_end
    pieces = [(0.0, t_on, model.input_vector(0.0)), (t_on, t_off, model.input_vector(120.0)),
              (t_off, sizes.t_end, model.input_vector(0.0, 0.0, on=0.0))]
    x, toes = model.rest_state(), []
    ia, ib = model.states.index(f"A.w{model.n_elements}"), model.states.index(f"B.w{model.n_elements}")
    nfev = 0
    for a, b, u in pieces:
        if b <= a:
            continue
        keep = (res.t > a) & (res.t <= b)
        sol = solve_ivp(ode.rhs(u, p, a), (a, b), x, method=method, t_eval=res.t[keep],
                        jac=ode.jacobian(u, p, a, dense=method == "LSODA"), rtol=FAST["rtol"],
                        atol=FAST["atol"] * x_nom)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp {method} failed at t = {sol.t[-1] if len(sol.t) else a}: {sol.message}")
        toes.append(sol.y[[ia, ib]])
        x, nfev = sol.y[:, -1], nfev + sol.nfev
    toe = np.hstack([np.zeros((2, 1)), *toes])
    return {"toe_a": toe[0], "toe_b": toe[1], "nfev": nfev}


def bench_scipy(model, res, sizes: Sizes) -> list[dict]:
    ode = ScipyODE(model)
    rows = []
    for method in sizes.scipy_methods:
        wall, out = median_time(lambda m=method: scipy_throw(model, ode, res, m, sizes), sizes.scipy_repeats,
                                warm_up=1)   # nothing to build (ScipyODE is ready): one run warms the memory
        rows.append({"method": method, "wall_s": wall, "rhs_evals": out["nfev"],
                     "max_toe_diff_m": toe_difference(out, res)})
    return rows


# ---------------------------------------------------------------- mesh sweep
def bench_mesh(sizes: Sizes, progress=None) -> tuple[list[dict], float]:
    rows = []
    for n in sizes.meshes:
        model = SwitchModel(n_elements=n)
        integ = Integrator(model, **{**FAST, "compiled": False})   # compiling: 17 s at 40, 50 s at 80 elements
        wall, res = median_time(lambda model=model, integ=integ: throw_case(model, integ, sizes), sizes.mesh_repeats)
        steps = integ.stats["steps"] / (sizes.mesh_repeats + WARM_UPS)
        rows.append({"elements": n, "variables": len(model.states) + len(model.algebraics),
                     "wall_per_sim_s": wall / sizes.t_end, "steps": steps,
                     "closed_at_s": res.summary()["closed_at_s"]})
        if progress is not None:
            progress.update()
    return rows, fit_exponent(rows)


def fit_exponent(rows: list[dict], smallest: int = 20) -> float:
    """Slope of log(cost) against log(N) for N >= smallest (all rows if fewer than two qualify)."""
    use = [r for r in rows if r["elements"] >= smallest]
    use = use if len(use) >= 2 else rows
    if len(use) < 2:
        return float("nan")
    return float(np.polyfit(np.log([r["elements"] for r in use]), np.log([r["wall_per_sim_s"] for r in use]), 1)[0])


# ---------------------------------------------------------------- batch
def batch_cases(n: int, seed: int = 0) -> list[tuple[float, dict]]:
    """n throws: friction mu 0.1-0.3, voltage 100-140 V, Young's modulus E +-10 % (blade stiffness)."""
    rng = np.random.default_rng(seed)
    base = SwitchParameters()
    return [(float(rng.uniform(100, 140)), {"mu": float(rng.uniform(0.1, 0.3)),
                                            "E": float(base.E * rng.uniform(0.9, 1.1))}) for _ in range(n)]


_WORKER: dict = {}


def _init_worker(n_elements: int, sizes: Sizes) -> None:
    """A worker's model and integrator: inherited when forked, built here when spawned."""
    if not _WORKER:
        model = SwitchModel(n_elements=n_elements)
        _WORKER.update(model=model, integ=Integrator(model, **FAST), sizes=sizes)


def _batch_throw(case) -> float:
    """One batch throw in this process's model and integrator; its closure time."""
    voltage, changes = case
    model, integ, sizes = _WORKER["model"], _WORKER["integ"], _WORKER["sizes"]
    res = throw_case(model, integ, sizes, voltage=voltage, params=model.params.replace(**changes))
    return res.summary()["closed_at_s"]


def bench_batch(model, sizes: Sizes) -> dict:
    """The batch on one core, then on two worker processes, both warm, timed alternately.

    Both sides run in processes that have thrown before (a fresh process's first throws pay
    for new memory: 20, 16, 14 ms against 11 ms); starting the pool and warming its workers
    is timed apart (pool_start_s), a one-off cost of a batch.
    """
    cases = batch_cases(sizes.batch)
    _WORKER.update(model=model, integ=Integrator(model, **FAST), sizes=sizes)
    for case in cases:   # builds every integrator size the batch uses, before timing (and before forking)
        _batch_throw(case)
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    start = time.perf_counter()
    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context(method), initializer=_init_worker,
                             initargs=(model.n_elements, sizes)) as pool:
        list(pool.map(_batch_throw, cases[:WARM_UPS * 2], chunksize=1))
        pool_start = time.perf_counter() - start
        # small tasks (2 throws): the two workers finish together (tasks of 8 left one idle ~0.1 s)
        runs = {"serial": lambda: [_batch_throw(c) for c in cases],
                "processes": lambda: list(pool.map(_batch_throw, cases, chunksize=max(1, len(cases) // 32)))}
        times, results = {name: [] for name in runs}, {}
        for _ in range(max(1, sizes.batch_repeats)):   # alternated, so a busy spell slows both alike
            for name, run in runs.items():
                start = time.perf_counter()
                results[name] = run()
                times[name].append(time.perf_counter() - start)
    serial, parallel = results["serial"], results["processes"]
    t_serial, t_processes = statistics.median(times["serial"]), statistics.median(times["processes"])
    if not np.allclose(np.array(serial, dtype=float), np.array(parallel, dtype=float), equal_nan=True):
        raise RuntimeError("batch: the parallel throws differ from the serial ones")
    threads = bench_thread_map(model, cases)
    return {"throws": len(cases), "serial_s": t_serial, "processes_s": t_processes, "start_method": method,
            "pool_start_s": pool_start, "batch_speedup": t_serial / t_processes,
            "throws_per_s_2_cores": len(cases) / t_processes,
            "thread_map_speedup": threads, "faster": "processes" if t_serial / t_processes >= threads else "threads",
            "closed_at_s_range": [float(np.nanmin(np.array(serial, dtype=float))),
                                  float(np.nanmax(np.array(serial, dtype=float)))]}


def bench_thread_map(model, cases) -> float:
    """Speed-up of CasADi map with 2 threads over map in serial, on one integrator call per case.

    The call is the first second of the motor-on piece (1000 output samples), the batch's parameters
    and voltages as the map's columns: the part of a throw that needs no Python between steps.
    """
    F = Integrator(model, **FAST, driver="casadi").function(1000)   # a CasADi integrator on the compiled DAE
    ps = np.column_stack([np.r_[model.parameter_vector(model.params.replace(**ch)), 1.0] for _, ch in cases])
    us = np.column_stack([np.tile(model.input_vector(v)[:, None], (1, 1000)) for v, _ in cases])
    x0 = model.rest_state()
    z0 = np.column_stack([model.consistent_algebraics(x0, model.input_vector(v), ps[:-1, k])
                          for k, (v, _) in enumerate(cases)])
    times = {}
    for mode in ("serial", "thread"):
        mapped = F.map(len(cases), mode, 2) if mode == "thread" else F.map(len(cases), mode)
        args = {"x0": np.tile(x0[:, None], (1, len(cases))), "z0": z0, "p": ps, "u": us}
        mapped(**args)
        times[mode] = min(_timed(lambda mapped=mapped, args=args: mapped(**args)) for _ in range(3))
    return times["serial"] / times["thread"]


def _timed(run) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


# ---------------------------------------------------------------- build
_BUILD = """
import json, time
t0 = time.perf_counter()
from switch_casadi import SwitchModel, simulate
from switch_casadi.integrate import Integrator
t1 = time.perf_counter()
model = SwitchModel(n_elements={n})
tm = time.perf_counter()
integ = Integrator(model, rtol={rtol}, atol={atol}, compiled={compiled}, energy="{energy}")
t2 = time.perf_counter()
simulate(model, integrator=integ)
t3 = time.perf_counter()
simulate(model, integrator=integ)
t4 = time.perf_counter()
print(json.dumps({{"import_s": t1 - t0, "setup_s": t2 - t1, "model_s": tm - t1, "integrator_s": t2 - tm,
                  "compile_s": integ.compile_s, "first_s": t3 - t2, "warm_throw_s": t4 - t3,
                  "compiled": integ.compiled, "status": integ.compile_status}}))
"""


def build_in_fresh_process(n_elements: int, cache: str) -> dict:
    """Build time in a new Python process with the compiled-code cache at ``cache``.

    Build = imports + model + integrator set-up (compilation included) + the first throw's
    extra time over a warm throw (the integrators CasADi builds on first use).
    """
    code = _BUILD.format(n=n_elements, **FAST)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "SWITCH_CASADI_CACHE": cache})
    r = json.loads(out.stdout.strip().splitlines()[-1])
    return {**r, "build_s": r["import_s"] + r["setup_s"] + r["first_s"] - r["warm_throw_s"]}


def bench_build(sizes: Sizes) -> dict:
    """Cold: a fresh process and an empty cache (it compiles); warm: a fresh process that finds the cache."""
    cold, warm = [], []
    for _ in range(sizes.cold_repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(build_in_fresh_process(sizes.elements, cache))
            warm.append(build_in_fresh_process(sizes.elements, cache))
    med = statistics.median
    return {"build_cold_s": med(c["build_s"] for c in cold), "build_warm_s": med(w["build_s"] for w in warm),
            "cold_compile_s": med(c["compile_s"] for c in cold), "warm_compile_s": med(w["compile_s"] for w in warm),
            "import_s": med(c["import_s"] for c in cold + warm), "compiled": all(c["compiled"] for c in cold),
            "compile_status": cold[-1]["status"]}


def bench_warm_build(sizes: Sizes, cache: str, repeats: int = 7) -> dict:
    """The warm build (model, integrator, the first throw's extra over a warm one, imports) in fresh
    processes that find the cache at ``cache`` (filled first if empty): medians and each part's."""
    build_in_fresh_process(sizes.elements, cache)   # fills the cache if it is empty (compiles)
    rows = [build_in_fresh_process(sizes.elements, cache) for _ in range(repeats)]
    med = {k: statistics.median(r[k] for r in rows) for k in ("build_s", "import_s", "model_s", "integrator_s")}
    med["first_throw_extra_s"] = statistics.median(r["first_s"] - r["warm_throw_s"] for r in rows)
    return {**med, "build_s_runs": [r["build_s"] for r in rows], "compiled": all(r["compiled"] for r in rows)}


def motor_on_phase(model, integ, voltage: float = 120.0, t_on: float = 1.0, dt: float = 1e-3):
    """run() of the default throw's motor-on phase: from rest, ``voltage`` from t_on, on simulate()'s
    output grid up to the last sample before the cut-off the default throw finds (the event search
    left out); it returns the number of samples."""
    x0, p, u = model.rest_state(), model.parameter_vector(), model.input_vector(voltage)
    z0 = model.consistent_algebraics(x0, u, p)
    off = simulate(model, voltage, t_on, dt=dt, integrator=integ).events.motor_off_at
    t_end = t_on + dt * np.floor((off - t_on) / dt + 1e-9)

    def run():
        return sum(len(t) for t, *_ in integ.chunks(x0, z0, u, p, t_on, t_end, dt))
    return run


def settled_at(res, integ) -> float:
    """The first time after the motor's cut-off from which every state's rate, held to the end, would
    move it less than its error weight (rtol |x| + its absolute tolerance): where filling the rest
    of a run with the state (a steady state) would be within the tolerance; the run's end if never."""
    m, p = integ.model, integ.model.parameter_vector()
    nx = len(m.states)
    k0 = int(np.searchsorted(res.t, res.events.motor_off_at))
    rates = m.dae_function.map(len(res.t) - k0)
    ode, _ = rates(res.t[k0:], res.X[k0:].T, res.Z[k0:].T, res.U[k0:].T, p)
    weights = integ.rtol * np.abs(res.X[k0:]) + integ.absolute_tolerances()[:nx]
    drift = np.max(np.abs(np.array(ode).T) * (res.t[-1] - res.t[k0:, None]) / weights, axis=1)
    above = np.flatnonzero(drift > 1.0)
    return float(res.t[k0 + above[-1] + 1]) if len(above) and above[-1] + 1 < len(drift) else float(res.t[-1])


def bench_whole_throw(model, rtol: float, rounds: int = 7, repeats: int = 3) -> dict:
    """The whole default throw (simulate(), 6 s: rest, the motor-on phase, the cut-off located, the
    blades settling after it) against its motor-on phase alone (motor_on_phase), on one compiled
    integrator with the default energy balance: interleaved rounds of process CPU time (each a
    median of repeats), the per-round ratios and their median; steps of each, and when the motion
    after the cut-off has settled to within the tolerance (settled_at)."""
    integ = Integrator(model, rtol=rtol, atol=rtol, compiled=True)
    phase = motor_on_phase(model, integ)

    def whole():
        return simulate(model, integrator=integ)

    def cpu(run):
        times = []
        for _ in range(repeats):
            start = time.process_time()
            run()
            times.append(time.process_time() - start)
        return statistics.median(times)

    def steps(run):
        before = integ.stats["steps"]
        out = run()
        return integ.stats["steps"] - before, out
    for _ in range(WARM_UPS):
        phase(), whole()
    rows = []
    for k in range(rounds):
        pair = (phase, whole) if k % 2 == 0 else (whole, phase)
        t = {run: cpu(run) for run in pair}
        rows.append((t[phase], t[whole]))
    phase_steps, _ = steps(phase)
    whole_steps, res = steps(whole)
    ratios = [w / p for p, w in rows]
    where = where_steps_go(integ, whole) if integ.driver == "idas-klu" else None
    return {"rtol": rtol, "elements": model.n_elements, "compiled": integ.compiled,
            "phase_cpu_s": statistics.median(p for p, _ in rows), "whole_cpu_s": statistics.median(w for _, w in rows),
            "ratio_runs": ratios, "ratio": statistics.median(ratios), "phase_steps": phase_steps,
            "whole_steps": whole_steps, "motor_off_at_s": res.events.motor_off_at,
            "settled_at_s": settled_at(res, integ), "t_end_s": float(res.t[-1]), "steps_by_stretch": where}


STRETCH_S = 0.1    # the braking after the cut-off, and the lock's engagement, are counted over this long


def where_steps_go(integ, run) -> dict:
    """Where one run() of a throw (a SimulationResult) spends the driver's steps: up to the motor's cut-off
    (the event searches included), in the STRETCH_S after it (the shorted motor braking), in the
    STRETCH_S from the lock's engagement (the last sample after the cut-off before the screw's speed
    falls into the lock's smoothing band, lock_smoothing: the load back-drives it into its one-way lock)
    and in the rest, where the switch settles."""
    with integ.step_ends() as ends:
        res = run()
    t, p = np.array(ends), integ.model.params
    off = res.events.motor_off_at
    screw = np.asarray(res["motor_speed"]) * as_direction(res.events.direction).sign / p.n_gear
    slow = np.flatnonzero((res.t > off) & (screw <= p.lock_smoothing))
    lock = float(res.t[slow[0] - 1]) if len(slow) else math.inf
    stretches = {"to_cut_off": t <= off, "braking": (t > off) & (t <= off + STRETCH_S),
                 "lock": (t > max(lock, off + STRETCH_S)) & (t <= lock + STRETCH_S)}
    counts = {name: int(np.sum(mask)) for name, mask in stretches.items()}
    counts["settled"] = len(t) - sum(counts.values())
    return {**counts, "lock_at_s": lock if math.isfinite(lock) else None}


# ---------------------------------------------------------------- all of it
def run_all(sizes: Sizes = FULL, progress: bool = False) -> dict:
    """Every measurement of the benchmark, as one JSON-ready dict."""
    from .cli import progress_bar
    bar = progress_bar(6 + len(sizes.meshes), "bench", disable=not progress)
    out = {"machine": _machine(), "sizes": sizes.__dict__, "fast_tolerances": FAST}
    model = SwitchModel(n_elements=sizes.elements)
    throw = bench_throw(model, sizes)
    bar.update()
    res = throw.pop("result")
    out.update(throw)
    out["summary"] = {k: res.summary()[k] for k in ("closed_at_s", "motor_off_at_s", "peak_current_A", "energy_J")}
    out["accuracy"], reference = bench_accuracy(model, sizes)
    out["max_toe_diff_vs_reference_m"] = toe_difference(res, reference)
    out["linear_solvers"] = bench_linear_solvers(model, sizes)
    bar.update()
    out["scipy"] = bench_scipy(model, res, sizes)
    best = min(out["scipy"], key=lambda r: r["wall_s"])
    out.update(scipy_best_method=best["method"], scipy_best_wall_s=best["wall_s"],
               speedup_vs_scipy=best["wall_s"] / out["throw_wall_s"], max_toe_diff_m=best["max_toe_diff_m"])
    bar.update()
    out["mesh"], out["mesh_exponent"] = bench_mesh(sizes, bar)
    out["mesh_exponent_all"] = fit_exponent(out["mesh"], smallest=0)
    out["batch"] = bench_batch(model, sizes)
    out["batch_speedup"] = out["batch"]["batch_speedup"]
    bar.update()
    out.update(bench_build(sizes))
    bar.update()
    bar.close()
    return out


def _machine() -> dict:
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
            "casadi": ca.__version__, "load_average_1_5_15": list(load)}


def format_report(r: dict) -> str:
    """The headline figures and the tables, as text."""
    lines = [f"machine: {r['machine']['cpus']} CPUs, load average {r['machine']['load_average_1_5_15'][0]:.2f} "
             f"(shared), casadi {r['machine']['casadi']}",
             f"throw (FAST rtol={FAST['rtol']:g}, atol={FAST['atol']:g}): {r['throw_wall_s'] * 1e3:.1f} ms median, "
             f"{r['realtime_factor']:.0f}x real time; toe within {r['max_toe_diff_vs_reference_m'] * 1e3:.4f} mm "
             "of the tight reference",
             f"the same with every output evaluated: {r['throw_with_all_outputs_wall_s'] * 1e3:.1f} ms",
             f"simulate() defaults (1e-6, not compiled): {r['default_config_wall_s'] * 1e3:.1f} ms",
             f"scipy best ({r['scipy_best_method']}): {r['scipy_best_wall_s'] * 1e3:.0f} ms, speed-up "
             f"{r['speedup_vs_scipy']:.1f}x, max toe difference {r['max_toe_diff_m'] * 1e3:.4f} mm",
             f"mesh exponent (20..{max(r['sizes']['meshes'])}): {r['mesh_exponent']:.2f}",
             f"batch of {r['batch']['throws']}: serial {r['batch']['serial_s']:.2f} s, 2 processes "
             f"{r['batch']['processes_s']:.2f} s (pool start-up {r['batch']['pool_start_s']:.2f} s apart), "
             f"speed-up {r['batch_speedup']:.2f} "
             f"(CasADi thread map: {r['batch']['thread_map_speedup']:.2f})",
             f"build: cold {r['build_cold_s']:.2f} s (compiling {r['cold_compile_s']:.2f} s), warm "
             f"{r['build_warm_s']:.2f} s (loading {r['warm_compile_s']:.2f} s), imports {r['import_s']:.2f} s",
             "", "profile of one throw (median):"]
    lines += [f"  {k:32s} {v:.4g}" for k, v in r["profile"].items()]
    lines += ["", "accuracy study:  rtol=atol   wall ms   max toe diff mm   closure diff ms   energy residual"]
    lines += [f"  {a['rtol']:>24g} {a['wall_s'] * 1e3:9.1f} {a['max_toe_diff_m'] * 1e3:17.5f} "
              f"{(a['closure_diff_s'] or 0) * 1e3:17.4f} {a['energy_residual']:17.2e}" for a in r["accuracy"]]
    lines += ["", "scipy solve_ivp:  method   wall ms   rhs evals   max toe diff mm"]
    lines += [f"  {s['method']:>15s} {s['wall_s'] * 1e3:9.0f} {s['rhs_evals']:11d} {s['max_toe_diff_m'] * 1e3:17.5f}"
              for s in r["scipy"]]
    lines += ["", "linear solver (Newton matrix):  wall ms"]
    lines += [f"  {ls['linear_solver']:>29s} {ls['wall_s'] * 1e3:9.1f}" for ls in r["linear_solvers"]]
    lines += ["", "mesh sweep:  N   variables   wall per simulated s (ms)   steps"]
    lines += [f"  {m['elements']:>10d} {m['variables']:11d} {m['wall_per_sim_s'] * 1e3:27.2f} {m['steps']:7.0f}"
              for m in r["mesh"]]
    return "\n".join(lines)
