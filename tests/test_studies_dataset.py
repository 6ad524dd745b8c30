import json

import numpy as np
import pytest

pytest.importorskip("distributed")
pd = pytest.importorskip("pandas")

from switch_casadi import ParameterError  # noqa: E402
from switch_casadi.cli import main  # noqa: E402
from switch_casadi.studies.dataset import LABELS, build_dataset, signature_figure  # noqa: E402
from switch_casadi.studies.faults import FAULTS  # noqa: E402
from switch_casadi.studies.sweep import read_traces  # noqa: E402

N_SAMPLES = sum(len(f.levels) for f in FAULTS.values())
RATE, T_END = 50.0, 2.0


@pytest.fixture(scope="module")
def client():
    from distributed import Client, LocalCluster
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=40) as cluster, Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def dataset(tmp_path_factory, client):
    out = tmp_path_factory.mktemp("faults")
    report = build_dataset(out, RATE, {"current": 0.05}, seed=1, t_end=T_END, dt=0.01, client=client, progress=False)
    return out, report


def test_labels_one_row_per_fault_severity(dataset):
    out, report = dataset
    labels = pd.read_parquet(out / "labels.parquet")
    assert report["samples"] == len(labels) == N_SAMPLES and report["failed"] == 0
    assert labels["sample"].tolist() == list(range(N_SAMPLES))
    for _, row in labels.iterrows():
        fault = FAULTS[row["fault"]]
        assert row["label"] == fault.label and LABELS[row["label_id"]] == fault.label
        assert 1 <= row["severity"] <= len(fault.levels)
        assert json.loads(row["settings"]) == fault.settings(int(row["severity"]))
    assert set(labels["label"]) == set(LABELS)


def test_signatures_shape_units_and_grid(dataset):
    out, report = dataset
    sig = pd.read_parquet(out / "signatures.parquet")
    n_t = len(np.arange(0.0, T_END + 1e-9, 1 / RATE))
    assert sig.shape == (N_SAMPLES * n_t, 9) and report["rows"] == len(sig)
    assert list(sig.columns) == ["sample", "fault", "label", "label_id", "severity", "t_s", "current_A", "power_W",
                                 "toe_a_m"]
    assert (sig.groupby("sample")["t_s"].apply(lambda t: np.allclose(np.diff(t), 1 / RATE))).all()
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["sample_rate_Hz"] == RATE and meta["noise_std"] == {"current_A": 0.05}
    low = sig[(sig["fault"] == "low_voltage") & (sig["severity"] == 3)]
    healthy = sig[sig["fault"] == "healthy"]
    assert low["toe_a_m"].iloc[-1] < healthy["toe_a_m"].iloc[-1]      # 85 V moves the toe slower


def test_noise_is_added_to_the_current_only_with_the_given_std(dataset):
    out, report = dataset
    sig = pd.read_parquet(out / "signatures.parquet").sort_values(["sample", "t_s"], ignore_index=True)
    clean = read_traces(report["runs"])
    diff = sig["current_A"].to_numpy() - clean["current"].to_numpy()
    assert np.std(diff) == pytest.approx(0.05, rel=0.05) and abs(np.mean(diff)) < 0.005
    assert np.array_equal(sig["power_W"].to_numpy(), clean["power"].to_numpy())


def test_rebuilding_is_reproducible_and_reuses_the_runs(dataset, client):
    out, _ = dataset
    first = pd.read_parquet(out / "signatures.parquet")
    report = build_dataset(out, RATE, {"current": 0.05}, seed=1, t_end=T_END, dt=0.01, client=client,
                           progress=False)
    assert report["skipped"] == N_SAMPLES and report["done"] == 0
    assert pd.read_parquet(out / "signatures.parquet").equals(first)
    fig = signature_figure(first, pd.read_parquet(out / "labels.parquet"))
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown) == len(LABELS) - 1
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    for left, right in zip(fig.axes[0::2], fig.axes[1::2], strict=False):   # right labels clear of the left panels
        if right.get_visible():
            assert right.get_ylabel() == ""
            assert right.get_tightbbox(renderer).x0 > left.get_window_extent(renderer).x1


def test_bad_dataset_options(tmp_path, client):
    with pytest.raises(ParameterError, match="noise"):
        build_dataset(tmp_path, noise={"voltage": 1.0}, client=client)
    with pytest.raises(ParameterError, match="sample_rate"):
        build_dataset(tmp_path, sample_rate=1e4, dt=0.01, client=client)
    assert main(["faults", "--out", str(tmp_path), "--current-noise", "-1"]) == 2


def test_faults_command_reports_the_dataset(dataset, client, capsys):
    out, _ = dataset
    assert main(["faults", "--out", str(out), "--scheduler", client.scheduler.address, "--rate", str(RATE),
                 "--t-end", str(T_END), "--dt", "0.01", "--current-noise", "0.05", "--seed", "1", "--no-plots",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["samples"] == N_SAMPLES and report["skipped"] == N_SAMPLES and report["figures"] == []
