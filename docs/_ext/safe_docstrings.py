"""Docstrings that are not valid reStructuredText are shown as they are written, not as build errors.

The package's docstrings are plain text with ``literals``: most parse as reStructuredText, but an
indented formula or a stray ``*`` makes docutils warn, which fails a ``-W`` build. Each docstring is
parsed on its own first; one that makes docutils complain is rendered as a preformatted block.
"""

from __future__ import annotations

import io

from docutils.core import publish_doctree
from docutils.utils import Reporter


def is_clean_rst(lines: list[str]) -> bool:
    """True if docutils parses these lines without a warning (roles Sphinx adds are allowed)."""
    text = "\n".join(lines)
    stream = io.StringIO()
    try:
        publish_doctree(text, settings_overrides={"report_level": Reporter.WARNING_LEVEL,
                                                  "halt_level": Reporter.SEVERE_LEVEL + 1,
                                                  "warning_stream": stream, "file_insertion_enabled": False,
                                                  "raw_enabled": False})
    except Exception:   # docutils raises on what it cannot represent at all
        return False
    complaints = [line for line in stream.getvalue().splitlines()
                  if any(level in line for level in ("WARNING", "ERROR", "SEVERE"))
                  and "Unknown interpreted text role" not in line]
    return not complaints


def preformatted(lines: list[str]) -> list[str]:
    return ["::", "", *[f"    {line}" if line else "" for line in lines], ""]


def keep_or_preformat(app, what, name, obj, options, lines: list[str]) -> None:
    if lines and not is_clean_rst(lines):
        lines[:] = preformatted(lines)


def setup(app):
    app.connect("autodoc-process-docstring", keep_or_preformat)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
