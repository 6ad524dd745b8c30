"""Smoothed stock-rail contact (eq 9, corrected) and slide-chair friction (eq 24).

Both are C1 so that BDF integrators and Newton iterations see continuous Jacobians; their
smoothing widths are parameters. The contact force is exactly zero out of contact, so a blade
resting against its stock rail with zero penetration is at rest (a softplus would push it off
with K_r*w*ln 2).
"""

from __future__ import annotations

import casadi as ca

from .blade import element_sections


def contact_force(penetration, penetration_rate, stiffness, damping, width):
    """Compressive contact force (>= 0 at rest) for a penetration in m.

    Spring: 0 out of contact, K*d^2/(2w) for 0 < d < w, K*(d - w/2) beyond: C1, and the
    same as eq 9's K_r*(d) shifted by w/2 once in full contact. Damper (eq 9 corrected to act
    on the velocity): C_r*d_dot, faded in with a C1 smoothstep over the same width.
    """
    d = penetration
    spring = ca.if_else(d <= 0, 0, ca.if_else(d < width, d**2 / (2 * width), d - width / 2))
    s = ca.fmin(ca.fmax(d / width, 0), 1)
    return stiffness * spring + damping * (3 * s**2 - 2 * s**3) * penetration_rate


def smooth_sign(v, width):
    """v/sqrt(v^2 + width^2): the smoothed sign of Coulomb friction."""
    return v / ca.sqrt(v**2 + width**2)


def friction_loads(p, mesh, blade: str, velocity):
    """Nodal friction loads of one blade (eq 24 with physics.md's reading), as {dof: load}.

    Element e carries f_e = mu * m_e * g, m_e its share of the blade mass (so the blade
    carries mu*m*g in all), opposing the element's midpoint velocity; f_e is spread as a
    uniform load, whose consistent nodal loads are f_e*(1/2, le/12, 1/2, -le/12).
    """
    le = p.length / mesh.n_elements
    loads: dict[int, object] = {}
    midpoint = (0.5, le / 8, 0.5, -le / 8)   # Hermite shape functions at xi = 1/2
    spread = (0.5, le / 12, 0.5, -le / 12)
    for e, (_, _, m_e) in enumerate(element_sections(p, mesh.n_elements, mesh.tapered)):
        dofs = mesh.element_dofs(blade, e)
        v_mid = sum(wt * velocity[i] for wt, i in zip(midpoint, dofs, strict=True) if i is not None)
        f_e = p.mu * m_e * p.g * smooth_sign(v_mid, p.friction_smoothing)
        for wt, i in zip(spread, dofs, strict=True):
            if i is not None:
                loads[i] = loads.get(i, 0) - wt * f_e
    return loads
