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

import itertools
import json
import logging
import os
import signal
import threading
import time
import uuid
from collections.abc import Sequence
from contextlib import ExitStack, contextmanager, suppress
from multiprocessing import resource_tracker
from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import ParameterError
from ..integrate import Integrator
from ..io import write_bytes_atomic, write_text_atomic
from ..locks import LockHeldError, describe, held
from ..parameters import SwitchParameters
from ..simulate import simulate
from . import DEFAULT_MAX_CASES, DEFAULT_MAX_GB, require
from .faults import THROW_SETTINGS, scenario
from .runner import runner
from .sampling import count_points, sample
from .spec import SweepSpec

log = logging.getLogger(__name__)

FLOAT_METRICS = ("closed_at_s", "detected_at_s", "motor_off_at_s", "throw_time_s", "peak_current_A", "energy_J",
                 "peak_contact_force_N", "peak_penetration_m", "landing_speed_m_s", "final_toe_a_m",
                 "final_toe_b_m", "wall_time_s")
FLUSH_SECONDS = 5.0
PART_META = b"switch_casadi.sweep"   # Parquet schema metadata of every part: {"digest", "name"}


# ----------------------------------------------------------------------------- cases
class Cases(Sequence):
    """All cases of a spec: every scenario at every sample point, numbered in a fixed order, each
    made when asked for (a sweep holds only the cases in flight, never the whole list).

    A case's settings are the scenario's (fault) settings together with the sample point's (a
    spec never sweeps what one of its scenarios sets).
    """

    def __init__(self, spec: SweepSpec):
        self.scenarios = [(ref, *scenario(ref)) for ref in spec.scenarios]
        self.points = sample(spec)

    def __len__(self) -> int:
        return len(self.scenarios) * len(self.points)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[j] for j in range(*k.indices(len(self)))]
        if not 0 <= k < len(self):
            raise IndexError(f"case {k} of {len(self)}")
        which, j = divmod(k, len(self.points))
        ref, fault, level = self.scenarios[which]
        return {"case": k, "scenario": ref, "fault": fault.name, "label": fault.label,
                "severity": level or len(fault.levels), "settings": {**fault.settings(level), **self.points[j]}}


def expand(spec: SweepSpec) -> Cases:
    """The cases of a spec (see Cases)."""
    return Cases(spec)


# ----------------------------------------------------------------------------- size
ROW_TEXT_BYTES = 200   # a result row's strings (scenario, fault, label, status, worker) and their offsets


def sweep_size(spec: SweepSpec) -> dict:
    """The sweep's case count and the memory its results take when read back (read_results,
    read_traces): {"cases", "points", "scenarios", "result_bytes", "trace_bytes"}; counted
    from the spec alone, before any case is made."""
    points = count_points(spec)
    cases = points * len(spec.scenarios)
    row = 8 * len(result_schema(spec)) + ROW_TEXT_BYTES + 24 * (len(spec.ranges) + 2)   # + the settings text
    samples = int(spec.throw_settings["t_end"] * spec.trace_rate) + 1
    trace = 8 * samples * (2 + len(spec.trace_signals)) if spec.traces else 0
    return {"cases": cases, "points": points, "scenarios": len(spec.scenarios),
            "result_bytes": cases * row, "trace_bytes": cases * trace}


def check_size(spec: SweepSpec, max_cases: int = DEFAULT_MAX_CASES, max_gb: float = DEFAULT_MAX_GB) -> dict:
    """Refuse a sweep above max_cases cases or whose results need more than max_gb GB to read
    back, naming both figures and how to lift the limit; its size (sweep_size) otherwise."""
    size = sweep_size(spec)
    need_gb = (size["result_bytes"] + size["trace_bytes"]) / 1e9
    if size["cases"] > max_cases or need_gb > max_gb:
        traces = f" (traces {size['trace_bytes'] / 1e9:.3g} GB)" if spec.traces else ""
        raise ParameterError(
            f"sweep {spec.name!r} has {size['cases']:,} cases ({size['points']:,} sample points x "
            f"{size['scenarios']} scenario(s)); their results need about {need_gb:.3g} GB to read back{traces}: "
            f"above the limits of {max_cases:,} cases and {max_gb:g} GB (raise them with --max-cases and --max-gb, "
            "or run_sweep(max_cases=..., max_gb=...))")
    return size


# ----------------------------------------------------------------------------- worker side
_SIMULATORS: dict = {}   # per process running cases: (structure, solver, rtol, atol, compiled) -> (model, Integrator)


def _simulator(structure, throw: dict):
    compiled = throw.get("compiled", False)
    key = (structure.with_elements(throw["n_elements"]), throw["solver"], throw["rtol"], throw["atol"], compiled)
    if key not in _SIMULATORS:
        model = key[0].build()
        _SIMULATORS[key] = (model, Integrator(model, throw["solver"], throw["rtol"], throw["atol"], compiled=compiled))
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
    status = "failed"
    if outcome.state == "timeout":
        error = (f"CaseTimeout: stopped after case_timeout = {timeout:g} s (the simulation had not finished; "
                 "raise sweep.case_timeout to let such cases run)")
    elif outcome.state == "died":
        status, error = "killed", f"WorkerDied: the case's process ended ({outcome.value})"
    else:
        error = str(outcome.value)
    row.update(status=status, error=error, case_wall_s=outcome.elapsed_s,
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
            "status": None, "error": None, "worker": f"{os.uname().nodename}:{os.getpid()}",
            "attempt": case.get("attempt", 1)}


def _resample(res, case_id: int, trace: dict) -> dict:
    """The chosen signals on a uniform grid of trace["rate"] Hz from 0 to the end of the run."""
    t = np.arange(0.0, res.t[-1] + 1e-9, 1.0 / trace["rate"])
    out = {"case": np.full(len(t), case_id, dtype=np.int64), "t_s": t}
    out.update({name: np.interp(t, res.t, res[name]) for name in trace["signals"]})
    return out


def lost_row(case: dict, exc: BaseException) -> dict:
    """The row of a case that never returned (its worker died, the scheduler lost it): not the
    case's doing, so it is "killed", run again on resume."""
    row = _base_row(case)
    row.update(status="killed", error=f"WorkerDied: {type(exc).__name__}: {exc}", worker=None)
    return row


def final_row(row: dict, max_attempts: int) -> dict:
    """A killed case's row at its last attempt: recorded as failed (with how its process ended),
    no longer run again."""
    if row["status"] != "killed" or row["attempt"] < max_attempts:
        return row
    return {**row, "status": "failed",
            "error": f"{row['error']}; attempt {row['attempt']} of sweep.max_attempts = {max_attempts}, not run again"}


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
    fields += [("case_wall_s", pa.float64()), ("worker", pa.string()), ("attempt", pa.int64())]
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


class Recorded(NamedTuple):
    """What a folder holds of a sweep: the cases that need no run (finished, or killed at their
    last attempt), the parts set aside, and how often each case to run again was killed."""

    done: set[int]
    aside: list[str]
    killed: dict[int, int]


def recorded_cases(out: Path, spec: SweepSpec, cases: Sequence[dict]) -> Recorded:
    """The cases already recorded in out for this spec, and the parts set aside while finding them.

    A part that cannot be read, holds no rows, records other settings for a case than the spec
    gives it, or whose traces are damaged, is set aside (``*.damaged``) and its cases are not
    counted; parts of another sweep (another digest, or none) are refused before anything moves.
    A case recorded only as "killed" (its process ended: a signal, the OOM killer) is run again
    until it has been killed sweep.max_attempts times.
    """
    out = Path(out)
    _drop_orphan_traces(out)
    finished: set[int] = set()
    killed: dict[int, int] = {}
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
            for case, status in zip(table.column("case").to_pylist(), table.column("status").to_pylist(),
                                    strict=True):
                if status == "killed":
                    killed[case] = killed.get(case, 0) + 1
                else:
                    finished.add(case)
        else:
            aside.append((part, problem))
    if foreign:
        part, digest = foreign[0]
        raise ParameterError(f"--out {str(out)!r} holds {len(foreign)} result part(s) of another sweep (e.g. "
                             f"{part.name}: spec digest {digest or 'not recorded'}, this spec {spec.digest}); "
                             "use a new folder, or the spec that wrote them")
    for part, problem in aside:
        _set_aside(out, part, problem)
    given_up = {case for case, n in killed.items() if n >= spec.max_attempts}
    again = {case: n for case, n in killed.items() if case not in finished and case not in given_up}
    return Recorded(finished | given_up, [part.name for part, _ in aside], again)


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
    the folder lock, a killed case run again) is read once: from its first part, or the first
    that records it finished rather than killed.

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
    chosen: dict[int, tuple[int, int, bool]] = {}   # case -> (table, row, killed): a finished row before a killed one
    for t, (_, table) in enumerate(tables):
        for i, (case, status) in enumerate(zip(table.column("case").to_pylist(), table.column("status").to_pylist(),
                                               strict=True)):
            if case not in chosen or (chosen[case][2] and status != "killed"):
                chosen[case] = (t, i, status == "killed")
    rows: list[list[int]] = [[] for _ in tables]
    for t, i, _ in chosen.values():
        rows[t].append(i)
    return [(name, table.take(pa.array(sorted(picked), type=pa.int64())))
            for (name, table), picked in zip(tables, rows, strict=True) if picked]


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
IN_FLIGHT_PER_WORKER = 4   # cases handed to the scheduler per worker thread ahead of their results
CLOSE_TIMEOUT_S = 3.0      # after an interrupt, the cluster's close may take this long; then its workers are killed
PRELOAD = "switch_casadi.studies.runner"   # its dask_setup: a local worker restarted later ignores SIGINT too


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C (SIGINT) during a sweep: what was recorded is kept, a rerun resumes (the CLI's one line)."""


@contextmanager
def dask_client(scheduler: str | None = None, workers: int | None = None, timeout: float = 10.0):
    """A Dask client: on an existing scheduler (connecting for up to timeout s), or on an embedded
    LocalCluster of worker processes (one thread each: CasADi objects stay in their process).

    The local workers (and their case processes) ignore SIGINT, so Ctrl-C at a terminal, which
    reaches the whole process group, is met by this process alone: on it the case processes are
    killed and the cluster closed within CLOSE_TIMEOUT_S (_abandon), so an interrupted sweep ends
    in seconds whatever its cases are doing. The client is not made the process's default: a
    caller's own default client stays the default, and a failed connection leaves nothing behind.
    """
    require("distributed")
    from distributed import Client, LocalCluster
    if scheduler:
        try:
            client = Client(scheduler, timeout=f"{timeout}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as exc:   # ValueError: not an address at all
            raise ParameterError(f"--scheduler {scheduler!r}: cannot connect ({exc})") from None
        with client:
            yield client
        return
    n = workers or os.cpu_count() or 1
    with _sigint_held() as release:   # the workers started now inherit it held (restarted ones: the preload)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                               silence_logs=40, preload=[PRELOAD])
        try:
            release()   # a Ctrl-C pressed while the workers started is answered here
            client = Client(cluster, set_as_default=False)
        except BaseException:
            _abandon(cluster, None)
            raise
    try:
        yield client
    except BaseException:
        _abandon(cluster, client)
        raise
    client.close()
    cluster.close()


@contextmanager
def _sigint_held():
    """SIGINT blocked meanwhile, in this process and in the processes it starts (a blocked signal
    stays blocked across fork and exec, where a Python handler does not survive), and left pending
    until release() or the end: a Ctrl-C while the workers start then interrupts once they exist,
    and reaches none of them. Yields release (unblock now; called again, it does nothing)."""
    if threading.current_thread() is not threading.main_thread():
        yield lambda: None
        return
    resource_tracker.ensure_running()   # starting it unblocks SIGINT in the thread that starts it
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    released = False

    def release() -> None:
        nonlocal released
        if not released:
            released = True
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)

    try:
        yield release
    finally:
        release()


def _abandon(cluster, client) -> None:
    """Close a LocalCluster after an error or an interrupt, in bounded time: the case processes
    are killed first (a worker thread waiting on one is then free, so the workers close at
    once), then the cluster is closed with a timeout, and a worker still alive then is killed."""
    workers = [w.pid for w in cluster.workers.values() if getattr(w, "pid", None)]
    for pid in _children(workers):
        with suppress(OSError):
            os.kill(pid, signal.SIGKILL)
    for close in ([client.close] if client is not None else []) + [cluster.close]:
        with suppress(Exception):
            close(timeout=CLOSE_TIMEOUT_S)
    for pid in workers:
        with suppress(OSError):
            os.kill(pid, signal.SIGKILL)


def _children(pids: list[int]) -> list[int]:
    """The child processes of these processes (Linux: /proc/PID/task/*/children; else none)."""
    found = []
    for pid in pids:
        for listing in Path(f"/proc/{pid}/task").glob("*/children"):
            with suppress(OSError, ValueError):
                found += [int(child) for child in listing.read_text().split()]
    return found


def run_sweep(spec: SweepSpec, out: str | Path, scheduler: str | None = None, workers: int | None = None,
              progress: bool = True, client=None, max_cases: int = DEFAULT_MAX_CASES,
              max_gb: float = DEFAULT_MAX_GB) -> dict:
    """Run (or resume) a sweep into folder ``out``; returns {"cases", "done", "failed", "killed", "skipped",
    "set_aside", "out"}.

    done, failed and killed count the cases this run recorded (killed: the case's process ended, a
    signal or the OOM killer; run again on resume); skipped those found recorded.
    client: an existing distributed.Client (else one is made from scheduler/workers).
    A sweep over max_cases cases, or whose results need over max_gb GB to read back, is refused
    (check_size) before anything is written; so is a scheduler that cannot be reached.
    SIGINT (Ctrl-C) raises SweepInterrupted once the finished cases are written.
    """
    require("distributed", "pyarrow", "pandas")
    check_size(spec, max_cases, max_gb)
    out = Path(out)
    with ExitStack() as stack:
        if client is None and scheduler:
            client = stack.enter_context(dask_client(scheduler))
        try:
            out.mkdir(parents=True, exist_ok=True)
            stack.enter_context(held(out / "sweep.lock", wait=False))
        except LockHeldError as exc:
            raise ParameterError(f"--out {str(out)!r} is in use by another sweep run ({describe(exc.holder)}); "
                                 "wait for it to finish or use another folder") from None
        except OSError as exc:
            raise ParameterError(f"--out {str(out)!r} cannot be used as the sweep's folder "
                                 f"({exc.strerror or exc})") from None
        return _run_locked(spec, out, workers, progress, client)


def _run_locked(spec: SweepSpec, out: Path, workers, progress: bool, client) -> dict:
    cases = Cases(spec)
    has_manifest = _check_manifest(out, spec)
    recorded = recorded_cases(out, spec, cases)
    if not has_manifest:
        _write_manifest(out, spec, len(cases))
    counts = {"cases": len(cases), "done": 0, "failed": 0, "killed": 0, "skipped": len(recorded.done),
              "set_aside": len(recorded.aside), "out": str(out)}
    if counts["skipped"] == len(cases):
        return counts
    todo = ({**case, "attempt": recorded.killed.get(case["case"], 0) + 1}
            for case in cases if case["case"] not in recorded.done)
    try:
        if client is not None:
            _run(client, spec, todo, out, counts, progress)
        else:
            with dask_client(None, workers) as own:
                _run(own, spec, todo, out, counts, progress)
    except KeyboardInterrupt:
        ran = counts["done"] + counts["failed"]
        raise SweepInterrupted(f"{ran} case(s) of this run recorded in {out}/results/; run the same command "
                               "again to resume") from None
    return counts


def _run(client, spec: SweepSpec, todo, out: Path, counts: dict, progress: bool) -> None:
    """Run the cases of ``todo`` (an iterator), a bounded number in flight, each row written as it comes."""
    from distributed import as_completed

    from ..cli import progress_bar
    trace = {"rate": spec.trace_rate, "signals": list(spec.trace_signals)} if spec.traces else None
    run_id = uuid.uuid4().hex[:8]
    window = IN_FLIGHT_PER_WORKER * max(1, sum(client.nthreads().values()))
    case_of: dict[str, dict] = {}
    pending: dict[str, object] = {}

    def submit(case) -> object:
        future = client.submit(run_case_limited, case, throw=spec.throw_settings, trace=trace,
                               timeout=spec.case_timeout, pure=False, key=f"switch-case-{run_id}-{case['case']}")
        case_of[future.key], pending[future.key] = case, future
        return future

    # the client's own loop: the default client's (another one, perhaps no longer running) would never wake it
    queue = as_completed([submit(c) for c in itertools.islice(todo, window)], loop=client.loop)
    writer = PartWriter(out, spec)
    bar = progress_bar(counts["cases"] - counts["skipped"], f"sweep {spec.name}", disable=not progress)
    try:
        for future in queue:
            case = case_of.pop(future.key)
            pending.pop(future.key)
            try:
                row, tr = future.result()
            except Exception as exc:  # the worker died or the task was lost: record it, go on
                row, tr = lost_row(case, exc), None
            row = final_row(row, spec.max_attempts)
            writer.add(row, tr)
            counts[row["status"]] += 1
            bar.update(1)
            future.release()
            for case in itertools.islice(todo, 1):
                queue.add(submit(case))
    finally:
        writer.flush()
        bar.close()
        with suppress(Exception):
            client.cancel(list(pending.values()))
