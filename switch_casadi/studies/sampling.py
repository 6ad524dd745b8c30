"""Sample points of a sweep: a full grid, uniform random draws, or a Latin hypercube.

Each point is a dict {name: value}. Random and Latin-hypercube draws are uniform in [low, high]
(uniform in log if ``log``) and reproducible from the spec's seed, so a rerun of the same spec
produces the same cases: that is what makes a sweep resumable.
"""

from __future__ import annotations

import itertools

import numpy as np

from .spec import ParameterRange, SweepSpec


def grid_values(r: ParameterRange) -> np.ndarray:
    """The grid points of one range: its explicit values, or num points from low to high."""
    if r.values is not None:
        return np.asarray(r.values, dtype=float)
    if r.log:
        return np.geomspace(r.low, r.high, r.num)
    return np.linspace(r.low, r.high, r.num)


def scale(r: ParameterRange, unit: np.ndarray) -> np.ndarray:
    """Map points of [0, 1) to [low, high] (log-uniformly if r.log)."""
    if r.log:
        return np.exp(np.log(r.low) + unit * (np.log(r.high) - np.log(r.low)))
    return r.low + unit * (r.high - r.low)


def unit_points(method: str, n: int, d: int, seed: int) -> np.ndarray:
    """n points in [0, 1)^d: independent uniform draws, or a Latin hypercube (one point per stratum)."""
    if method == "random":
        return np.random.default_rng(seed).random((n, d))
    if method == "lhs":
        from scipy.stats import qmc
        return qmc.LatinHypercube(d=d, seed=seed).random(n)
    raise ValueError(f"unit_points: unknown method {method!r}")


def sample(spec: SweepSpec) -> list[dict[str, float]]:
    """The sweep's sample points (without scenarios); a grid with no ranges is the single point {}."""
    names = [r.name for r in spec.ranges]
    if spec.method == "grid":
        axes = [grid_values(r) for r in spec.ranges]
        return [dict(zip(names, map(float, point), strict=True)) for point in itertools.product(*axes)]
    unit = unit_points(spec.method, spec.samples, len(spec.ranges), spec.seed)
    columns = [scale(r, unit[:, k]) for k, r in enumerate(spec.ranges)]
    return [dict(zip(names, map(float, row), strict=True)) for row in zip(*columns, strict=True)]
