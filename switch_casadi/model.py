"""Assembly of the whole switch into one symbolic CasADi model.

The model is built once: drives (drivetrain.py) at chosen nodes, the blade pair (blade.py),
contact and friction (contact.py). Its equations of motion, eq 25, are kept in
semi-explicit DAE form, accelerations ``a`` algebraic and the mass matrix in the residual

    q' = v,   v' = a,   x_drive' = f_drive,   0 = M a + C v + K q - F(q, v, x_drive, u),

which keeps every Jacobian sparse and banded (IDAS); the ODE form solves M a = ... inside
the right-hand side (CVODES). Every other module reaches states, inputs, parameters and
outputs by name; only this module knows their offsets.
"""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np

from . import parameters as params_mod
from .blade import BLADES, BladeMesh, StretcherBar, check_elements
from .contact import contact_force, friction_loads
from .drivetrain import INPUTS as DRIVE_INPUTS
from .drivetrain import STATES as DRIVE_STATES
from .drivetrain import Actuator, drive_equations
from .errors import ParameterError
from .parameters import SwitchParameters


class Names:
    """An ordered set of signal names with units: name -> index, and back."""

    def __init__(self, names, units):
        self.names = list(names)
        self.units = dict(zip(self.names, units, strict=True))
        self._index = {n: i for i, n in enumerate(self.names)}
        if len(self._index) != len(self.names):
            raise ValueError("duplicate signal names")

    def __len__(self):
        return len(self.names)

    def __iter__(self):
        return iter(self.names)

    def __contains__(self, name):
        return name in self._index

    def index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise ParameterError(f"unknown signal {name!r}; known: {', '.join(self.names[:12])}"
                                 f"{', ...' if len(self.names) > 12 else ''}") from None

    def vector(self, values: dict[str, float], default: np.ndarray | None = None) -> np.ndarray:
        """A numpy vector from {name: value}, starting from ``default`` (zeros)."""
        out = np.zeros(len(self)) if default is None else np.array(default, dtype=float)
        for name, value in values.items():
            out[self.index(name)] = value
        return out


# The finest mesh (elements per blade) whose throw IDAS integrates, by the tighter of rtol and atol:
# (tolerance at least, elements at most), measured on the paper's Fig 7 throw with
# benchmarks/bench_elements.py (below 1e-9 not measured: 20 assumed). Finer meshes end in IDA_CONV_FAIL soon after
# the integrator restarts (at the step, or where a call ends). The static and modal analyses take up
# to MAX_ELEMENTS (blade.py).
MESH_LIMITS = ((1e-2, 2000), (1e-3, 1500), (1e-4, 800), (1e-5, 400), (1e-6, 280), (1e-7, 160), (1e-8, 60),
               (1e-9, 30), (0.0, 20))


def max_elements(rtol: float, atol: float) -> int:
    """The finest mesh a throw integrates at these tolerances (MESH_LIMITS)."""
    tol = min(rtol, atol)
    return next((limit for bound, limit in MESH_LIMITS if tol >= bound), MESH_LIMITS[-1][1])


def check_mesh_for_tolerances(n_elements: int, rtol: float, atol: float) -> None:
    """Refuse, before any work, a simulation on a mesh finer than its tolerances integrate."""
    limit = max_elements(rtol, atol)
    if n_elements > limit:
        looser = [f"{limit_} at tolerances >= {bound:g}" for bound, limit_ in MESH_LIMITS if limit_ >= n_elements]
        hint = f"; up to {looser[-1]}" if looser else ""
        raise ParameterError(f"n_elements = {n_elements} is finer than a throw integrates at rtol = {rtol:g}, "
                             f"atol = {atol:g}: at most {limit} elements per blade there{hint}. 20-40 elements "
                             "converge the throw (README: mesh range)")


def default_bars(n_elements: int) -> tuple[StretcherBar, ...]:
    """Stretcher bars at the toe and at 3/4 of the length from the heel (node 15 of 20).

    The paper does not say where its bars sit; the toe and the P1 position (2.3 m from the
    toe, 0.75 of 9.21 m) are where the actuator and the back drive of a real switch act. On a mesh
    too coarse to have a node there apart from the toe (2 elements), the second bar takes the node
    next to the toe.
    """
    return (StretcherBar(n_elements), StretcherBar(max(1, min(n_elements - 1, round(0.75 * n_elements)))))


class SwitchModel:
    """The whole switch as CasADi expressions of (t, x, z, u, p).

    params: default parameter values (a SwitchParameters); every scalar parameter is also a
    symbolic input p, so sweeps, sensitivities and batches change it without a rebuild.
    n_elements: elements per blade. actuators: where the drives act (default one, at blade
    A's toe). bars: stretcher bars (default: the toe and node 0.75 N, spring-damper).
    load_points: (blade, node) pairs that get an external lateral force input "F_<blade><node>".
    """

    def __init__(self, params: SwitchParameters | None = None, n_elements: int = 20,
                 actuators: tuple[Actuator, ...] = (Actuator(),), bars: tuple[StretcherBar, ...] | None = None,
                 tapered: bool = True, load_points: tuple[tuple[str, int], ...] = ()):
        self.params = params if params is not None else SwitchParameters()
        if not isinstance(self.params, SwitchParameters):
            raise ParameterError(f"params must be a SwitchParameters, got {type(self.params).__name__}")
        n_elements = check_elements(n_elements)
        self.mesh = BladeMesh(n_elements, BLADES, default_bars(n_elements) if bars is None else tuple(bars),
                              tapered)
        self.n_elements = n_elements
        if not actuators:
            raise ParameterError("actuators: at least one actuator is needed")
        self.actuators = tuple(Actuator(a.blade, n_elements if a.node is None else a.node) for a in actuators)
        for a in self.actuators:
            self.mesh.dof(a.blade, a.node)  # validates blade and node
        self.load_points = tuple((b, int(k)) for b, k in load_points)
        for blade, node in self.load_points:
            self.mesh.dof(blade, node)
        self._build()

    # ------------------------------------------------------------------ build
    def _build(self):
        mesh = self.mesh
        n = mesh.n_dofs
        pnames = params_mod.names()
        self.p = ca.SX.sym("p", len(pnames))
        pv = SimpleNamespace(**{name: self.p[i] for i, name in enumerate(pnames)})
        self.parameters = Names(pnames, [row["unit"] for row in params_mod.describe()])

        q, v, a = ca.SX.sym("q", n), ca.SX.sym("v", n), ca.SX.sym("a", n)
        n_act = len(self.actuators)
        xd = ca.SX.sym("xd", len(DRIVE_STATES) * n_act)
        u = ca.SX.sym("u", len(DRIVE_INPUTS) * n_act + len(self.load_points))
        t = ca.SX.sym("t")
        self.t, self.x, self.z, self.u = t, ca.vertcat(q, v, xd), a, u

        M, K_blades, K_bars, C_bars = mesh.matrices(pv)
        K = K_blades + K_bars
        C = pv.a0 * M + pv.a1 * K_blades + C_bars                      # eq 26 (+ bar dampers)

        loads = [0] * n
        drive_rates, forces, supplies = [], [], []
        for j, act in enumerate(self.actuators):
            i_dof = mesh.dof(act.blade, act.node)
            xs = xd[len(DRIVE_STATES) * j: len(DRIVE_STATES) * (j + 1)]
            us = u[len(DRIVE_INPUTS) * j: len(DRIVE_INPUTS) * (j + 1)]
            rate, force, supply = drive_equations(pv, xs, us, t, q[i_dof], v[i_dof])
            loads[i_dof] += force
            drive_rates.append(rate)
            forces.append(force)
            supplies.append(supply)
        for k, (blade, node) in enumerate(self.load_points):
            loads[mesh.dof(blade, node)] += u[len(DRIVE_INPUTS) * n_act + k]

        toe = {b: mesh.dof(b, self.n_elements) for b in BLADES}
        pen_a, pen_a_rate = q[toe["A"]] - pv.stroke, v[toe["A"]]          # A closes at +stroke
        pen_b, pen_b_rate = -q[toe["B"]], -v[toe["B"]]                   # B rests on its rail at 0
        fc_a = contact_force(pen_a, pen_a_rate, pv.K_r, pv.C_r, pv.contact_smoothing)
        fc_b = contact_force(pen_b, pen_b_rate, pv.K_r, pv.C_r, pv.contact_smoothing)
        pen_obs = q[toe["A"]] - (pv.stroke - pv.obstruction_gap)          # an obstacle before rail A
        fc_obs = ca.if_else(pv.obstruction_gap > 0, contact_force(pen_obs, v[toe["A"]], pv.K_obstruction, pv.C_r,
                                                                  pv.contact_smoothing), 0)
        loads[toe["A"]] -= fc_a + fc_obs
        loads[toe["B"]] += fc_b
        for blade in BLADES:
            for i, f in friction_loads(pv, mesh, blade, v).items():
                loads[i] += f
        F = ca.vertcat(*loads)

        residual = ca.mtimes(M, a) + ca.mtimes(C, v) + ca.mtimes(K, q) - F  # eq 25
        self._ode = ca.vertcat(v, a, *drive_rates)
        self._alg = residual
        self._M, self._rhs = M, F - ca.mtimes(C, v) - ca.mtimes(K, q)

        self.states = Names(
            mesh.dof_names + [f"{d}_dot" for d in mesh.dof_names]
            + [f"act{j}.{s}" for j in range(n_act) for s, _ in DRIVE_STATES],
            ["m" if ".w" in d else "rad" for d in mesh.dof_names]
            + ["m/s" if ".w" in d else "rad/s" for d in mesh.dof_names]
            + [unit for _ in range(n_act) for _, unit in DRIVE_STATES])
        self.algebraics = Names([f"{d}_ddot" for d in mesh.dof_names],
                                ["m/s^2" if ".w" in d else "rad/s^2" for d in mesh.dof_names])
        self.inputs = Names(
            [f"act{j}.{s}" for j in range(n_act) for s, _ in DRIVE_INPUTS]
            + [f"F_{b}{k}" for b, k in self.load_points],
            [unit for _ in range(n_act) for _, unit in DRIVE_INPUTS] + ["N"] * len(self.load_points))
        self._voltages = [self.inputs.index(f"act{j}.voltage") for j in range(n_act)]
        self._voltage_rates = [self.inputs.index(f"act{j}.voltage_rate") for j in range(n_act)]

        currents = [xd[len(DRIVE_STATES) * j] for j in range(n_act)]
        outputs = [
            ("toe_a", "m", q[toe["A"]]), ("toe_b", "m", q[toe["B"]]),
            ("toe_a_velocity", "m/s", v[toe["A"]]), ("toe_b_velocity", "m/s", v[toe["B"]]),
            ("gap_a", "m", pv.stroke - q[toe["A"]]),
            ("current", "A", sum(currents)),
            ("supply_voltage", "V", supplies[0]),
            ("motor_speed", "rad/s", xd[1]),
            ("actuator_force", "N", sum(forces)),
            ("power", "W", sum(s * i for s, i in zip(supplies, currents, strict=True))),
            ("contact_force_a", "N", fc_a), ("contact_force_b", "N", fc_b), ("obstruction_force", "N", fc_obs),
            ("penetration_a", "m", pen_a), ("penetration_b", "m", pen_b),
        ]
        if n_act > 1:
            outputs += [(f"act{j}.force", "N", f) for j, f in enumerate(forces)]
        self.outputs = Names([o[0] for o in outputs], [o[1] for o in outputs])
        self._y = ca.vertcat(*[o[2] for o in outputs])
        # outputs that are a state as it is (toe positions, current, ...): read, never evaluated
        state_of = {self.x[i].element_hash(): i for i in range(self.x.numel())}
        self.output_states = {name: state_of[expr.element_hash()] for name, _, expr in outputs
                              if expr.is_symbolic() and expr.element_hash() in state_of}
        self._deflection = {b: ca.vertcat(0, *[q[mesh.dof(b, k)] for k in range(1, self.n_elements + 1)])
                            for b in BLADES}
        self._functions()

    def _functions(self):
        t, x, z, u, p = self.t, self.x, self.z, self.u, self.p
        self.dae_function = ca.Function("switch_dae", [t, x, z, u, p], [self._ode, self._alg],
                                        ["t", "x", "z", "u", "p"], ["ode", "alg"])
        self.output_function = ca.Function("switch_outputs", [t, x, z, u, p], [self._y],
                                           ["t", "x", "z", "u", "p"], ["y"])
        self.deflection_function = ca.Function("deflection", [x], [self._deflection["A"], self._deflection["B"]],
                                                ["x"], ["A", "B"])
        mass = ca.Function("mass", [p], [self._M])
        rhs = ca.Function("rhs", [t, x, u, p], [self._rhs])
        tm, xm, um, pm = _mx_like(t, x, u, p)
        acc = ca.solve(mass(pm), rhs(tm, xm, um, pm), "ldl")
        self.acceleration_function = ca.Function("accelerations", [tm, xm, um, pm], [acc],
                                                 ["t", "x", "u", "p"], ["a"])
        self.ode_function = ca.Function("switch_ode", [tm, xm, um, pm], [self.dae_function(tm, xm, acc, um, pm)[0]],
                                        ["t", "x", "u", "p"], ["ode"])

    # ------------------------------------------------------------------ use
    def dae(self) -> dict:
        """Semi-explicit DAE for ``casadi.integrator(..., 'idas', dae, ...)`` (SX, sparse)."""
        return {"t": self.t, "x": self.x, "z": self.z, "u": self.u, "p": self.p,
                "ode": self._ode, "alg": self._alg}

    def ode(self) -> dict:
        """ODE form (M solved inside the right-hand side) for CVODES (MX)."""
        t, x, u, p = _mx_like(self.t, self.x, self.u, self.p)
        return {"t": t, "x": x, "u": u, "p": p, "ode": self.ode_function(t, x, u, p)}

    def parameter_vector(self, params: SwitchParameters | None = None) -> np.ndarray:
        params = self.params if params is None else params
        return np.array([getattr(params, name) for name in self.parameters], dtype=float)

    def nominal_magnitudes(self) -> tuple[np.ndarray, np.ndarray]:
        """Typical size of each state and algebraic variable during a throw (for error weights)."""
        by_unit = {"m": 0.1, "rad": 0.02, "m/s": 0.05, "rad/s": 0.01, "m/s^2": 1.0, "rad/s^2": 0.2}
        drive = {"current": 40.0, "omega_m": 400.0, "omega_g": 400.0, "shaft_twist": 1e-3, "x_nut": 0.1}
        x = [drive[n.split(".", 1)[1]] if n.startswith("act") else by_unit[self.states.units[n]]
             for n in self.states]
        z = [by_unit[self.algebraics.units[n]] for n in self.algebraics]
        return np.array(x), np.array(z)

    def rest_state(self) -> np.ndarray:
        """The unstressed blades at x = 0, blade B touching its stock rail: an exact equilibrium."""
        return np.zeros(len(self.states))

    def input_vector(self, voltage: float = 0.0, voltage_rate: float = 0.0, on: float = 1.0,
                     loads: dict[str, float] | None = None) -> np.ndarray:
        """Inputs with every drive given the same supply; loads: {"F_A20": 100.0, ...}."""
        values = {}
        for j in range(len(self.actuators)):
            values.update({f"act{j}.voltage": voltage, f"act{j}.voltage_rate": voltage_rate,
                           f"act{j}.on": on})
        values.update(loads or {})
        return self.inputs.vector(values)

    def shift_inputs(self, u, elapsed: float) -> np.ndarray:
        """Inputs for a restart ``elapsed`` seconds into a ramp: voltage += voltage_rate * elapsed."""
        u = np.array(u, dtype=float)
        u[self._voltages] += u[self._voltage_rates] * elapsed
        return u

    def is_time_invariant(self, u) -> bool:
        """True if inputs u hold the supply constant (no voltage ramp)."""
        return not np.any(np.asarray(u)[self._voltage_rates])

    def consistent_algebraics(self, x, u, p, t: float = 0.0) -> np.ndarray:
        """Accelerations consistent with state x (the IDAS initial guess that needs no search)."""
        return np.asarray(self.acceleration_function(t, x, u, p)).ravel()

    def dof_index(self, blade: str, node: int, kind: str = "w") -> int:
        """Index in x of a blade DOF's position (its velocity is at + n_dofs)."""
        return self.mesh.dof(blade, node, kind)

    def __repr__(self):
        return (f"SwitchModel(n_elements={self.n_elements}, states={len(self.states)}, "
                f"algebraics={len(self.algebraics)}, inputs={len(self.inputs)}, actuators={len(self.actuators)})")


def _mx_like(*symbols: ca.SX) -> tuple[ca.MX, ...]:
    return tuple(ca.MX.sym(name, s.sparsity()) for name, s in zip("txup", symbols, strict=True))
