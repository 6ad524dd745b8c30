"""A huge sweep and Ctrl-C: how fast a sweep starts, what it holds, how fast SIGINT ends it.

    python benchmarks/bench_sweep_interrupt.py [--grid 1000] [--repeats 3] [--workers 1]

Each repeat runs ``switch-casadi sweep`` on a grid x grid sweep (friction x supply voltage, 4-element
throws of 3 s) with the case limit lifted, in its own process group as a terminal runs it, waits for
its first recorded part, lets it run 10 s more, reads the sweep process's resident memory, then sends
SIGINT to the whole group (a terminal's Ctrl-C) and times the exit. Recorded per repeat: seconds to
the first part, resident MB, seconds from SIGINT to exit, the exit status, the lines on stderr, and
the processes of the group still alive 3 s after the exit. Each repeat also sends SIGINT as soon as
the sweep's process has started a child (its Dask workers are starting) and records the same. Also
timed: the refusal of the same sweep at the default limit.
Results: benchmarks/bench_sweep_interrupt_results.json.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from provenance import provenance, provenance_line, write_results  # beside this script

from switch_casadi.studies import DEFAULT_MAX_CASES

RESULTS = Path(__file__).resolve().parent / "bench_sweep_interrupt_results.json"
SETTLE_S = 10.0   # the sweep runs this long after its first part before memory is read and SIGINT sent


def spec_text(grid: int) -> str:
    return (f'[sweep]\nname = "huge"\nmethod = "grid"\nflush_every = 1\n\n[throw]\nt_end = 3.0\ndt = 0.01\n'
            f"n_elements = 4\n\n[parameters.mu]\nlow = 0.05\nhigh = 0.6\nnum = {grid}\n\n"
            f"[parameters.voltage]\nlow = 60.0\nhigh = 130.0\nnum = {grid}\n")


def _cli(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "switch_casadi.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, **kw)


def _rss_mb(pid: int) -> float:
    return int(Path(f"/proc/{pid}/status").read_text().split("VmRSS:")[1].split()[0]) / 1024


def _left(session: int) -> int:
    found = subprocess.run(["pgrep", "-s", str(session)], capture_output=True, text=True).stdout.split()
    return len(found)


def interrupted_run(spec: Path, out: Path, grid: int, workers: int) -> dict:
    shutil.rmtree(out, ignore_errors=True)
    start = time.monotonic()
    proc = _cli("sweep", str(spec), "--out", str(out), "--workers", str(workers), "--json",
                "--max-cases", str(grid * grid))
    while not list((out / "results").glob("part-*.parquet")):
        if proc.poll() is not None or time.monotonic() - start > 300:
            raise RuntimeError(f"the sweep ended or stalled before its first part: {proc.communicate()[1]}")
        time.sleep(0.05)
    first = time.monotonic() - start
    time.sleep(SETTLE_S)
    rss = _rss_mb(proc.pid)
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    took = time.monotonic() - sent
    time.sleep(3.0)
    return {"first_part_s": first, "rss_mb": rss, "sigint_to_exit_s": took, "exit_status": proc.returncode,
            "stderr_lines": len(err.strip().splitlines()), "stderr": err.strip(), "processes_left": _left(proc.pid),
            "parts": len(list((out / "results").glob("part-*.parquet")))}


def _children(pid: int) -> list[str]:
    return [c for listing in Path(f"/proc/{pid}/task").glob("*/children") for c in listing.read_text().split()]


def early_interrupt(spec: Path, out: Path, grid: int, workers: int) -> dict:
    """SIGINT to the group as soon as the sweep has a child process (its workers are starting)."""
    shutil.rmtree(out, ignore_errors=True)
    start = time.monotonic()
    proc = _cli("sweep", str(spec), "--out", str(out), "--workers", str(workers), "--json",
                "--max-cases", str(grid * grid))
    while not _children(proc.pid):
        if proc.poll() is not None or time.monotonic() - start > 300:
            raise RuntimeError(f"the sweep ended or stalled before starting a worker: {proc.communicate()[1]}")
        time.sleep(0.01)
    sent = time.monotonic()
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    took = time.monotonic() - sent
    time.sleep(3.0)
    return {"sent_after_s": sent - start, "sigint_to_exit_s": took, "exit_status": proc.returncode,
            "stderr_lines": len(err.strip().splitlines()), "stderr": err.strip(), "processes_left": _left(proc.pid),
            "parts": len(list((out / "results").glob("part-*.parquet")))}


def refusal(spec: Path, out: Path) -> dict:
    """The same sweep at the default limits (refused: it is above them)."""
    start = time.monotonic()
    proc = _cli("sweep", str(spec), "--out", str(out))
    try:
        _, err = proc.communicate(timeout=120)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    return {"seconds": time.monotonic() - start, "exit_status": proc.returncode, "stderr": err.strip(),
            "out_created": out.exists()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", type=int, default=1000, help="points per parameter (default 1000: 1e6 cases)")
    ap.add_argument("--repeats", type=int, default=3, help="interrupted runs (default 3)")
    ap.add_argument("--workers", type=int, default=1, help="local Dask workers (default 1)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "huge.toml"
        spec.write_text(spec_text(args.grid))
        refused = refusal(spec, Path(tmp) / "refused") if args.grid ** 2 > DEFAULT_MAX_CASES else None
        runs = [interrupted_run(spec, Path(tmp) / "out", args.grid, args.workers) for _ in range(args.repeats)]
        early = [early_interrupt(spec, Path(tmp) / "early", args.grid, args.workers) for _ in range(args.repeats)]
    settings = {"grid": args.grid, "cases": args.grid ** 2, "repeats": args.repeats, "workers": args.workers,
                "settle_s": SETTLE_S}
    write_results(RESULTS, {"provenance": provenance(settings), "refusal": refused, "runs": runs,
                           "early": early})
    print(markdown_tables()["interrupt"])
    return 0


def markdown_tables() -> dict[str, str]:
    import json
    results = json.loads(RESULTS.read_text(encoding="utf-8"))
    runs, settings = results["runs"], results["provenance"]["settings"]
    refused = results["refusal"]

    def span(key: str, fmt: str, of=runs) -> str:
        values = [r[key] for r in of]
        return f"{statistics.median(values):{fmt}} (max {max(values):{fmt}})"
    rows = ["| measured | value |", "|---|---|"]
    if refused:
        rows.append(f"| sweep of {settings['cases']:,} cases at the default limit | refused in "
                    f"{refused['seconds']:.1f} s, exit {refused['exit_status']}, "
                    f"{len(refused['stderr'].splitlines())} line; `--out` created: "
                    f"{'yes' if refused['out_created'] else 'no'} |")
    rows += [
        f"| same sweep, limit lifted, {settings['workers']} worker: first recorded part after | "
        f"{span('first_part_s', '.1f')} s |",
        f"| its process's resident memory {settings['settle_s']:g} s later | {span('rss_mb', '.0f')} MB |",
        f"| Ctrl-C (SIGINT to the process group) to exit | {span('sigint_to_exit_s', '.2f')} s |",
        f"| exit status; lines on stderr; processes left 3 s later | "
        f"{', '.join(sorted({str(r['exit_status']) for r in runs}))}; "
        f"{', '.join(sorted({str(r['stderr_lines']) for r in runs}))}; {max(r['processes_left'] for r in runs)} |",
    ]
    early = results.get("early", [])
    if early:
        rows += [
            f"| Ctrl-C while the workers start ({span('sent_after_s', '.2f', early)} s after launch) to exit | "
            f"{span('sigint_to_exit_s', '.2f', early)} s |",
            f"| its exit status; lines on stderr; parts recorded; processes left 3 s later | "
            f"{', '.join(sorted({str(r['exit_status']) for r in early}))}; "
            f"{', '.join(sorted({str(r['stderr_lines']) for r in early}))}; {max(r['parts'] for r in early)}; "
            f"{max(r['processes_left'] for r in early)} |",
        ]
    note = f"{len(runs)} interrupted runs of each kind, median (max)."
    return {"interrupt": "\n".join(rows) + f"\n\n{note} " + provenance_line(results["provenance"])}


if __name__ == "__main__":
    sys.exit(main())
