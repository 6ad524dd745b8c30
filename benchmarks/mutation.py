"""Mutation testing of the physics and logic core, on demand (not in CI): mutmut 3, module by module.

    nice -n 19 python benchmarks/mutation.py                      # every module, then the score table
    nice -n 19 python benchmarks/mutation.py --modules contact    # one module
    python benchmarks/mutation.py --no-run --write-docs          # re-score stored results into docs/testing.md

mutmut (configured in pyproject.toml, [tool.mutmut]) copies the package to mutants/, rewrites each
function into a trampoline over its mutated copies and, for every mutant, forks a worker that runs
only the tests that called the mutated function (recorded in one instrumented run of the fast
tests listed in ``pytest_add_cli_args_test_selection``). Functions that only run at import time
(the parameter fields' ``_p``) are out of the trampoline's reach: mutmut calls them "no tests".
This script applies each of those to a scratch copy of the project and runs the module's tests
there in a fresh interpreter.

Surviving mutants are either killed by a test or listed, with the reason they cannot change
behaviour, in benchmarks/mutation_equivalents.toml ([[equivalent]]). They are matched by their
changed lines, not by mutmut's running number, so the list survives edits elsewhere in the file.
The same file lists ([[fresh_process]]) mutants that a test kills only in a subprocess mutmut's
worker cannot steer (an ASCII-locale interpreter cannot read mutmut's non-ASCII mutant names):
those are checked in a scratch copy too. The score of a module is killed / (all - equivalent);
timeouts count as killed. Each run stores its modules' scores in benchmarks/mutation_results.json,
and the docs table is written from that file, so a run over one module keeps the others' last scores.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EQUIVALENTS = ROOT / "benchmarks" / "mutation_equivalents.toml"
DOCS = ROOT / "docs" / "testing.md"
RESULTS = ROOT / "benchmarks" / "mutation_results.json"   # the last score of each module, for the docs
BEGIN, END = "<!-- mutation-results:begin -->", "<!-- mutation-results:end -->"

# module -> (mutmut name prefix, the fast tests that check it: used for the import-time mutants)
MODULES = {
    "blade": ("switch_casadi.blade", ["tests/test_blade.py", "tests/test_static.py", "tests/test_contact.py"]),
    "contact": ("switch_casadi.contact", ["tests/test_contact.py"]),
    "parameters": ("switch_casadi.parameters", ["tests/test_parameters.py", "tests/test_properties.py"]),
    "static": ("switch_casadi.static", ["tests/test_static.py"]),
    "linearise": ("switch_casadi.analysis.linearise", ["tests/test_analysis_linearise.py"]),
    "drivetrain": ("switch_casadi.drivetrain", ["tests/test_drivetrain.py", "tests/test_model.py"]),
    "supervisor": ("switch_casadi.supervisor", ["tests/test_supervisor.py", "tests/test_properties.py"]),
    "model": ("switch_casadi.model", ["tests/test_model.py", "tests/test_analysis_linearise.py"]),
}
KILLED = {"killed", "timeout", "caught by type check", "segfault"}


def mutmut(*args: str, check: bool = True) -> str:
    done = subprocess.run([sys.executable, "-m", "mutmut", *args], cwd=ROOT, capture_output=True, text=True)
    if check and done.returncode != 0:
        raise SystemExit(f"mutmut {' '.join(args)} failed ({done.returncode}):\n{done.stdout[-2000:]}"
                         f"{done.stderr[-2000:]}")
    return done.stdout


def run_mutmut(modules: list[str], max_children: int) -> None:
    patterns = [f"{MODULES[m][0]}.*" for m in modules]
    print(f"mutmut run over {', '.join(modules)} ({max_children} workers) ...", file=sys.stderr, flush=True)
    subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children), *patterns],
                   cwd=ROOT, check=False, stdout=subprocess.DEVNULL)


def statuses() -> dict[str, str]:
    """{mutant name: status} of every mutant mutmut has stored."""
    out = {}
    for line in mutmut("results", "--all", "true").splitlines():
        name, sep, status = line.strip().rpartition(": ")
        if sep:
            out[name] = status
    return out


def changed_lines(name: str) -> tuple[str, str]:
    """The mutant's removed and added lines, whitespace-normalised: its identity across renumbering."""
    try:   # in-process (fast); the CLI's ``mutmut show`` prints the same diff
        from mutmut.mutation.diff_apply import get_diff_for_mutant
        diff = get_diff_for_mutant(name)
    except ImportError:
        diff = mutmut("show", name)
    minus = [line[1:] for line in diff.splitlines() if line.startswith("-") and not line.startswith("---")]
    plus = [line[1:] for line in diff.splitlines() if line.startswith("+") and not line.startswith("+++")]
    return tuple(" ".join(" ".join(lines).split()) for lines in (minus, plus))


def function_of(name: str) -> str:
    """'switch_casadi.blade.xǁBladeMeshǁdof__mutmut_4' -> 'BladeMesh.dof'."""
    tail = name.rsplit(".", 1)[1].rsplit("__mutmut_", 1)[0]
    return tail[2:] if tail.startswith("x_") else ".".join(part for part in tail[1:].split("ǁ") if part)


def load_equivalents() -> tuple[list[dict], list[dict]]:
    listed = tomllib.loads(EQUIVALENTS.read_text(encoding="utf-8"))
    return listed.get("equivalent", []), listed.get("fresh_process", [])


def match_entry(module: str, name: str, lines: tuple[str, str], entries: list[dict]) -> dict | None:
    for entry in entries:
        if (entry["module"] == module and entry["function"] == function_of(name)
                and " ".join(entry["original"].split()) == lines[0] and " ".join(entry["mutated"].split()) == lines[1]):
            return entry
    return None


def check_in_fresh_process(name: str, tests: list[str]) -> str:
    """Apply one mutant to a scratch copy of the project and run ``tests`` there: 'killed' or 'survived'."""
    with tempfile.TemporaryDirectory(prefix="mutant-") as tmp:
        scratch = Path(tmp)
        for item in ("switch_casadi", "controllers", "tests", "pyproject.toml", "mutants"):
            source = ROOT / item
            (shutil.copytree if source.is_dir() else shutil.copy2)(source, scratch / item)
        subprocess.run([sys.executable, "-m", "mutmut", "apply", name], cwd=scratch, check=True,
                       capture_output=True)
        env = {**os.environ, "PYTHONPATH": str(scratch)}
        done = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                              cwd=scratch, env=env, capture_output=True, text=True)
        return "killed" if done.returncode != 0 else "survived"


def score(modules: list[str], fresh_process: bool) -> dict:
    found = statuses()
    equivalents, fresh = load_equivalents()
    report = {"date": datetime.date.today().isoformat(), "tool": f"mutmut {_mutmut_version()}", "modules": {}}
    used = set()
    for module in modules:
        prefix, tests = MODULES[module]
        names = sorted((n for n in found if n.startswith(prefix + ".x")), key=_natural)
        if all(found[n] == "not checked" for n in names):   # none here, or never run in this checkout
            print(f"no checked mutants of {module}: its last score is kept", file=sys.stderr)
            continue
        rows = {"date": report["date"], "tool": report["tool"], "total": len(names), "killed": 0, "fresh_process": 0,
                "equivalent": [], "survived": [], "not_checked": []}
        for name in names:
            status = found[name]
            if status == "no tests" and fresh_process:
                status = check_in_fresh_process(name, tests)
                rows["fresh_process"] += 1
                print(f"  import-time {name}: {status}", file=sys.stderr, flush=True)
            if status in KILLED:
                rows["killed"] += 1
                continue
            if status == "not checked":
                rows["not_checked"].append(name)
                continue
            lines = changed_lines(name)
            if fresh_process and status == "survived" and match_entry(module, name, lines, fresh):
                status = check_in_fresh_process(name, tests)
                rows["fresh_process"] += 1
                print(f"  fresh process {name}: {status}", file=sys.stderr, flush=True)
                if status in KILLED:
                    rows["killed"] += 1
                    continue
            entry = match_entry(module, name, lines, equivalents)
            record = {"name": name, "function": function_of(name), "original": lines[0], "mutated": lines[1],
                      "status": status}
            if entry is None:
                rows["survived"].append(record)
            else:
                used.add(id(entry))
                rows["equivalent"].append({**record, "reason": entry["reason"]})
        checked = rows["total"] - len(rows["not_checked"]) - len(rows["equivalent"])
        rows["score"] = rows["killed"] / checked if checked else None
        report["modules"][module] = rows
    report["unused_equivalents"] = [e for e in equivalents if id(e) not in used and e["module"] in report["modules"]]
    return report


def merge_results(report: dict) -> dict:
    """The stored score of every module (RESULTS), updated with the modules scored now, and stored again."""
    stored = json.loads(RESULTS.read_text(encoding="utf-8")) if RESULTS.exists() else {"modules": {}}
    modules = {**stored["modules"], **report["modules"]}
    merged = {"modules": {m: modules[m] for m in MODULES if m in modules}}
    from switch_casadi.io import write_text_atomic
    write_text_atomic(RESULTS, json.dumps(merged, indent=1, ensure_ascii=False) + "\n")
    return merged


def _natural(name: str):
    return [int(part) if part.isdigit() else part for part in re.split(r"(\d+)", name)]


def _mutmut_version() -> str:
    from importlib.metadata import version
    return version("mutmut")


def table(report: dict) -> str:
    lines = ["| module | mutants | killed | equivalent | surviving | not checked | score (killed / non-equivalent) "
             "| measured |", "|---|---|---|---|---|---|---|---|"]
    for module, rows in report["modules"].items():
        pct = "n/a" if rows["score"] is None else f"{100 * rows['score']:.1f} %"
        lines.append(f"| `{module}` | {rows['total']} | {rows['killed']} | {len(rows['equivalent'])} | "
                     f"{len(rows['survived'])} | {len(rows['not_checked'])} | {pct} | {rows['date']} |")
    return "\n".join(lines)


def docs_section(report: dict) -> str:
    tools = sorted({rows["tool"] for rows in report["modules"].values()})
    out = [BEGIN, f"Measured with {', '.join(tools)} (`python benchmarks/mutation.py`; each module's date in the "
           "table, its details in `benchmarks/mutation_results.json`).", "", table(report), ""]
    fresh = {m: r["fresh_process"] for m, r in report["modules"].items() if r["fresh_process"]}
    if fresh:
        out += ["Checked in a scratch copy by a fresh interpreter (import-time code, subprocess-only kills): "
                + ", ".join(f"{n} in `{m}`" for m, n in fresh.items()) + ".", ""]
    for module, rows in report["modules"].items():
        if rows["survived"]:
            out += [f"Surviving in `{module}` (not yet killed, not equivalent):", ""]
            out += [f"- `{r['function']}`: `{r['original']}` → `{r['mutated']}`" for r in rows["survived"]]
            out.append("")
    out += ["### Equivalent mutants", "", "| module | function | original | mutated | why it cannot change behaviour |",
            "|---|---|---|---|---|"]
    for module, rows in report["modules"].items():
        for r in rows["equivalent"]:
            cells = [module, r["function"], r["original"], r["mutated"]]
            out.append("| " + " | ".join(_code_cell(c) for c in cells) + f" | {r['reason']} |")
    out.append(END)
    return "\n".join(out)


def _code_cell(text: str) -> str:
    return "`" + text.replace("|", "\\|") + "`"


def write_docs(report: dict) -> None:
    text = DOCS.read_text(encoding="utf-8")
    start, end = text.index(BEGIN), text.index(END) + len(END)
    from switch_casadi.io import write_text_atomic
    write_text_atomic(DOCS, text[:start] + docs_section(report) + text[end:])


def markdown_tables() -> dict[str, str]:
    """The stored score of every module (RESULTS) as the docs' table (benchmarks/readme_numbers.py)."""
    from provenance import provenance_line
    stored = json.loads(RESULTS.read_text(encoding="utf-8"))
    return {"scores": f"{table(stored)}\n\n{provenance_line(stored.get('provenance'))}"}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--modules", nargs="+", choices=sorted(MODULES), default=list(MODULES),
                        help="modules to mutate (default: all)")
    parser.add_argument("--max-children", type=int, default=2, help="parallel mutmut workers (default: 2)")
    parser.add_argument("--no-run", action="store_true", help="score the stored results without running mutmut")
    parser.add_argument("--fresh", action="store_true", help="forget stored results (delete mutants/) first")
    parser.add_argument("--no-fresh-process", action="store_true",
                        help="leave import-time mutants unchecked instead of running them in a scratch copy")
    parser.add_argument("--write-docs", action="store_true", help="write the results into docs/testing.md")
    parser.add_argument("--json", action="store_true", help="print the full report as JSON")
    args = parser.parse_args(argv)
    os.chdir(ROOT)
    if args.fresh:
        shutil.rmtree(ROOT / "mutants", ignore_errors=True)
    if not args.no_run:
        run_mutmut(args.modules, args.max_children)
    report = score(args.modules, not args.no_fresh_process)
    if args.json:
        print(json.dumps(report, indent=2, ensure_ascii=False))
    else:
        print(table(report))
        for module, rows in report["modules"].items():
            for r in rows["survived"]:
                print(f"surviving {module} {r['name']}: {r['original']!r} -> {r['mutated']!r}")
        for e in report["unused_equivalents"]:
            print(f"stale equivalent entry (no such mutant now): {e['module']} {e['function']}: {e['original']!r}")
    merged = merge_results(report)
    if args.write_docs:
        write_docs(merged)
    return 0


if __name__ == "__main__":
    sys.exit(main())
