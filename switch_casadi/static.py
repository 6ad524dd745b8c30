"""Static bending of the blades: Macaulay's analytic cantilever and static FE solves.

The analytic deflection is eqs 10-17 with the clamped-end moment term restored (docs/model.md, static bending):

    EI x(z) = M_a z^2/2 + R_a z^3/6 + sum_i P_i <z - a_i>^3 / 6,
    R_a = -sum P_i (eq 10),  M_a = sum P_i a_i (eq 11),

a_i the load positions from the heel. It is the reference for the FE blade: Hermite elements
are exact at the nodes for point loads on a uniform beam. The dynamic steady state integrates
the FE blade's equations of motion (eq 25, no friction) until they settle, an independent
check of the dynamic code path.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .blade import BladeMesh, StretcherBar
from .errors import ParameterError
from .parameters import SwitchParameters


def macaulay_deflection(z, loads, EI: float) -> np.ndarray:
    """Analytic deflection (m) at positions z (m from the heel) of a uniform cantilever.

    loads: [(a_i, P_i), ...] point forces P_i (N) at a_i (m from the heel).
    """
    z = np.asarray(z, dtype=float)
    R_a = -sum(P for _, P in loads)
    M_a = sum(P * a for a, P in loads)
    x = M_a * z**2 / 2 + R_a * z**3 / 6
    for a, P in loads:
        x = x + P * np.maximum(z - a, 0.0) ** 3 / 6
    return x / EI


def numeric_matrices(mesh: BladeMesh, params: SwitchParameters):
    """(M, K, C) of a mesh as dense numpy arrays (C: Rayleigh on the blades plus bar dampers)."""
    M, K_blades, K_bars, C_bars = (np.array(ca.evalf(m)) for m in mesh.matrices(params))
    return M, K_blades + K_bars, params.a0 * M + params.a1 * K_blades + C_bars


def _load_vector(mesh: BladeMesh, blade: str, loads, length: float) -> np.ndarray:
    f = np.zeros(mesh.n_dofs)
    for z, P in loads:
        if not 0 <= z <= length:
            raise ParameterError(f"load position z = {z!r} m is off the blade; allowed 0..{length} m from the heel")
        for i, value in mesh.point_load(blade, z, P, length).items():
            f[i] += value
    return f


def node_positions(params: SwitchParameters, n_elements: int) -> np.ndarray:
    """Node positions from the heel, heel (node 0) first."""
    return np.linspace(0.0, params.length, n_elements + 1)


def blade_static(params: SwitchParameters, loads, n_elements: int = 20, tapered: bool = True) -> np.ndarray:
    """Static FE deflection of one blade at its nodes (heel first), loads [(z_from_heel, P), ...]."""
    mesh = BladeMesh(n_elements, ("A",), (), tapered)
    _, K, _ = numeric_matrices(mesh, params)
    q = np.linalg.solve(K, _load_vector(mesh, "A", loads, params.length))
    return np.r_[0.0, [q[mesh.dof("A", k)] for k in range(1, n_elements + 1)]]


def blade_dynamic_steady_state(params: SwitchParameters, loads, n_elements: int = 20, tapered: bool = True,
                               t_end: float = 40.0) -> np.ndarray:
    """Deflection at the nodes after integrating eq 25 (M a + C v + K q = F, from rest) to t_end.

    The loads come on smoothly (time constant 0.1 s) and Rayleigh damping relaxes the blade
    with time constant a1 (0.6 s), so 40 s settles it far below the FE's own error; no
    friction (the static references have none).
    """
    mesh = BladeMesh(n_elements, ("A",), (), tapered)
    M, K, C = numeric_matrices(mesh, params)
    f = _load_vector(mesh, "A", loads, params.length)
    n = mesh.n_dofs
    q, v, a, t = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n), ca.SX.sym("t")
    applied = ca.DM(f) * (1 - ca.exp(-t / 0.1))   # a smooth onset: a step would excite 1e9 1/s modes
    dae = {"t": t, "x": ca.vertcat(q, v), "z": a, "ode": ca.vertcat(v, a),
           "alg": ca.mtimes(ca.DM(M), a) + ca.mtimes(ca.DM(C), v) + ca.mtimes(ca.DM(K), q) - applied}
    F = ca.integrator("blade_steady", "idas", dae, 0.0, t_end,
                      {"abstol": 1e-10, "reltol": 1e-8, "calc_ic": True, "suppress_algebraic": True,
                       "max_num_steps": 100000})
    out = F(x0=np.zeros(2 * n), z0=np.zeros(n))
    qf = np.asarray(out["xf"]).ravel()[:n]
    return np.r_[0.0, [qf[mesh.dof("A", k)] for k in range(1, n_elements + 1)]]


def pair_toe_force(params: SwitchParameters, displacement: float, n_elements: int = 20,
                   bars: tuple[StretcherBar, ...] | None = None, tapered: bool = True) -> float:
    """Total force (N) that holds both toes of the pair at ``displacement`` (m): Table 2's test."""
    from .model import default_bars
    mesh = BladeMesh(n_elements, ("A", "B"), default_bars(n_elements) if bars is None else bars, tapered)
    _, K, _ = numeric_matrices(mesh, params)
    fixed = sorted({mesh.dof("A", n_elements), mesh.dof("B", n_elements)})
    free = [i for i in range(mesh.n_dofs) if i not in fixed]
    q = np.zeros(mesh.n_dofs)
    q[fixed] = displacement
    q[free] = np.linalg.solve(K[np.ix_(free, free)], -K[np.ix_(free, fixed)] @ q[fixed])
    return float(np.sum((K @ q)[fixed]))


def toe_stiffness(params: SwitchParameters, n_elements: int = 20, tapered: bool = True) -> float:
    """Pair stiffness at the toes, N/m (the slope of Table 2)."""
    return pair_toe_force(params, 1e-3, n_elements, tapered=tapered) / 1e-3
