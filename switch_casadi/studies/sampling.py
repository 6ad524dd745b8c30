"""Sample points of a sweep: a full grid, uniform random draws, or a Latin hypercube.

Each point is a dict {name: value}. Random and Latin-hypercube draws are uniform in [low, high]
(uniform in log if ``log``) and reproducible from the spec's seed, so a rerun of the same spec
produces the same cases: that is what makes a sweep resumable.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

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


class Points(Sequence):
    """The sweep's sample points (without scenarios), each made when asked for: a grid point from
    its index (the product's order, last parameter fastest), so a grid of a million points costs
    nothing until its points are used; random and Latin-hypercube draws are made together (an
    LHS places its points jointly), n x d numbers. A grid with no ranges is the single point {}."""

    def __init__(self, spec: SweepSpec):
        self.names = [r.name for r in spec.ranges]
        if spec.method == "grid":
            self.axes, self.columns = [grid_values(r) for r in spec.ranges], None
            self.shape = tuple(len(axis) for axis in self.axes)
            self.size = math.prod(self.shape)
        else:
            unit = unit_points(spec.method, spec.samples, len(spec.ranges), spec.seed)
            self.columns = [scale(r, unit[:, k]) for k, r in enumerate(spec.ranges)]
            self.size = spec.samples

    def __len__(self) -> int:
        return self.size

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[j] for j in range(*k.indices(self.size))]
        if not -self.size <= k < self.size:
            raise IndexError(f"point {k} of {self.size}")
        k %= self.size
        if self.columns is not None:
            return {name: float(column[k]) for name, column in zip(self.names, self.columns, strict=True)}
        index = np.unravel_index(k, self.shape) if self.shape else ()
        return {name: float(axis[i]) for name, axis, i in zip(self.names, self.axes, index, strict=True)}


def count_points(spec: SweepSpec) -> int:
    """Points of the spec's sampling (before scenarios), counted without making them."""
    if spec.method != "grid":
        return spec.samples
    return math.prod(len(r.values) if r.values is not None else r.num for r in spec.ranges)


def sample(spec: SweepSpec) -> Points:
    """The sweep's sample points, made on demand (see Points)."""
    return Points(spec)
