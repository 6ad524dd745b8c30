"""Shared fixtures: one model and one default throw per test session (building them is the slow part)."""

import pytest

from switch_casadi import Integrator, SwitchModel, SwitchParameters, simulate


@pytest.fixture(scope="session")
def params():
    return SwitchParameters()


@pytest.fixture(scope="session")
def model(params):
    return SwitchModel(params)


@pytest.fixture(scope="session")
def throw(model):
    """The paper's Fig 7 throw: 120 V at 1 s, 6 s, IDAS."""
    return simulate(model)


@pytest.fixture(scope="session")
def plant():
    """A coarse plant (10 elements per blade) and its integrator, for the closed-loop tests."""
    model = SwitchModel(n_elements=10)
    return model, Integrator(model)
