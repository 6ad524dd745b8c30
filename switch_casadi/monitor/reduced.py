"""The monitor's model: the SwitchModel itself, reduced by Galerkin projection onto static shapes.

The blades' lateral motion is projected onto the static deflections K^-1 e_k of unit loads at the
nodes where the driving loads act (each drive, each toe's stock-rail contact), the stretcher bars
held as links (static_shapes), made orthonormal in the mass matrix: q = Phi eta. The projected
equations of motion are the full model's own residual (eq 25) evaluated at q = Phi eta, v = Phi eta', weighed by Phi':

    eta'' = -Phi' r(Phi eta, Phi eta', x_drive, u),   r = M a + C v + K q - F at a = 0, Phi' M Phi = I,

and the drives (eqs 1-8) are the full model's own equations, so any variant the user builds
(several drives, rigid or compliant bars, a failed drive) reaches the monitor unchanged. The
high blade modes (overdamped, docs/monitor.md) are dropped. Static shapes represent the blade
exactly under point loads (cubic Hermite elements), so the projection is done on the coarsest mesh
of the same structure that has a node wherever a drive or a bar acts (``coarse_elements``).

The step between samples is exponential Rosenbrock-Euler (Hochbruck, Ostermann & Schweitzer, SIAM J
Numer Anal 47, 2009), x+ = x + h phi(hJ) f(x), J = df/dx, with phi(z) = (e^z - 1)/z replaced by the
rational function for which 1 + z phi(z) is the (1, 2) Pade approximant of e^z:

    phi(hJ) = (I - hJ/6) (I - 2hJ/3 + (hJ)^2/6)^-1,

second order and L-stable, so the stiff parts (the bars' dampers, the friction and the screw lock
near standstill, the stiff contacts) need no small steps, and f is evaluated at x alone (a second
stage could land in another friction or lock regime at switch-on). Linearly implicit Euler, first
order, errs by tens of mA in the current's decay after switch-on at 1 kHz: a bias that the drive
constants learnt from that decay take up.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..blade import BLADES, StretcherBar
from ..drivetrain import STATES as DRIVE_STATES
from ..drivetrain import Actuator
from ..errors import ParameterError
from ..model import SwitchModel, as_direction
from ..variants import FailedDriveModel

MIN_ELEMENTS = 4        # the coarsest mesh the projection uses: the taper and the friction spread need a few
MEASURED = ("current", "toe_a", "toe_b", "motor_speed", "actuator_force")   # signals the monitor can take in


def coarse_elements(model: SwitchModel, at_least: int = MIN_ELEMENTS) -> int:
    """The coarsest mesh (>= at_least elements, <= the model's) with a node at every drive and bar."""
    nodes = [a.node for a in model.actuators] + [bar.node for bar in model.mesh.bars]
    n = model.n_elements
    for n_c in range(min(at_least, n), n + 1):
        if all(k * n_c % n == 0 for k in nodes):
            return n_c
    return n


def twin(model: SwitchModel, n_elements: int) -> SwitchModel:
    """The same switch (class, parameters, drives, bars, taper) on a mesh of n_elements."""
    n = model.n_elements
    scale = n_elements / n
    nodes = [a.node for a in model.actuators] + [bar.node for bar in model.mesh.bars]
    if any(abs(k * scale - round(k * scale)) > 1e-9 for k in nodes):
        raise ParameterError(f"n_elements = {n_elements}: a drive or bar of the model (nodes {nodes} of {n}) "
                             "falls between its nodes; use a mesh with a node at each of them")
    kwargs = {"actuators": tuple(Actuator(a.blade, round(a.node * scale)) for a in model.actuators),
              "bars": tuple(StretcherBar(round(b.node * scale), b.rigid) for b in model.mesh.bars),
              "tapered": model.mesh.tapered}
    if isinstance(model, FailedDriveModel):
        kwargs["failed"] = model.failed
    return type(model)(model.params, n_elements, **kwargs)


def load_nodes(model: SwitchModel) -> list[tuple[str, int]]:
    """(blade, node) where the loads that move the blades act: each drive and each toe (its rail)."""
    nodes = [(a.blade, a.node) for a in model.actuators] + [(b, model.n_elements) for b in BLADES]
    return list(dict.fromkeys(nodes))


def static_shapes(model: SwitchModel, params=None) -> np.ndarray:
    """Phi (n_dofs x r): static deflections under unit loads at load_nodes with the spring-damper
    stretcher bars as rigid links, M-orthonormal (dependent shapes dropped: loads the links make
    equivalent give one shape).

    Over a throw a bar's damper (b_bar/k_bar = 1000 s with the defaults) carries its force like a
    rigid link (SwitchModel.end_state reads it so too), so the blades move in these shapes; a blade
    held by a bar away from its toe (a toe bar lost) lags at its toe, as they show.
    """
    p = model.parameter_vector(params)
    K = np.array(ca.Function("K", [model.p], [model._K])(p))
    M = np.array(ca.Function("M", [model.p], [model._M])(p))
    n, mesh = model.mesh.n_dofs, model.mesh
    links = [bar.node for bar in mesh.bars if not bar.rigid]
    kkt = np.zeros((n + len(links), n + len(links)))
    kkt[:n, :n] = K
    for k, node in enumerate(links):
        for blade, sign in (("A", 1.0), ("B", -1.0)):
            kkt[n + k, mesh.dof(blade, node)] = kkt[mesh.dof(blade, node), n + k] = sign
    loads = np.zeros((n + len(links), 0))
    for blade, node in load_nodes(model):
        e = np.zeros((n + len(links), 1))
        e[mesh.dof(blade, node)] = 1.0
        loads = np.hstack([loads, e])
    raw = np.linalg.solve(kkt, loads)[:n]
    w, V = np.linalg.eigh(raw.T @ M @ raw)
    keep = w > 1e-9 * w.max()
    return raw @ V[:, keep] / np.sqrt(w[keep])


class ReducedSwitch:
    """The projected model as CasADi expressions of the reduced state x = (eta, eta', drives), the
    supply voltage V (V, as recorded: signed in the throw direction) and the full parameter vector p.

    model: the SwitchModel (any variant); direction: the throw's; n_elements: the projection's mesh
    (None: coarse_elements). ``f`` is x', ``outputs`` the MEASURED signals; ``simulator`` steps it by
    ``rosenbrock_step``.
    """

    def __init__(self, model: SwitchModel, direction="normal", n_elements: int | None = None):
        if not isinstance(model, SwitchModel):
            raise ParameterError(f"model must be a SwitchModel, got {type(model).__name__}")
        self.direction = as_direction(direction)
        self.source = model
        n_c = coarse_elements(model) if n_elements is None else n_elements
        self.model = model if n_c == model.n_elements else twin(model, n_c)
        m = self.model
        self.phi = static_shapes(m)
        n, r, n_d = m.mesh.n_dofs, self.phi.shape[1], len(DRIVE_STATES) * len(m.actuators)
        self.n_shapes, self.nx = r, 2 * r + n_d
        self.x, self.V, self.p = ca.SX.sym("x", self.nx), ca.SX.sym("V"), ca.SX.sym("p", len(m.parameters))
        sign = self.direction.sign
        u0 = m.input_vector(0.0, direction=sign)
        u = u0 + (m.input_vector(sign, direction=sign) - u0) * self.V      # the recorded V in the throw direction
        full = self.full_state(self.x)
        zeros = ca.SX.zeros(n)
        ode, alg = m.dae_function(0.0, full, zeros, u, self.p)
        self.f = ca.vertcat(self.x[r:2 * r], -ca.mtimes(self.phi.T, alg), ode[2 * n:])
        acc = ca.SX.sym("a", n)
        y = m.output_function(0.0, full, acc, u, self.p)
        if ca.depends_on(y, acc):
            raise ValueError("a monitored output depends on the accelerations")
        self.outputs = ca.vertcat(*[y[m.outputs.index(name)] for name in MEASURED])

    def full_state(self, x):
        """The full model's state (q, v, drives) of a reduced state: q = Phi eta, v = Phi eta'."""
        r = self.n_shapes
        return ca.vertcat(ca.mtimes(self.phi, x[:r]), ca.mtimes(self.phi, x[r:2 * r]), x[2 * r:])

    def reduce_state(self, x_full) -> np.ndarray:
        """The reduced state of a full state of the projection's mesh (the M-orthogonal projection)."""
        m, _r = self.model, self.n_shapes
        n = m.mesh.n_dofs
        M = np.array(ca.Function("M", [m.p], [m._M])(m.parameter_vector()))
        x_full = np.asarray(x_full, dtype=float)
        return np.r_[self.phi.T @ M @ x_full[:n], self.phi.T @ M @ x_full[n:2 * n], x_full[2 * n:]]

    def start_state(self, params=None) -> np.ndarray:
        """At rest at the end position the throw leaves (SwitchModel.end_state), reduced."""
        return self.reduce_state(self.model.end_state(self.direction.opposite, params))

    def simulator(self, params=None) -> ca.Function:
        """(x, V, h) -> x+ at fixed parameters (the model's own by default)."""
        x, V, h = ca.SX.sym("x", self.nx), ca.SX.sym("V"), ca.SX.sym("h")
        f = ca.substitute(self.f, ca.vertcat(self.x, self.V, self.p),
                          ca.vertcat(x, V, ca.DM(self.model.parameter_vector(params))))
        nxt, _, _ = rosenbrock_step(f, x, h)
        return ca.Function("reduced_step", [x, V, h], [nxt], ["x", "V", "h"], ["x_next"])

    def output_function(self, params=None) -> ca.Function:
        """(x, V) -> MEASURED at fixed parameters."""
        y = ca.substitute(self.outputs, self.p, ca.DM(self.model.parameter_vector(params)))
        return ca.Function("reduced_outputs", [self.x, self.V], [y], ["x", "V"], ["y"])


def rosenbrock_step(f, x, h, theta=None):
    """(x+, dx+/dx, dx+/dtheta) of one step (module docstring) of x' = f(x, theta), theta held, as SX;
    the derivatives are those of the step with J and df/dtheta held over it, which is what a Kalman
    filter propagates its covariance with."""
    n = x.numel()
    hJ = h * ca.jacobian(f, x)
    eye = ca.SX.eye(n)
    phi = ca.mtimes(eye - hJ / 6, ca.inv(eye - 2 * hJ / 3 + ca.mtimes(hJ, hJ) / 6))
    x_next = x + h * ca.mtimes(phi, f)
    F_x = eye + ca.mtimes(phi, hJ)
    if theta is None or theta.numel() == 0:
        return x_next, F_x, ca.SX.zeros(n, 0)
    return x_next, F_x, h * ca.mtimes(phi, ca.jacobian(f, theta))


def reduction_error(model: SwitchModel, reduced: ReducedSwitch | None = None, voltage: float = 120.0,
                    t_step: float = 0.5, t_end: float = 4.5, rate: float = 1000.0, params=None) -> dict:
    """The reduced model against the full one on the same throw, the reduced one stepped by the
    full run's recorded supply (supervised, so the cut-off is in the voltage both see).

    Returns the largest toe errors before closure (m), the current's RMS and largest error (A)
    during travel (from 50 ms after switch-on, past the inrush's first samples), the closure times (s).
    """
    from ..simulate import simulate
    reduced = reduced or ReducedSwitch(model)
    d = reduced.direction
    res = simulate(model, voltage=voltage, t_step=t_step, t_end=t_end, dt=1.0 / rate, params=params,
                   direction=d.name)
    step, out = reduced.simulator(params), reduced.output_function(params)
    x = reduced.start_state(params)
    Y = np.zeros((len(res.t), len(MEASURED)))
    V = np.asarray(res["supply_voltage"], dtype=float)
    for k in range(len(res.t)):
        if k:    # the supply over an interval is the sample that ends it, as the monitor takes it
            x = np.asarray(step(x, V[k], res.t[k] - res.t[k - 1])).ravel()
        Y[k] = np.asarray(out(x, V[k])).ravel()
    gap = res[d.gap]
    closed = _first(res.t, gap <= model.params.detection_gap)
    travel = (res.t >= t_step + 0.05) & (res.t <= (closed if closed is not None else t_end))
    before = res.t <= (closed if closed is not None else t_end)
    err = {name: Y[:, k] - np.asarray(res[name]) for k, name in enumerate(MEASURED)}
    gap_red = closing_gap(model, d, Y.T)
    return {"toe_a_max_error_m": float(np.max(np.abs(err["toe_a"][before]))),
            "toe_b_max_error_m": float(np.max(np.abs(err["toe_b"][before]))),
            "current_rms_error_A": float(np.sqrt(np.mean(err["current"][travel] ** 2))),
            "current_max_error_A": float(np.max(np.abs(err["current"][travel]))),
            "force_rms_error_N": float(np.sqrt(np.mean(err["actuator_force"][travel] ** 2))),
            "detected_full_s": closed, "detected_reduced_s": _first(res.t, gap_red <= model.params.detection_gap),
            "states_full": len(model.states), "states_reduced": reduced.nx,
            "elements_reduced": reduced.model.n_elements}


def closing_gap(model: SwitchModel, direction, y) -> np.ndarray:
    """The closing toe's gap to its stock rail from MEASURED outputs y (rows): toe A's for a normal
    throw, toe B's for a reverse one."""
    y = np.asarray(y)
    return model.params.stroke - y[1] if as_direction(direction).sign > 0 else y[2]


def _first(t, mask):
    hits = np.flatnonzero(mask)
    return None if len(hits) == 0 else float(t[hits[0]])

