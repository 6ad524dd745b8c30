import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

from switch_casadi import ParameterError, SwitchParameters, simulate
from switch_casadi.cli import main
from switch_casadi.studies import require
from switch_casadi.studies.faults import FAULTS
from switch_casadi.studies.spec import parse_spec
from switch_casadi.studies.sweep import (
    PartWriter,
    dask_client,
    expand,
    finished_cases,
    read_results,
    read_traces,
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

[parameters.L_m]
values = [0.0108, 2e-6]     # 2 uH: IDAS fails its error test at the voltage step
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
    assert cases[1]["settings"] == {"mu": 0.1, "L_m": 2e-6}
    assert parse_spec(SMALL.replace('"drive_failed"', '"dry_chairs:1"'))  # scenario settings are overridden
    assert expand(parse_spec(SMALL.replace('"drive_failed"', '"dry_chairs:1"')))[4]["settings"]["mu"] == 0.1


def test_small_sweep_records_results_traces_and_failures(tmp_path, cluster, capsys):
    out = tmp_path / "small"
    spec_file = tmp_path / "small.toml"
    spec_file.write_text(SMALL)
    assert main(["sweep", str(spec_file), "--out", str(out), "--scheduler", cluster.scheduler_address,
                 "--json"]) == 0
    counts = json.loads(capsys.readouterr().out)
    assert counts == {"cases": 8, "done": 4, "failed": 4, "skipped": 0, "out": str(out)}
    df = read_results(out)
    assert df["case"].tolist() == list(range(8))
    failed = df[df["status"] == "failed"]
    assert (failed["L_m"] == 2e-6).all() and failed["error"].str.contains("IDA_ERR_FAIL").all()
    done = df[df["status"] == "done"]
    assert done["error"].isna().all() and (done["L_m"] == 0.0108).all()
    # each case is the simulate() call it describes (a local, independent run)
    row = done[(done["scenario"] == "drive_failed") & (done["mu"] == 0.3)].iloc[0]
    local = simulate(FAULTS["drive_failed"].structure.build(), t_step=0.2, t_end=1.5, dt=0.01,
                     params=SwitchParameters(mu=0.3)).summary()
    assert row["final_toe_a_mm"] == pytest.approx(local["final_toe_a_mm"], rel=1e-9)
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


def test_orphan_traces_are_dropped_and_temporary_files_ignored(tmp_path):
    spec = parse_spec(SMALL)
    writer = PartWriter(tmp_path, spec)
    writer.add({"case": 5, "scenario": "healthy", "status": "done"}, {"case": np.array([5]), "t_s": np.array([0.0]),
                                                                      "current": [0.0], "power": [0.0], "toe_a": [0.0]})
    writer.flush()
    (tmp_path / "results" / ".part-0000009-aaaa.parquet.tmp").write_bytes(b"half a file")
    orphan = tmp_path / "traces" / "part-0000007-deadbeef.parquet"
    orphan.write_bytes((next((tmp_path / "traces").glob("part-*.parquet"))).read_bytes())
    assert finished_cases(tmp_path) == {5}
    assert not orphan.exists() and len(list((tmp_path / "traces").glob("part-*"))) == 1


def test_a_folder_belongs_to_one_spec(tmp_path, client):
    spec = parse_spec(SMALL.replace("values = [0.1, 0.3]", "values = [0.1]").replace("2e-6]", "0.02]"))
    run_sweep(spec, tmp_path, client=client, progress=False)
    with pytest.raises(ParameterError, match="holds another sweep"):
        run_sweep(parse_spec(SMALL), tmp_path, client=client, progress=False)


def test_missing_optional_packages_are_named():
    with pytest.raises(ParameterError, match=r"no_such_package_xyz.*switch-casadi\[studies\]"):
        require("no_such_package_xyz")


def test_bad_scheduler_address_is_one_clear_error():
    with pytest.raises(ParameterError, match="cannot connect"), dask_client("tcp://127.0.0.1:9", timeout=0.5):
        pass


def test_commands_without_the_optional_packages_say_what_to_install(tmp_path, monkeypatch, capsys):
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(SMALL)
    monkeypatch.setitem(sys.modules, "distributed", None)       # import distributed now fails
    assert main(["sweep", str(spec_file), "--out", str(tmp_path / "o")]) == 2
    assert "dask[distributed]" in capsys.readouterr().err
    assert main(["faults", "--out", str(tmp_path / "f")]) == 2
    assert not (tmp_path / "o").exists() and not (tmp_path / "f").exists()
