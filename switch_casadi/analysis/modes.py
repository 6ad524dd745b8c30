"""Natural frequencies of the blade and the physical meaning of the switch's poles.

Blade modes: the undamped generalised eigenproblem K phi = w^2 M phi of one FE blade
(eqs 18-23), against the Euler-Bernoulli cantilever w_i = (beta_i L)^2 sqrt(EI/(rhoA L^4)),
rhoA = m/L (docs/model.md#reference-figures: 1.27, 7.98, 22.4 Hz).

Pole meaning: each eigenvalue of A is labelled by where its eigenvector keeps its energy
(independent of the states' units): the armature inductance (electrical L/R), the rotor and
gearbox inertia, the shaft spring K_s, the screw-toe linkage K_b, the stretcher bars, or the
blades (strain and kinetic). A blade pole is further named by the undamped bending mode of the
blade pair (with its bars) that its eigenvector projects onto most.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import scipy.linalg as sla

from ..blade import BladeMesh
from ..parameters import SwitchParameters
from ..static import numeric_matrices

BETA_L = (1.8751, 4.6941, 7.8548, 10.9955)   # roots of cos(bL) cosh(bL) = -1
STORES = {"electrical": "electrical (L/R)", "rotor": "rotor inertia (J_m, back-emf damping)",
          "shaft": "shaft torsion (K_s)", "linkage": "screw-toe linkage (K_b)",
          "bars": "stretcher bars (k_bar, b_bar)", "contact": "stock-rail contact (K_r)"}


def blade_modes(params: SwitchParameters | None = None, n_elements: int = 20, tapered: bool = True,
                n_modes: int = 4) -> np.ndarray:
    """The first natural frequencies (Hz) of one clamped blade, FE, undamped."""
    params = SwitchParameters() if params is None else params
    M, K, _ = numeric_matrices(BladeMesh(n_elements, ("A",), (), tapered), params)
    return np.sqrt(sla.eigh(K, M, eigvals_only=True)[:n_modes]) / (2 * np.pi)


def analytic_blade_modes(params: SwitchParameters | None = None, n_modes: int = 3) -> np.ndarray:
    """Euler-Bernoulli cantilever frequencies (Hz) of the uniform blade, rhoA = m/L."""
    params = SwitchParameters() if params is None else params
    rho_a = params.mass / params.length
    scale = np.sqrt(params.E * params.I / (rho_a * params.length**4))
    return np.array(BETA_L[:n_modes]) ** 2 * scale / (2 * np.pi)


def pole_meanings(model, sys, params: SwitchParameters | None = None, op=None) -> list[dict]:
    """One dict per pole of ``sys`` (a linearise() result of a one-drive model), slowest first.

    Keys: re, im, hz (|s|/2pi), meaning, shares (the mode's energy by store, summing to 1).
    op: the operating point; if toe A presses on its stock rail there, the contact spring K_r
    is one more store.
    """
    params = model.params if params is None else params
    lam, V = np.linalg.eig(sys.A)
    stores = _energy_stores(model, params)
    if op is not None and op.outputs(model)["contact_force_a"] > 0:
        toe_a = model.dof_index("A", model.n_elements)
        stores["contact"] = lambda x: 0.5 * params.K_r * abs(x[toe_a]) ** 2
    shapes, freqs = _pair_modes(model, params)
    rows = []
    for i in np.argsort(np.abs(lam)):
        energy = {name: float(store(V[:, i])) for name, store in stores.items()}
        total = sum(energy.values()) or 1.0
        share = {name: e / total for name, e in energy.items()}
        rows.append({"re": float(lam[i].real), "im": float(lam[i].imag), "hz": float(abs(lam[i]) / (2 * np.pi)),
                     "meaning": _meaning(share, shapes, freqs, V[:model.mesh.n_dofs, i]), "shares": share})
    return rows


def _meaning(share, shapes, freqs, q):
    """The store holding most of the mode's energy, and a second one holding over 20 %."""
    def label(store):
        if store != "blades":
            return STORES[store]
        k = int(np.argmax(np.abs(shapes.T @ q)))
        return f"blade bending, pair mode {k + 1} ({freqs[k]:.3g} Hz undamped)"
    first, second = sorted(share, key=share.get, reverse=True)[:2]
    return label(first) + (f" with {label(second)}" if share[second] > 0.2 else "")


def _energy_stores(model, params):
    """Functions of a mode shape x -> energy in each store (|.|^2 of complex amplitudes).

    Electrical L i^2/2 (eq 1), rotor and gearbox kinetic J w^2/2 (eqs 2-6), shaft K_s tw^2/2
    (eq 4), linkage K_b (x_nut - toe)^2/2 (eq 8), blades q^H K q/2 + v^H M v/2 (eq 25) and
    stretcher-bar springs (eq 27).
    """
    M, K_blades, K_bars, _ = (np.array(ca.evalf(m)) for m in model.mesh.matrices(params))
    n = model.mesh.n_dofs
    idx = {name.split(".", 1)[1]: model.states.index(name) for name in model.states if name.startswith("act0.")}
    toe = model.dof_index(model.actuators[0].blade, model.actuators[0].node)
    inertia = params.J_g + params.J_b / params.n_gear**2

    def quad(x, A, lo):
        y = x[lo:lo + n]
        return 0.5 * abs(np.real(np.conj(y) @ A @ y))

    return {
        "electrical": lambda x: 0.5 * params.L_m * abs(x[idx["current"]]) ** 2,
        "rotor": lambda x: 0.5 * (params.J_m * abs(x[idx["omega_m"]]) ** 2 + inertia * abs(x[idx["omega_g"]]) ** 2),
        "shaft": lambda x: 0.5 * params.K_s * abs(x[idx["shaft_twist"]]) ** 2,
        "linkage": lambda x: 0.5 * params.K_b * abs(x[idx["x_nut"]] - x[toe]) ** 2,
        "bars": lambda x: quad(x, K_bars, 0),
        "blades": lambda x: quad(x, K_blades, 0) + quad(x, M, n),
    }


def _pair_modes(model, params):
    """Undamped modes of the blade pair with its bars: (M-weighted shapes for projection, Hz)."""
    M, K, _ = numeric_matrices(model.mesh, params)
    w2, phi = sla.eigh(K, M)
    return M @ phi, np.sqrt(np.abs(w2)) / (2 * np.pi)
