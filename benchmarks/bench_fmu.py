"""The plant's FMU in FMPy: export time, both throws' simulation time and accuracy, where the time goes.

Run: .venv/bin/python benchmarks/bench_fmu.py [--repeats 5] [--elements 10 20 40] [--out FILE.json]
(stored in bench_fmu_results.json with its provenance unless --out says otherwise)
For each mesh: the FMU is exported (code generation, then compilation), one untimed FMPy run
warms up, then the Fig 7 throw (120 V at 1 s, 6 s, 1 ms output) is simulated by FMPy's CVode
(BDF, dense difference-quotient Jacobian; FMPy does not call fmi2GetDirectionalDerivative) at the
FMU's default tolerance (1e-6) and at 1e-4, and the reverse throw (direction = reverse, the states
started at model.end_state("normal"), relay_start normal) at 1e-6; medians over the repeats.
Baselines in the same run: simulate() with its defaults (IDAS, rtol 1e-6) and in its fastest
configuration (compiled, 1e-3), each with its integrator built once and reused.
Accuracy is against simulate()'s defaults in the same direction: toe over the throw, current
before the cut-off, closure time. The cost breakdown counts FMPy's calls into the FMU and times
fmi2GetDerivatives alone, the size of each generated function, and the design choice: derivatives
with the mass matrix factored in every call against factored once (the same expressions, compiled
and called alike). The robustness table runs FMPy on a stone in blade A's gap (the toe pressed on
a 1e9 N/m contact) at four tolerances, for two trip settings, and counts the runs CVode completes.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import tempfile
import time
from ctypes import POINTER, c_double
from pathlib import Path

import casadi as ca
import numpy as np
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import FMU2Model
from provenance import provenance, provenance_line, write_results

from switch_casadi import Integrator, SwitchModel, SwitchParameters, simulate
from switch_casadi.fmu import export_fmu, plant_functions
from switch_casadi.integrate import PointEvaluator

FIG7 = np.array([(0.0, 0.0, True), (1.0, 0.0, True), (1.0, 120.0, True), (6.0, 120.0, True)],
                dtype=[("time", float), ("act0.voltage", float), ("act0.on", bool)])
REVERSE = np.array([(0.0, 0.0, -1), (1.0, 0.0, -1), (1.0, 120.0, -1), (6.0, 120.0, -1)],
                   dtype=[("time", float), ("act0.voltage", float), ("direction", np.int32)])
OUTPUTS = ["toe_a", "toe_b", "current", "closed_at"]
# a stone 20 mm before blade A's rail: a 0.7 A trip armed after 1 s trips 0.12 s after the toe meets it;
# an 8 A trip only after 2 s pressed on it
STONES = ({"obstruction_gap": 0.02, "trip_current": 0.7, "trip_blanking": 1.0},
          {"obstruction_gap": 0.02, "trip_current": 8.0})
STONE_TOLERANCES = (1e-4, 2e-5, 2e-6, 1e-6)


def median_time(run, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = run()
        times.append(time.perf_counter() - t0)
    return float(np.median(times)), out


def errors(result, native) -> dict:
    t = result["time"]
    off = native.summary()["motor_off_at_s"]
    toe = max(np.max(np.abs(result[k] - np.interp(t, native.t, native[k]))) for k in ("toe_a", "toe_b"))
    before = t < off - 1e-4
    current = np.max(np.abs(result["current"] - np.interp(t, native.t, native["current"]))[before])
    return {"toe_mm": float(toe * 1e3), "current_A": float(current),
            "closure_s": float(abs(result["closed_at"][-1] - native.summary()["closed_at_s"]))}


def call_counts(path: Path) -> dict:
    """How often FMPy calls the FMU during one throw (an untimed, counting run)."""
    counts = dict.fromkeys(("getDerivatives", "getEventIndicators", "setContinuousStates", "newDiscreteStates"), 0)
    originals = {name: getattr(FMU2Model, name) for name in counts}

    def counting(name):
        def wrapper(self, *args, **kwargs):
            counts[name] += 1
            return originals[name](self, *args, **kwargs)
        return wrapper
    for name in counts:
        setattr(FMU2Model, name, counting(name))
    try:
        simulate_fmu(str(path), stop_time=6.0, input=FIG7, output=["toe_a"], output_interval=1e-3)
    finally:
        for name, f in originals.items():
            setattr(FMU2Model, name, f)
    return counts


def derivative_call_us(path: Path, state: np.ndarray, n: int = 20000) -> float:
    """Microseconds per fmi2GetDerivatives (after fmi2SetContinuousStates), called from Python through ctypes."""
    md = read_model_description(str(path))
    folder = extract(str(path))
    fmu = FMU2Model(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.modelExchange.modelIdentifier,
                    instanceName="bench")
    fmu.instantiate()
    fmu.setupExperiment(startTime=0.0)
    fmu.enterInitializationMode()
    fmu.exitInitializationMode()
    fmu.newDiscreteStates()
    fmu.enterContinuousTimeMode()
    vr = {v.name: v.valueReference for v in md.modelVariables}
    fmu.setReal([vr["act0.voltage"]], [120.0])
    x = np.ascontiguousarray(state, dtype=float)
    dx = np.zeros_like(x)
    px, pdx = x.ctypes.data_as(POINTER(c_double)), dx.ctypes.data_as(POINTER(c_double))
    t0 = time.perf_counter()
    for k in range(n):
        x[0] = state[0] * (1 + 1e-12 * (k % 2))   # a new state each call: nothing cached
        fmu.setContinuousStates(px, len(x))
        fmu.getDerivatives(pdx, len(x))
    per_call = (time.perf_counter() - t0) / n * 1e6
    fmu.terminate()
    fmu.freeInstance()
    return per_call


def factoring_cost_us(model, state: np.ndarray, folder: Path, n: int = 20000) -> dict:
    """Microseconds per derivative evaluation, compiled alike and called alike (CasADi buffers): the mass
    matrix factored inside every call (the FMU's derivatives with its factors computed from p in the same
    expression, common subexpressions merged alike) against factored once per parameter set (the FMU's:
    the factors are an input)."""
    fns = plant_functions(model)
    t, x, u, p = (ca.SX.sym(name, *fns.derivatives.size_in(name)) for name in ("t", "x", "u", "p"))
    inline = fns.derivatives(t, x, u, p, *fns.mass(p))
    per_call = ca.Function("per_call", [t, x, u, p], ca.cse([inline]))
    generator = ca.CodeGenerator("factoring.c")
    generator.add(per_call)
    generator.add(fns.derivatives)
    generator.generate(str(folder) + os.sep)
    library = folder / "factoring.so"
    compiler = os.environ.get("CC", "cc")
    subprocess.run([compiler, "-O2", "-fPIC", "-shared", str(folder / "factoring.c"), "-o", str(library), "-lm"],
                   check=True)
    p, u = model.parameter_vector(), model.input_vector(120.0)
    D, LT = (np.array(v.nonzeros()) for v in fns.mass(p))   # the factors' nonzeros, as the FMU holds them
    out = {}
    for name, args in (("per_call", (0.0, state, u, p)), (fns.derivatives.name(), (0.0, state, u, p, D, LT))):
        f = PointEvaluator(ca.external(name, str(library)))
        t0 = time.perf_counter()
        for _ in range(n):
            f(*args)
        out[name] = (time.perf_counter() - t0) / n * 1e6
    return {"factored_per_call_us": out["per_call"], "factored_once_us": out[fns.derivatives.name()],
            "instructions": {f.name(): f.n_instructions() for f in (*fns.all(), per_call)}}


def stone_robustness(model, path: Path) -> list[dict]:
    """Does FMPy's CVode complete a throw with the toe pressed on a stone? Each case at each tolerance,
    with the trip time's difference from simulate()'s where it does."""
    rows = []
    for changes in STONES:
        native = simulate(model, params=SwitchParameters().replace(**changes)).events.motor_off_at
        for tol in STONE_TOLERANCES:
            row = {**changes, "rtol": tol, "native_motor_off_at": native}
            try:
                result = simulate_fmu(str(path), stop_time=6.0, input=FIG7, relative_tolerance=tol,
                                      output_interval=1e-3, output=["motor_off_at"], start_values=changes)
                rows.append({**row, "completed": True, "motor_off_error_s": float(result["motor_off_at"][-1]) - native})
            except Exception as exc:   # FMPy raises a bare Exception with CVode's message
                rows.append({**row, "completed": False, "error": str(exc)[-160:]})
    return rows


def bench_mesh(n_elements: int, repeats: int, folder: Path) -> dict:
    model = SwitchModel(n_elements=n_elements)
    path = folder / f"switch_{n_elements}.fmu"
    stages = []
    export = export_fmu(model, path, progress=lambda message: stages.append((time.perf_counter(), message)))
    compile_s = export.build_s - (stages[1][0] - stages[0][0]) if len(stages) > 1 else float("nan")
    default, fast = Integrator(model), Integrator(model, rtol=1e-3, atol=1e-3, compiled=True)
    native_default = simulate(model, integrator=default)   # also the warm-up of both integrators
    native_reverse = simulate(model, integrator=default, direction="reverse")
    simulate(model, integrator=fast)
    row = {"elements": n_elements, "states": len(model.states), "export_s": export.build_s,
           "compile_s": compile_s, "fmu_kib": export.size_bytes / 1024}
    end = model.end_state("normal")
    from_normal_end = {**{name: float(end[i]) for i, name in enumerate(model.states)}, "relay_start": 1}
    runs = (("fmpy_rtol_1e-06", 1e-6, FIG7, {}, native_default), ("fmpy_rtol_0.0001", 1e-4, FIG7, {}, native_default),
            ("fmpy_reverse_rtol_1e-06", 1e-6, REVERSE, from_normal_end, native_reverse))
    for key, tol, signal, start, native in runs:
        def fmpy_run(tol=tol, signal=signal, start=start):
            return simulate_fmu(str(path), stop_time=6.0, input=signal, relative_tolerance=tol, output_interval=1e-3,
                                output=OUTPUTS, start_values=start)
        fmpy_run()   # warm-up: loading the library, first-touch memory
        seconds, result = median_time(fmpy_run, repeats)
        row[key] = {"s": seconds, **errors(result, native)}
    row["simulate_default_s"], _ = median_time(lambda: simulate(model, integrator=default), repeats)
    row["simulate_fastest_s"], _ = median_time(lambda: simulate(model, integrator=fast), repeats)
    row["ratio_fmpy_to_simulate_default"] = row["fmpy_rtol_1e-06"]["s"] / row["simulate_default_s"]
    row["calls"] = call_counts(path)
    moving = native_default.X[np.searchsorted(native_default.t, 2.5)]
    row["get_derivatives_us"] = derivative_call_us(path, moving)
    row.update(factoring_cost_us(model, moving, folder))
    row["stone_robustness"] = stone_robustness(model, path)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed runs per configuration (default 5)")
    ap.add_argument("--elements", type=int, nargs="+", default=[10, 20], help="meshes (default 10 20)")
    ap.add_argument("--out", metavar="FILE.json", default=str(RESULTS),
                    help="where the figures are stored, with their provenance (default the docs' results file)")
    args = ap.parse_args()
    prov = provenance({"repeats": args.repeats, "elements": args.elements})   # the code measured: taken before the run
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        rows = [bench_mesh(n, args.repeats, Path(tmp)) for n in args.elements]
    load = {"load_average_before": load_before, "load_average_after": os.getloadavg()[0]}
    print(f"load average (1 min) {load_before:.1f} before, {load['load_average_after']:.1f} after, on "
          f"{os.cpu_count()} cores")
    for r in rows:
        f6, f4 = r["fmpy_rtol_1e-06"], r["fmpy_rtol_0.0001"]
        print(f"{r['elements']} elements/blade, {r['states']} states: export {r['export_s']:.1f} s "
              f"(compile {r['compile_s']:.1f} s), {r['fmu_kib']:.0f} KiB")
        print(f"  FMPy CVode rtol 1e-6: {f6['s'] * 1e3:.0f} ms  (toe {f6['toe_mm']:.1e} mm, current "
              f"{f6['current_A']:.1e} A, closure {f6['closure_s']:.1e} s)")
        print(f"  FMPy CVode rtol 1e-4: {f4['s'] * 1e3:.0f} ms  (toe {f4['toe_mm']:.1e} mm, current "
              f"{f4['current_A']:.1e} A, closure {f4['closure_s']:.1e} s)")
        fr = r["fmpy_reverse_rtol_1e-06"]
        print(f"  FMPy CVode rtol 1e-6, reverse throw: {fr['s'] * 1e3:.0f} ms  (toe {fr['toe_mm']:.1e} mm, current "
              f"{fr['current_A']:.1e} A, closure {fr['closure_s']:.1e} s)")
        print(f"  simulate() defaults {r['simulate_default_s'] * 1e3:.1f} ms, fastest "
              f"{r['simulate_fastest_s'] * 1e3:.1f} ms; FMPy / simulate() defaults = "
              f"{r['ratio_fmpy_to_simulate_default']:.0f}x")
        inside = r["calls"]["getDerivatives"] * r["get_derivatives_us"] * 1e-3
        print(f"  FMPy calls per throw: {r['calls']}; fmi2GetDerivatives {r['get_derivatives_us']:.1f} us per call "
              f"({inside:.0f} ms of the throw)")
        print(f"  derivatives with M factored in every call {r['factored_per_call_us']:.1f} us, factored once "
              f"{r['factored_once_us']:.1f} us; generated instructions {r['instructions']}")
        for case in STONES:
            runs = [s for s in r["stone_robustness"] if all(s[k] == v for k, v in case.items())]
            done = ", ".join(f"{s['rtol']:g} "
                             + (f"trip {s['motor_off_error_s']:+.1e} s" if s["completed"] else "failed") for s in runs)
            print(f"  stone, trip {case['trip_current']:g} A: {done}")
    write_results(args.out, {"provenance": prov, **load, "rows": rows})


RESULTS = Path(__file__).with_name("bench_fmu_results.json")


def speed_table(results: dict) -> str:
    """Per mesh: export, FMPy's throws against simulate() and their differences (docs/fmu.md)."""
    lines = ["| elements per blade | states | export (compile) | FMU | FMPy rtol 1e-6: throw, toe, current, closure "
             "| FMPy rtol 1e-4 | FMPy, reverse throw | `simulate()` defaults / fastest | FMPy / `simulate()` |",
             "|---|---|---|---|---|---|---|---|---|"]
    def run(f: dict) -> str:
        return f"{f['s']:.2f} s, {f['toe_mm']:.1e} mm, {f['current_A']:.1e} A, {f['closure_s']:.1e} s"
    for r in results.get("rows", []):
        lines.append(f"| {r['elements']} | {r['states']} | {r['export_s']:.1f} s ({r['compile_s']:.1f} s) | "
                     f"{r['fmu_kib']:.0f} KiB | {run(r['fmpy_rtol_1e-06'])} | {run(r['fmpy_rtol_0.0001'])} | "
                     f"{run(r['fmpy_reverse_rtol_1e-06'])} | {r['simulate_default_s'] * 1e3:.0f} / "
                     f"{r['simulate_fastest_s'] * 1e3:.0f} ms | {r['ratio_fmpy_to_simulate_default']:.1f}× |")
    return "\n".join(lines)


def cost_table(results: dict) -> str:
    """Per mesh: where FMPy's throw goes (its calls into the FMU, the derivatives' share) (docs/fmu.md)."""
    lines = ["| elements per blade | FMPy throw, rtol 1e-6 | calls: derivatives / event indicators / set states "
             "| fmi2GetDerivatives per call | of the throw | derivatives, mass matrix factored per call / once |",
             "|---|---|---|---|---|---|"]
    for r in results.get("rows", []):
        c = r["calls"]
        inside = c["getDerivatives"] * r["get_derivatives_us"] * 1e-6
        lines.append(f"| {r['elements']} | {r['fmpy_rtol_1e-06']['s']:.2f} s | {c['getDerivatives']} / "
                     f"{c['getEventIndicators']} / {c['setContinuousStates']} | {r['get_derivatives_us']:.1f} us "
                     f"| {inside * 1e3:.0f} ms | {r['factored_per_call_us']:.1f} / {r['factored_once_us']:.1f} us |")
    return "\n".join(lines)


def stones_table(results: dict) -> str:
    """Per mesh and trip setting: which of FMPy's runs on a toe pressed on a stone complete (docs/fmu.md)."""
    lines = ["| elements per blade | trip | " + " | ".join(f"rtol {t:g}" for t in STONE_TOLERANCES) + " |",
             "|---|---|" + "---|" * len(STONE_TOLERANCES)]
    for r in results.get("rows", []):
        for case in STONES:
            runs = {s["rtol"]: s for s in r["stone_robustness"] if all(s[k] == v for k, v in case.items())}
            cells = [("cut-off " + f"{runs[t]['motor_off_error_s']:+.1e} s") if runs[t]["completed"] else "failed"
                     for t in STONE_TOLERANCES if t in runs]
            lines.append(f"| {r['elements']} | {case['trip_current']:g} A | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def markdown_tables() -> dict[str, str]:
    """The docs' tables of the stored run (benchmarks/readme_numbers.py)."""
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    load = results.get("load_average_before")
    note = f"Load average {load:.1f} (1 min) at the start of the run.\n\n" if load is not None else ""
    line = provenance_line(results.get("provenance"))
    return {"speed": f"{speed_table(results)}\n\n{note}{line}", "cost": f"{cost_table(results)}\n\n{line}",
            "stones": f"{stones_table(results)}\n\n{line}"}


if __name__ == "__main__":
    main()
