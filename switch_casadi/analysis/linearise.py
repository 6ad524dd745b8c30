"""Linear models of the switch about an operating point, by CasADi's exact derivatives.

Two routes give the same (A, B, C, D):
- ``form="ode"``: jacobian of model.ode_function (the mass matrix solved inside, MX), and of
  the outputs with the accelerations a(x, u) substituted;
- ``form="dae"``: jacobians of the sparse semi-explicit DAE x' = f(x, z, u), 0 = g(x, z, u)
  (model.dae_function), then the algebraic accelerations eliminated exactly,
  A = f_x - f_z g_z^-1 g_x (and likewise B, C, D).

Friction (eq 24, smoothed v/sqrt(v^2 + eps^2)) has no useful slope: at rest it is a viscous
damper of mu*m_e*g/eps per element (5.4e5 N*s/m per blade at eps = 1 mm/s), which glues the
blades to their chairs; in motion it is flat. ``friction`` chooses what the linear model sees:
- ``"sliding"``: no friction slope (Jacobian with mu = 0). Exact for Coulomb friction while the
  chairs slide one way (the perturbation velocity smaller than the sliding speed): friction is
  then a constant force that sets the operating point but not the small-signal dynamics.
- ``"viscous"``: the describing-function equivalent of Coulomb friction for a sinusoidal
  velocity of amplitude V_a about standstill, c_e = 4*mu*m_e*g/(pi*V_a) per element, spread as
  the model spreads friction (the smoothed slope at rest with eps replaced by pi*V_a/4).
  Smaller V_a: more damping, slower blade poles. Suits held and closed points.
- ``"smoothed"``: the model's own slope where it stands (stick-like at rest): what the
  nonlinear model does for motions far below eps.
What the choice does (measured, 20 elements, 1 V step over 0.5 s against IDAS): moving
mid-stroke, "sliding" and "smoothed" agree within 1 % in |toe/V| up to 10 Hz and match the
nonlinear step to 3e-4 and 2e-5; "viscous" about standstill is wrong there (7 %). Held at
rest, friction sets the toe's response above ~1 Hz (|toe/V| at 10 Hz: 2.0e-9 smoothed,
8.4e-9 viscous, 2.5e-8 m/V sliding); "smoothed" follows a 10 mV step within 0.3 %, while a
1 V step releases the lock and leaves every linear model 9-26 % off.
The one-way screw lock (drivetrain.py) needs no such choice: its smoothed slope at rest is
c_lock/2, exactly the describing function of a brake acting in one direction only, and it is
flat in forward motion.
"""

from __future__ import annotations

import functools
import math

import casadi as ca
import control as ct
import numpy as np

from ..errors import ParameterError

FORMS = ("ode", "dae")
FRICTION = ("sliding", "viscous", "smoothed")


def linearise(model, op, inputs=("act0.voltage",), outputs=("toe_a", "current"), form: str = "ode",
              friction: str | None = None, friction_amplitude: float = 0.01) -> ct.StateSpace:
    """The linear model of ``model`` about ``op`` as a named control.StateSpace.

    The StateSpace's states carry the model's state names exactly (A.w10, act0.omega_m, ...); its
    inputs and outputs too, except that python-control reserves '.' in them for "system.signal"
    (interconnect), so there act0.voltage reads act0_voltage (signal_name).

    inputs: model input names (act0.voltage, F_A20, ...; act0_voltage is accepted too). outputs:
    model output names or state names (e.g. "A.w10", the deflection of blade A's node 10;
    "act0.omega_m"), in either spelling.
    friction: see the module docstring (default: the operating point's own choice).
    friction_amplitude: V_a of the "viscous" treatment, m/s.
    """
    if form not in FORMS:
        raise ParameterError(f"form = {form!r} is not allowed; use one of {', '.join(FORMS)}")
    friction = op.friction if friction is None else friction
    if friction not in FRICTION:
        raise ParameterError(f"friction = {friction!r} is not allowed; use one of {', '.join(FRICTION)}")
    if not (isinstance(friction_amplitude, int | float) and 1e-6 <= friction_amplitude <= 1.0):
        raise ParameterError(f"friction_amplitude = {friction_amplitude!r} m/s must lie in [1e-6, 1]")
    inputs = [_model_name(name, model.inputs.names) for name in inputs]
    outputs = [_model_name(name, [*model.outputs.names, *model.states.names]) for name in outputs]
    i_in = [model.inputs.index(name) for name in inputs]
    picks = [_output_pick(model, name) for name in outputs]
    jac = _jacobian_function(model, form)
    A, B, C, D = _with_friction(model, op, jac, friction, friction_amplitude)
    eye = np.eye(A.shape[0])
    C_all = np.vstack([eye[k] if kind == "state" else C[k] for kind, k in picks])
    D_all = np.vstack([np.zeros(B.shape[1]) if kind == "state" else D[k] for kind, k in picks])
    return ct.ss(A, B[:, i_in], C_all, D_all[:, i_in], states=list(model.states.names),
                 inputs=[signal_name(s) for s in inputs], outputs=[signal_name(s) for s in outputs],
                 name=f"switch_{op.kind}")


def signal_name(name: str) -> str:
    """python-control's name for a model input or output: '.' is reserved there, so act0.voltage -> act0_voltage."""
    return name.replace(".", "_")


def _model_name(name: str, names) -> str:
    """The model's spelling of a signal given as the model or python-control names it."""
    if name in names:
        return name
    return next((n for n in names if signal_name(n) == name), name)


def _output_pick(model, name):
    """("state", k) for a state name (C row = e_k), ("output", k) for a model output."""
    if name in model.outputs:
        return "output", model.outputs.index(name)
    if name in model.states:
        return "state", model.states.index(name)
    raise ParameterError(f"unknown output {name!r}; use a model output ({', '.join(model.outputs.names)}) "
                         f"or a state name (e.g. A.w10, act0.omega_m)")


def _with_friction(model, op, jac, friction, amplitude):
    """(A, B, C_y, D_y) of every state/input/output, with the friction treatment applied.

    The friction's own contribution is the difference of two Jacobians that differ only in mu;
    for "viscous" it is taken at standstill with eps = pi*V_a/4 (slope 4*mu*m_e*g/(pi*V_a)).
    """
    p = np.array(op.p, dtype=float)
    if friction == "smoothed":
        return _state_space(jac, op.x, op.z, op.u, p)
    p_free = _with(model, p, mu=0.0)
    base = _state_space(jac, op.x, op.z, op.u, p_free)
    if friction == "sliding":
        return base
    x_rest = np.array(op.x, dtype=float)
    n = model.mesh.n_dofs
    x_rest[n:2 * n] = 0.0
    stuck = _state_space(jac, x_rest, op.z, op.u, _with(model, p, friction_smoothing=math.pi * amplitude / 4))
    free = _state_space(jac, x_rest, op.z, op.u, p_free)
    return tuple(b + s - f for b, s, f in zip(base, stuck, free, strict=True))


def _state_space(jac, x, z, u, p):
    """(A, B, C, D) of all states, inputs and model outputs at (t = 0, x, z, u, p)."""
    return tuple(np.asarray(ca.densify(m)) if isinstance(m, ca.DM) else np.asarray(m)
                 for m in jac(0.0, x, z, u, p))


def _with(model, p, **values):
    p = np.array(p, dtype=float)
    for name, value in values.items():
        p[model.parameters.index(name)] = value
    return p


@functools.lru_cache(maxsize=8)
def _jacobian_function(model, form):
    """Function (t, x, z, u, p) -> (A, B, C, D) of all states, inputs and model outputs."""
    if form == "dae":
        t, x, z, u, p = model.t, model.x, model.z, model.u, model.p
        ode, alg = model.dae_function(t, x, z, u, p)
        y = model.output_function(t, x, z, u, p)
        fx, fz, fu = (ca.jacobian(ode, v) for v in (x, z, u))
        gx, gz, gu = (ca.jacobian(alg, v) for v in (x, z, u))
        hx, hz, hu = (ca.jacobian(y, v) for v in (x, z, u))
        blocks = ca.Function("blocks", [t, x, z, u, p], [fx, fz, fu, gx, gz, gu, hx, hz, hu])
        return _Eliminated(blocks)
    t, x, u, p = (ca.MX.sym(s, v.sparsity()) for s, v in zip("txup", (model.t, model.x, model.u, model.p),
                                                             strict=True))
    z = ca.MX.sym("z", model.z.sparsity())   # unused by the ODE form: accelerations solved from x, u
    ode = model.ode_function(t, x, u, p)
    y = model.output_function(t, x, model.acceleration_function(t, x, u, p), u, p)
    return ca.Function("ode_jacobians", [t, x, z, u, p],
                       [ca.jacobian(ode, x), ca.jacobian(ode, u), ca.jacobian(y, x), ca.jacobian(y, u)])


class _Eliminated:
    """The DAE's Jacobian blocks with the algebraic variables eliminated: A = f_x - f_z g_z^-1 g_x."""

    def __init__(self, blocks: ca.Function):
        self.blocks = blocks

    def __call__(self, t, x, z, u, p):
        fx, fz, fu, gx, gz, gu, hx, hz, hu = (np.asarray(ca.densify(m)) for m in self.blocks(t, x, z, u, p))
        solve_x, solve_u = np.linalg.solve(gz, gx), np.linalg.solve(gz, gu)
        return fx - fz @ solve_x, fu - fz @ solve_u, hx - hz @ solve_x, hu - hz @ solve_u
