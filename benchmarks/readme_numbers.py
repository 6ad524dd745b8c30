"""Rewrite the generated tables of README.md and docs/ from the stored results.

A document holds blocks

    <!-- numbers: SOURCE/TABLE -->
    ...
    <!-- /numbers -->

where SOURCE names a module ``benchmarks/SOURCE.py`` (or ``docs/SOURCE.py``) whose ``markdown_tables()``
returns {TABLE: markdown}, read from its stored ``*_results.json`` (provenance.py's convention).

    python benchmarks/readme_numbers.py            # rewrite every block of README.md and docs/**/*.md
    python benchmarks/readme_numbers.py --check    # exit 1 if a document differs from the stored results

Exit status 2 names a block whose source or table does not exist.
"""

from __future__ import annotations

import argparse
import importlib.util
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
SOURCE_DIRS = (REPO / "benchmarks", REPO / "docs")
BLOCK = re.compile(r"(?P<open><!-- numbers: (?P<source>[\w.-]+)/(?P<table>[\w.-]+) -->\n)(?P<body>.*?)"
                   r"(?P<close><!-- /numbers -->)", re.DOTALL)


class BlockError(Exception):
    """A block naming a source module or a table that does not exist."""


def documents(repo: Path = REPO) -> list[Path]:
    """README.md and every Markdown page under docs/ (not the built site)."""
    docs = sorted(p for p in (repo / "docs").rglob("*.md") if "_build" not in p.parts)
    return [repo / "README.md", *docs]


class Tables:
    """The tables of each source module, imported and computed once."""

    def __init__(self, dirs=SOURCE_DIRS):
        self.dirs = tuple(dirs)
        self._tables: dict[str, dict[str, str]] = {}

    def table(self, source: str, name: str) -> str:
        if source not in self._tables:
            self._tables[source] = self._load(source)
        tables = self._tables[source]
        if name not in tables:
            raise BlockError(f"{source}.markdown_tables() has no table {name!r}; it has: {', '.join(tables)}")
        return tables[name].strip()

    def _load(self, source: str) -> dict[str, str]:
        path = next((d / f"{source}.py" for d in self.dirs if (d / f"{source}.py").is_file()), None)
        if path is None:
            raise BlockError(f"no module {source}.py in {', '.join(str(d.relative_to(REPO)) for d in self.dirs)}")
        if str(path.parent) not in sys.path:
            sys.path.insert(0, str(path.parent))        # the benchmarks import provenance.py beside them
        spec = importlib.util.spec_from_file_location(f"_numbers_{source}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        if not hasattr(module, "markdown_tables"):
            raise BlockError(f"{path.relative_to(REPO)} defines no markdown_tables()")
        return module.markdown_tables()


def render(text: str, tables: Tables) -> str:
    """``text`` with every numbers block's body replaced by its table."""
    def replace(match: re.Match) -> str:
        body = tables.table(match["source"], match["table"])
        return f"{match['open']}{body}\n{match['close']}"
    return BLOCK.sub(replace, text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="write nothing; exit 1 if a document is out of date")
    ap.add_argument("files", nargs="*", type=Path, help="documents (default: README.md and docs/**/*.md)")
    args = ap.parse_args(argv)
    tables = Tables()
    stale = []
    for path in args.files or documents():
        text = path.read_text(encoding="utf-8")
        try:
            new = render(text, tables)
        except BlockError as exc:
            print(f"readme_numbers: {path}: {exc}", file=sys.stderr)
            return 2
        if new != text:
            stale.append(path)
            if not args.check:
                path.write_text(new, encoding="utf-8")
    for path in stale:
        verb = "differs from the stored results" if args.check else "rewritten"
        print(f"{path.relative_to(REPO) if path.is_relative_to(REPO) else path}: {verb}")
    if args.check and stale:
        print("run: python benchmarks/readme_numbers.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
