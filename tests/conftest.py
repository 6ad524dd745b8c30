"""Shared fixtures: one model and one default throw per test session (building them is the slow part).

With ``--model-per-test`` (mutmut's instrumented run, pyproject.toml) the model and the throw are built for
every test that uses them instead: mutmut credits a function to the tests that were running when it was
called, and a session fixture calls the model's functions only while the first of its tests is set up.

Every test belongs to one part of the suite, marked as such at collection (``-m unit``, ``-m "not notebooks"``):
notebooks (tests/test_notebooks.py), integration (the modules in INTEGRATION: the command line end to end,
generated and compiled code, the paper's validation, the closed loop) and unit (the rest). At the end the
run prints each part's test count and summed duration (setup, call and teardown), and the wall time.
"""

import time
from collections import defaultdict
from pathlib import Path

import pytest

from switch_casadi import Integrator, SwitchModel, SwitchParameters, simulate


def pytest_addoption(parser):
    parser.addoption("--model-per-test", action="store_true",
                     help="build the shared model and throw for each test (mutation testing's instrumented run)")


def _shared(fixture_name, config):
    return "function" if config.getoption("--model-per-test") else "session"


@pytest.fixture(scope="session")
def params():
    return SwitchParameters()


@pytest.fixture(scope=_shared)
def model(params):
    return SwitchModel(params)


@pytest.fixture(scope=_shared)
def throw(model):
    """The paper's Fig 7 throw: 120 V at 1 s, 6 s, IDAS."""
    return simulate(model)


@pytest.fixture(scope="session")
def plant():
    """A coarse plant (10 elements per blade) and its integrator, for the closed-loop tests."""
    model = SwitchModel(n_elements=10)
    return model, Integrator(model)


PARTS = ("unit", "integration", "notebooks")
INTEGRATION = frozenset({
    "test_cli.py", "test_analysis_cli.py", "test_calibration_cli.py", "test_controllers_cli.py",   # the CLI end to end
    "test_compiled.py", "test_controllers_export.py", "test_fmu.py",                  # generated and compiled C
    "test_validation.py", "test_controllers_harness.py", "test_bench.py",             # paper, closed loop, benchmarks
})
_durations: dict[str, float] = defaultdict(float)
_counts: dict[str, int] = defaultdict(int)
_started: list[float] = []


def suite_part(where) -> str:
    """The part of the suite (PARTS) of a test module, by its path or a test's node id."""
    name = Path(str(where).split("::", 1)[0]).name
    return "notebooks" if name == "test_notebooks.py" else "integration" if name in INTEGRATION else "unit"


def pytest_sessionstart(session):
    _started.append(time.monotonic())


def pytest_collection_modifyitems(items):
    for item in items:
        item.add_marker(suite_part(item.path))


def pytest_runtest_logreport(report):
    part = suite_part(report.nodeid)
    _durations[part] += report.duration
    if report.when == "call" or (report.when == "setup" and not report.passed):
        _counts[part] += 1


def pytest_terminal_summary(terminalreporter):
    if not _counts:
        return
    terminalreporter.write_sep("-", "duration per part (setup + call + teardown)")
    for part in PARTS:
        if _counts[part]:
            terminalreporter.write_line(f"{part:12s} {_counts[part]:5d} tests {_durations[part]:9.1f} s")
    terminalreporter.write_line(f"{'all':12s} {sum(_counts.values()):5d} tests {sum(_durations.values()):9.1f} s")
    workers = getattr(terminalreporter.config.option, "numprocesses", None) or 1
    terminalreporter.write_line(f"{'wall':12s} {time.monotonic() - _started[0]:21.1f} s "
                                f"on {workers} process{'es' if workers > 1 else ''}")
