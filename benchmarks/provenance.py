"""Where a stored benchmark result came from: commit, date, machine, load and settings.

Every ``benchmarks/*_results.json`` written from now on carries a ``"provenance"`` block made here, so
that a number quoted in the README or docs/ can be traced to the run behind it and a result older than
the code it measures is visible (its commit is printed beside it).

    from provenance import provenance, write_results
    write_results("benchmarks/bench_x_results.json", {"provenance": provenance(settings), ...})

Tables quoted in the README or docs/ are generated, never typed: a benchmark module
``benchmarks/bench_x.py`` defines ``markdown_tables() -> dict[str, str]`` (table name to Markdown,
read from its stored results, each ending with ``provenance_line(...)``), and the document holds

    <!-- numbers: bench_x/table_name -->
    ...written by benchmarks/readme_numbers.py...
    <!-- /numbers -->

``python benchmarks/readme_numbers.py`` rewrites every such block; ``--check`` exits 1 when one differs.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import platform
import subprocess
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def _git(*args: str) -> str:
    try:
        out = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip()


def provenance(settings: dict | None = None) -> dict:
    """The commit (with a flag for uncommitted changes), UTC date, machine and load of this run."""
    import casadi

    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return {
        "commit": _git("rev-parse", "--short=12", "HEAD") or "unknown",
        # changes to the measured code: not the stored results nor the pages written from them
        "dirty": bool(_git("status", "--porcelain", "--untracked-files=no", "--", ".",
                           ":(exclude,glob)**/*_results.json", ":(exclude,glob)**/*.md")),
        "date_utc": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "casadi": casadi.__version__,
        },
        "load_average_1_5_15": [round(x, 2) for x in load],
        "settings": dict(settings or {}),
    }


def provenance_line(prov: dict | None) -> str:
    """One line saying where a stored result came from, printed under every generated table."""
    if not prov:
        return "*Measured before results recorded their commit (provenance unknown).*"
    load = prov.get("load_average_1_5_15") or []
    machine = prov.get("machine", {})
    dirty = " + uncommitted changes" if prov.get("dirty") else ""
    return (f"*Measured at commit `{prov.get('commit', 'unknown')[:10]}`{dirty} on {prov.get('date_utc', '?')[:10]}, "
            f"{machine.get('cpus', '?')} cores, load {'/'.join(f'{x:g}' for x in load) or '?'} (1/5/15 min), "
            f"CasADi {machine.get('casadi', '?')}.*")


def write_results(path: str | os.PathLike, data: dict) -> Path:
    """Write ``data`` as JSON atomically (a temporary file renamed), so a killed run leaves the old file."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=path.name, suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=1, sort_keys=False, default=float)
            fh.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path
