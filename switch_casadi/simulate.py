"""Simulate a throw: the supply profile, the supervisor's cut-off, and SUNDIALS in between.

The throw is integrated piece by piece: each linear piece of the supply profile with the
motor on, then, from the cut-off, the rest with the motor off. Within each piece inputs are
constant, so the integrator never restarts inside it; at every discontinuity (voltage step,
cut-off) it restarts from the exact state there.
"""

from __future__ import annotations

import time

import numpy as np

from .errors import ParameterError
from .integrate import Integrator, sample_evaluator
from .parameters import SwitchParameters
from .result import SimulationResult
from .supervisor import Supervisor, as_profile


class _Trace:
    """The samples of a run so far: times, states, algebraics, inputs (inputs at piece start)."""

    def __init__(self, t0, x0, z0, u0, t_piece):
        self.t, self.X, self.Z, self.U, self.T0 = [np.array([t0])], [x0[None]], [z0[None]], [u0[None]], [[t_piece]]

    def add(self, t, X, Z, u, t_piece):
        if len(t):
            self.t.append(np.asarray(t))
            self.X.append(X)
            self.Z.append(Z)
            self.U.append(np.tile(u, (len(t), 1)))
            self.T0.append([t_piece] * len(t))

    @property
    def last(self):
        return self.t[-1][-1], self.X[-1][-1], self.Z[-1][-1]

    def arrays(self):
        return (np.concatenate(self.t), np.vstack(self.X), np.vstack(self.Z), np.vstack(self.U),
                np.concatenate([np.asarray(a, dtype=float) for a in self.T0]))


def simulate(model, voltage=120.0, t_step: float = 1.0, t_end: float = 6.0, dt: float = 1e-3,
             solver: str = "idas", params: SwitchParameters | None = None, rtol: float = 1e-6,
             atol: float = 1e-6, integrator: Integrator | None = None, supervise: bool = True) -> SimulationResult:
    """Simulate a throw from rest and return its named signals on the output grid.

    voltage: a number (a step to that voltage at t_step), a VoltageProfile, knots [(t, V), ...]
    or a function of time. params: parameter values for this run (default: the model's), with
    no rebuild. integrator: reuse one across runs (its integrators are cached). supervise: apply
    the cut-off logic (False keeps the motor on whatever happens).
    """
    _check_times(t_step, t_end, dt)
    params = model.params if params is None else params
    if not isinstance(params, SwitchParameters):
        raise ParameterError(f"params must be a SwitchParameters, got {type(params).__name__}")
    profile = as_profile(voltage, t_step, t_end, dt)
    integ = integrator or Integrator(model, solver, rtol, atol)
    if integ.model is not model:
        raise ParameterError("integrator was built for another model")
    p = model.parameter_vector(params)
    supervisor = Supervisor(params, profile)

    wall = time.perf_counter()
    x0 = model.rest_state()
    u0 = model.input_vector(profile.value_right(0.0))
    trace = _Trace(0.0, x0, integ.consistent_algebraics(x0, u0, p), u0, 0.0)
    off = None
    for a, b, v0, slope in profile.pieces(0.0, t_end):
        u = model.input_vector(v0, slope)
        off = _run_piece(model, integ, trace, supervisor, supervise, u, p, a, b, dt)
        if off is not None:
            break
    if off is not None:
        supervisor.events.motor_off_at, supervisor.events.off_reason = off
        if off[0] < t_end:   # motor off: the toe may still coast to the rail, so closure is still watched
            _run_piece(model, integ, trace, supervisor, False, model.input_vector(0.0, 0.0, on=0.0), p,
                       off[0], t_end, dt)
    wall = time.perf_counter() - wall
    return SimulationResult.from_run(model, *trace.arrays(), p, params, supervisor.events, integ, wall,
                                     profile.description)


def _run_piece(model, integ, trace, supervisor, supervise, u, p, a, b, dt):
    """Integrate [a, b] with inputs u (one linear piece of the supply), recording closure and
    detection; if supervise, stop at the supervisor's cut-off and return (time, reason)."""
    watched = (model.outputs.index("gap_a"), model.outputs.index("current"))
    t_last, x, _ = trace.last
    z = integ.consistent_algebraics(x, u, p, t_last - a)
    outputs = sample_evaluator(model, "output_function", (True, True, True, False, False), rows=watched)
    y_last = outputs([t_last - a], x, z, u, p)[0][:, 0]
    for t, X, Z in integ.chunks(x, z, u, p, a, b, dt):
        Y = outputs(t - a, X, Z, u, p)[0]   # rows: gap_a, current
        samples = (np.r_[t_last, t], np.r_[y_last[0], Y[0]], np.r_[y_last[1], Y[1]])
        off = supervisor.observe(*samples) if supervise else supervisor.record(*samples[:2])
        if off is None:
            trace.add(t, X, Z, u, a)
            t_last, y_last = t[-1], Y[:, -1]
            continue
        keep = t < off[0] - 1e-12
        trace.add(t[keep], X[keep], Z[keep], u, a)
        t_prev, x_prev, z_prev = trace.last
        if off[0] - t_prev > 1e-12:
            Xc, Zc = integ.run(x_prev, z_prev, model.shift_inputs(u, t_prev - a), p, t_prev, off[0], 1)
            trace.add([off[0]], Xc, Zc, u, a)
        return off
    return None


def _check_times(t_step, t_end, dt):
    for name, value in (("t_step", t_step), ("t_end", t_end), ("dt", dt)):
        if isinstance(value, bool) or not isinstance(value, int | float) or not np.isfinite(value):
            raise ParameterError(f"{name} = {value!r} must be a finite number of seconds")
    if t_end <= 0:
        raise ParameterError(f"t_end = {t_end!r} s must be > 0")
    if t_step < 0:
        raise ParameterError(f"t_step = {t_step!r} s must be >= 0")
    if not 1e-6 <= dt <= t_end:
        raise ParameterError(f"dt = {dt!r} s must lie in [1e-6, t_end = {t_end}]")
