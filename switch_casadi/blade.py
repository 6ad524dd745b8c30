"""Tapered Euler-Bernoulli switch blades of 2-node Hermite elements (eqs 18-23) and their pair.

One blade is a cantilever clamped at the heel (node 0) with nodes 1..N towards the toe, each
node carrying a lateral deflection ``w`` and a rotation ``phi``. Element sections follow the
taper of eqs 20-21, evaluated at the element midpoint. The pair (blade A closing on its stock
rail, blade B opening from its own) is joined by stretcher bars (eqs 27-28): a spring-damper
bar couples the two lateral DOFs, a rigid bar merges them into one DOF. DOFs are numbered node
by node across both blades, so every coupling stays within a narrow band of the matrices.

All functions take parameters as CasADi symbols (or numbers) so one assembly serves the
symbolic model, its Jacobians and the numeric static solves.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .errors import ParameterError

BLADES = ("A", "B")


def taper_ratios(p, z):
    """Section ratios (I/I_full, A/A_full) at distance z from the heel, eqs 20-21.

    The planed (tapered) part is the ``planed_length`` nearest the toe: full section for
    z <= Z = length - planed_length, then I falls linearly to 15/16 and A to 3/4 at the toe.
    """
    s = ca.fmax(z - (p.length - p.planed_length), 0) / ca.fmax(p.planed_length, 1e-12)
    return 1 - s / 16, 1 - s / 4


def element_sections(p, n_elements: int, tapered: bool = True):
    """Per element (EI, rhoA, mass); the effective density makes the masses sum to ``p.mass``.

    Table 1's blade mass (276.58 kg) is far below rho_steel*A*L (675 kg); eq 24 writes the
    friction with that mass, so the mass matrix is made to carry it too (docs/model.md#mass-and-density).
    """
    le = p.length / n_elements
    ratios = [taper_ratios(p, (e + 0.5) * le) if tapered else (1, 1) for e in range(n_elements)]
    area_sum = sum(r_a for _, r_a in ratios)
    rho_a_full = p.mass / (le * area_sum)  # rho_eff * A_full, kg/m
    return [(p.E * p.I * r_i, rho_a_full * r_a, p.mass * r_a / area_sum) for r_i, r_a in ratios]


def hermite_stiffness(EI, le):
    """Element stiffness matrix, eq 18."""
    c = EI / le**3
    return [[12 * c, 6 * le * c, -12 * c, 6 * le * c],
            [6 * le * c, 4 * le**2 * c, -6 * le * c, 2 * le**2 * c],
            [-12 * c, -6 * le * c, 12 * c, -6 * le * c],
            [6 * le * c, 2 * le**2 * c, -6 * le * c, 4 * le**2 * c]]


def hermite_mass(rhoA, le):
    """Consistent element mass matrix, eq 19."""
    c = rhoA * le / 420
    return [[156 * c, 22 * le * c, 54 * c, -13 * le * c],
            [22 * le * c, 4 * le**2 * c, 13 * le * c, -3 * le**2 * c],
            [54 * c, 13 * le * c, 156 * c, -22 * le * c],
            [-13 * le * c, -3 * le**2 * c, -22 * le * c, 4 * le**2 * c]]


def hermite_shape(xi: float, le: float) -> np.ndarray:
    """Hermite shape functions at xi in [0, 1]: weights of (w1, phi1, w2, phi2)."""
    return np.array([1 - 3 * xi**2 + 2 * xi**3, le * (xi - 2 * xi**2 + xi**3),
                     3 * xi**2 - 2 * xi**3, le * (-xi**2 + xi**3)])


@dataclass(frozen=True)
class StretcherBar:
    """A bar joining blade A's and blade B's lateral DOF at one node (eqs 27-28)."""

    node: int
    rigid: bool = False


MAX_ELEMENTS = 2000   # per blade, for the static and linear analyses (the dynamic range: model.py)


def check_elements(n_elements) -> int:
    """Elements per blade as an int (numpy integers too), refused outside 2..MAX_ELEMENTS."""
    if isinstance(n_elements, bool) or not isinstance(n_elements, numbers.Integral) \
            or not 2 <= n_elements <= MAX_ELEMENTS:
        raise ParameterError(f"n_elements = {n_elements!r} is not allowed; use a whole number from 2 to "
                             f"{MAX_ELEMENTS}")
    return int(n_elements)


class BladeMesh:
    """DOF numbering and assembly for one blade ("A") or the pair ("A", "B")."""

    def __init__(self, n_elements: int = 20, blades: tuple[str, ...] = BLADES,
                 bars: tuple[StretcherBar, ...] = (), tapered: bool = True):
        n_elements = check_elements(n_elements)
        if len(blades) == 1 and bars:
            raise ParameterError("stretcher bars need both blades (A and B)")
        for bar in bars:
            self._check_node("stretcher-bar node", bar.node, n_elements)
        if len({bar.node for bar in bars}) != len(bars):
            raise ParameterError(f"two stretcher bars at the same node: {[b.node for b in bars]}")
        self.n_elements = n_elements
        self.blades = tuple(blades)
        self.bars = tuple(bars)
        self.tapered = tapered
        self._index, self.dof_names = self._number_dofs()

    @staticmethod
    def _check_node(what: str, node, n_elements: int) -> None:
        if not isinstance(node, int | np.integer) or not 1 <= node <= n_elements:
            raise ParameterError(f"{what} = {node!r} is outside the mesh; allowed nodes: 1..{n_elements} "
                                 f"(0 is the clamped heel, {n_elements} the toe)")

    def _number_dofs(self):
        rigid = {bar.node for bar in self.bars if bar.rigid}
        index, names = {}, []
        for node in range(1, self.n_elements + 1):
            for blade in self.blades:
                for kind in ("w", "phi"):
                    if blade == "B" and kind == "w" and node in rigid:
                        index[(blade, node, kind)] = index[("A", node, kind)]
                        names[-2] = f"AB.w{node}"
                        continue
                    index[(blade, node, kind)] = len(names)
                    names.append(f"{blade}.{kind}{node}")
        return index, names

    @property
    def n_dofs(self) -> int:
        return len(self.dof_names)

    def dof(self, blade: str, node: int, kind: str = "w") -> int:
        """Global index of a DOF; the clamped heel (node 0) has none."""
        if blade not in self.blades:
            raise ParameterError(f"blade = {blade!r} is not in this mesh; allowed: {', '.join(self.blades)}")
        self._check_node("node", node, self.n_elements)
        return self._index[(blade, node, kind)]

    def element_dofs(self, blade: str, e: int) -> list[int | None]:
        """Global indices of element e's (w1, phi1, w2, phi2); None for the clamped heel."""
        return [None if node == 0 else self._index[(blade, node, kind)]
                for node in (e, e + 1) for kind in ("w", "phi")]

    def matrices(self, p):
        """Sparse symbolic (M, K_blades, K_bars, C_bars) of the mesh, as CasADi SX."""
        sections = element_sections(p, self.n_elements, self.tapered)
        le = p.length / self.n_elements
        m_entries, k_entries = {}, {}
        for blade in self.blades:
            for e, (EI, rhoA, _) in enumerate(sections):
                dofs = self.element_dofs(blade, e)
                _scatter(m_entries, dofs, hermite_mass(rhoA, le))
                _scatter(k_entries, dofs, hermite_stiffness(EI, le))
        kbar_entries, cbar_entries = {}, {}
        for bar in self.bars:
            if bar.rigid:
                continue
            dofs = [self.dof("A", bar.node), self.dof("B", bar.node)]
            _scatter(kbar_entries, dofs, [[p.k_bar, -p.k_bar], [-p.k_bar, p.k_bar]])
            _scatter(cbar_entries, dofs, [[p.b_bar, -p.b_bar], [-p.b_bar, p.b_bar]])
        n = self.n_dofs
        return tuple(_sparse(entries, n) for entries in (m_entries, k_entries, kbar_entries, cbar_entries))

    def point_load(self, blade: str, z_from_heel: float, force=1.0, length: float = 1.0) -> dict[int, object]:
        """Consistent nodal loads of a lateral point force at z (m from the heel): {dof: load}."""
        le = length / self.n_elements
        e = min(int(z_from_heel / le), self.n_elements - 1)
        weights = hermite_shape(z_from_heel / le - e, le)
        loads = {}
        for dof, weight in zip(self.element_dofs(blade, e), weights, strict=True):
            if dof is not None and abs(weight) > 1e-15:
                loads[dof] = loads.get(dof, 0) + force * weight
        return loads


def _scatter(entries: dict, dofs, block) -> None:
    for a, i in enumerate(dofs):
        if i is None:
            continue
        for b, j in enumerate(dofs):
            if j is not None:
                entries[(i, j)] = entries.get((i, j), 0) + block[a][b]


def _sparse(entries: dict, n: int) -> ca.SX:
    if not entries:
        return ca.SX(n, n)
    keys = sorted(entries, key=lambda ij: (ij[1], ij[0]))
    rows, cols = [k[0] for k in keys], [k[1] for k in keys]
    return ca.SX.triplet(rows, cols, ca.vertcat(*[ca.SX(entries[k]) for k in keys]), n, n)
