"""The documentation site builds with warnings as errors, and its generated pages hold what they promise."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "docs" / "_ext"))

# every command the README and the guide document (a command that stops registering drops out of the reference)
COMMANDS = ("simulate", "validate", "params", "plot", "linearise", "control", "export-controller", "export-fmu",
            "calibrate", "diagnose", "sweep", "faults", "bench")


def test_docstrings_that_are_not_rst_are_shown_as_written():
    from safe_docstrings import is_clean_rst, keep_or_preformat
    good = ["The ``mu`` of eq 24, see :func:`simulate`.", "", "- one", "- two"]
    bad = ["Energy, eq 1 x i:", "      V i = R i^2 + d/dt(L i^2/2)", "  *unbalanced emphasis"]
    assert is_clean_rst(good) and not is_clean_rst(bad)
    lines = list(bad)
    keep_or_preformat(None, "function", "f", None, {}, lines)
    assert lines[0] == "::" and lines[2] == "    Energy, eq 1 x i:"
    lines = list(good)
    keep_or_preformat(None, "function", "f", None, {}, lines)
    assert lines == good


def test_the_cli_reference_lists_every_command():
    from cli_reference import help_text, subcommands

    from switch_casadi.cli import build_parser
    subs = subcommands(build_parser())
    assert set(COMMANDS) <= set(subs)
    text = help_text(subs["simulate"])
    assert "--voltage" in text and "--elements" in text and max(len(line) for line in text.splitlines()) <= 88


@pytest.mark.slow
def test_the_site_builds_with_warnings_as_errors(tmp_path):
    out = tmp_path / "html"
    run = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                          str(ROOT / "docs"), str(out)], capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr[-3000:]
    cli = (out / "cli.html").read_text(encoding="utf-8")
    assert all(f'id="switch-casadi-{name}"' in cli for name in COMMANDS)
    api = (out / "api.html").read_text(encoding="utf-8")
    assert 'id="switch_casadi.model.SwitchModel"' in api and 'id="switch_casadi.simulate.simulate"' in api
    model = (out / "model.html").read_text(encoding="utf-8")
    assert "<code class=\"docutils literal notranslate\"><span class=\"pre\">planed_length</span></code>" in model
    notebooks = sorted(p.stem for p in (out / "notebooks").glob("*.html"))
    assert notebooks == sorted(p.stem for p in (ROOT / "notebooks").glob("*.ipynb"))
    page = (out / "notebooks" / f"{notebooks[0]}.html").read_text(encoding="utf-8")
    assert "<img" in page          # the stored figures are rendered
