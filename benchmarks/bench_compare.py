"""The default throw of this checkout against another one, timed alternately in one session.

    python benchmarks/bench_compare.py --baseline /path/to/other/checkout [--rounds 8] [--repeats 9]

Each round runs one fresh process per checkout (the order alternating from round to round),
which builds the model, warms up and reports the medians of wall time and of the process's
CPU time over ``--repeats`` throws of ``switch-casadi bench``'s default throw
(switch_casadi.bench: FAST configuration, 2 x 20 elements, 6 s, 1 ms output, toe trajectories
read). On a shared machine the load changes during a run; alternating puts both checkouts
under the same load, the per-round ratios (this / baseline) are the figures to read, and CPU
time, which other processes inflate less than wall time, is the steadier of the two.
Another checkout: e.g. ``git worktree add`` or ``git archive <commit> | tar -x -C DIR``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

CHILD = """
import json, statistics, time
from switch_casadi.bench import FAST, FULL, WARM_UPS, throw_case, toe_trajectories
from switch_casadi import Integrator, SwitchModel
model = SwitchModel(n_elements=FULL.elements)
integ = Integrator(model, **FAST)
for _ in range(WARM_UPS):
    toe_trajectories(throw_case(model, integ, FULL))
wall, cpu = [], []
for _ in range({repeats}):
    w, c = time.perf_counter(), time.process_time()
    res = toe_trajectories(throw_case(model, integ, FULL))
    wall.append(time.perf_counter() - w)
    cpu.append(time.process_time() - c)
print(json.dumps({{"wall_s": statistics.median(wall), "cpu_s": statistics.median(cpu),
                  "closed_at_s": res.events.closed_at}}))
"""


def time_checkout(tree: Path, repeats: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    done = subprocess.run([sys.executable, "-c", CHILD.format(repeats=repeats)], env=env, cwd=tree,
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--baseline", required=True, type=Path, help="the other checkout (its root folder)")
    parser.add_argument("--rounds", type=int, default=8, help="alternating rounds (default 8)")
    parser.add_argument("--repeats", type=int, default=9, help="timed throws per process (default 9)")
    parser.add_argument("--json", action="store_true", help="print every figure as one JSON object")
    args = parser.parse_args(argv)
    here = Path(__file__).resolve().parents[1]
    rows = []
    for k in range(args.rounds):
        order = [("baseline", args.baseline), ("this", here)]
        if k % 2:
            order.reverse()
        row = {name: time_checkout(tree, args.repeats) for name, tree in order}
        for kind in ("wall", "cpu"):
            row[f"{kind}_ratio"] = row["this"][f"{kind}_s"] / row["baseline"][f"{kind}_s"]
        rows.append(row)
        if not args.json:
            print(f"round {k + 1}: wall {row['baseline']['wall_s'] * 1e3:6.2f} / {row['this']['wall_s'] * 1e3:6.2f} ms "
                  f"({row['wall_ratio']:.3f}), cpu {row['baseline']['cpu_s'] * 1e3:6.2f} / "
                  f"{row['this']['cpu_s'] * 1e3:6.2f} ms ({row['cpu_ratio']:.3f})", file=sys.stderr)
    out = {"load_average_1_5_15": list(os.getloadavg()),
           "closed_at_s": {"baseline": rows[-1]["baseline"]["closed_at_s"], "this": rows[-1]["this"]["closed_at_s"]}}
    for kind in ("wall", "cpu"):
        out[kind] = {"baseline_ms": statistics.median(r["baseline"][f"{kind}_s"] for r in rows) * 1e3,
                     "this_ms": statistics.median(r["this"][f"{kind}_s"] for r in rows) * 1e3,
                     "median_ratio": statistics.median(r[f"{kind}_ratio"] for r in rows),
                     "ratios": [r[f"{kind}_ratio"] for r in rows]}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for kind in ("wall", "cpu"):
        o = out[kind]
        print(f"{kind}: baseline {o['baseline_ms']:.2f} ms, this {o['this_ms']:.2f} ms (medians over rounds); "
              f"this/baseline median {o['median_ratio']:.3f}, rounds {', '.join(f'{r:.3f}' for r in o['ratios'])}")
    print(f"load average {out['load_average_1_5_15'][0]:.2f} (a shared machine: read the ratios)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
