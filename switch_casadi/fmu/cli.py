"""``switch-casadi export-fmu``: the plant as an FMI 2.0 model-exchange FMU."""

from __future__ import annotations

import sys

from ..cli import _load_params, output_file_arg, positive_int, print_json


def cmd_export_fmu(args) -> int:
    from ..model import SwitchModel
    from ..signals import terminate_cleanly
    from .build import check_replaceable, export_fmu
    check_replaceable(args.out, "--out", args.force)
    params = _load_params(args.params)
    quiet = args.json
    def status(message):
        if not quiet:
            print(f"export-fmu: {message} ...", file=sys.stderr, flush=True)
    status(f"building the model ({args.elements} elements per blade)")
    model = SwitchModel(params, n_elements=args.elements)
    with terminate_cleanly():
        done = export_fmu(model, args.out, params, start=args.start, binary=not args.sources_only, progress=status)
    if args.json:
        print_json(done.as_dict())
        return 0
    binary = f"binary for {done.platform}" if done.platform else "sources only (no binary)"
    print(f"FMU written to {done.path} ({done.size_bytes / 1024:.0f} KiB, {binary}, {done.build_s:.1f} s)")
    print(f"  FMI 2.0 model exchange, GUID {done.guid}; the points start in the {done.start} position")
    print(f"  {done.states} states, {done.event_indicators} event indicators, {len(done.parameters)} parameters "
          f"(tunable, with units and ranges)")
    print(f"  inputs:  {', '.join(done.inputs)}")
    print(f"  outputs: {', '.join(done.outputs)}")
    return 0


def register(subparsers) -> None:
    e = subparsers.add_parser(
        "export-fmu", help="write the plant as an FMI 2.0 model-exchange FMU (Simulink, OpenModelica, FMPy)",
        description="Write the switch (drive, blades, contact, friction, lock and the supervisor's cut-off) as an "
                    "FMI 2.0 model-exchange FMU: the model's CasADi-generated C, the supply voltage and the throw "
                    "direction (normal or reverse) in, toe positions, gaps, current, contact forces, the energy "
                    "balance's terms and the supervisor's events out, every parameter tunable with its unit. Needs "
                    "FMPy for the FMI headers (pip install 'switch-casadi[fmu]') and a C compiler ($CC, cc or gcc) "
                    "for the binary.")
    e.add_argument("--out", metavar="FILE.fmu", required=True, type=output_file_arg("--out", ("fmu",)),
                   help="the FMU to write (the folder must exist); written whole, then renamed over the old one; "
                        "an existing file that is not an FMU switch-casadi wrote is refused (see --force)")
    e.add_argument("--force", action="store_true",
                   help="replace --out even if it is not an FMU switch-casadi wrote")
    e.add_argument("--elements", type=positive_int, default=20, help="elements per blade (default 20)")
    e.add_argument("--params", metavar="FILE.toml", help="parameter file: the FMU parameters' start values "
                                                         "(default: the built-in defaults)")
    e.add_argument("--start", choices=("reverse", "normal"), default="reverse",
                   help="where the points are at t = 0 (the states' start values and relay_start): reverse "
                        "(default: the rest state, blade B on its stock rail, ready for a normal throw) or normal "
                        "(blade A held on its rail, model.end_state('normal') for --params, ready for a reverse "
                        "throw: set the input direction = reverse)")
    e.add_argument("--sources-only", action="store_true",
                   help="write the C sources without compiling a binary (for an importer that compiles them)")
    e.add_argument("--json", action="store_true", help="print what was written as one JSON object")
    e.set_defaults(func=cmd_export_fmu)
