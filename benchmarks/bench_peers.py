"""The project's integration against its peers on the same equations: IDAKLU, scipy, assimulo.

    python benchmarks/bench_peers.py [--elements 20 80] [--rtol 1e-3 1e-6] [--rounds 7] [--out FILE.json]

The problem is the motor-on phase of the default throw: from rest, 120 V switched on at 1 s, to the
last 1 ms sample before the cut-off the project's default throw finds (held fixed for every solver).
Every solver integrates the project's exported CasADi DAE (Integrator.scaled_dae's equations in real
time: x' = f(x, z), 0 = g(x, z) with the algebraic rows scaled), at the same rtol and the same
per-variable absolute tolerances (Integrator.absolute_tolerances):

* project: Integrator(compiled=True) with its default energy balance (energy="controlled": the
  energy terms integrated under the error test), on the 1 ms grid as simulate() runs it (chunks), with
  its default driver (IDAS and KLU driven from C, native.py, where SUNDIALS is installed) and, as
  project_casadi_driver, with CasADi's IDAS on the same compiled DAE;
  the same with energy="uncontrolled" and "off" for the cost of the balance; and the whole default
  throw (simulate(), 6 s) on the same integrator, for what the rest and the coasting add to the phase;
* IDAKLU (pybammsolvers, the [bench] extra): IDAS with the KLU sparse LU, fed the residual, the
  Jacobian minus cj times the mass matrix and the products PyBaMM feeds it, as CasADi functions
  either compiled to C (one library, compiled.py's cache) or in CasADi's virtual machine;
* scipy solve_ivp BDF and Radau on the ODE form (model.ode_function, accelerations eliminated);
* assimulo's IDA where it installs (not on this machine: PyPI has only its 2018 source release,
  whose build fails), recorded as such.

Accuracy: each solver's largest toe error (toe_a, toe_b) on the grid against a 1e-10 reference
(the project's uncompiled IDAS at rtol = atol = 1e-10, itself checked against IDAKLU at 1e-10). A
faster solver counts only if its toe error is within a factor 2 of the project's.

Timing: rounds interleave the solvers (the order rotates each round), each figure a median over
``--repeats`` runs in its round; medians over rounds and the per-round ratios to the project's
default are reported, wall and process CPU time (CPU time is what other processes on a shared
machine inflate least). Counts per run: steps, residual and Jacobian evaluations, Newton iterations
and linear-solver setups (a Jacobian and an LU each), as each solver reports them. A threads section
measures two threads throwing on one model: one Integrator each, sharing one, or simulate()'s own. Thread pools
are pinned to one thread (OMP, OpenBLAS, MKL: the script runs itself again with them set); the load is recorded with the
provenance.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import threading
import time
from pathlib import Path

import casadi as ca
import numpy as np
from provenance import provenance, provenance_line, write_results

from switch_casadi import compiled as compiled_code
from switch_casadi.bench import ScipyODE
from switch_casadi.integrate import Integrator, _row_scales, call_size
from switch_casadi.model import SwitchModel
from switch_casadi.simulate import simulate

RESULTS = Path(__file__).resolve().parent / "bench_peers_results.json"
T_ON, VOLTAGE, DT = 1.0, 120.0, 1e-3
REFERENCE_TOL = 1e-10
ACCURACY_FACTOR = 2.0   # a peer's toe error may be at most this many times the project's to count
TARGET_SPEEDUP = 1.5    # the project's default against IDAKLU compiled
PINNED = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _pin_threads() -> None:
    """Run this script again with one thread per pool (OMP, OpenBLAS, MKL read it only when loaded)."""
    if any(os.environ.get(name) != "1" for name in PINNED):
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **dict.fromkeys(PINNED, "1")})


class Phase:
    """The motor-on phase of the default throw on one mesh: start, inputs, grid, toe indices."""

    def __init__(self, n_elements: int):
        self.model = m = SwitchModel(n_elements=n_elements)
        self.p, self.u = m.parameter_vector(), m.input_vector(VOLTAGE)
        self.x0 = m.rest_state()
        self.z0 = m.consistent_algebraics(self.x0, self.u, self.p)
        # the last sample before the default throw's cut-off: the phase ends on the grid (simulate()
        # locates the cut-off itself, an event search no peer is asked to do)
        samples = int(np.floor((simulate(m).events.motor_off_at - T_ON) / DT + 1e-9))
        self.grid = T_ON + DT * np.arange(1, samples + 1)
        self.t_off = float(self.grid[-1])
        self.toes = [m.states.index(f"{b}.w{n_elements}") for b in "AB"]


# ---------------------------------------------------------------- the project
class Project:
    """The project's Integrator over the phase, on the 1 ms grid as simulate() runs it."""

    def __init__(self, phase: Phase, rtol: float, energy: str = "controlled", compiled: bool = True,
                 driver: str = "auto"):
        ph = self.phase = phase
        self.rtol = rtol
        self.integ = Integrator(ph.model, rtol=rtol, atol=rtol, compiled=compiled, energy=energy, driver=driver)
        if compiled and not self.integ.compiled:
            raise RuntimeError(f"the project's DAE did not compile: {self.integ.compile_status}")
        self.driver = self.integ.driver

    def run(self) -> tuple[np.ndarray, dict]:
        ph, integ = self.phase, self.integ
        before = dict(integ.stats)
        toes = [X[:, ph.toes] for _, X, _, _ in integ.chunks(ph.x0, ph.z0, ph.u, ph.p, T_ON, ph.t_off, DT)]
        counts = {k: integ.stats.get(k, 0) - before.get(k, 0)
                  for k in ("steps", "calls", "residual_evals", "jacobian_evals")}
        return np.vstack(toes), counts


def profile_project(phase: Phase, rtol: float, repeats: int = 5, thinning: int = 32) -> dict:
    """Where the project's phase run spends its CPU time (medians over repeats): the energy terms (the run
    with energy="off" against the default), the output samples (the same call with every ``thinning``-th
    sample: the same steps, fewer outputs), and the rest (the steps: SUNDIALS, the sparse LU, the compiled
    residual and Jacobian, and the driver around them)."""
    ph = phase
    n = call_size(len(ph.grid))
    runs = {"default": Project(ph, rtol).integ, "energy_off": Project(ph, rtol, "off").integ}
    cpu = {name: [] for name in (*runs, "thinned")}
    for _ in range(repeats):
        for name, integ in runs.items():
            integ.run(ph.x0, ph.z0, ph.u, ph.p, T_ON, T_ON + n * DT, n)   # warm (built on first use)
            c = time.process_time()
            integ.run(ph.x0, ph.z0, ph.u, ph.p, T_ON, T_ON + n * DT, n)
            cpu[name].append(time.process_time() - c)
        integ = runs["default"]
        integ.run(ph.x0, ph.z0, ph.u, ph.p, T_ON, T_ON + n * DT, n // thinning)
        c = time.process_time()
        integ.run(ph.x0, ph.z0, ph.u, ph.p, T_ON, T_ON + n * DT, n // thinning)
        cpu["thinned"].append(time.process_time() - c)
    med = {k: statistics.median(v) * 1e3 for k, v in cpu.items()}
    outputs = med["default"] - med["thinned"]
    energy = med["default"] - med["energy_off"]
    return {"samples": n, "driver": runs["default"].driver, "call_ms": med["default"], "energy_terms_ms": energy,
            "output_samples_ms": outputs, "output_us_per_sample": outputs * 1e3 / (n - n // thinning),
            "rest_ms": med["default"] - outputs - energy}


class FullThrow:
    """The whole default throw (simulate(), 6 s: rest, the phase, the cut-off located, the coasting
    after it) on the project's integrator; its toes on the phase's grid."""

    def __init__(self, project: Project):
        self.project = project

    def run(self) -> tuple[np.ndarray, dict]:
        ph, integ = self.project.phase, self.project.integ
        before = dict(integ.stats)
        res = simulate(ph.model, integrator=integ)
        on_grid = np.abs(res.t / DT - np.round(res.t / DT)) < 1e-6   # not the located event times
        keep = on_grid & (res.t > T_ON + DT / 2) & (res.t < ph.t_off + DT / 2)
        counts = {k: integ.stats.get(k, 0) - before.get(k, 0)
                  for k in ("steps", "calls", "residual_evals", "jacobian_evals")}
        return res.X[keep][:, ph.toes], counts


# ---------------------------------------------------------------- IDAKLU
def idaklu_functions(model) -> list[ca.Function]:
    """The phase's DAE in IDAKLU's form F(t, y, y') = rhs_alg(t, y, inputs) - M y', y = (x, z),
    inputs = (u, p): the residual, its Jacobian minus cj M, the Jacobian's action and M's action."""
    x, z, u, p = model.x, model.z, model.u, model.p
    t, cj = ca.SX.sym("t"), ca.SX.sym("cj")
    y, inputs, v = ca.vertcat(x, z), ca.vertcat(u, p), ca.SX.sym("v", x.numel() + z.numel())
    ode, alg = model.dae_function(t, x, z, u, p)
    rhs = ca.cse(ca.vertcat(ode, alg * ca.DM(_row_scales(model))))
    mass = ca.diagcat(ca.DM.eye(x.numel()), ca.DM(z.numel(), z.numel()))
    jac = ca.jacobian(rhs, y)
    return [ca.Function("peer_rhs_alg", [t, y, inputs], [rhs]),
            ca.Function("peer_jac_times_cjmass", [t, y, inputs, cj], [ca.cse(jac - cj * mass)]),
            ca.Function("peer_jac_action", [t, y, inputs, v], [ca.cse(ca.mtimes(jac, v))]),
            ca.Function("peer_mass_action", [v], [ca.densify(ca.mtimes(mass, v))])]


IDAKLU_OPTIONS = {   # PyBaMM's defaults for IDAKLUSolver, with the project's choices where they differ
    "print_stats": False, "jacobian": "sparse", "preconditioner": "none", "precon_half_bandwidth": 5,
    "precon_half_bandwidth_keep": 5, "num_threads": 1, "num_solvers": 1, "linear_solver": "SUNLinSol_KLU",
    "linsol_max_iterations": 5, "epsilon_linear_tolerance": 0.05, "increment_factor": 1.0,
    "linear_solution_scaling": True, "max_order_bdf": 5, "max_num_steps": 200000, "dt_init": 0.0,
    "dt_min": 0.0, "dt_max": 0.0, "max_error_test_failures": 10, "max_nonlinear_iterations": 40,
    "max_convergence_failures": 100, "nonlinear_convergence_coefficient": 0.33,
    "suppress_algebraic_error": True,   # as the project's IDAS: accelerations out of the error test
    "hermite_interpolation": False, "nonlinear_convergence_coefficient_ic": 0.0033, "max_num_steps_ic": 50,
    "max_num_jacobians_ic": 40, "max_num_iterations_ic": 100, "max_linesearch_backtracks_ic": 100,
    "linesearch_off_ic": False, "init_all_y_ic": False,
    "calc_ic": False,   # z0 is consistent, as for the project
}


class Idaklu:
    """IDAKLU on the phase, its functions compiled to C (compiled.py's cache) or in CasADi's VM."""

    def __init__(self, phase: Phase, rtol: float, compiled: bool):
        from pybammsolvers import idaklu
        ph = self.phase = phase
        self.rtol = rtol
        m = ph.model
        fns = idaklu_functions(m)
        self.compile_status = "virtual machine"
        if compiled:
            key = b"peers-idaklu-1 " + b"".join(f.serialize().encode() for f in fns)
            library, self.compile_status = compiled_code.library("peer_idaklu", key, lambda: fns,
                                                                 [f.name() for f in fns])
            if library is None:
                raise RuntimeError(f"IDAKLU's functions did not compile: {self.compile_status}")
            fns = [library[f.name()] for f in fns]
        self._keep = fns   # the Python Functions IDAKLU's share must outlive
        rhs, jac, jac_action, mass_action = (idaklu.generate_function(f.serialize()) for f in fns)
        sparsity = fns[1].sparsity_out(0)
        empty = idaklu.generate_function(ca.Function("none", [], []).serialize())
        nx, nz = len(m.states), len(m.algebraics)
        integ = Integrator(m, rtol=rtol, atol=rtol)
        self.solver = idaklu.create_casadi_solver_group(
            number_of_states=nx + nz, number_of_parameters=0, rhs_alg=rhs, jac_times_cjmass=jac,
            jac_times_cjmass_colptrs=np.array(sparsity.colind(), dtype=np.int64),
            jac_times_cjmass_rowvals=np.array(sparsity.row(), dtype=np.int64),
            jac_times_cjmass_nnz=sparsity.nnz(), jac_bandwidth_lower=sparsity.bw_lower(),
            jac_bandwidth_upper=sparsity.bw_upper(), jac_action=jac_action, mass_action=mass_action,
            sens=empty, events=empty, number_of_events=0, rhs_alg_id=np.r_[np.ones(nx), np.zeros(nz)],
            atol=integ.absolute_tolerances(), rtol=rtol, inputs=len(ph.u) + len(ph.p), var_fcns=[],
            dvar_dy_fcns=[], dvar_dp_fcns=[], options=dict(IDAKLU_OPTIONS), alg_res=empty, alg_jac=empty,
            upsampling_fcn=empty)
        self.y0 = np.r_[ph.x0, ph.z0]
        ode, _ = m.dae_function(0.0, ph.x0, ph.z0, ph.u, ph.p)
        self.yp0 = np.r_[np.asarray(ode).ravel(), np.zeros(nz)]
        self.inputs = np.r_[ph.u, ph.p][None, :]
        self.t_eval = np.array([T_ON, ph.t_off])

    def run(self) -> tuple[np.ndarray, dict]:
        ph = self.phase
        sol = self.solver.solve(self.t_eval, ph.grid, self.y0[None, :], self.yp0[None, :], self.inputs)[0]
        if sol.flag < 0:
            raise RuntimeError(f"IDAKLU failed (flag {sol.flag})")
        y = np.asarray(sol.y).reshape(len(sol.t), -1)
        keep = np.isin(np.asarray(sol.t), ph.grid)
        s = sol.stats
        counts = {"steps": s.number_of_steps, "residual_evals": s.number_of_residual_evaluations,
                  "jacobian_evals": s.number_of_jacobian_evaluations,
                  "newton_iterations": s.number_of_nonlinear_solver_iterations,
                  "linear_setups": s.number_of_linear_solver_setups,
                  "error_test_failures": s.number_of_error_test_failures}
        return y[keep][:, ph.toes], counts


# ---------------------------------------------------------------- scipy
class Scipy:
    """solve_ivp on the ODE form (accelerations eliminated) with its sparse Jacobian."""

    def __init__(self, phase: Phase, rtol: float, method: str):
        self.phase, self.rtol, self.method = phase, rtol, method
        self.ode = ScipyODE(phase.model)
        self.atol = rtol * phase.model.nominal_magnitudes()[0]

    def run(self) -> tuple[np.ndarray, dict]:
        from scipy.integrate import solve_ivp
        ph = self.phase
        sol = solve_ivp(self.ode.rhs(ph.u, ph.p, T_ON), (T_ON, ph.t_off), ph.x0, method=self.method,
                        t_eval=ph.grid, jac=self.ode.jacobian(ph.u, ph.p, T_ON, dense=False), rtol=self.rtol,
                        atol=self.atol)
        if sol.status != 0:
            raise RuntimeError(f"solve_ivp {self.method} failed: {sol.message}")
        return sol.y[ph.toes].T, {"residual_evals": sol.nfev, "jacobian_evals": sol.njev, "lu": sol.nlu}


def assimulo_status() -> str:
    try:
        import assimulo  # noqa: F401
    except ImportError:
        return "not installable here: PyPI has only its 2018 source release (3.0), whose build fails"
    return "installed, not yet wired"


# ---------------------------------------------------------------- timing
def timed(run, repeats: int) -> tuple[float, float, object]:
    """Median wall and CPU time of run() over repeats, and its last result."""
    wall, cpu, out = [], [], None
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        out = run()
        wall.append(time.perf_counter() - w)
        cpu.append(time.process_time() - c)
    return statistics.median(wall), statistics.median(cpu), out


def toe_error(toes: np.ndarray, reference: np.ndarray) -> float:
    return float(np.max(np.abs(toes - reference)))


MATCH_STEPS = (2, 4, 10, 30, 100)   # IDAKLU's rtol divided by these in turn, for its accuracy-matched run


def solvers_for(phase: Phase, reference: np.ndarray, rtol: float, scipy_methods) -> dict:
    """The solvers of one case; idaklu_compiled_matched: IDAKLU at the loosest of rtol / MATCH_STEPS whose
    toe error is within ACCURACY_FACTOR of the project's (when its own at rtol is not)."""
    project = Project(phase, rtol)
    solvers = {"project": project, "project_full_throw": FullThrow(project),
               "project_casadi_driver": Project(phase, rtol, driver="casadi"),
               "project_energy_uncontrolled": Project(phase, rtol, "uncontrolled"),
               "project_energy_off": Project(phase, rtol, "off"),
               "idaklu_compiled": Idaklu(phase, rtol, compiled=True),
               "idaklu_vm": Idaklu(phase, rtol, compiled=False)}
    limit = ACCURACY_FACTOR * toe_error(solvers["project"].run()[0], reference)
    if toe_error(solvers["idaklu_compiled"].run()[0], reference) > limit:
        for divisor in MATCH_STEPS:
            peer = Idaklu(phase, rtol / divisor, compiled=True)
            if toe_error(peer.run()[0], reference) <= limit:
                solvers["idaklu_compiled_matched"] = peer
                break
    solvers.update({f"scipy_{m}": Scipy(phase, rtol, m) for m in scipy_methods})
    return solvers


def bench_case(phase: Phase, reference: np.ndarray, rtol: float, rounds: int, repeats: int,
               scipy_methods=("BDF", "Radau")) -> dict:
    """Every solver on one mesh and tolerance: interleaved rounds, medians, per-round ratios, counts."""
    solvers = solvers_for(phase, reference, rtol, scipy_methods)
    names = list(solvers)
    rows = {n: {"wall": [], "cpu": []} for n in names}
    counts, errors = {}, {}
    for name, s in solvers.items():   # warm-up: builds integrators, touches memory
        toes, counts[name] = s.run()
        errors[name] = toe_error(toes, reference)
    for k in range(rounds):
        order = names[k % len(names):] + names[:k % len(names)]
        for name in order:
            slow = name.startswith("scipy")
            wall, cpu, _ = timed(solvers[name].run, 1 if slow else repeats)
            rows[name]["wall"].append(wall)
            rows[name]["cpu"].append(cpu)
    out = {"rtol": rtol, "elements": phase.model.n_elements, "t_off_s": phase.t_off, "samples": len(phase.grid),
           "solvers": {}}
    base = rows["project"]
    for name in names:
        r = rows[name]
        out["solvers"][name] = {
            "wall_ms": statistics.median(r["wall"]) * 1e3, "cpu_ms": statistics.median(r["cpu"]) * 1e3,
            "wall_ratio_to_project": [w / b for w, b in zip(r["wall"], base["wall"], strict=True)],
            "cpu_ratio_to_project": [c / b for c, b in zip(r["cpu"], base["cpu"], strict=True)],
            "toe_error_m": errors[name], "counts": counts[name], "rtol": getattr(solvers[name], "rtol", rtol),
            "driver": getattr(solvers[name], "driver", None)}
    for s in out["solvers"].values():
        s["median_cpu_ratio_to_project"] = statistics.median(s["cpu_ratio_to_project"])
        s["median_wall_ratio_to_project"] = statistics.median(s["wall_ratio_to_project"])
    peer = out["solvers"]["idaklu_compiled"]
    out["full_throw_to_phase_cpu"] = out["solvers"]["project_full_throw"]["median_cpu_ratio_to_project"]
    out["speedup_vs_idaklu_compiled_cpu"] = peer["median_cpu_ratio_to_project"]
    out["speedup_vs_idaklu_compiled_wall"] = peer["median_wall_ratio_to_project"]
    out["idaklu_as_accurate"] = peer["toe_error_m"] <= ACCURACY_FACTOR * out["solvers"]["project"]["toe_error_m"]
    matched = out["solvers"].get("idaklu_compiled_matched", peer if out["idaklu_as_accurate"] else None)
    out["speedup_vs_idaklu_matched_cpu"] = matched["median_cpu_ratio_to_project"] if matched else None
    return out


def bench_threads(n_elements: int = 20, throws: int = 3, rounds: int = 3) -> dict:
    """Two threads throwing on one model (one Integrator each, sharing one, or simulate()'s default)
    against the same throws one after the other: CasADi releases the GIL during a call, so threads
    with their own integrators run side by side while one shared Integrator takes its calls in turn."""
    model = SwitchModel(n_elements=n_elements)
    own, shared = Integrator(model), Integrator(model)
    for integ in (*[own, shared], Integrator(model)):
        simulate(model, integrator=integ)

    def work(integ):
        for _ in range(throws):
            simulate(model, integrator=integ)

    def warm_default():   # each thread's own default integrator, built before the timing
        pool = [threading.Thread(target=simulate, args=(model,)) for _ in range(2)]
        for th in pool:
            th.start()
        for th in pool:
            th.join()

    def two_threads(a, b):
        pool = [threading.Thread(target=work, args=(i,)) for i in (a, b)]
        start = time.perf_counter()
        for th in pool:
            th.start()
        for th in pool:
            th.join()
        return time.perf_counter() - start

    other = Integrator(model)
    simulate(model, integrator=other)
    times = {"serial": [], "threads_own_integrators": [], "threads_one_shared": [], "threads_default": []}
    for _ in range(rounds):
        start = time.perf_counter()
        work(own)
        work(other)
        times["serial"].append(time.perf_counter() - start)
        times["threads_own_integrators"].append(two_threads(own, other))
        times["threads_one_shared"].append(two_threads(shared, shared))
        warm_default()   # thread identities are reused, so a new pair may need its integrators built
        times["threads_default"].append(two_threads(None, None))
    med = {k: statistics.median(v) for k, v in times.items()}
    return {"elements": n_elements, "throws_per_thread": throws, **{f"{k}_s": v for k, v in med.items()},
            "speedup_own_integrators": med["serial"] / med["threads_own_integrators"],
            "speedup_one_shared": med["serial"] / med["threads_one_shared"],
            "speedup_default": med["serial"] / med["threads_default"]}


# ---------------------------------------------------------------- tables
def markdown_tables(results: dict | None = None) -> dict[str, str]:
    """The stored results as Markdown tables (docs/performance.md)."""
    import json
    r = results or json.loads(RESULTS.read_text())
    line = provenance_line(r.get("provenance"))
    head = ("| elements | rtol | solver | CPU ms | wall ms | CPU / project (median of rounds) | toe error mm | "
            "steps | residuals | Jacobians | Newton its | LU setups |\n" + "|---" * 12 + "|")
    body = []
    for case in r["cases"]:
        for name, s in case["solvers"].items():
            c = s["counts"]
            body.append(f"| {case['elements']} | {case['rtol']:g} | {name} | {s['cpu_ms']:.1f} | {s['wall_ms']:.1f} | "
                        f"{s['median_cpu_ratio_to_project']:.2f} | {s['toe_error_m'] * 1e3:.2e} | "
                        f"{c.get('steps', '')} | {c.get('residual_evals', '')} | {c.get('jacobian_evals', '')} | "
                        f"{c.get('newton_iterations', '')} | {c.get('linear_setups', c.get('lu', ''))} |")
    peers = "\n".join([head, *body, "", line])
    shead = ("| elements | rtol | IDAKLU compiled / project, CPU (rounds) | median | target | "
             "IDAKLU toe error within 2x of the project's | IDAKLU at matched accuracy / project |\n"
             "|---|---|---|---|---|---|---|")
    srows = []
    for c in r["cases"]:
        matched = c["solvers"].get("idaklu_compiled_matched")
        match = (f"{matched['median_cpu_ratio_to_project']:.2f} (rtol {matched['rtol']:g})" if matched else
                 f"{c['speedup_vs_idaklu_compiled_cpu']:.2f}" if c["idaklu_as_accurate"] else "none within rtol/100")
        srows.append(f"| {c['elements']} | {c['rtol']:g} | "
                     f"{', '.join(f'{x:.2f}' for x in c['solvers']['idaklu_compiled']['cpu_ratio_to_project'])} | "
                     f"{c['speedup_vs_idaklu_compiled_cpu']:.2f} | {TARGET_SPEEDUP} | "
                     f"{'yes' if c['idaklu_as_accurate'] else 'no'} | {match} |")
    fhead = ("| elements | rtol | motor-on phase CPU ms | whole throw CPU ms | whole / phase (median of rounds) | "
             "target | steps phase / whole |\n|---|---|---|---|---|---|---|")
    frows = []
    for c in r["cases"]:
        phase, full = c["solvers"]["project"], c["solvers"]["project_full_throw"]
        frows.append(f"| {c['elements']} | {c['rtol']:g} | {phase['cpu_ms']:.1f} | {full['cpu_ms']:.1f} | "
                     f"{c['full_throw_to_phase_cpu']:.2f} | 1.3 | {phase['counts']['steps']} / "
                     f"{full['counts']['steps']} |")
    phead = ("| elements | rtol | driver | call CPU ms | energy terms | output samples (us each) | "
             "the steps: SUNDIALS, KLU, residuals, Jacobians |\n|---|---|---|---|---|---|---|")
    prows = [f"| {c['elements']} | {c['rtol']:g} | {q['driver']} | {q['call_ms']:.1f} | {q['energy_terms_ms']:.1f} | "
             f"{q['output_samples_ms']:.1f} ({q['output_us_per_sample']:.2f}) | {q['rest_ms']:.1f} |"
             for c in r["cases"] if (q := c.get("profile"))]
    tables = {"profile": "\n".join([phead, *prows, "", line]), "peers": peers,
              "speedup": "\n".join([shead, *srows, "", line]),
              "full_throw": "\n".join([fhead, *frows, "", line])}
    if "threads" in r:
        t = r["threads"]
        tables["threads"] = "\n".join([
            "| two threads on one model | time s | speed-up over one after the other |", "|---|---|---|",
            f"| one after the other ({2 * t['throws_per_thread']} throws) | {t['serial_s']:.2f} | 1 |",
            f"| two threads, an Integrator each | {t['threads_own_integrators_s']:.2f} | "
            f"{t['speedup_own_integrators']:.2f} |",
            f"| two threads sharing one Integrator | {t['threads_one_shared_s']:.2f} | {t['speedup_one_shared']:.2f} |",
            f"| two threads calling simulate() without an integrator | {t['threads_default_s']:.2f} | "
            f"{t['speedup_default']:.2f} |",
            "", line])
    return tables


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--elements", type=int, nargs="+", default=[20, 80])
    ap.add_argument("--rtol", type=float, nargs="+", default=[1e-3, 1e-6])
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--repeats", type=int, default=3, help="runs per round of the fast solvers (median)")
    ap.add_argument("--scipy-elements", type=int, nargs="*", default=[20],
                    help="meshes scipy runs on (default 20: at 80 elements a run takes many seconds)")
    ap.add_argument("--no-threads", action="store_true", help="skip the threads section")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    if argv is None:
        _pin_threads()
    settings = {"elements": args.elements, "rtol": args.rtol, "rounds": args.rounds, "repeats": args.repeats,
                "problem": "motor-on phase of the default throw, 1 ms samples", "assimulo": assimulo_status()}
    prov = provenance(settings)   # the code measured: taken before the run
    cases = []
    for n in args.elements:
        phase = Phase(n)
        reference = Project(phase, REFERENCE_TOL, energy="off", compiled=False).run()[0]
        check = toe_error(Idaklu(phase, REFERENCE_TOL, compiled=False).run()[0], reference)
        for rtol in args.rtol:
            case = bench_case(phase, reference, rtol, args.rounds, args.repeats,
                              ("BDF", "Radau") if n in args.scipy_elements else ())
            case["reference_check_m"] = check   # IDAKLU at 1e-10 against the reference
            case["profile"] = profile_project(phase, rtol)
            cases.append(case)
            print(f"N={n} rtol={rtol:g}: project {case['solvers']['project']['cpu_ms']:.1f} ms CPU, IDAKLU compiled "
                  f"{case['solvers']['idaklu_compiled']['cpu_ms']:.1f} ms; speed-up "
                  f"{case['speedup_vs_idaklu_compiled_cpu']:.2f}", file=sys.stderr)
    out = {"provenance": prov, "load_after_1_5_15": list(os.getloadavg()), "cases": cases}
    if not args.no_threads:
        out["threads"] = bench_threads()
    write_results(args.out, out)
    for text in markdown_tables(out).values():
        print(text, "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
