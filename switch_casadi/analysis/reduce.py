"""Reduced linear models for controller design, and their frequency-response error.

The full model spans poles from ~1e-6 to ~2e9 s^-1 (Rayleigh damping of the highest FE
modes, docs/model.md#rayleigh-damping-eqs-25-26), far beyond what balanced truncation's Gramians resolve. Both methods
therefore first split off the modes faster than ``fast`` rad/s (an ordered real Schur form
and a Sylvester equation block-diagonalise A) and residualise them: they act statically far
below their frequency, so their DC contribution -C_f A_f^-1 B_f moves into D.
- ``"balanced"``: balanced truncation (slycot through control.balred, DC matched) of the rest,
  with the outputs weighted by their typical gain so the toe (m/V) and current (A/V) count alike.
- ``"modal"``: keep the ``order`` modes that contribute most, relative to the full response,
  at some frequency of the band, and residualise all others (DC matched).
"""

from __future__ import annotations

import warnings

import control as ct
import numpy as np
import scipy.linalg as sla

from ..errors import ParameterError

METHODS = ("balanced", "modal")


def reduce_model(sys: ct.StateSpace, order: int = 12, method: str = "balanced", f_max: float = 50.0,
                 fast: float = 1e4) -> ct.StateSpace:
    """A model of at most ``order`` states matching ``sys`` in 0..f_max Hz (same names of inputs/outputs)."""
    if method not in METHODS:
        raise ParameterError(f"method = {method!r} is not allowed; use one of {', '.join(METHODS)}")
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or not 1 <= order < sys.nstates:
        raise ParameterError(f"order = {order!r} must be a whole number from 1 to {sys.nstates - 1}")
    if np.max(np.linalg.eigvals(sys.A).real) >= 0:
        raise ParameterError("reduce_model needs a stable model (every pole in the open left half-plane)")
    red = _balanced(sys, order, f_max, fast) if method == "balanced" else _modal(sys, order, f_max)
    return ct.ss(red.A, red.B, red.C, red.D, inputs=sys.input_labels, outputs=sys.output_labels,
                 name=f"{sys.name}_{method}{red.nstates}")


def _balanced(sys, order, f_max, fast):
    """Residualise the modes faster than ``fast``, then balanced truncation (DC matched) of the rest."""
    slow, fast_part = _split(sys, lambda z: abs(z) < fast)
    slow = ct.ss(slow.A, slow.B, slow.C, slow.D + ct.dcgain(fast_part))
    if slow.nstates <= order:
        return slow
    weight = _output_weights(slow, f_max)[:, None]
    with warnings.catch_warnings():   # slycot warns when the minimal order is below ``order``
        warnings.simplefilter("ignore")
        red = ct.balred(ct.ss(slow.A, slow.B, weight * slow.C, weight * slow.D), order, method="matchdc")
    return ct.ss(red.A, red.B, red.C / weight, red.D / weight)


def _modal(sys, order, f_max):
    """Keep the pole groups that matter most in the band; residualise the others (DC matched).

    Poles closer than 1e-6 (relative) form one group: the ~80 slow poles near -1/a1 of the
    stiff FE modes are one such cluster; a cluster is kept as R/(s - c) of rank(R) states.
    """
    blocks = _scored_blocks(sys, f_max)
    kept, used = [], 0
    for _score, block in sorted(blocks, key=lambda b: -b[0]):
        if used + block.nstates <= order:
            kept.append(block)
            used += block.nstates
    dc = sys.D + sum(np.atleast_2d(ct.dcgain(block)) for _, block in blocks)
    red = kept[0]
    for block in kept[1:]:
        red = _parallel(red, block)
    return ct.ss(red.A, red.B, red.C, red.D + dc - np.atleast_2d(ct.dcgain(red)))


def _scored_blocks(sys, f_max):
    """[(score, block)]: each modal block's largest share of |G| over 0.01..f_max Hz, any I/O pair."""
    f = np.logspace(-2, np.log10(f_max), 100)
    G = np.abs(frequency_response(sys, f))
    return [(float(np.max(np.abs(frequency_response(block, f)) / G)), block) for block in _modal_blocks(sys)]


def _modal_blocks(sys, tol: float = 1e-6):
    """The modal decomposition of sys as real blocks summing to it (D excluded).

    An isolated real pole is one state, an isolated complex pair two (real form
    [[sigma, omega], [-omega, sigma]]), both from its right and left eigenvectors; a cluster of
    nearly equal poles (ill-conditioned eigenvectors) is split off by an ordered Schur form and
    compressed to R/(s - c).
    """
    lam, W, V = sla.eig(sys.A, left=True, right=True)
    W = W / np.conj(np.sum(np.conj(W) * V, axis=0))           # w_i^H v_i = 1
    blocks = []
    for centre in _pole_groups(lam, tol):
        near = np.flatnonzero(np.abs(lam - centre) <= tol * abs(centre))
        if len(near) > 1:
            part, _ = _split(sys, lambda z, c=centre: min(abs(z - c), abs(z - np.conj(c))) <= tol * abs(c))
            blocks.append(_compress(part, centre))
            continue
        i = near[0]
        b, c = np.conj(W[:, i]) @ sys.B, sys.C @ V[:, i]
        if abs(lam[i].imag) <= tol * abs(lam[i]):
            blocks.append(ct.ss([[lam[i].real]], b.real[None], c.real[:, None], np.zeros_like(sys.D)))
        else:
            sigma, omega = lam[i].real, lam[i].imag
            blocks.append(ct.ss([[sigma, omega], [-omega, sigma]], np.vstack([b.real, -b.imag]),
                                np.column_stack([2 * c.real, 2 * c.imag]), np.zeros_like(sys.D)))
    return blocks
def frequency_error(full: ct.StateSpace, reduced: ct.StateSpace, f_min: float = 0.01, f_max: float = 50.0,
                    n: int = 300) -> dict:
    """Largest magnitude (dB) and phase (deg) error of ``reduced`` against ``full`` on f_min..f_max Hz."""
    f = np.logspace(np.log10(f_min), np.log10(f_max), n)
    G, Gr = frequency_response(full, f), frequency_response(reduced, f)
    db = np.abs(20 * np.log10(np.abs(Gr) / np.abs(G)))
    deg = np.abs(np.degrees(np.angle(Gr / G)))
    pairs = {f"{o}/{i}": {"max_error_db": float(db[a, b].max()), "max_error_deg": float(deg[a, b].max())}
             for a, o in enumerate(full.output_labels) for b, i in enumerate(full.input_labels)}
    return {"max_error_db": float(db.max()), "max_error_deg": float(deg.max()), "f_min_hz": f_min,
            "f_max_hz": f_max, "pairs": pairs}


def frequency_response(sys, f):
    """G(j 2 pi f) as (outputs, inputs, frequencies), by one solve per frequency."""
    n = sys.nstates
    out = np.empty((sys.noutputs, sys.ninputs, len(f)), dtype=complex)
    for k, fk in enumerate(f):
        X = np.linalg.solve(2j * np.pi * fk * np.eye(n) - sys.A, sys.B) if n else np.zeros((0, sys.ninputs))
        out[:, :, k] = sys.C @ X + sys.D
    return out


def _pole_groups(lam, tol: float = 1e-6):
    """One representative (upper half-plane) pole per group of nearly equal poles."""
    centres: list[complex] = []
    for z in sorted(lam, key=lambda z: (abs(z), -z.imag)):
        z = complex(z.real, abs(z.imag))
        if not any(abs(z - c) <= tol * abs(c) for c in centres):
            centres.append(z)
    return centres


def _compress(part, centre):
    """A group's block as is (1 or 2 states), or a cluster as R/(s - c) with DC-matched residue R."""
    if part.nstates <= 2:
        return ct.ss(part.A, part.B, part.C, np.zeros_like(part.D))
    R = -centre.real * (np.atleast_2d(ct.dcgain(part)) - part.D)
    U, S, Vh = np.linalg.svd(R)
    r = max(1, int(np.sum(1e-12 * S[0] < S)))
    root = np.sqrt(S[:r])
    return ct.ss(centre.real * np.eye(r), root[:, None] * Vh[:r], U[:, :r] * root, np.zeros_like(part.D))


def _parallel(a, b):
    """The sum of two systems with the same inputs and outputs (block-diagonal states)."""
    return ct.ss(sla.block_diag(a.A, b.A), np.vstack([a.B, b.B]), np.hstack([a.C, b.C]), a.D + b.D)


def _split(sys, keep):
    """(kept, rest): A block-diagonalised into the poles with keep(z) true and the others.

    An ordered real Schur form puts the kept poles first; a Sylvester equation
    A11 X - X A22 = -A12 removes the coupling. ``rest`` carries sys.D, ``kept`` none.
    """
    T, Z, k = sla.schur(sys.A, output="real", sort=lambda re, im: keep(complex(re, im)))
    A11, A12, A22 = T[:k, :k], T[:k, k:], T[k:, k:]
    X = sla.solve_sylvester(A11, -A22, -A12)
    B, C = Z.T @ sys.B, sys.C @ Z
    kept = ct.ss(A11, B[:k] - X @ B[k:], C[:, :k], np.zeros_like(sys.D))
    rest = ct.ss(A22, B[k:], C[:, :k] @ X + C[:, k:], sys.D)
    return kept, rest


def _output_weights(sys, f_max):
    """1 / (geometric-mean gain over the band) per output, so each output counts alike."""
    G = np.abs(frequency_response(sys, np.logspace(-2, np.log10(f_max), 50)))
    return 1.0 / np.exp(np.mean(np.log(np.max(G, axis=1) + 1e-300), axis=1))


def visible_states(sys: ct.StateSpace, tol: float = 1e-6, f_max: float = 50.0) -> int:
    """States of the modes that are controllable from the inputs and observable at the outputs.

    A mode counts if its modal term C v_i w_i^H B / (s - lambda_i) reaches ``tol`` of |G| at
    some frequency of 0.01..f_max Hz for some input-output pair (a quantitative PBH test:
    its residue vanishes exactly when the mode is uncontrollable or unobservable). Adding a
    sensor never lowers the count.
    """
    return sum(block.nstates for score, block in _scored_blocks(sys, f_max) if score > tol)


def controllability_observability(sys: ct.StateSpace, tol: float = 1e-9) -> dict:
    """PBH eigenvector tests, one mode at a time: mode i is controllable when its left eigenvector
    w_i sees an input (|w_i^H b_j| > tol |w_i| |b_j|), observable when an output sees its right
    eigenvector (|c_k v_i| > tol |v_i| |c_k|), after balancing A so the states' units do not decide.
    Counts are of states (a complex pair counts twice).
    """
    A, T = sla.matrix_balance(sys.A, permute=False)    # a diagonal similarity: states of like size
    B, C = sys.B / np.diag(T)[:, None], sys.C * np.diag(T)[None, :]
    _, W, V = sla.eig(A, left=True, right=True)
    # per input column and per output row, so that a sensor added never hides another
    ctrb = np.max(np.abs(W.conj().T @ B) / np.linalg.norm(B, axis=0), axis=1) / np.linalg.norm(W, axis=0)
    obsv = np.max(np.abs(C @ V) / np.linalg.norm(C, axis=1)[:, None], axis=0) / np.linalg.norm(V, axis=0)
    controllable, observable = ctrb > tol, obsv > tol
    return {"n_states": int(sys.nstates), "controllable": int(controllable.sum()),
            "observable": int(observable.sum()), "controllable_and_observable": int((controllable & observable).sum()),
            "weakest_controllable": float(ctrb.min()), "weakest_observable": float(obsv.min())}
