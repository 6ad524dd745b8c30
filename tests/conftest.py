"""Shared fixtures: one model and one default throw per test session (building them is the slow part).

With ``--model-per-test`` (mutmut's instrumented run, pyproject.toml) the model and the throw are built for
every test that uses them instead: mutmut credits a function to the tests that were running when it was
called, and a session fixture calls the model's functions only while the first of its tests is set up.
"""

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
