"""Benchmark of the simulation speed, runnable by anyone from a checkout.

    python benchmarks/bench_throw.py [--quick] [--json]

is ``switch-casadi bench``: the default throw with the fastest configuration, scipy's
solve_ivp (BDF, Radau, LSODA) on the same equations, a mesh sweep 10-160 elements per
blade, a batch of throws on one and two cores, and model build times; medians over
repeats, ratios measured in the same run. The measurements live in switch_casadi/bench.py.
"""

import sys

from switch_casadi.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
