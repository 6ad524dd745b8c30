"""Smoothed stock-rail contact (eq 9, corrected) and slide-chair friction (eq 24).

Both are C1 so that BDF integrators and Newton iterations see continuous Jacobians; their
smoothing widths are parameters. The contact force is exactly zero out of contact, so a blade
resting against its stock rail with zero penetration is at rest (a softplus would push it off
with K_r*w*ln 2). Each force comes with the energy terms of the balance: the contact spring's
potential and the power its damper and the friction dissipate.
"""

from __future__ import annotations

import casadi as ca

from .blade import element_sections


def contact_spring(penetration, width):
    """The spring part of the contact force per unit stiffness, m: 0 out of contact, d^2/(2w) for
    0 < d < w, d - w/2 beyond (C1, and eq 9's K_r*d shifted by w/2 once in full contact)."""
    d = penetration
    return ca.if_else(d <= 0, 0, ca.if_else(d < width, d**2 / (2 * width), d - width / 2))


def contact_fade(penetration, width):
    """The damper's C1 smoothstep 3s^2 - 2s^3 over the same width (0 out of contact, 1 in full contact)."""
    s = ca.fmin(ca.fmax(penetration / width, 0), 1)
    return 3 * s**2 - 2 * s**3


def contact_force(penetration, penetration_rate, stiffness, damping, width):
    """Compressive contact force (>= 0 at rest) for a penetration in m.

    Spring K*contact_spring(d); damper (eq 9 corrected to act on the velocity) C*d_dot, faded in
    with contact_fade.
    """
    return (stiffness * contact_spring(penetration, width)
            + damping * contact_fade(penetration, width) * penetration_rate)


def contact_potential(penetration, stiffness, width):
    """Elastic energy in the contact spring, J: K times the integral of contact_spring over d,
    0, d^3/(6w), d^2/2 - w d/2 + w^2/6 (continuous at d = w, so d/dt of it is the spring's power)."""
    d = penetration
    return stiffness * ca.if_else(d <= 0, 0, ca.if_else(d < width, d**3 / (6 * width),
                                                          d**2 / 2 - width * d / 2 + width**2 / 6))


def contact_damping_power(penetration, penetration_rate, damping, width):
    """Power the contact damper dissipates, W: C*fade(d)*d_dot^2 (>= 0)."""
    return damping * contact_fade(penetration, width) * penetration_rate**2


def smooth_sign(v, width):
    """v/sqrt(v^2 + width^2): the smoothed sign of Coulomb friction."""
    return v / ca.sqrt(v**2 + width**2)


def friction_loads(p, mesh, blade: str, velocity):
    """Nodal friction loads of one blade (eq 24 as docs/model.md#slide-chair-friction-eq-24 reads it), as {dof: load}.

    Element e carries f_e = mu * m_e * g, m_e its share of the blade mass (so the blade
    carries mu*m*g in all), opposing the element's midpoint velocity; f_e is spread as a
    uniform load, whose consistent nodal loads are f_e*(1/2, le/12, 1/2, -le/12).
    """
    le = p.length / mesh.n_elements
    loads: dict[int, object] = {}
    for dofs, f_e in _element_friction(p, mesh, blade, velocity):
        half, moment = f_e / 2, f_e * le / 12
        for wt, i in zip((half, moment, half, -moment), dofs, strict=True):
            if i is not None:
                loads[i] = loads.get(i, 0) - wt
    return loads


def friction_power(p, mesh, blade: str, velocity):
    """Power the chair friction of one blade dissipates, W: -sum(load * velocity) over the loads of
    friction_loads, element by element f_e times the element's mean velocity (v1 + v2)/2 +
    le/12 (phi1' - phi2'), the velocity the consistent loads weigh."""
    le = p.length / mesh.n_elements
    return sum(f_e * _combine(velocity, dofs, le / 12) for dofs, f_e in _element_friction(p, mesh, blade, velocity))


def _element_friction(p, mesh, blade: str, velocity):
    """Per element of a blade: its DOFs and f_e, against the midpoint velocity (Hermite shape
    functions at xi = 1/2: (v1 + v2)/2 + le/8 (phi1' - phi2'))."""
    le = p.length / mesh.n_elements
    weight = p.mu * p.g
    for e, (_, _, m_e) in enumerate(element_sections(p, mesh.n_elements, mesh.tapered)):
        dofs = mesh.element_dofs(blade, e)
        yield dofs, weight * m_e * smooth_sign(_combine(velocity, dofs, le / 8), p.friction_smoothing)


def _combine(values, dofs, c):
    """(w1 + w2)/2 + c (phi1 - phi2) of an element's DOFs (w1, phi1, w2, phi2); clamped ones are 0."""
    w1, phi1, w2, phi2 = (0 if i is None else values[i] for i in dofs)
    return (w1 + w2) / 2 + c * (phi1 - phi2)
