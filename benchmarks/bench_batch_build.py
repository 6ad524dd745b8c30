"""The batch of throws on one and two processes, and the build time, stored with their provenance.

    python benchmarks/bench_batch_build.py [--batch 64] [--repeats 3] [--cold 2] [--out FILE.json]

The same measurements as ``switch-casadi bench`` (switch_casadi/bench.py: bench_batch, alternating
serial and two warm worker processes; bench_build, fresh processes with an empty and then a warm
compiled-code cache), with the machine's load average before and after: the batch's speed-up on two
cores is only as good as the second core is free, so the load says what the figure means.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import replace
from pathlib import Path

from provenance import provenance, provenance_line, write_results

from switch_casadi.bench import FULL, bench_batch, bench_build
from switch_casadi.model import SwitchModel

RESULTS = Path(__file__).resolve().parent / "bench_batch_build_results.json"
TARGET_BATCH_SPEEDUP = 1.7   # the warm build's target is bench_throw.py's (--requirements)


def markdown_tables(results: dict | None = None) -> dict[str, str]:
    """The stored batch and build figures as a Markdown table (docs/performance.md)."""
    r = results or json.loads(RESULTS.read_text())
    b, d = r["batch"], r["build"]
    rows = ["| measurement | value | target |", "|---|---|---|",
            f"| batch of {b['throws']} throws: one process | {b['serial_s']:.2f} s | |",
            f"| the same on two processes | {b['processes_s']:.2f} s | |",
            f"| speed-up on 2 cores | {b['batch_speedup']:.2f} | >= {TARGET_BATCH_SPEEDUP} on a quiet machine |",
            f"| load average during the batch (1 min, before / after) | {r['load_before'][0]:.1f} / "
            f"{r['load_after_batch'][0]:.1f} | |",
            f"| cold build (empty cache: compiles) | {d['build_cold_s']:.2f} s | |",
            "", provenance_line(r.get("provenance"))]
    return {"batch_build": "\n".join(rows)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=64, help="throws in the batch (default 64)")
    ap.add_argument("--repeats", type=int, default=3, help="alternating serial / parallel repeats (default 3)")
    ap.add_argument("--cold", type=int, default=2, help="cold and warm build pairs (default 2)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args(argv)
    sizes = replace(FULL, batch=args.batch, batch_repeats=args.repeats, cold_repeats=args.cold)
    prov = provenance({"batch": args.batch, "repeats": args.repeats, "cold": args.cold})   # before the run
    load_before = list(os.getloadavg())
    batch = bench_batch(SwitchModel(n_elements=sizes.elements), sizes)
    load_after_batch = list(os.getloadavg())
    build = bench_build(sizes)
    out = {"provenance": prov, "load_before": load_before, "load_after_batch": load_after_batch, "batch": batch,
           "build": build}
    write_results(args.out, out)
    print(markdown_tables(out)["batch_build"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
