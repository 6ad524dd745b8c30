"""Static force-displacement measurements (the form of the paper's Table 2) and the model of them.

The test holds both toes of the blade pair at a displacement d and measures the force: in the
FE model F = k(p) d, k the pair's stiffness at the toes (K condensed onto the two toe DOFs,
``static.pair_toe_force``). k is built here from the same symbolic stiffness matrices as the
dynamic model, so its derivatives by every parameter (E, I, length, the taper, the bars) are
exact (CasADi through the linear solve), as the fit needs.
"""

from __future__ import annotations

import csv
import re
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import casadi as ca
import numpy as np

from ..blade import BladeMesh
from ..errors import ParameterError
from ..model import default_bars
from ..parameters import names as parameter_names
from ..recording import convert_unit

_HEADER = re.compile(r"^\s*(?P<name>[^\[\]]+?)\s*\[(?P<unit>[^\[\]]*)\]\s*$")


@dataclass(frozen=True)
class StaticData:
    """Toe displacements [m] and the forces holding both toes there [N]."""

    toe: np.ndarray
    force: np.ndarray
    source: str

    def __post_init__(self):
        if self.toe.shape != self.force.shape or self.toe.ndim != 1 or len(self.toe) < 2:
            raise ParameterError(f"{self.source}: static data needs at least two (toe, force) rows of equal length")
        if not (np.all(np.isfinite(self.toe)) and np.all(np.isfinite(self.force))):
            raise ParameterError(f"{self.source}: static data must be finite numbers")
        if not np.any(self.toe != 0):
            raise ParameterError(f"{self.source}: every toe displacement is zero; nothing to fit")


def table2_experiment() -> StaticData:
    """The experimental column of the paper's Table 2 (toe in mm, force in N), in SI units."""
    from ..validation import TABLE2
    rows = np.array([(d, f) for d, f, *_ in TABLE2], dtype=float)
    return StaticData(rows[:, 0] * 1e-3, rows[:, 1], "Li et al. 2023, Table 2, experimental")


def read_static(path) -> StaticData:
    """Read a CSV with the columns ``toe [unit]`` and ``force [unit]`` (e.g. ``toe [mm]``, ``force [N]``)."""
    path = Path(path)
    source = str(path)
    if not path.is_file():
        raise ParameterError(f"static data {source!r} does not exist")
    lines = [ln for ln in path.read_text(encoding="utf-8-sig").splitlines() if ln.strip() and not ln.startswith("#")]
    if not lines:
        raise ParameterError(f"{source} is empty")
    header = next(csv.reader([lines[0]]))
    columns = {}
    for k, cell in enumerate(header):
        match = _HEADER.match(cell)
        if match is None:
            raise ParameterError(f"{source}: column header {cell!r} is not of the form 'name [unit]'")
        columns[match["name"]] = (k, match["unit"])
    for need in ("toe", "force"):
        if need not in columns:
            raise ParameterError(f"{source}: no {need!r} column; columns: {', '.join(header)}")
    values = {name: [] for name in ("toe", "force")}
    for row_number, row in enumerate(csv.reader(lines[1:]), start=1):
        for name in values:
            k = columns[name][0]
            try:
                values[name].append(float(row[k]))
            except (ValueError, IndexError):
                raise ParameterError(f"{source}: row {row_number}, column {header[k]!r}: "
                                     f"{row[k] if k < len(row) else ''!r} is not a number") from None
    toe, toe_unit = convert_unit(np.array(values["toe"]), columns["toe"][1], f"{source}: column toe")
    force, force_unit = convert_unit(np.array(values["force"]), columns["force"][1], f"{source}: column force")
    if toe_unit != "m" or force_unit != "N":
        raise ParameterError(f"{source}: toe must be a length and force a force (got [{toe_unit}], [{force_unit}])")
    return StaticData(toe, force, source)


class PairStiffness:
    """The pair's toe stiffness k(p) [N/m] and its gradient by the parameter vector, exactly."""

    def __init__(self, n_elements: int = 20, bars=None, tapered: bool = True):
        mesh = BladeMesh(n_elements, ("A", "B"), default_bars(n_elements) if bars is None else tuple(bars), tapered)
        pnames = parameter_names()
        p = ca.SX.sym("p", len(pnames))
        _, K_blades, K_bars, _ = mesh.matrices(SimpleNamespace(**{n: p[i] for i, n in enumerate(pnames)}))
        stiffness = ca.Function("stiffness", [p], [K_blades + K_bars])
        fixed = sorted({mesh.dof("A", n_elements), mesh.dof("B", n_elements)})
        free = [i for i in range(mesh.n_dofs) if i not in fixed]
        pm = ca.MX.sym("p", len(pnames))
        K = stiffness(pm)
        ones = ca.DM.ones(len(fixed))                          # both toes held at a unit displacement
        q_free = -ca.solve(K[free, free], ca.mtimes(K[free, fixed], ones), "ldl")
        k = ca.sum1(ca.mtimes(K[fixed, free], q_free) + ca.mtimes(K[fixed, fixed], ones))
        self._f = ca.Function("pair_stiffness", [pm], [k, ca.jacobian(k, pm)])

    def __call__(self, p: np.ndarray) -> tuple[float, np.ndarray]:
        """(k, dk/dp) at parameter vector p."""
        k, dk = self._f(p)
        return float(k), np.asarray(dk).ravel()
