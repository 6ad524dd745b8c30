"""``switch-casadi bench``: the command line of the speed benchmark (switch_casadi/bench.py), kept apart
so that listing the commands does not import the numerics the benchmark measures."""

from __future__ import annotations

import json

from .cli import output_file_arg, print_json, write_outputs
from .errors import ParameterError


def cmd_bench(args) -> int:
    from dataclasses import replace

    from .bench import FULL, QUICK, format_report, run_all
    from .io import write_text_atomic
    sizes = QUICK if args.quick else FULL
    if args.elements is not None:
        if args.elements < 2:
            raise ParameterError(f"--elements = {args.elements} must be >= 2")
        sizes = replace(sizes, elements=args.elements)
    result = run_all(sizes, progress=not args.json)
    if args.json:
        print_json(result)
    else:
        print(format_report(result))
    return write_outputs((write_text_atomic, args.out, json.dumps(result, indent=2, default=float) + "\n")
                         ) if args.out else 0


def register(subparsers) -> None:
    b = subparsers.add_parser("bench", help="measure simulation speed against scipy, over meshes and batches",
                              description="Benchmark the default throw (fastest configuration) and where its "
                                          "time goes, an accuracy study over tolerances, the throw with each "
                                          "linear solver, scipy solve_ivp on the same equations, a mesh sweep, "
                                          "a batch on 1 and 2 cores, and model build time; medians over repeats "
                                          "after warm-up runs, ratios from the same run.")
    b.add_argument("--quick", action="store_true", help="fewer repeats and a smaller batch (under a minute)")
    b.add_argument("--elements", type=int, default=None, help="elements per blade of the throw (default 20)")
    b.add_argument("--json", action="store_true", help="print every figure as one JSON object")
    b.add_argument("--out", metavar="FILE.json", type=output_file_arg("--out"),
                   help="also write every figure as JSON to this file")
    b.set_defaults(func=cmd_bench)
