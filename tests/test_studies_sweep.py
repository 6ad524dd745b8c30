import contextlib
import json
import logging
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import types

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

import pyarrow as pa
import pyarrow.parquet as pq

from switch_casadi import ParameterError, SwitchParameters, simulate
from switch_casadi.cli import main
from switch_casadi.studies import require
from switch_casadi.studies.faults import FAULTS
from switch_casadi.studies.spec import parse_spec
from switch_casadi.studies.sweep import (
    FLOAT_METRICS,
    PartWriter,
    _base_row,
    _children,
    check_size,
    dask_client,
    expand,
    read_results,
    read_traces,
    recorded_cases,
    run_case,
    run_sweep,
)

SMALL = """
[sweep]
name = "small"
method = "grid"
scenarios = ["healthy", "drive_failed"]
traces = true
trace_rate = 20.0
flush_every = 3

[throw]
t_step = 0.2
t_end = 1.5
dt = 0.01

[parameters.mu]
values = [0.1, 0.3]

[parameters.length]
values = [6.0]

[parameters.planed_length]
values = [5.037, 7.0]       # each valid alone; 7 m planed on a 6 m blade is not: the case fails
"""


@pytest.fixture(scope="module")
def cluster():
    from distributed import LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=40) as c:
        yield c


@pytest.fixture(scope="module")
def client(cluster):
    from distributed import Client
    with Client(cluster) as c:
        yield c


def test_cases_cover_every_scenario_and_point_in_a_fixed_order():
    cases = expand(parse_spec(SMALL))
    assert [c["case"] for c in cases] == list(range(8))
    assert [c["scenario"] for c in cases] == ["healthy"] * 4 + ["drive_failed"] * 4
    assert cases[1]["settings"] == {"mu": 0.1, "length": 6.0, "planed_length": 7.0}
    assert expand(parse_spec(SMALL.replace('"drive_failed"', '"bar_loose:1"')))[4]["settings"] == {
        "k_bar": 1e3, "b_bar": 1e6, "mu": 0.1, "length": 6.0, "planed_length": 5.037}


def test_small_sweep_records_results_traces_and_failures(tmp_path, cluster, capsys):
    out = tmp_path / "small"
    spec_file = tmp_path / "small.toml"
    spec_file.write_text(SMALL)
    assert main(["sweep", str(spec_file), "--out", str(out), "--scheduler", cluster.scheduler_address,
                 "--json"]) == 0
    counts = json.loads(capsys.readouterr().out)
    assert counts == {"cases": 8, "done": 4, "failed": 4, "killed": 0, "skipped": 0, "set_aside": 0, "out": str(out)}
    df = read_results(out)
    assert df["case"].tolist() == list(range(8))
    failed = df[df["status"] == "failed"]
    assert (failed["planed_length"] == 7.0).all()
    assert failed["error"].str.startswith("ParameterError: planed_length = 7.0 m is longer than the blade").all()
    done = df[df["status"] == "done"]
    assert done["error"].isna().all() and (done["planed_length"] == 5.037).all()
    # each case is the simulate() call it describes (a local, independent run)
    row = done[(done["scenario"] == "drive_failed") & (done["mu"] == 0.3)].iloc[0]
    local = simulate(FAULTS["drive_failed"].structure.build(), t_step=0.2, t_end=1.5, dt=0.01,
                     params=SwitchParameters(mu=0.3, length=6.0)).summary()
    assert row["final_toe_a_m"] == pytest.approx(local["final_toe_a_m"], rel=1e-9)
    assert row["energy_J"] == pytest.approx(local["energy_J"], rel=1e-9)
    traces = read_traces(out)
    assert sorted(traces["case"].unique()) == sorted(done["case"])
    assert traces.groupby("case").size().unique().tolist() == [len(np.arange(0, 1.5 + 1e-9, 1 / 20))]
    # a rerun finds everything recorded and runs nothing
    assert run_sweep(parse_spec(SMALL), out, client=None, scheduler=cluster.scheduler_address,
                     progress=False) == {**counts, "done": 0, "failed": 0, "skipped": 8}
    assert len(read_results(out)) == 8


RESUME = """
[sweep]
name = "resume"
method = "grid"
flush_every = 1

[throw]
t_step = 0.2
t_end = 3.0
dt = 0.01

[parameters.mu]
low = 0.05
high = 0.6
num = 24
"""


def test_resume_after_a_killed_run_loses_nothing_and_repeats_nothing(tmp_path, client):
    out, spec_file = tmp_path / "resume", tmp_path / "resume.toml"
    spec_file.write_text(RESUME)
    proc = subprocess.Popen([sys.executable, "-m", "switch_casadi.cli", "sweep", str(spec_file), "--out", str(out),
                             "--workers", "1", "--json"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "results").glob("part-*.parquet"))) < 3 and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)     # the CLI, its nanny and its worker: one process group
        proc.wait()
    before = read_results(out)
    assert 3 <= len(before) < 24, "the run should be killed part-way"
    counts = run_sweep(parse_spec(RESUME), out, client=client, progress=False)
    assert counts["skipped"] == len(before) and counts["done"] == 24 - len(before) and counts["failed"] == 0
    after = read_results(out)
    assert after["case"].tolist() == list(range(24))             # nothing lost, nothing twice
    kept = after.set_index("case").loc[before["case"], "worker"]
    assert kept.tolist() == before["worker"].tolist()            # finished cases were not rerun
    # bit-identical to the same cases run here, one recorded before the kill and one after it
    spec, metrics = parse_spec(RESUME), [m for m in FLOAT_METRICS if m != "wall_time_s"]
    for case in (int(before["case"].iloc[0]), int(after["case"][~after["case"].isin(before["case"])].iloc[-1])):
        here, _ = run_case(expand(spec)[case], spec.throw_settings)
        np.testing.assert_array_equal(after.loc[case, metrics].to_numpy(float),
                                      np.array([here[m] for m in metrics], dtype=float))   # exact; NaN: not closed


def _row(case: dict, status: str = "done") -> dict:
    """A result row of a case as a worker writes it (no metrics: enough for the bookkeeping)."""
    return {**_base_row(case), "status": status}


def _trace(case_id: int) -> dict:
    return {"case": np.array([case_id]), "t_s": np.array([0.0]), "current": [0.0], "power": [0.0], "toe_a": [0.0]}


def test_orphan_traces_are_dropped_and_temporary_files_ignored(tmp_path):
    spec = parse_spec(SMALL)
    cases = expand(spec)
    writer = PartWriter(tmp_path, spec)
    writer.add(_row(cases[5]), _trace(5))
    writer.flush()
    (tmp_path / "results" / ".part-0000009-aaaa.parquet.tmp").write_bytes(b"half a file")
    orphan = tmp_path / "traces" / "part-0000007-deadbeef.parquet"
    orphan.write_bytes((next((tmp_path / "traces").glob("part-*.parquet"))).read_bytes())
    assert recorded_cases(tmp_path, spec, cases) == ({5}, [], {})
    assert not orphan.exists() and len(list((tmp_path / "traces").glob("part-*"))) == 1


def test_a_folder_belongs_to_one_spec(tmp_path, client):
    spec = parse_spec(SMALL.replace("values = [0.1, 0.3]", "values = [0.1]").replace("5.037, 7.0]", "5.037, 5.5]"))
    run_sweep(spec, tmp_path, client=client, progress=False)
    with pytest.raises(ParameterError, match="holds another sweep"):
        run_sweep(parse_spec(SMALL), tmp_path, client=client, progress=False)


def test_missing_optional_packages_are_named():
    with pytest.raises(ParameterError, match=r"no_such_package_xyz.*switch-casadi\[studies\]"):
        require("no_such_package_xyz")


@pytest.mark.parametrize("address", ["tcp://127.0.0.1:9", "not a url"])
def test_bad_scheduler_address_is_one_clear_error(address):
    """... and leaves no half-made client behind as the process's default: "not a url" left one, whose
    loop stopped once it was collected, and a later sweep waited on that loop for ever."""
    from distributed.client import _get_global_client
    before = _get_global_client()
    with pytest.raises(ParameterError, match="cannot connect"), dask_client(address, timeout=0.5):
        pass
    assert _get_global_client() is before


def test_commands_without_the_optional_packages_say_what_to_install(tmp_path, monkeypatch, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(SMALL)
    monkeypatch.setitem(sys.modules, "distributed", None)       # import distributed now fails
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "o")]) == 2
    assert "dask[distributed]" in capsys.readouterr().err
    assert main(["faults", "--out", str(tmp_path / "f")]) == 2
    assert not (tmp_path / "o").exists() and not (tmp_path / "f").exists()


FOUR = """
[sweep]
name = "four"
method = "grid"
flush_every = 1
traces = true
trace_rate = 20.0

[throw]
t_step = 0.2
t_end = 1.0
dt = 0.01
n_elements = 4

[parameters.mu]
values = [0.1, 0.2, 0.3, 0.4]
"""

HOLD = """
import sys, time
from switch_casadi.locks import held
with held(sys.argv[1]):
    print("held", flush=True)
    time.sleep(120)
"""


def test_a_second_run_into_the_same_folder_is_refused_naming_the_holder(tmp_path, client):
    """Two sweeps into one --out recorded every case twice."""
    out = tmp_path / "out"
    out.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(out / "sweep.lock")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        who = rf"pid {holder.pid} on host {re.escape(socket.gethostname())} since \d{{4}}-\d\d-\d\dT"
        with pytest.raises(ParameterError, match=rf"is in use by another sweep run \({who}"):
            run_sweep(parse_spec(FOUR), out, client=client, progress=False)
        assert not (out / "results").exists()
    finally:
        holder.kill()                       # a holder that dies leaves its lock file behind: it is free
        holder.wait()
    assert json.loads((out / "sweep.lock").read_text())["pid"] == holder.pid
    assert run_sweep(parse_spec(FOUR), out, client=client, progress=False)["done"] == 4
    assert (out / "sweep.lock").read_text() == ""                 # released, the record cleared


def test_a_case_recorded_twice_is_read_once(tmp_path):
    """Results are keyed by case: whatever raced into the folder, a case is read back once."""
    spec = parse_spec(FOUR)
    cases = expand(spec)
    for run in (1.0, 2.0):
        writer = PartWriter(tmp_path, spec)
        for k in (1, 2):
            writer.add({**_row(cases[k]), "energy_J": run}, {**_trace(k), "current": [run]})
        writer.flush()
    first = {}   # each case's value in the first part (by name) that holds it
    for part in sorted((tmp_path / "results").glob("part-*.parquet")):
        for row in pq.read_table(part).to_pylist():
            first.setdefault(row["case"], row["energy_J"])
    results, traces = read_results(tmp_path), read_traces(tmp_path)
    assert results["case"].tolist() == [1, 2] and results["energy_J"].tolist() == [first[1], first[2]]
    assert traces["case"].tolist() == [1, 2] and traces["current"].tolist() == [first[1], first[2]]


def test_damaged_parts_are_set_aside_and_their_cases_run_again(tmp_path, client, caplog):
    """A truncated or empty part stopped every resume with an ArrowInvalid traceback."""
    spec, out = parse_spec(FOUR), tmp_path / "out"
    run_sweep(spec, out, client=client, progress=False)
    before = read_results(out)
    parts = sorted((out / "results").glob("part-*.parquet"))
    assert len(parts) == 4
    damaged = {parts[0]: parts[0].read_bytes()[:300], parts[1]: b"", out / "traces" / parts[2].name: b"PAR1"}
    for path, data in damaged.items():
        path.write_bytes(data)
    with caplog.at_level(logging.WARNING, logger="switch_casadi.studies.sweep"):
        counts = run_sweep(spec, out, client=client, progress=False)
    assert (counts["set_aside"], counts["done"], counts["skipped"]) == (3, 3, 1)
    for path, data in damaged.items():                            # kept as they were, under another name
        assert path.with_name(path.name + ".damaged").read_bytes() == data and not path.exists()
    assert len([r for r in caplog.records if "set aside" in r.getMessage()]) == 3
    after = read_results(out)
    assert after["case"].tolist() == [0, 1, 2, 3] and (after["status"] == "done").all()
    metrics = [m for m in FLOAT_METRICS if m != "wall_time_s"]
    assert after[metrics].equals(before[metrics])                 # the rerun cases came out bit for bit the same
    assert sorted(read_traces(out)["case"].unique()) == [0, 1, 2, 3]


def test_parts_of_another_sweep_are_never_adopted(tmp_path, client):
    """With sweep.json removed, the parts of another sweep were adopted and their cases kept wrong settings."""
    spec, other = parse_spec(FOUR), parse_spec(FOUR.replace("0.1, 0.2, 0.3, 0.4", "0.5, 0.45, 0.35, 0.25"))
    out = tmp_path / "out"
    run_sweep(spec, out, client=client, progress=False)
    (out / "sweep.json").unlink()
    with pytest.raises(ParameterError, match=rf"holds 4 result part\(s\) of another sweep .*{spec.digest}"):
        run_sweep(other, out, client=client, progress=False)
    assert len(list((out / "results").glob("part-*.parquet"))) == 4 and not (out / "sweep.json").exists()
    # a part of this spec whose row records other settings for its case is set aside, the case rerun
    part = sorted((out / "results").glob("part-*.parquet"))[1]
    table = pq.read_table(part)
    pq.write_table(table.set_column(table.schema.get_field_index("settings"), "settings",
                                    pa.array(['{"mu": 0.6}'])), part)
    counts = run_sweep(spec, out, client=client, progress=False)
    assert (counts["set_aside"], counts["done"], counts["skipped"]) == (1, 1, 3)
    assert read_results(out)["mu"].tolist() == [0.1, 0.2, 0.3, 0.4]


CRAWL = """
[sweep]
name = "crawl"
method = "grid"
case_timeout = 4.0

[throw]
n_elements = 160
rtol = 1e-9
atol = 1e-9
t_end = 12.0
dt = 0.01

[parameters.voltage]
values = [0.0, 60.0, 0.0]      # at rest (no solver steps, under 0.1 s); a throw of 25 s (quiet 2-core machine)
"""


def test_a_case_over_its_time_limit_is_stopped_and_recorded(tmp_path, client):
    """A crawling case tied up its worker with no limit."""
    counts = run_sweep(parse_spec(CRAWL), tmp_path, client=client, progress=False)
    assert (counts["done"], counts["failed"]) == (2, 1)
    df = read_results(tmp_path)
    slow = df[df["voltage"] == 60.0].iloc[0]
    assert slow["status"] == "failed" and slow["error"].startswith("CaseTimeout: stopped after case_timeout = 4 s")
    assert slow["case_wall_s"] >= 4.0
    with pytest.raises(ProcessLookupError):                       # its process was stopped, not left crawling
        os.kill(int(slow["worker"].split(":")[1]), 0)
    assert (df[df["voltage"] == 0.0]["status"] == "done").all()


HUGE = """
[sweep]
name = "huge"
method = "grid"

[parameters.mu]
low = 0.05
high = 0.6
num = 1000

[parameters.voltage]
low = 60.0
high = 130.0
num = 1000
"""


def test_a_huge_grid_is_refused_before_anything_is_made_and_its_cases_are_made_lazily(tmp_path, capsys):
    """A 1000 x 1000 grid reached 6.9 GB with no case finished in 4 minutes."""
    import tracemalloc
    spec = parse_spec(HUGE)
    out = tmp_path / "huge"
    (tmp_path / "huge.toml").write_text(HUGE)
    assert main(["sweep", str(tmp_path / "huge.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and not out.exists()
    # 1e6 rows of 8-byte metrics and text: the figure is the schema's width times the count
    assert "has 1,000,000 cases (1,000,000 sample points x 1 scenario(s)); their results need about" in err
    assert "above the limits of 100,000 cases and 4 GB (raise them with --max-cases and --max-gb" in err
    gb = float(re.search(r"need about ([\d.]+) GB", err).group(1))
    assert 0.3 < gb < 1.0                                        # 1e6 rows of ~40 values: a few hundred bytes each
    tracemalloc.start()
    cases = expand(spec)
    last = cases[len(cases) - 1]
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(cases) == 1_000_000 and peak < 1_000_000          # not the whole list: a few kB
    assert last["case"] == 999_999 and last["settings"] == {"mu": 0.6, "voltage": 130.0}
    assert cases[1001]["settings"] == pytest.approx({"mu": 0.05 + 0.55 / 999, "voltage": 60.0 + 70.0 / 999})
    assert check_size(spec, max_cases=2_000_000)["cases"] == 1_000_000          # the option lifts the limit
    with pytest.raises(ParameterError, match=r"their results need about .* GB"):
        check_size(spec, max_cases=2_000_000, max_gb=0.1)


def test_sweep_settings_every_case_refuses_are_exit_2_before_any_case(tmp_path, capsys):
    """throw.n_elements = 100000 was accepted: every case failed, exit 0."""
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(FOUR.replace("n_elements = 4", "n_elements = 100000"))
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "o")]) == 2
    assert "[throw]: n_elements = 100000 is finer" in capsys.readouterr().err and not (tmp_path / "o").exists()


def test_a_scheduler_that_is_not_an_address_is_one_line_and_leaves_nothing(tmp_path, capsys):
    """`sweep --scheduler "not a url"` gave a ValueError traceback and left sweep.json and a lock in --out."""
    spec_file, out = tmp_path / "s.toml", tmp_path / "o"
    spec_file.write_text(FOUR)
    assert main(["sweep", str(spec_file), "--out", str(out), "--scheduler", "not a url"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--scheduler 'not a url': cannot connect" in err
    assert not out.exists()


TEN = FOUR.replace("values = [0.1, 0.2, 0.3, 0.4]", "low = 0.1\nhigh = 0.5\nnum = 10")
# long enough that a signal sent after its first recorded case finds most still to run (on a quiet machine
# ten 1 s throws of 4 elements all finished between the first part and the signal)
FORTY = FOUR.replace("values = [0.1, 0.2, 0.3, 0.4]", "low = 0.1\nhigh = 0.5\nnum = 40").replace(
    "t_end = 1.0", "t_end = 3.0")


def _start_sweep(spec_file, out, workers: str = "1") -> subprocess.Popen:
    """The CLI in its own process group, as a terminal runs it (Ctrl-C reaches the whole group)."""
    return subprocess.Popen([sys.executable, "-m", "switch_casadi.cli", "sweep", str(spec_file), "--out", str(out),
                             "--workers", workers, "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def _session_processes(session: int, wait: float) -> list[str]:
    """The command lines of the processes still in a session after up to ``wait`` seconds."""
    deadline = time.monotonic() + wait
    while True:
        found = subprocess.run(["pgrep", "-a", "-s", str(session)], capture_output=True, text=True).stdout
        if not found.strip() or time.monotonic() > deadline:
            return found.strip().splitlines()
        time.sleep(0.1)


def _wait_for_parts(out, n: int, proc, timeout: float = 90.0) -> None:
    deadline = time.monotonic() + timeout
    while len(list((out / "results").glob("part-*.parquet"))) < n:
        assert proc.poll() is None and time.monotonic() < deadline, "the sweep should still be running"
        time.sleep(0.05)


@pytest.mark.slow
@pytest.mark.parametrize("to_group", [True, False], ids=["ctrl-c", "kill-int"])
def test_sigint_ends_a_sweep_within_seconds_in_one_line_and_it_resumes(tmp_path, client, to_group):
    """Ctrl-C printed about 99 lines of worker tracebacks; a large sweep still burned CPU in Cluster.close 10
    minutes after SIGINT."""
    out, spec_file = tmp_path / "interrupted", tmp_path / "interrupted.toml"
    spec_file.write_text(FORTY)
    proc = _start_sweep(spec_file, out)
    try:
        _wait_for_parts(out, 1, proc)
        sent = time.monotonic()
        (os.killpg if to_group else os.kill)(proc.pid, signal.SIGINT)   # a terminal's Ctrl-C, or kill -INT
        _, err = proc.communicate(timeout=30)
        took = time.monotonic() - sent
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and took < 10
    assert len(err.strip().splitlines()) == 1, err
    assert re.fullmatch(r"switch-casadi: interrupted; \d+ case\(s\) of this run recorded in .*/results/; run the "
                        r"same command again to resume", err.strip())
    assert _session_processes(proc.pid, wait=3.0) == [], "no worker or case process outlives the sweep by 3 s"
    before = read_results(out)
    assert 1 <= len(before) < 40, "the run should be interrupted part-way"
    counts = run_sweep(parse_spec(FORTY), out, client=client, progress=False)
    assert counts["skipped"] == len(before) and counts["done"] == 40 - len(before)
    assert read_results(out)["case"].tolist() == list(range(40))   # nothing lost, nothing twice


def _wait_for_worker_start(proc, timeout: float = 60.0) -> None:
    """Until the sweep's process has started a child (its first Dask worker is starting)."""
    deadline = time.monotonic() + timeout
    while not _children([proc.pid]):
        assert proc.poll() is None and time.monotonic() < deadline, "the sweep should be starting its workers"
        time.sleep(0.01)


HELD_IN_A_SPAWNED_WORKER = """
import multiprocessing, signal, threading
from switch_casadi.studies.sweep import _sigint_held

def report(conn):
    conn.send(signal.SIGINT in signal.pthread_sigmask(signal.SIG_BLOCK, []))

def start(ctx, conn, started):
    started.append(ctx.Process(target=report, args=(conn,)))
    started[0].start()

if __name__ == "__main__":
    ctx = multiprocessing.get_context("spawn")   # Dask's: its first start also starts the resource tracker
    mine, theirs = ctx.Pipe()
    with _sigint_held():
        started = []
        thread = threading.Thread(target=start, args=(ctx, theirs, started))   # as Dask starts a worker
        thread.start()
        thread.join()
    print(mine.recv())
    started[0].join()
"""


def test_sigint_stays_held_in_a_worker_started_by_another_thread(tmp_path):
    """A process started from a thread while SIGINT is held starts with it held, even when that start is
    the first and also starts multiprocessing's resource tracker (whose start unblocks SIGINT in its thread:
    a Ctrl-C then printed a worker's traceback from its interpreter's start)."""
    script = tmp_path / "held.py"
    script.write_text(HELD_IN_A_SPAWNED_WORKER)
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "True"


@pytest.mark.slow
def test_ctrl_c_while_the_workers_start_ends_the_sweep(tmp_path):
    """Ctrl-C pressed while the local workers start is answered once they exist: nothing is run."""
    out, spec_file = tmp_path / "early", tmp_path / "early.toml"
    spec_file.write_text(TEN)
    proc = _start_sweep(spec_file, out)
    try:
        _wait_for_worker_start(proc)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, err
    assert re.fullmatch(r"switch-casadi: interrupted; 0 case\(s\) of this run recorded in .*/results/; run the "
                        r"same command again to resume", err.strip()), err
    assert _session_processes(proc.pid, wait=3.0) == [], "no worker outlives the sweep by 3 s"
    assert not list((out / "results").glob("part-*.parquet"))


ONE = FOUR.replace("values = [0.1, 0.2, 0.3, 0.4]", "values = [0.25]").replace("t_end = 1.0", "t_end = 3.0")


def test_a_sweep_given_a_client_waits_on_that_client_not_the_default_one(tmp_path, client, monkeypatch):
    """Another client left in the process (the default, its loop no longer running) made a sweep given
    its own client wait for ever for results its workers had finished."""
    import distributed.client
    from tornado.ioloop import IOLoop
    stale = IOLoop(make_current=False)     # never started: what a leaked client's stopped loop is
    monkeypatch.setattr(distributed.client, "default_client", lambda: types.SimpleNamespace(loop=stale))
    spec, out, counts = parse_spec(ONE), tmp_path / "out", {}
    sweep = threading.Thread(target=lambda: counts.update(run_sweep(spec, out, client=client, progress=False)),
                             daemon=True)
    sweep.start()
    sweep.join(timeout=60)
    stale.close()
    assert not sweep.is_alive(), f"the sweep still waits after 60 s: {_state(client)}"
    assert (counts["done"], read_results(out)["status"].tolist()) == (1, ["done"])


def _state(client) -> str:
    """Where the sweep's tasks are, as the client, the scheduler and the workers see them."""
    def on_scheduler(dask_scheduler):
        return {key: (ts.state, ts.processing_on.address if ts.processing_on else None)
                for key, ts in dask_scheduler.tasks.items()}
    try:
        return (f"client {({key: f.status for key, f in list(client.futures.items())})}; scheduler "
                f"{client.run_on_scheduler(on_scheduler)}; workers "
                f"{client.run(lambda dask_worker: {k: ts.state for k, ts in dask_worker.state.tasks.items()})}; "
                f"their children {_children(list(client.run(os.getpid).values()))}")
    except Exception as exc:   # the state is for the message only
        return f"(state not available: {exc!r})"


def _kill_case_processes_while_running(client, out, spec) -> None:
    """Run the sweep in a thread and SIGKILL (as the OOM killer does) every case process of the workers until
    its one case has come back."""
    workers = list(client.run(os.getpid).values())
    sweep = threading.Thread(target=run_sweep, args=(spec, out), kwargs={"client": client, "progress": False})
    sweep.start()
    deadline = time.monotonic() + 120.0
    while sweep.is_alive():
        assert time.monotonic() < deadline, f"the sweep did not record its killed case within 120 s: {_state(client)}"
        for pid in _children(workers):
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        time.sleep(0.05)
    sweep.join()


def test_a_case_whose_process_was_killed_runs_again_on_resume(tmp_path, client):
    """`kill -9` of a case's runner (what the OOM killer does) was recorded as a final failure: never run again."""
    spec, out = parse_spec(ONE), tmp_path / "out"
    _kill_case_processes_while_running(client, out, spec)
    killed = pq.read_table(next((out / "results").glob("part-*.parquet"))).to_pylist()[0]
    assert killed["status"] == "killed" and killed["attempt"] == 1
    assert killed["error"] == "WorkerDied: the case's process ended (killed by SIGKILL)"
    counts = run_sweep(spec, out, client=client, progress=False)
    assert (counts["skipped"], counts["done"]) == (0, 1)
    row = read_results(out).iloc[0]
    assert row["status"] == "done" and row["attempt"] == 2      # the finished run is the one read back
    here, _ = run_case(expand(spec)[0], spec.throw_settings)
    assert row["final_toe_a_m"] == here["final_toe_a_m"]
    assert run_sweep(spec, out, client=client, progress=False)["skipped"] == 1


def test_a_case_killed_at_every_attempt_is_recorded_failed_with_the_signal(tmp_path, client):
    spec, out = parse_spec(ONE.replace('name = "four"', 'name = "four"\nmax_attempts = 2')), tmp_path / "out"
    _kill_case_processes_while_running(client, out, spec)
    assert read_results(out).iloc[0]["status"] == "killed"     # attempt 1 of 2: to be run again
    _kill_case_processes_while_running(client, out, spec)
    row = read_results(out).iloc[0]
    assert row["status"] == "failed" and row["attempt"] == 2
    assert row["error"] == ("WorkerDied: the case's process ended (killed by SIGKILL); attempt 2 of "
                            "sweep.max_attempts = 2, not run again")
    counts = run_sweep(spec, out, client=client, progress=False)
    assert (counts["skipped"], counts["done"], counts["failed"]) == (1, 0, 0)


def test_a_compiled_case_gives_the_plain_case_to_the_tolerance():
    """throw.compiled = true: the case's Integrator runs the generated C (the driver where SUNDIALS is)."""
    text = SMALL.replace('"healthy", "drive_failed"', '"healthy"').replace("t_end = 1.5", "t_end = 4.0")
    spec = parse_spec(text.replace("dt = 0.01", "dt = 0.01\nn_elements = 4\ncompiled = true"))
    case = expand(spec)[0]
    plain, _ = run_case(case, {**spec.throw_settings, "compiled": False})
    fast, _ = run_case(case, spec.throw_settings)
    assert plain["status"] == fast["status"] == "done" and plain["closed"] and fast["closed"]
    assert fast["closed_at_s"] == pytest.approx(plain["closed_at_s"], abs=1e-4)
