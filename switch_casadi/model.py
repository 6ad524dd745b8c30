"""Assembly of the whole switch into one symbolic CasADi model.

The model is built once: drives (drivetrain.py) at chosen nodes, the blade pair (blade.py),
contact and friction (contact.py). Its equations of motion, eq 25, are kept in
semi-explicit DAE form, accelerations ``a`` algebraic and the mass matrix in the residual

    q' = v,   v' = a,   x_drive' = f_drive,   0 = M a + C v + K q - F(q, v, x_drive, u),

which keeps every Jacobian sparse and banded (IDAS); the ODE form solves M a = ... inside
the right-hand side (CVODES). Every other module reaches states, inputs, parameters and
outputs by name; only this module knows their offsets.

Geometry of a throw: both toes sit at 0 at rest (blades unbent, B against its stock rail);
blade A's stock rail is at +stroke. A normal throw moves both toes to +stroke (A closes on
its rail, both blades bent), a reverse throw back to 0 (B closes on its rail).

Energy balance (``powers``: W, integrated as quadratures; ``stored``: J). Eq 25 multiplied by
v', with C = a0 M + a1 K_blades + C_bars (eqs 26-28) and K = K_blades + K_bars:

    d/dt(v'M v/2) + d/dt(q'K_blades q/2 + q'K_bars q/2) = v'F - v'(a0 M + a1 K_blades) v - v'C_bars v,

and v'F splits by load: the drives' F_j v_j (which their own balance, drive_equations, hands
over: it cancels in the sum), the chair friction -sum_e f_e vbar_e (eq 24; the consistent
loads weigh the element's mean velocity, contact.friction_power), each contact (eq 9
corrected, penetration d) -F_c d' = -d/dt(K Phi(d)) - C fade(d) d'^2 with Phi the spring's
potential (contact.contact_potential), and the external loads sum_k F_k v_k. With the drives'
balance: supply + conversion mismatch + external work = every loss + d/dt(every store).
"""

from __future__ import annotations

from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from . import model_cache
from . import parameters as params_mod
from .blade import BLADES, BladeMesh, StretcherBar, check_elements, element_sections
from .contact import contact_damping_power, contact_force, contact_potential, friction_loads, friction_power
from .drivetrain import INPUTS as DRIVE_INPUTS
from .drivetrain import POWERS as DRIVE_POWERS
from .drivetrain import STATES as DRIVE_STATES
from .drivetrain import STORED as DRIVE_STORED
from .drivetrain import Actuator, drive_equations
from .errors import ParameterError
from .parameters import SwitchParameters

# power terms of the whole switch (W, integrated as quadratures) and its stored energies (J)
POWERS = (*DRIVE_POWERS, "friction", "rayleigh_damping", "bar_dampers", "contact_damping", "obstruction_damping",
          "external_work")
STORED = (*DRIVE_STORED, "kinetic_blades", "elastic_blades", "elastic_bars", "contact_springs")
# signals whose level crossings are events, with their first and second time derivatives (event_function)
EVENT_SIGNALS = ("gap_a", "gap_b", "current")
# the expressions a model is made of (SwitchModel._derive), in the order the model cache keeps them
EXPRESSIONS = ("ode", "alg", "mass", "rhs", "stiffness", "powers", "stored", "outputs", "events",
               "deflection_A", "deflection_B")


@dataclass(frozen=True)
class Direction:
    """A throw direction: the blade that closes on its stock rail and what the supervisor watches.

    sign: the drives' ``direction`` input (the relay: +1 normal, -1 reverse); gap: the output
    that is the closing blade's clearance to its rail; obstruction: the parameter that puts an
    obstacle in that gap.
    """

    name: str
    sign: float
    closing: str
    gap: str
    obstruction: str

    @property
    def opposite(self) -> Direction:
        return REVERSE if self is NORMAL else NORMAL


NORMAL = Direction("normal", 1.0, "A", "gap_a", "obstruction_gap")
REVERSE = Direction("reverse", -1.0, "B", "gap_b", "obstruction_gap_b")
DIRECTIONS = {d.name: d for d in (NORMAL, REVERSE)}


def as_direction(spec) -> Direction:
    """A Direction from its name ("normal", "reverse") or itself."""
    if isinstance(spec, Direction):
        return spec
    if spec not in DIRECTIONS:
        raise ParameterError(f"direction = {spec!r} is not allowed; use one of: {', '.join(DIRECTIONS)}")
    return DIRECTIONS[spec]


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
# benchmarks/bench_elements.py (below 1e-10 not measured: 20 assumed; 1e-5 and looser measured before the
# acceleration tolerance floor, which tighter tolerances needed). Finer meshes end in IDA_CONV_FAIL soon after
# the integrator restarts (at the step, or where a call ends). The static and modal analyses take up
# to MAX_ELEMENTS (blade.py).
MESH_LIMITS = ((1e-2, 2000), (1e-3, 1500), (1e-4, 800), (1e-5, 400), (1e-6, 1000), (1e-7, 400), (1e-8, 200),
               (1e-9, 160), (1e-10, 80), (0.0, 20))


def max_elements(rtol: float, atol: float) -> int:
    """The finest mesh a throw integrates at these tolerances (MESH_LIMITS)."""
    tol = min(rtol, atol)
    return next((limit for bound, limit in MESH_LIMITS if tol >= bound), MESH_LIMITS[-1][1])


def check_mesh_for_tolerances(n_elements: int, rtol: float, atol: float) -> None:
    """Refuse, before any work, a simulation on a mesh finer than its tolerances integrate."""
    limit = max_elements(rtol, atol)
    if n_elements > limit:
        looser = [f"{limit_} at rtol = atol = {bound:g}" for bound, limit_ in MESH_LIMITS if limit_ >= n_elements]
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

    failed: tuple[int, ...] = ()        # drives without supply (``variants.FailedDriveModel``)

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
        """The model's expressions, from the on-disk model cache where a model of this structure was built
        before (model_cache.py), else derived here and stored there; names and units beside them."""
        mesh, n_act = self.mesh, len(self.actuators)
        pnames = params_mod.names()
        self.parameters = Names(pnames, [row["unit"] for row in params_mod.describe()])
        self.powers = Names(POWERS, ["W"] * len(POWERS))
        self.stored = Names(STORED, ["J"] * len(STORED))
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
        self.t, self.x, self.z, self.u, self.p = self._symbols()
        self.cache_key = model_cache.structure_key(self._structure())
        expressions, outputs, digest = model_cache.expressions("switch_model", self.cache_key,
                                                               (self.t, self.x, self.z, self.u, self.p), self._derive)
        # what the model's functions compute: its expressions' content and the code (_functions) combining them
        self.functions_digest = model_cache.structure_key(digest, ("model.py",))
        (self._ode, self._alg, self._M, self._rhs, self._K, self._powers, self._stored, self._y,
         self._events, deflection_a, deflection_b) = (expressions[name] for name in EXPRESSIONS)
        self._deflection = {"A": deflection_a, "B": deflection_b}
        self.outputs = Names(*outputs)
        # outputs that are a state as it is (toe positions, current, ...): read, never evaluated
        state_of = {self.x[i].element_hash(): i for i in range(self.x.numel())}
        self.output_states = {name: state_of[self._y[k].element_hash()] for k, name in enumerate(self.outputs)
                              if self._y[k].is_symbolic() and self._y[k].element_hash() in state_of}
        self.event_signals = Names(EVENT_SIGNALS, [self.outputs.units[name] for name in EVENT_SIGNALS])
        self._functions()

    def _structure(self) -> str:
        """What the expressions depend on besides this package's code: the model's class (a subclass
        outside the package by its module's text), the mesh, the drives and which have failed, the load
        points, the parameters' names (their values are symbolic inputs, not part of the expressions)
        and the names of the energy terms and event signals as this module holds them (a test may
        change them)."""
        cls = type(self)
        foreign = "" if cls.__module__.startswith(__package__ + ".") else model_cache.source_digest(cls)
        return repr((f"{cls.__module__}.{cls.__qualname__}", foreign, self.failed, self.n_elements, self.mesh.bars,
                     self.mesh.tapered, self.actuators, self.load_points, params_mod.names(), POWERS, STORED,
                     EVENT_SIGNALS))

    def _symbols(self) -> tuple[ca.SX, ...]:
        """Fresh symbols (t, x, z, u, p): x = (q, v, drive states), z = the accelerations a."""
        n, n_act = self.mesh.n_dofs, len(self.actuators)
        q, v = ca.SX.sym("q", n), ca.SX.sym("v", n)
        xd = ca.SX.sym("xd", len(DRIVE_STATES) * n_act)
        u = ca.SX.sym("u", len(DRIVE_INPUTS) * n_act + len(self.load_points))
        return ca.SX.sym("t"), ca.vertcat(q, v, xd), ca.SX.sym("a", n), u, ca.SX.sym("p", len(params_mod.names()))

    def _derive(self) -> tuple[dict, list[list[str]]]:
        """The model's expressions (EXPRESSIONS) in its own symbols, and the outputs' names and units."""
        mesh = self.mesh
        n = mesh.n_dofs
        t, x, a, u, p = self.t, self.x, self.z, self.u, self.p
        q, v, xd = x[:n], x[n:2 * n], x[2 * n:]
        pv = SimpleNamespace(**{name: p[i] for i, name in enumerate(self.parameters)})

        M, K_blades, K_bars, C_bars = mesh.matrices(pv)
        K = K_blades + K_bars
        C = pv.a0 * M + pv.a1 * K_blades + C_bars                      # eq 26 (+ bar dampers)

        loads = [0] * n
        drives = []
        n_act = len(self.actuators)
        for j, act in enumerate(self.actuators):
            i_dof = mesh.dof(act.blade, act.node)
            xs = xd[len(DRIVE_STATES) * j: len(DRIVE_STATES) * (j + 1)]
            us = u[len(DRIVE_INPUTS) * j: len(DRIVE_INPUTS) * (j + 1)]
            drives.append(drive_equations(pv, xs, us, t, q[i_dof], v[i_dof]))
            loads[i_dof] += drives[-1].force
        external = 0
        for k, (blade, node) in enumerate(self.load_points):
            i_dof = mesh.dof(blade, node)
            loads[i_dof] += u[len(DRIVE_INPUTS) * n_act + k]
            external += u[len(DRIVE_INPUTS) * n_act + k] * v[i_dof]

        toe = {b: mesh.dof(b, self.n_elements) for b in BLADES}
        rails = _rail_contacts(pv, q[toe["A"]], v[toe["A"]], q[toe["B"]], v[toe["B"]])
        loads[toe["A"]] -= rails.force_a + rails.obstruction_a
        loads[toe["B"]] += rails.force_b + rails.obstruction_b
        for blade in BLADES:
            for i, f in friction_loads(pv, mesh, blade, v).items():
                loads[i] += f
        F = ca.vertcat(*loads)

        residual = ca.mtimes(M, a) + ca.mtimes(C, v) + ca.mtimes(K, q) - F  # eq 25
        out = {"ode": ca.vertcat(v, a, *[d.derivatives for d in drives]), "alg": residual,
               "mass": M, "rhs": F - ca.mtimes(C, v) - ca.mtimes(K, q), "stiffness": K}

        # the energy balance (module docstring): the drives' terms, then the blades'
        powers = {name: sum(d.powers[name] for d in drives) for name in DRIVE_POWERS}
        powers.update(friction=sum(friction_power(pv, mesh, blade, v) for blade in BLADES),
                      rayleigh_damping=_rayleigh_power(pv, mesh, v),
                      bar_dampers=ca.bilin(C_bars, v, v), contact_damping=rails.damping,
                      obstruction_damping=rails.obstruction_damping, external_work=external)
        stored = {name: sum(d.stored[name] for d in drives) for name in DRIVE_STORED}
        stored.update(kinetic_blades=ca.bilin(M, v, v) / 2, elastic_blades=ca.bilin(K_blades, q, q) / 2,
                      elastic_bars=ca.bilin(K_bars, q, q) / 2, contact_springs=rails.potential)
        out["powers"] = ca.vertcat(*[powers[name] for name in POWERS])
        out["stored"] = ca.vertcat(*[stored[name] for name in STORED])

        currents = [xd[len(DRIVE_STATES) * j] for j in range(n_act)]
        # the supply the machine is fed, as a logger at its terminals records it: a supplied drive's
        fed = next((j for j in range(n_act) if j not in self.failed), 0)
        forces = [d.force for d in drives]
        outputs = [
            ("toe_a", "m", q[toe["A"]]), ("toe_b", "m", q[toe["B"]]),
            ("toe_a_velocity", "m/s", v[toe["A"]]), ("toe_b_velocity", "m/s", v[toe["B"]]),
            ("gap_a", "m", pv.stroke - q[toe["A"]]), ("gap_b", "m", q[toe["B"]]),
            ("current", "A", sum(currents)),
            ("supply_voltage", "V", drives[fed].supply),
            ("motor_speed", "rad/s", xd[1]),
            ("actuator_force", "N", sum(forces)),
            ("power", "W", powers["supply"]),
            ("contact_force_a", "N", rails.force_a), ("contact_force_b", "N", rails.force_b),
            ("obstruction_force", "N", rails.obstruction_a + rails.obstruction_b),
            ("penetration_a", "m", rails.penetration_a), ("penetration_b", "m", rails.penetration_b),
        ]
        if n_act > 1:
            outputs += [(f"act{j}.force", "N", f) for j, f in enumerate(forces)]
        out["outputs"] = ca.vertcat(*[o[2] for o in outputs])
        by_name = {name: expr for name, _, expr in outputs}
        out["events"] = ca.vertcat(*[by_name[name] for name in EVENT_SIGNALS])
        for b in BLADES:
            out[f"deflection_{b}"] = ca.vertcat(0, *[q[mesh.dof(b, k)] for k in range(1, self.n_elements + 1)])
        return out, [[o[0] for o in outputs], [o[1] for o in outputs]]

    def _functions(self):
        t, x, z, u, p = self.t, self.x, self.z, self.u, self.p
        self.dae_function = ca.Function("switch_dae", [t, x, z, u, p], [self._ode, self._alg],
                                        ["t", "x", "z", "u", "p"], ["ode", "alg"])
        self.output_function = ca.Function("switch_outputs", [t, x, z, u, p], [self._y],
                                           ["t", "x", "z", "u", "p"], ["y"])
        self.power_function = ca.Function("switch_powers", [t, x, z, u, p], [self._powers],
                                          ["t", "x", "z", "u", "p"], ["powers"])
        self.stored_energy_function = ca.Function("switch_stored", [x, p], [self._stored], ["x", "p"], ["stored"])
        self.event_function = self._event_function()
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
        self._stiffness = ca.Function("stiffness", [p], [self._K])

    def _event_function(self) -> ca.Function:
        """(y, y', y'') of the EVENT_SIGNALS along the solution: y' = y_x x' + y_t exactly (x' is the
        DAE's right-hand side, its accelerations the algebraic variables), and y'' the same way
        from y', which depends on no acceleration (a gap's rate is a velocity, a current's rate
        eq 1)."""
        t, x, z, u, p = self.t, self.x, self.z, self.u, self.p
        y = self._events
        rate = ca.mtimes(ca.jacobian(y, x), self._ode) + ca.jacobian(y, t)
        if ca.depends_on(rate, z):
            raise ValueError("an event signal's rate depends on the accelerations")
        curvature = ca.mtimes(ca.jacobian(rate, x), self._ode) + ca.jacobian(rate, t)
        return ca.Function("switch_events", [t, x, z, u, p], [y, rate, curvature], ["t", "x", "z", "u", "p"],
                           ["y", "rate", "curvature"])

    # ------------------------------------------------------------------ use
    def dae(self, quadratures: bool = False) -> dict:
        """Semi-explicit DAE for ``casadi.integrator(..., 'idas', dae, ...)`` (SX, sparse); with
        quadratures, the power terms (``powers``) as ``quad``: qf is then each energy term in J."""
        out = {"t": self.t, "x": self.x, "z": self.z, "u": self.u, "p": self.p,
               "ode": self._ode, "alg": self._alg}
        if quadratures:
            out["quad"] = self._powers
        return out

    def ode(self, quadratures: bool = False) -> dict:
        """ODE form (M solved inside the right-hand side) for CVODES (MX); quadratures as in dae()."""
        t, x, u, p = _mx_like(self.t, self.x, self.u, self.p)
        out = {"t": t, "x": x, "u": u, "p": p, "ode": self.ode_function(t, x, u, p)}
        if quadratures:   # the powers depend on no acceleration
            out["quad"] = self.power_function(t, x, ca.MX.zeros(self.z.sparsity()), u, p)
        return out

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
        """The unstressed blades at x = 0, blade B touching its stock rail: an exact equilibrium (the
        reverse end position with no preload)."""
        return np.zeros(len(self.states))

    def end_state(self, direction: str | Direction = "normal", params: SwitchParameters | None = None,
                  preload: float = 0.0) -> np.ndarray:
        """The switch held at the end of a throw in ``direction``: a state a throw can start from.

        The closing blade rests on its stock rail with contact force ``preload`` (N; 0: just
        touching), the drive at rest with every nut at the same travel (identical drives on one
        supply turn alike), and the blades bent as the static equilibrium K q = K_b (x_nut - q) +
        contact gives with the spring-damper stretcher bars at no extension: their dampers (b_bar)
        relax an extension only over b_bar/k_bar (1000 s with the defaults), so over a throw they
        carry the bars' force like rigid links and the opening blade follows the closing one. The
        screw lock holds the state (it creeps back at the lock's rate: quasi-static).
        end_state("reverse") with no preload is rest_state(); a throw's own end is
        ``SimulationResult.final_state``.
        """
        d = as_direction(direction)
        params = self.params if params is None else params
        if not (isinstance(preload, int | float) and np.isfinite(preload) and preload >= 0):
            raise ParameterError(f"preload = {preload!r} N must be a number >= 0")
        if getattr(params, d.obstruction) > 0:
            raise ParameterError(f"{d.obstruction} = {getattr(params, d.obstruction)} m puts an obstacle where "
                                 f"blade {d.closing} is held at the {d.name} end; an obstruction sits in the open "
                                 "blade's gap")
        n, mesh = self.mesh.n_dofs, self.mesh
        bars = [bar.node for bar in mesh.bars if not bar.rigid]
        kkt = np.zeros((n + len(bars), n + len(bars)))
        kkt[:n, :n] = np.array(self._stiffness(self.parameter_vector(params)))
        for k, node in enumerate(bars):   # the bars as links: q_A - q_B = 0 at their nodes
            for blade, sign in (("A", 1.0), ("B", -1.0)):
                kkt[n + k, mesh.dof(blade, node)] = kkt[mesh.dof(blade, node), n + k] = sign
        pull, push = np.zeros(n + len(bars)), np.zeros(n + len(bars))
        for act in self.actuators:
            i = mesh.dof(act.blade, act.node)
            kkt[i, i] += params.K_b
            pull[i] += params.K_b
        toe = mesh.dof(d.closing, self.n_elements)
        push[toe] = -d.sign * preload                # the rail pushes the closing toe back
        per_travel, fixed = (np.linalg.solve(kkt, f)[:n] for f in (pull, push))
        penetration = _penetration(preload, params.K_r, params.contact_smoothing)
        target = params.stroke + penetration if d is NORMAL else -penetration
        travel = (target - fixed[toe]) / per_travel[toe]
        x = self.rest_state()
        x[:n] = travel * per_travel + fixed
        for j in range(len(self.actuators)):
            x[self.states.index(f"act{j}.x_nut")] = travel
        return x

    def input_vector(self, voltage: float = 0.0, voltage_rate: float = 0.0, on: float = 1.0,
                     loads: dict[str, float] | None = None, direction: float = 1.0) -> np.ndarray:
        """Inputs with every drive given the same supply; loads: {"F_A20": 100.0, ...}.

        direction: the relay of every drive, +1 (or "normal") or -1 ("reverse"): the armature sees
        direction * voltage, and the screw lock holds against rotation opposite to it.
        """
        sign = as_direction(direction).sign if isinstance(direction, str | Direction) else float(direction)
        if sign not in (1.0, -1.0):
            raise ParameterError(f"direction = {direction!r}: use +1, -1, 'normal' or 'reverse'")
        values = {}
        for j in range(len(self.actuators)):
            values.update({f"act{j}.voltage": voltage, f"act{j}.voltage_rate": voltage_rate,
                           f"act{j}.on": on, f"act{j}.direction": sign})
        values.update(loads or {})
        return self.inputs.vector(values)

    def shift_inputs(self, u: np.ndarray, elapsed: float) -> np.ndarray:
        """Inputs for a restart ``elapsed`` seconds into a ramp: voltage += voltage_rate * elapsed."""
        u = np.array(u, dtype=float)
        u[self._voltages] += u[self._voltage_rates] * elapsed
        return u

    def is_time_invariant(self, u: np.ndarray) -> bool:
        """True if inputs u hold the supply constant (no voltage ramp)."""
        return not np.any(np.asarray(u)[self._voltage_rates])

    def consistent_algebraics(self, x: np.ndarray, u: np.ndarray, p: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Accelerations consistent with state x (the IDAS initial guess that needs no search)."""
        return np.asarray(self.acceleration_function(t, x, u, p)).ravel()

    def dof_index(self, blade: str, node: int, kind: str = "w") -> int:
        """Index in x of a blade DOF's position (its velocity is at + n_dofs)."""
        return self.mesh.dof(blade, node, kind)

    def __repr__(self):
        return (f"SwitchModel(n_elements={self.n_elements}, states={len(self.states)}, "
                f"algebraics={len(self.algebraics)}, inputs={len(self.inputs)}, actuators={len(self.actuators)})")



def _rail_contacts(p, q_a, v_a, q_b, v_b) -> SimpleNamespace:
    """The toes on their stock rails and on obstacles in their gaps (eq 9 corrected): the forces
    (>= 0, pushing the toe away), penetrations, the dampers' power and the springs' energy.

    Blade A's rail is at +stroke, B's at 0; an obstacle obstruction_gap before A's rail, or
    obstruction_gap_b before B's (0: none), is a stiff contact K_obstruction with the rail's damping.
    """
    pen_a, pen_b = q_a - p.stroke, -q_b
    force_a = contact_force(pen_a, v_a, p.K_r, p.C_r, p.contact_smoothing)
    force_b = contact_force(pen_b, -v_b, p.K_r, p.C_r, p.contact_smoothing)
    obs_a, obs_b = q_a - (p.stroke - p.obstruction_gap), p.obstruction_gap_b - q_b
    on_a, on_b = p.obstruction_gap > 0, p.obstruction_gap_b > 0
    w = p.contact_smoothing
    return SimpleNamespace(
        penetration_a=pen_a, penetration_b=pen_b, force_a=force_a, force_b=force_b,
        obstruction_a=ca.if_else(on_a, contact_force(obs_a, v_a, p.K_obstruction, p.C_r, w), 0),
        obstruction_b=ca.if_else(on_b, contact_force(obs_b, -v_b, p.K_obstruction, p.C_r, w), 0),
        damping=contact_damping_power(pen_a, v_a, p.C_r, w) + contact_damping_power(pen_b, v_b, p.C_r, w),
        obstruction_damping=(ca.if_else(on_a, contact_damping_power(obs_a, v_a, p.C_r, w), 0)
                             + ca.if_else(on_b, contact_damping_power(obs_b, v_b, p.C_r, w), 0)),
        potential=(contact_potential(pen_a, p.K_r, w) + contact_potential(pen_b, p.K_r, w)
                   + ca.if_else(on_a, contact_potential(obs_a, p.K_obstruction, w), 0)
                   + ca.if_else(on_b, contact_potential(obs_b, p.K_obstruction, w), 0)))


def _rayleigh_power(p, mesh, v):
    """Power of the blades' Rayleigh damping (eq 26), v'(a0 M + a1 K_blades) v, summed element by element.

    In the coordinates (w1, t1, w2, t2) = (w1, le phi1, w2, le phi2) an element's consistent mass
    and stiffness (eqs 18-19) are rhoA le/420 and EI/le^3 times constant matrices, whose quadratic
    forms (_mass_form, _stiffness_form) take a few products each: cheaper than the assembled
    forms' product per matrix entry (this power is integrated at every solver step).
    """
    le = p.length / mesh.n_elements
    mass_factor, stiffness_factor = p.a0 * le / 420, p.a1 / le**3   # common to every element
    total = 0
    for blade in mesh.blades:
        for e, (EI, rhoA, _) in enumerate(element_sections(p, mesh.n_elements, mesh.tapered)):
            w1, phi1, w2, phi2 = (0 if i is None else v[i] for i in mesh.element_dofs(blade, e))
            w = (w1, le * phi1, w2, le * phi2)
            total += mass_factor * rhoA * _mass_form(*w) + stiffness_factor * EI * _stiffness_form(*w)
    return total


def _mass_form(w1, t1, w2, t2):
    """w' M w of eq 19's matrix (156, 22, 54, -13; 4, 13, -3; 156, -22; 4) in (w1, t1, w2, t2): with
    s = w1 + w2, d = w1 - w2, g = t1 + t2, r = t1 - t2 it splits into the symmetric and the
    antisymmetric motion, 105 s^2 + 35 s r + 3.5 r^2 + 51 d^2 + 9 d g + 0.5 g^2."""
    s, d, g, r = w1 + w2, w1 - w2, t1 + t2, t1 - t2
    return 105 * s * s + 35 * s * r + 3.5 * r * r + 51 * d * d + 9 * d * g + 0.5 * g * g


def _stiffness_form(w1, t1, w2, t2):
    """w' K w of eq 18's matrix (12, 6, -12, 6; 4, -6, 2; 12, -6; 4) in (w1, t1, w2, t2): the bending
    energy of the element's two strain modes, 3 (2 (w1 - w2) + t1 + t2)^2 + (t1 - t2)^2."""
    a = 2 * (w1 - w2) + t1 + t2
    return 3 * a * a + (t1 - t2) ** 2


def _penetration(force: float, stiffness: float, width: float) -> float:
    """The penetration at which the contact spring carries ``force`` (the inverse of contact_spring)."""
    d_full = force / stiffness + width / 2        # K (d - w/2) = force, valid for d >= w
    return d_full if d_full >= width else float(np.sqrt(2 * width * force / stiffness))


def _mx_like(*symbols: ca.SX) -> tuple[ca.MX, ...]:
    return tuple(ca.MX.sym(name, s.sparsity()) for name, s in zip("txup", symbols, strict=True))
