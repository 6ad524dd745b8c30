"""The sweep engine: every case of a spec simulated on Dask distributed, results as Parquet parts.

Cases are plain dicts (scenario, settings), sent to worker processes (CasADi objects cannot be
pickled); each worker builds one model and one Integrator per structure and reuses them, so a
case costs one simulate() call. Results arrive as they complete and are written in parts
(``results/part-*.parquet``, one row of summary metrics per case; ``traces/`` holds the
optional resampled signals), each part atomically (temporary file, then rename), so a killed
run leaves only whole parts. A rerun of the same spec into the same folder reads the cases
already recorded and runs only the rest. A case whose solver fails (or whose settings are
invalid) is recorded with its error, and the sweep goes on.
"""

from __future__ import annotations

import json
import os
import sys
import time
import uuid
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..integrate import Integrator
from ..io import write_bytes_atomic, write_text_atomic
from ..parameters import SwitchParameters
from ..simulate import simulate
from . import require
from .faults import THROW_SETTINGS, scenario
from .sampling import sample
from .spec import SweepSpec

FLOAT_METRICS = ("closed_at_s", "detected_at_s", "motor_off_at_s", "throw_time_s", "peak_current_A", "energy_J",
                 "peak_contact_force_N", "peak_penetration_mm", "landing_speed_m_s", "final_toe_a_mm",
                 "final_toe_b_mm", "wall_time_s")
FLUSH_SECONDS = 5.0


# ----------------------------------------------------------------------------- cases
def expand(spec: SweepSpec) -> list[dict]:
    """All cases of a spec: every scenario at every sample point, numbered in a fixed order.

    A case's settings are the scenario's (fault) settings overridden by the sample point's.
    """
    cases = []
    for ref in spec.scenarios:
        fault, level = scenario(ref)
        for point in sample(spec):
            cases.append({"case": len(cases), "scenario": ref, "fault": fault.name, "label": fault.label,
                          "severity": level or len(fault.levels), "settings": {**fault.settings(level), **point}})
    return cases


# ----------------------------------------------------------------------------- worker side
_SIMULATORS: dict = {}   # per worker process: (structure, solver, rtol, atol) -> (model, Integrator)


def _simulator(structure, throw: dict):
    key = (structure.with_elements(throw["n_elements"]), throw["solver"], throw["rtol"], throw["atol"])
    if key not in _SIMULATORS:
        model = key[0].build()
        _SIMULATORS[key] = (model, Integrator(model, throw["solver"], throw["rtol"], throw["atol"]))
    return _SIMULATORS[key]


def run_case(case: dict, throw: dict, trace: dict | None = None) -> tuple[dict, dict | None]:
    """Simulate one case (on a worker): its result row and, if asked, its resampled traces.

    trace: {"rate": Hz, "signals": [...]} or None. Any exception of the case is caught and
    recorded in the row (status "failed"), so one bad case never stops a sweep.
    """
    start = time.perf_counter()
    row = _base_row(case)
    try:
        settings = dict(case["settings"])
        voltage = settings.pop("voltage", throw["voltage"])
        params = SwitchParameters().replace(**{k: v for k, v in settings.items() if k not in THROW_SETTINGS})
        model, integ = _simulator(scenario(case["scenario"])[0].structure, throw)
        res = simulate(model, voltage=voltage, t_step=throw["t_step"], t_end=throw["t_end"], dt=throw["dt"],
                       params=params, integrator=integ)
    except Exception as exc:  # the case is recorded as failed, whatever went wrong
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}", case_wall_s=time.perf_counter() - start)
        return row, None
    summary = res.summary()
    row.update({k: summary[k] for k in FLOAT_METRICS}, closed=summary["closed"], off_reason=summary["off_reason"],
               voltage=float(voltage), status="done", case_wall_s=time.perf_counter() - start)
    return row, (_resample(res, case["case"], trace) if trace else None)


def _base_row(case: dict) -> dict:
    return {"case": case["case"], "scenario": case["scenario"], "fault": case["fault"], "label": case["label"],
            "severity": case["severity"], **case["settings"], "status": None, "error": None,
            "worker": f"{os.uname().nodename}:{os.getpid()}"}


def _resample(res, case_id: int, trace: dict) -> dict:
    """The chosen signals on a uniform grid of trace["rate"] Hz from 0 to the end of the run."""
    t = np.arange(0.0, res.t[-1] + 1e-9, 1.0 / trace["rate"])
    out = {"case": np.full(len(t), case_id, dtype=np.int64), "t_s": t}
    out.update({name: np.interp(t, res.t, res[name]) for name in trace["signals"]})
    return out


def failed_row(case: dict, exc: BaseException) -> dict:
    """The row of a case that never returned (its worker died, the scheduler lost it)."""
    row = _base_row(case)
    row.update(status="failed", error=f"{type(exc).__name__}: {exc}", worker=None)
    return row


# ----------------------------------------------------------------------------- storage
def result_schema(spec: SweepSpec):
    import pyarrow as pa
    swept = sorted({k for ref in spec.scenarios for k in scenario(ref)[0].settings(scenario(ref)[1])}
                   | {r.name for r in spec.ranges} | {"voltage"})
    fields = [("case", pa.int64()), ("scenario", pa.string()), ("fault", pa.string()), ("label", pa.string()),
              ("severity", pa.int64())]
    fields += [(name, pa.float64()) for name in swept]
    fields += [("status", pa.string()), ("error", pa.string()), ("closed", pa.bool_()), ("off_reason", pa.string())]
    fields += [(name, pa.float64()) for name in FLOAT_METRICS]
    fields += [("case_wall_s", pa.float64()), ("worker", pa.string())]
    return pa.schema(fields)


def trace_schema(spec: SweepSpec):
    import pyarrow as pa
    return pa.schema([("case", pa.int64()), ("t_s", pa.float64())]
                     + [(name, pa.float64()) for name in spec.trace_signals])


def write_parquet(table, path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink)
    write_bytes_atomic(path, sink.getvalue().to_pybytes())


class PartWriter:
    """Buffers finished cases and writes them as Parquet parts: traces first, then results.

    A case counts as finished once its results part exists; a traces part whose results part
    is missing (a kill between the two writes) is an orphan, removed on resume.
    """

    def __init__(self, out: Path, spec: SweepSpec):
        self.out, self.spec = out, spec
        self.schema, self.tschema = result_schema(spec), trace_schema(spec)
        self.rows: list[dict] = []
        self.traces: list[dict] = []
        self.last_flush = time.monotonic()

    def add(self, row: dict, trace: dict | None) -> None:
        self.rows.append(row)
        if trace is not None:
            self.traces.append(trace)
        if len(self.rows) >= self.spec.flush_every or time.monotonic() - self.last_flush > FLUSH_SECONDS:
            self.flush()

    def flush(self) -> None:
        import pyarrow as pa
        if not self.rows:
            return
        stem = f"part-{min(r['case'] for r in self.rows):07d}-{uuid.uuid4().hex[:8]}.parquet"
        if self.traces:
            columns = {f.name: np.concatenate([t[f.name] for t in self.traces]) for f in self.tschema}
            write_parquet(pa.table(columns, schema=self.tschema), self.out / "traces" / stem)
        columns = {f.name: [r.get(f.name) for r in self.rows] for f in self.schema}
        write_parquet(pa.table(columns, schema=self.schema), self.out / "results" / stem)
        self.rows, self.traces, self.last_flush = [], [], time.monotonic()


def _parts(folder: Path) -> list[Path]:
    return sorted(folder.glob("part-*.parquet")) if folder.is_dir() else []


def finished_cases(out: Path) -> set[int]:
    """Case numbers already recorded in out/results (done or failed); drops orphan trace parts."""
    import pyarrow.parquet as pq
    results = _parts(Path(out) / "results")
    names = {p.name for p in results}
    for orphan in (p for p in _parts(Path(out) / "traces") if p.name not in names):
        orphan.unlink()
    done: set[int] = set()
    for part in results:
        done.update(pq.read_table(part, columns=["case"]).column("case").to_pylist())
    return done


def read_results(out: str | Path):
    """All recorded result rows of a sweep folder as one pandas DataFrame, ordered by case."""
    return _read(Path(out) / "results").sort_values("case", ignore_index=True)


def read_traces(out: str | Path):
    """All recorded traces (long format: case, t_s, signals) as one pandas DataFrame."""
    return _read(Path(out) / "traces").sort_values(["case", "t_s"], ignore_index=True)


def _read(folder: Path):
    import pandas as pd
    import pyarrow.parquet as pq
    parts = _parts(folder)
    if not parts:
        raise ParameterError(f"no results in {str(folder)!r} (run the sweep first)")
    return pd.concat([pq.read_table(p).to_pandas() for p in parts], ignore_index=True)


def _manifest(out: Path, spec: SweepSpec, n_cases: int) -> None:
    """out/sweep.json ties the folder to one spec: resuming with another spec is an error."""
    path = out / "sweep.json"
    if path.is_file():
        old = json.loads(path.read_text(encoding="utf-8"))
        if old.get("digest") != spec.digest:
            raise ParameterError(f"--out {str(out)!r} holds another sweep ({old.get('name')!r}, spec digest "
                                 f"{old.get('digest')}); use a new folder or the same spec")
        return
    write_text_atomic(path, json.dumps({"name": spec.name, "digest": spec.digest, "cases": n_cases,
                                        "spec": spec.text}, indent=2))


# ----------------------------------------------------------------------------- engine
@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, timeout: float = 10.0):
    """A Dask client: on an existing scheduler (connecting for up to timeout s), or on an embedded
    LocalCluster of worker processes (one thread each: CasADi objects stay in their process)."""
    require("distributed")
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{timeout}s")
        except (OSError, TimeoutError) as exc:
            raise ParameterError(f"--scheduler {scheduler!r}: cannot connect ({exc})") from None
        with client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=40) as cluster, Client(cluster) as client:
        yield client


def run_sweep(spec: SweepSpec, out: str | Path, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, client=None) -> dict:
    """Run (or resume) a sweep into folder ``out``; returns {"cases", "done", "failed", "skipped", "out"}.

    done and failed count the cases finished by this run; skipped those found recorded.
    client: an existing distributed.Client (else one is made from scheduler/workers).
    """
    require("distributed", "pyarrow", "pandas")
    out = Path(out)
    cases = expand(spec)
    _manifest(out, spec, len(cases))
    recorded = finished_cases(out)
    todo = [c for c in cases if c["case"] not in recorded]
    counts = {"cases": len(cases), "done": 0, "failed": 0, "skipped": len(cases) - len(todo), "out": str(out)}
    if not todo:
        return counts
    if client is not None:
        _run(client, spec, todo, out, counts, progress)
    else:
        with dask_client(scheduler, workers) as own:
            _run(own, spec, todo, out, counts, progress)
    return counts


def _run(client, spec: SweepSpec, todo: list[dict], out: Path, counts: dict, progress: bool) -> None:
    from distributed import as_completed
    from tqdm import tqdm
    trace = {"rate": spec.trace_rate, "signals": list(spec.trace_signals)} if spec.traces else None
    run_id = uuid.uuid4().hex[:8]
    futures = client.map(run_case, todo, throw=spec.throw_settings, trace=trace, pure=False,
                         key=[f"switch-case-{run_id}-{c['case']}" for c in todo])
    case_of = {f.key: c for f, c in zip(futures, todo, strict=True)}
    writer = PartWriter(out, spec)
    bar = tqdm(total=len(todo), desc=f"sweep {spec.name}", disable=not progress, file=sys.stderr, leave=False)
    try:
        for future in as_completed(futures):
            try:
                row, tr = future.result()
            except Exception as exc:  # the worker died or the task was lost: record it, go on
                row, tr = failed_row(case_of[future.key], exc), None
            writer.add(row, tr)
            counts["done" if row["status"] == "done" else "failed"] += 1
            bar.update(1)
            future.release()
    finally:
        writer.flush()
        bar.close()
        client.cancel(futures)
