"""The linear model against the nonlinear one: a small voltage step about an operating point.

Both start at the operating point; the nonlinear response is the difference of two IDAS runs
of the full model (with and without the step), so the operating point's own drift along a
throw cancels; the linear response is that of linearise() to the same step. The reported
error is max |y_nonlinear - y_linear| / max |y_nonlinear| per output.
"""

from __future__ import annotations

import control as ct
import numpy as np

from ..integrate import Integrator
from .linearise import linearise, signal_name


def step_validation(model, op, step: float = 1.0, t_end: float = 0.5, n: int = 100,
                    outputs=("toe_a", "current"), friction: str | None = None) -> dict:
    """Responses of the nonlinear and the linear model to a ``step`` (V) on act0.voltage at t = 0."""
    t = np.linspace(0.0, t_end, n + 1)
    integ = Integrator(model, "idas", rtol=1e-9, atol=1e-9)
    du = model.inputs.vector({"act0.voltage": step})
    y = [_run(model, integ, op, op.u + d, t_end, n, outputs) for d in (du, 0 * du)]
    nonlinear = y[0] - y[1]
    sys = linearise(model, op, ("act0.voltage",), outputs, form="dae", friction=friction)
    linear = ct.forced_response(sys, t, np.full_like(t, step)).outputs.reshape(len(outputs), -1)
    errors = {name: float(np.max(np.abs(nonlinear[k] - linear[k])) / np.max(np.abs(nonlinear[k])))
              for k, name in enumerate(outputs)}
    return {"t": t, "nonlinear": dict(zip(map(signal_name, outputs), nonlinear, strict=True)),
            "linear": dict(zip(map(signal_name, outputs), linear, strict=True)), "errors": errors,
            "max_error": max(errors.values()), "step_V": step, "friction": friction or op.friction}


def _run(model, integ, op, u, t_end, n, outputs):
    X, Z = integ.run(op.x, model.consistent_algebraics(op.x, u, op.p), u, op.p, 0.0, t_end, n)
    X, Z = np.vstack([op.x, X]), np.vstack([op.z, Z])
    Y = np.asarray(model.output_function(np.zeros((1, n + 1)), X.T, Z.T, u, op.p))
    rows = [Y[model.outputs.index(o)] if o in model.outputs else X[:, model.states.index(o)] for o in outputs]
    return np.array(rows)
