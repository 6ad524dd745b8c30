import numpy as np
import pytest

from switch_casadi.studies.sampling import sample
from switch_casadi.studies.spec import parse_spec


def _spec(method, extra="", ranges="[parameters.mu]\nlow = 0.1\nhigh = 0.5\n[parameters.E]\nlow = 1e11\nhigh = 4e11\n"):
    head = f'[sweep]\nmethod = "{method}"\n{extra}\n'
    return parse_spec(head + ranges)


def test_grid_is_the_full_product_in_order():
    spec = parse_spec('[sweep]\nmethod = "grid"\n[parameters.mu]\nvalues = [0.1, 0.3]\n'
                      '[parameters.E]\nlow = 1e11\nhigh = 1e12\nnum = 3\nlog = true\n')
    points = sample(spec)
    assert len(points) == 6
    assert points[0] == {"mu": 0.1, "E": pytest.approx(1e11)}
    assert [p["E"] for p in points[:3]] == pytest.approx([1e11, 10 ** 11.5, 1e12])   # log spacing
    assert {p["mu"] for p in points} == {0.1, 0.3}


def test_a_grid_without_parameters_is_one_case():
    assert list(sample(parse_spec('[sweep]\nmethod = "grid"\n'))) == [{}]


def test_latin_hypercube_puts_one_point_in_every_stratum():
    n = 16
    points = sample(_spec("lhs", f"samples = {n}\nseed = 2"))
    mu = np.array([p["mu"] for p in points])
    E = np.array([p["E"] for p in points])
    for values, lo, hi in ((mu, 0.1, 0.5), (E, 1e11, 4e11)):
        strata = np.floor((values - lo) / (hi - lo) * n).astype(int)
        assert sorted(strata) == list(range(n))


def test_random_draws_are_reproducible_and_within_bounds():
    a = sample(_spec("random", "samples = 50\nseed = 7"))
    b = sample(_spec("random", "samples = 50\nseed = 7"))
    c = sample(_spec("random", "samples = 50\nseed = 8"))
    assert list(a) == list(b) and list(a) != list(c)
    mu = np.array([p["mu"] for p in a])
    assert mu.min() >= 0.1 and mu.max() <= 0.5 and mu.std() > 0.05


def test_log_uniform_draws_are_uniform_in_log():
    spec = _spec("lhs", "samples = 200\nseed = 1", "[parameters.c_lock]\nlow = 1.0\nhigh = 1e4\nlog = true\n")
    logs = np.log10([p["c_lock"] for p in sample(spec)])
    assert logs.min() >= 0 and logs.max() <= 4
    assert np.histogram(logs, bins=4, range=(0, 4))[0].tolist() == [50, 50, 50, 50]
