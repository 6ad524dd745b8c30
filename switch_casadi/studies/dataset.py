"""A labelled dataset of throw signatures per fault, for condition-monitoring research.

Every severity of every fault in the library is simulated through the sweep engine (so the
dataset is built on Dask and is resumable like any sweep), its motor current, electrical power
and closing-toe position sampled at a chosen rate (point samples of the simulated signals,
interpolated from the output grid; no anti-alias filter), and, optionally, Gaussian measurement
noise added (seeded per sample, so the export is reproducible). Written as Parquet:

* ``signatures.parquet``: one row per sample and time step: sample, fault, label, label_id,
  severity, t_s, current_A, power_W, toe_a_m;
* ``labels.parquet``: one row per sample: its fault, class label, severity, settings (JSON),
  description and summary metrics (closure time, peak current, energy, cut-off reason);
* ``dataset.json``: sampling rate, noise levels, units, the label list.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import ParameterError
from ..io import write_text_atomic
from .faults import FAULTS
from .spec import parse_spec
from .sweep import read_results, read_traces, run_sweep, write_parquet

SIGNALS = {"current": "current_A", "power": "power_W", "toe_a": "toe_a_m"}
LABELS = tuple(dict.fromkeys(f.label for f in FAULTS.values()))   # class names in library order


def fault_spec(sample_rate: float, t_end: float, dt: float) -> str:
    """The sweep spec (TOML) of every fault at every severity, with traces at sample_rate."""
    scenarios = [f"{f.name}:{k}" for f in FAULTS.values() for k in range(1, len(f.levels) + 1)]
    return (f'[sweep]\nname = "faults"\nmethod = "grid"\nscenarios = {json.dumps(scenarios)}\n'
            f"traces = true\ntrace_rate = {float(sample_rate)!r}\n"
            f'trace_signals = {json.dumps(list(SIGNALS))}\n\n[throw]\nt_end = {float(t_end)!r}\ndt = {float(dt)!r}\n')


def friction_spec(mu: tuple[float, ...], t_end: float, dt: float) -> str:
    """A sweep of chair friction (healthy switch otherwise): closure time against mu."""
    return (f'[sweep]\nname = "friction"\nmethod = "grid"\n\n[throw]\nt_end = {float(t_end)!r}\n'
            f"dt = {float(dt)!r}\n\n[parameters.mu]\nvalues = {json.dumps([float(m) for m in mu])}\n")


def build_dataset(out: str | Path, sample_rate: float = 200.0, noise: dict[str, float] | None = None,
                  seed: int = 0, t_end: float = 8.0, dt: float = 2e-3, client=None, scheduler=None,
                  workers=None, progress: bool = True) -> dict:
    """Simulate the fault library (resumably, in out/runs/faults-<spec digest>) and write the dataset.

    noise: standard deviation per signal, {"current": A, "power": W, "toe_a": m} (default none).
    Returns the sweep counts and the dataset's shape.
    """
    noise = _check_noise(noise or {})
    if not 0 < sample_rate <= 1.0 / dt:
        raise ParameterError(f"sample_rate = {sample_rate!r} Hz must lie in (0, 1/dt = {1.0 / dt:g}]")
    out = Path(out)
    spec = parse_spec(fault_spec(sample_rate, t_end, dt), origin="faults")
    runs = out / "runs" / f"faults-{spec.digest}"          # one folder per rate and throw settings
    counts = run_sweep(spec, runs, scheduler=scheduler, workers=workers, progress=progress, client=client)
    labels = _labels(read_results(runs))
    signatures = _signatures(read_traces(runs), labels, noise, seed)
    _write_table(labels, out / "labels.parquet")
    _write_table(signatures, out / "signatures.parquet")
    meta = {"sample_rate_Hz": sample_rate, "noise_std": {SIGNALS[k]: v for k, v in noise.items()}, "seed": seed,
            "t_end_s": t_end, "labels": list(LABELS), "samples": len(labels),
            "rows": len(signatures), "columns": list(signatures.columns),
            "units": {"t_s": "s", "current_A": "A", "power_W": "W", "toe_a_m": "m"}}
    write_text_atomic(out / "dataset.json", json.dumps(meta, indent=2))
    return {**counts, "samples": meta["samples"], "rows": meta["rows"], "runs": str(runs)}


def _check_noise(noise: dict) -> dict:
    for key, value in noise.items():
        if key not in SIGNALS:
            raise ParameterError(f"noise: unknown signal {key!r}; allowed: {', '.join(SIGNALS)}")
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise ParameterError(f"noise[{key!r}] = {value!r} must be a standard deviation >= 0")
    return {k: float(v) for k, v in noise.items() if v > 0}


def _labels(results):
    keep = ["case", "fault", "label", "severity", "status", "error", "closed_at_s", "throw_time_s",
            "peak_current_A", "energy_J", "off_reason", "final_toe_a_m", "final_toe_b_m"]
    labels = results[keep].rename(columns={"case": "sample"})
    labels.insert(3, "label_id", labels["label"].map(LABELS.index).astype("int64"))
    labels["description"] = labels["fault"].map(lambda f: FAULTS[f].description)
    labels["settings"] = [json.dumps(FAULTS[f].settings(int(k))) for f, k in zip(labels["fault"],
                                                                                  labels["severity"], strict=True)]
    return labels.reset_index(drop=True)


def _signatures(traces, labels, noise: dict, seed: int):
    done = labels[labels["status"] == "done"][["sample", "fault", "label", "label_id", "severity"]]
    table = done.merge(traces.rename(columns={"case": "sample", **SIGNALS}), on="sample", how="inner")
    for signal, std in noise.items():
        column = SIGNALS[signal]
        for sample, rows in table.groupby("sample").groups.items():
            rng = np.random.default_rng([seed, int(sample), list(SIGNALS).index(signal)])
            table.loc[rows, column] += rng.normal(0.0, std, len(rows))
    return table.sort_values(["sample", "t_s"], ignore_index=True)


def _write_table(frame, path: Path) -> None:
    import pyarrow as pa
    write_parquet(pa.Table.from_pandas(frame, preserve_index=False), path)


def friction_curve(out: str | Path, mu: tuple[float, ...], t_end: float = 8.0, dt: float = 2e-3, client=None,
                   scheduler=None, workers=None, progress: bool = True):
    """Closure time against chair friction (a grid sweep in out/runs/friction-<digest>): a DataFrame."""
    spec = parse_spec(friction_spec(mu, t_end, dt), origin="friction")
    runs = Path(out) / "runs" / f"friction-{spec.digest}"
    run_sweep(spec, runs, scheduler=scheduler, workers=workers, progress=progress, client=client)
    return read_results(runs)[["mu", "status", "closed_at_s", "peak_current_A", "energy_J"]]


# ----------------------------------------------------------------------------- figures
def signature_figure(signatures, labels):
    """Motor current of each fault class's most severe case against the healthy throw."""
    from ..plotting import plt
    classes = [c for c in LABELS if c != "healthy"]
    fig, axes = plt.subplots(int(np.ceil(len(classes) / 2)), 2, figsize=(11, 2.4 * np.ceil(len(classes) / 2)),
                             sharex=True, sharey=True, squeeze=False)
    healthy = signatures[signatures["fault"] == "healthy"]
    for ax, cls in zip(axes.ravel(), classes, strict=False):
        ax.plot(healthy["t_s"], healthy["current_A"], color="k", lw=0.9, label="healthy")
        rows = labels[(labels["label"] == cls) & (labels["status"] == "done")]
        worst = rows.loc[rows.groupby("fault")["severity"].idxmax()]
        for _, row in worst.iterrows():
            s = signatures[signatures["sample"] == row["sample"]]
            ax.plot(s["t_s"], s["current_A"], lw=0.9, label=f"{row['fault']} (severity {row['severity']})")
        ax.set_title(cls, fontsize=10)
        ax.set_ylim(-3, 12)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    for ax in axes.ravel()[len(classes):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    for ax in axes[:, 0]:                   # one current scale per row, labelled once, on the left
        ax.set_ylabel("current [A]")
    fig.suptitle("Motor-current signature per fault class (inrush peak clipped)")
    fig.tight_layout()
    return fig


def friction_figure(curve, sensitivity: dict | None = None, mu0: float = 0.2):
    """Closure time against mu from the sweep, with the tangent dt_c/dmu from the sensitivities."""
    from ..plotting import plt
    fig, ax = plt.subplots(figsize=(6.5, 4))
    ok = curve[curve["status"] == "done"].sort_values("mu")
    ax.plot(ok["mu"], ok["closed_at_s"], "o-", label="sweep (simulated)")
    if sensitivity is not None:
        slope, t0 = sensitivity["d_closed_at_s"]["mu"], sensitivity["closed_at_s"]
        mu = np.array([ok["mu"].min(), ok["mu"].max()])
        ax.plot(mu, t0 + slope * (mu - mu0), "--", label=f"tangent at mu = {mu0}: {slope * 1e3:.1f} ms per unit mu")
    ax.set_xlabel("chair friction coefficient mu [-]")
    ax.set_ylabel("closure time [s]")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig
