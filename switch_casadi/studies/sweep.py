"""The sweep engine: every case of a spec simulated on Dask distributed, results as Parquet parts.

Cases are plain dicts (scenario, settings), sent to worker processes (CasADi objects cannot be
pickled). Each worker runs its cases in a child process (runner.py) that builds one model and
one Integrator per structure and reuses them, so a case costs one simulate() call, and that is
killed when a case overruns ``case_timeout``. Results arrive as they complete and are written in
parts (``results/part-*.parquet``, one row of summary metrics per case; ``traces/`` holds the
optional resampled signals), each part atomically (temporary file, then rename), so a killed
run leaves only whole parts. A case whose solver fails, whose settings are invalid or that
runs out of time is recorded with its error, and the sweep goes on.

A folder belongs to one sweep and one run at a time: ``sweep.lock`` is held while a run writes
(a second run is refused, naming the holder; a lock left by a dead process is taken over), and
every part records the spec's digest, every row its case's settings. A rerun of the same spec
into the same folder checks what is recorded and runs only the rest: a part that cannot be read
(truncated, empty) or whose rows are not the spec's cases is set aside (renamed ``*.damaged``,
never deleted) and its cases are run again; parts of another sweep are refused. Results are read
back keyed by case: a case recorded twice is read once.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
import uuid
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..integrate import Integrator
from ..io import write_bytes_atomic, write_text_atomic
from ..locks import LockHeldError, describe, held
from ..parameters import SwitchParameters
from ..simulate import simulate
from . import require
from .faults import THROW_SETTINGS, scenario
from .runner import runner
from .sampling import sample
from .spec import SweepSpec

log = logging.getLogger(__name__)

FLOAT_METRICS = ("closed_at_s", "detected_at_s", "motor_off_at_s", "throw_time_s", "peak_current_A", "energy_J",
                 "peak_contact_force_N", "peak_penetration_mm", "landing_speed_m_s", "final_toe_a_mm",
                 "final_toe_b_mm", "wall_time_s")
FLUSH_SECONDS = 5.0
PART_META = b"switch_casadi.sweep"   # Parquet schema metadata of every part: {"digest", "name"}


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
_SIMULATORS: dict = {}   # per process running cases: (structure, solver, rtol, atol) -> (model, Integrator)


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


def run_case_limited(case: dict, throw: dict, trace: dict | None = None,
                     timeout: float | None = None) -> tuple[dict, dict | None]:
    """run_case in this worker's child process, stopped after timeout s of simulation (the
    case then recorded as failed, the child replaced): the Dask task of a sweep."""
    outcome = runner().call(_prepare, run_case, (case, throw, trace), timeout)
    if outcome.state == "done":
        return outcome.value
    row = _base_row(case)
    if outcome.state == "timeout":
        error = (f"CaseTimeout: stopped after case_timeout = {timeout:g} s (the simulation had not finished; "
                 "raise sweep.case_timeout to let such cases run)")
    elif outcome.state == "died":
        error = f"WorkerDied: the case's process ended ({outcome.value})"
    else:
        error = str(outcome.value)
    row.update(status="failed", error=error, case_wall_s=outcome.elapsed_s,
               worker=f"{os.uname().nodename}:{outcome.pid}")
    return row, None


def _prepare(case: dict, throw: dict, trace: dict | None = None) -> None:
    """Build the case's model and integrator (in the child, before its time limit starts)."""
    _simulator(scenario(case["scenario"])[0].structure, throw)


def _settings_text(settings: dict) -> str:
    """A case's settings as recorded in its row (and compared on resume)."""
    return json.dumps(settings, sort_keys=True)


def _base_row(case: dict) -> dict:
    return {"case": case["case"], "scenario": case["scenario"], "fault": case["fault"], "label": case["label"],
            "severity": case["severity"], **case["settings"], "settings": _settings_text(case["settings"]),
            "status": None, "error": None, "worker": f"{os.uname().nodename}:{os.getpid()}"}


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
    fields += [(name, pa.float64()) for name in swept] + [("settings", pa.string())]
    fields += [("status", pa.string()), ("error", pa.string()), ("closed", pa.bool_()), ("off_reason", pa.string())]
    fields += [(name, pa.float64()) for name in FLOAT_METRICS]
    fields += [("case_wall_s", pa.float64()), ("worker", pa.string())]
    return pa.schema(fields, metadata=_part_meta(spec))


def trace_schema(spec: SweepSpec):
    import pyarrow as pa
    return pa.schema([("case", pa.int64()), ("t_s", pa.float64())]
                     + [(name, pa.float64()) for name in spec.trace_signals], metadata=_part_meta(spec))


def _part_meta(spec: SweepSpec) -> dict:
    return {PART_META: json.dumps({"digest": spec.digest, "name": spec.name}).encode()}


def _part_digest(schema) -> str | None:
    """The spec digest a part was written for (None: written without one)."""
    try:
        return json.loads((schema.metadata or {})[PART_META])["digest"]
    except (KeyError, ValueError, TypeError):
        return None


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


def _read_part(path: Path):
    """(table, None), or (None, why it cannot be used): truncated, empty, not Parquet."""
    import pyarrow.parquet as pq
    try:
        table = pq.read_table(path)
    except Exception as exc:  # ArrowInvalid, OSError, ...: whatever the file is, it is not a part
        return None, f"cannot be read ({type(exc).__name__}: {str(exc).strip().splitlines()[0][:120]})"
    if table.num_rows == 0:
        return None, "holds no rows"
    return table, None


def _rows_problem(table, cases: list[dict]) -> str | None:
    """None if every row is the spec's case of its number (same scenario, same settings)."""
    for case, ref, settings in zip(table.column("case").to_pylist(), table.column("scenario").to_pylist(),
                                   table.column("settings").to_pylist(), strict=True):
        if not (0 <= case < len(cases) and cases[case]["scenario"] == ref
                and _settings_text(cases[case]["settings"]) == settings):
            expected = (f"{cases[case]['scenario']} {_settings_text(cases[case]['settings'])}"
                        if 0 <= case < len(cases) else "no such case")
            return f"records case {case} as {ref} {settings}, the spec has {expected}"
    return None


def _traces_problem(out: Path, part: Path, table, spec: SweepSpec) -> str | None:
    """None if the part's traces (if the spec has them and any case of it is done) are there and whole."""
    import pyarrow.parquet as pq
    path = out / "traces" / part.name
    if not path.exists():
        done = "done" in table.column("status").to_pylist()
        return "has no traces part" if spec.traces and done else None
    try:
        meta = pq.read_schema(path)
        rows = pq.read_metadata(path).num_rows
    except Exception as exc:  # truncated, empty, not Parquet
        return f"has a traces part that cannot be read ({type(exc).__name__})"
    if _part_digest(meta) != spec.digest or not rows:
        return "has a traces part of another sweep or without rows"
    return None


def _drop_orphan_traces(out: Path) -> None:
    """A traces part whose results part is missing (a kill between the two writes) is removed:
    its cases were never recorded and run again."""
    names = {p.name for p in _parts(out / "results")}
    for orphan in (p for p in _parts(out / "traces") if p.name not in names):
        orphan.unlink()


def recorded_cases(out: Path, spec: SweepSpec, cases: list[dict]) -> tuple[set[int], list[str]]:
    """The cases already recorded in out for this spec, and the parts set aside while finding them.

    A part that cannot be read, holds no rows, records other settings for a case than the spec
    gives it, or whose traces are damaged, is set aside (``*.damaged``) and its cases are not
    counted; parts of another sweep (another digest, or none) are refused before anything moves.
    """
    out = Path(out)
    _drop_orphan_traces(out)
    done: set[int] = set()
    aside, foreign = [], []
    for part in _parts(out / "results"):
        table, problem = _read_part(part)
        if problem is None:
            digest = _part_digest(table.schema)
            if digest != spec.digest:
                foreign.append((part, digest))
                continue
            problem = _rows_problem(table, cases) or _traces_problem(out, part, table, spec)
        if problem is None:
            done.update(table.column("case").to_pylist())
        else:
            aside.append((part, problem))
    if foreign:
        part, digest = foreign[0]
        raise ParameterError(f"--out {str(out)!r} holds {len(foreign)} result part(s) of another sweep (e.g. "
                             f"{part.name}: spec digest {digest or 'not recorded'}, this spec {spec.digest}); "
                             "use a new folder, or the spec that wrote them")
    for part, problem in aside:
        _set_aside(out, part, problem)
    return done, [part.name for part, _ in aside]


def _set_aside(out: Path, part: Path, problem: str) -> None:
    """Rename a part (and its traces) to *.damaged: kept for inspection, no longer read."""
    for path in (part, out / "traces" / part.name):
        if path.exists():
            os.replace(path, path.with_name(path.name + ".damaged"))
    log.warning("set aside %s: it %s; its cases are run again (the file is kept as %s.damaged)",
                part.relative_to(out), problem, part.name)


def _catalog(out: Path) -> list[tuple[str, object]]:
    """The parts to read and, of each, only the rows of cases not read from an earlier part:
    [(part name, table)]. Keyed by case, so a case recorded twice (two runs that raced before
    the folder lock) is read once, from its first part.

    Only readable parts of the folder's sweep (sweep.json's digest; without it, the one digest
    all parts share) are read; the others are skipped with a warning.
    """
    import pyarrow as pa
    manifest = out / "sweep.json"
    expected = json.loads(manifest.read_text(encoding="utf-8")).get("digest") if manifest.is_file() else None
    tables = []
    for part in _parts(out / "results"):
        table, problem = _read_part(part)
        if problem is None and expected is not None and _part_digest(table.schema) != expected:
            problem = "belongs to another sweep"
        if problem is not None:
            log.warning("skipped %s: it %s (resume the sweep to run its cases again)", part.relative_to(out), problem)
            continue
        tables.append((part.name, table))
    if expected is None and len({_part_digest(t.schema) for _, t in tables}) > 1:
        raise ParameterError(f"{str(out)!r} holds the parts of different sweeps and no sweep.json")
    seen: set[int] = set()
    catalog = []
    for name, table in tables:
        first = []
        for i, case in enumerate(table.column("case").to_pylist()):
            if case not in seen:
                seen.add(case)
                first.append(i)
        if first:
            catalog.append((name, table.take(pa.array(first, type=pa.int64()))))
    return catalog


def read_results(out: str | Path):
    """All recorded result rows of a sweep folder as one pandas DataFrame, one row per case, ordered by case."""
    import pyarrow as pa
    catalog = _catalog(Path(out))
    if not catalog:
        raise ParameterError(f"no results in {str(Path(out) / 'results')!r} (run the sweep first)")
    table = pa.concat_tables([t for _, t in catalog], promote_options="default")
    return table.to_pandas().sort_values("case", ignore_index=True)


def read_traces(out: str | Path):
    """All recorded traces (long format: case, t_s, signals) as one pandas DataFrame, each case's
    from the part its result row is read from."""
    import pandas as pd
    import pyarrow.parquet as pq
    out = Path(out)
    frames = []
    for name, table in _catalog(out):
        path = out / "traces" / name
        if path.exists():
            frame = pq.read_table(path).to_pandas()
            frames.append(frame[frame["case"].isin(table.column("case").to_pylist())])
    if not frames:
        raise ParameterError(f"no traces in {str(out / 'traces')!r} (run a sweep with traces = true first)")
    return pd.concat(frames, ignore_index=True).sort_values(["case", "t_s"], ignore_index=True)


def _check_manifest(out: Path, spec: SweepSpec) -> bool:
    """out/sweep.json ties the folder to one spec: resuming with another spec is an error. True if it exists."""
    path = out / "sweep.json"
    if not path.is_file():
        return False
    old = json.loads(path.read_text(encoding="utf-8"))
    if old.get("digest") != spec.digest:
        raise ParameterError(f"--out {str(out)!r} holds another sweep ({old.get('name')!r}, spec digest "
                             f"{old.get('digest')}); use a new folder or the same spec")
    return True


def _write_manifest(out: Path, spec: SweepSpec, n_cases: int) -> None:
    write_text_atomic(out / "sweep.json", json.dumps({"name": spec.name, "digest": spec.digest, "cases": n_cases,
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
    with ExitStack() as stack:
        try:
            out.mkdir(parents=True, exist_ok=True)
            stack.enter_context(held(out / "sweep.lock", wait=False))
        except LockHeldError as exc:
            raise ParameterError(f"--out {str(out)!r} is in use by another sweep run ({describe(exc.holder)}); "
                                 "wait for it to finish or use another folder") from None
        except OSError as exc:
            raise ParameterError(f"--out {str(out)!r} cannot be used as the sweep's folder "
                                 f"({exc.strerror or exc})") from None
        return _run_locked(spec, out, scheduler, workers, progress, client)


def _run_locked(spec: SweepSpec, out: Path, scheduler, workers, progress: bool, client) -> dict:
    cases = expand(spec)
    has_manifest = _check_manifest(out, spec)
    recorded, aside = recorded_cases(out, spec, cases)
    if not has_manifest:
        _write_manifest(out, spec, len(cases))
    todo = [c for c in cases if c["case"] not in recorded]
    counts = {"cases": len(cases), "done": 0, "failed": 0, "skipped": len(cases) - len(todo),
              "set_aside": len(aside), "out": str(out)}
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
    futures = client.map(run_case_limited, todo, throw=spec.throw_settings, trace=trace, timeout=spec.case_timeout,
                         pure=False, key=[f"switch-case-{run_id}-{c['case']}" for c in todo])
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
