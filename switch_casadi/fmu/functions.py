"""The CasADi functions an FMU of the plant is generated from, in ODE form with a factored mass matrix.

The model's DAE (model.py) is ``x' = f(t, x, a, u, p), 0 = M(p) a - r(t, x, u, p)``: the mass
matrix depends on the parameters alone. An FMU for model exchange hands its importer an ODE, so
the accelerations are solved for,

    M(p) = P^T L D L^T P   (sparse LDL^T, a symbolic factorisation of M's pattern),
    a = M^-1 r             (two triangular solves and a diagonal scaling),

with the factorisation a function of p only, evaluated once per change of parameters, and the
solve inside the derivatives. Both are SX expressions, so CasADi generates them as flat C, with
common subexpressions merged first (casadi.cse: the element matrices' parameter terms repeat),
which shrinks the C and its compile time; no equation of the model is written again: M and r are
read off the model's own residual (M as its Jacobian in a, r as minus the residual at a = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from ..errors import ParameterError

PREFIX = "switch_plant"   # the FMU's model identifier and the prefix of its generated C functions


@dataclass(frozen=True)
class PlantFunctions:
    """The generated functions and what the FMU's description needs to know of them.

    mass(p) -> (D, LT): the LDL^T factors of M (D the diagonal, LT the strict upper factor);
    derivatives(t, x, u, p, D, LT) -> dx: the ODE right-hand side;
    outputs(t, x, u, p, D, LT) -> y: the model's outputs;
    energy(t, x, u, p, D, LT) -> e: the energy balance's power terms (model.powers), then its stored
    energies (model.stored), apart from the outputs so that the supervisor's frequent reads of y
    do not pay for them;
    directional(t, x, u, p, D, LT, seed_x, seed_u) -> (d dx, d y, d e): forward-mode derivatives along a seed.
    derivative_dependencies / output_dependencies / energy_dependencies: for each row, the columns of
    [x; u] it depends on.
    """

    mass: ca.Function
    derivatives: ca.Function
    outputs: ca.Function
    energy: ca.Function
    directional: ca.Function
    derivative_dependencies: list[list[int]]
    output_dependencies: list[list[int]]
    energy_dependencies: list[list[int]]

    def all(self) -> tuple[ca.Function, ...]:
        return self.mass, self.derivatives, self.outputs, self.energy, self.directional


def plant_functions(model) -> PlantFunctions:
    """The ODE form of ``model`` with its mass matrix factored once per parameter set."""
    t, x, z, u, p = model.t, model.x, model.z, model.u, model.p
    ode, alg = model.dae_function(t, x, z, u, p)
    mass = ca.jacobian(alg, z)
    if any(ca.depends_on(mass, s) for s in (t, x, z, u)):
        raise ParameterError("the model's mass matrix depends on the state or the inputs; the FMU needs it "
                             "to depend on the parameters only")
    residual_at_rest = ca.substitute(alg, z, ca.SX.zeros(z.shape))
    D_expr, LT_expr, order = ca.ldl(mass, False)   # natural order: the blade-interleaved band has no fill
    D, LT = ca.SX.sym("D", D_expr.sparsity()), ca.SX.sym("LT", LT_expr.sparsity())
    a = ca.ldl_solve(-residual_at_rest, D, LT, order)
    dx = ca.substitute(ode, z, a)
    y = ca.substitute(model.output_function(t, x, z, u, p), z, a)
    e = ca.substitute(ca.vertcat(model.power_function(t, x, z, u, p), model.stored_energy_function(x, p)), z, a)
    seed_x, seed_u = ca.SX.sym("seed_x", x.shape), ca.SX.sym("seed_u", u.shape)
    known = ca.vertcat(x, u)
    seed = ca.vertcat(seed_x, seed_u)
    args, names = [t, x, u, p, D, LT], ["t", "x", "u", "p", "D", "LT"]
    return PlantFunctions(
        mass=_generated("mass", [p], [D_expr, LT_expr], ["p"], ["D", "LT"]),
        derivatives=_generated("derivatives", args, [dx], names, ["dx"]),
        outputs=_generated("outputs", args, [y], names, ["y"]),
        energy=_generated("energy", args, [e], names, ["e"]),
        directional=_generated("directional", [*args, seed_x, seed_u],
                               [ca.jtimes(dx, known, seed), ca.jtimes(y, known, seed), ca.jtimes(e, known, seed)],
                               [*names, "seed_x", "seed_u"], ["d_dx", "d_y", "d_e"]),
        derivative_dependencies=_dependencies(dx, known),
        output_dependencies=_dependencies(y, known),
        energy_dependencies=_dependencies(e, known),
    )


def _generated(name: str, inputs, outputs, input_names, output_names) -> ca.Function:
    """switch_plant_<name>: a Function of the outputs with their common subexpressions merged."""
    return ca.Function(f"{PREFIX}_{name}", inputs, ca.cse(list(outputs)), input_names, output_names)


def _dependencies(expr: ca.SX, known: ca.SX) -> list[list[int]]:
    """For each row of expr, the entries of ``known`` it depends on (structurally), in ascending order."""
    rows, cols = ca.jacobian(expr, known).sparsity().get_triplet()
    out: list[list[int]] = [[] for _ in range(expr.numel())]
    for r, c in sorted(zip(rows, cols, strict=True)):
        out[r].append(c)
    return out
