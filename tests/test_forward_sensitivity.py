"""The forward-sensitivity integrator: calls over intervals of any lengths, steady states, seeds,
derived outputs, and bad input. (Its accuracy against independent references is tested through
its users: test_studies_sensitivity.py, test_calibration_replay.py.)"""

import numpy as np
import pytest

from switch_casadi import ParameterError, SwitchModel, simulate
from switch_casadi.forward_sensitivity import (
    OutputSensitivities,
    SensitivityIntegrator,
    balanced_seeds,
    sensitivity_size,
)


@pytest.fixture(scope="module")
def small():
    return SwitchModel(n_elements=4)


@pytest.fixture(scope="module")
def integ(small):
    return SensitivityIntegrator(small, 1, 1e-8, 1e-8)


def seeds(model, name):
    S = np.zeros((len(model.parameters), 1))
    S[model.parameters.index(name), 0] = getattr(model.params, name)
    return S


def test_uneven_intervals_give_the_states_of_simulate(small, integ):
    # one call over intervals of 1, 0.25 and 0.75 ms lengths (a cut-off between grid times) and the
    # Integrator through simulate() reach the same state
    x0, u, p = small.rest_state(), small.input_vector(120.0), small.parameter_vector()
    times = np.r_[np.arange(1, 501) * 1e-3, 0.50025, 0.501, np.arange(502, 801) * 1e-3]
    traj = integ.run(x0, np.zeros((len(x0), 1)), p, seeds(small, "mu"), 0.0, times, u)
    res = simulate(small, voltage=120.0, t_step=0.0, t_end=0.8, rtol=1e-10, atol=1e-10, supervise=False)
    for name in ("toe_a", "current"):
        i = small.output_states[name]
        reference = np.interp(times, res.t, res[name])
        assert np.max(np.abs(traj.X[:, i] - reference)) < 1e-6 * np.max(np.abs(reference)), name


def test_a_steady_state_is_held_without_sundials(small, integ):
    x0, p = small.rest_state(), small.parameter_vector()
    steps = integ.stats["steps"]
    traj = integ.run(x0, np.zeros((len(x0), 1)), p, seeds(small, "mu"), 0.0, [0.5, 1.0], small.input_vector(0.0))
    assert integ.stats["steps"] == steps
    assert np.all(traj.X == 0) and np.all(traj.XS == 0)


def test_derived_outputs_and_their_time_derivatives(small, integ):
    x0, u, p = small.rest_state(), small.input_vector(120.0), small.parameter_vector()
    S = seeds(small, "K_b")
    traj = integ.run(x0, np.zeros((len(x0), 1)), p, S, 0.0, [0.3], u)
    out = OutputSensitivities(small, ["actuator_force", "toe_a"], 1)
    y, dy = out(np.array([0.3]), traj, u, p, S)
    # actuator_force = C_b (omega_g lead / 2 pi n - v_toe) + K_b (x_nut - toe): d/d ln K_b at fixed states is
    # K_b (x_nut - toe), plus the states' own sensitivities through the same expression
    x, X = traj.X[0], traj.XS[0, :, 0]
    i_nut, i_toe = small.states.index("act0.x_nut"), small.output_states["toe_a"]
    i_g, i_v = small.states.index("act0.omega_g"), small.output_states["toe_a_velocity"]
    q = small.params
    ratio = q.lead / (2 * np.pi * q.n_gear)
    direct = q.K_b * (x[i_nut] - x[i_toe])
    through_states = q.C_b * (X[i_g] * ratio - X[i_v]) + q.K_b * (X[i_nut] - X[i_toe])
    assert dy[0, 0, 0] == pytest.approx(direct + through_states, rel=1e-9)
    assert y[0, 0] == pytest.approx(q.C_b * (x[i_g] * ratio - x[i_v]) + q.K_b * (x[i_nut] - x[i_toe]), rel=1e-12)
    assert dy[0, 1, 0] == X[i_toe]
    rates = out.rates(0.3, x, u, p)
    assert rates[1] == pytest.approx(x[i_v], rel=1e-12)                # d toe / dt is the toe velocity


def test_balanced_seeds_and_sizes(small):
    S = np.eye(len(small.parameters))[:, :3]
    scaled, factors = balanced_seeds(S, np.array([50.0, 0.0, 1e-12]))
    assert list(factors) == [50.0, 1.0, 1e-8]                           # no effect: unchanged; clipped at 1e8
    assert np.allclose(scaled * factors, S)
    XS = np.zeros((2, len(small.states), 2))
    XS[1, small.output_states["toe_a"], 0] = 0.05                        # half the toe's nominal 0.1 m
    assert list(sensitivity_size(small, XS)) == [0.5, 0.0]


def test_bad_input(small, integ):
    with pytest.raises(ParameterError, match="directions"):
        SensitivityIntegrator(small, -1)
    with pytest.raises(ParameterError, match="rtol"):
        SensitivityIntegrator(small, 1, rtol=2.0)
    x0, p = small.rest_state(), small.parameter_vector()
    with pytest.raises(ParameterError, match="increasing"):
        integ.run(x0, np.zeros((len(x0), 1)), p, seeds(small, "mu"), 0.0, [0.2, 0.1], small.input_vector(120.0))
    with pytest.raises(ParameterError, match="increasing"):
        integ.run(x0, np.zeros((len(x0), 1)), p, seeds(small, "mu"), 0.5, [0.5], small.input_vector(120.0))
