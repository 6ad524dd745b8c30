"""Simulate a throw: the supply profile, the supervisor's cut-off, and SUNDIALS in between.

The throw is integrated piece by piece: each linear piece of the supply profile with the
motor on, then, from the cut-off, the rest with the motor off. Within each piece inputs are
constant, so the integrator never restarts inside it but where a call ends; the supervisor
sizes those calls (its horizon: a predicted cut-off) so that little is computed past the
cut-off with the motor wrongly on. At every discontinuity (voltage step, cut-off) the
integrator restarts from the exact state there. The samples go straight into arrays
allocated once for the whole grid (_Trace).
"""

from __future__ import annotations

import os
import time

import numpy as np

from .errors import ParameterError
from .integrate import CALL_STEP, Integrator, sample_evaluator
from .model import check_mesh_for_tolerances
from .parameters import SwitchParameters, real_scalar
from .result import SimulationResult
from .supervisor import Supervisor, as_profile


class _Trace:
    """The samples of a run: times, states, algebraics, inputs and piece start times, in arrays
    allocated once for the whole grid and written in place by the integrator (no stacking)."""

    def __init__(self, model, rows: int):
        self.t, self.T0 = np.empty(rows), np.empty(rows)
        self.X, self.Z = np.empty((rows, len(model.states))), np.empty((rows, len(model.algebraics)))
        self.U = np.empty((rows, len(model.inputs)))
        self.n = 0

    def space(self, rows: int):
        """Writable (X, Z) views of the next rows (kept only once commit()ted)."""
        if self.n + rows > len(self.t):
            self._grow(self.n + rows)
        return self.X[self.n:self.n + rows], self.Z[self.n:self.n + rows]

    def commit(self, t, u, t_piece):
        """Keep the first len(t) rows written since the last commit, at times t with inputs u."""
        rows = slice(self.n, self.n + len(t))
        self.t[rows], self.U[rows], self.T0[rows] = t, u, t_piece
        self.n += len(t)

    def add(self, t, x, z, u, t_piece):
        X, Z = self.space(1)
        X[0], Z[0] = x, z
        self.commit([t], u, t_piece)

    def _grow(self, rows: int):
        rows = max(rows, len(self.t) + len(self.t) // 2)
        for name in ("t", "T0", "X", "Z", "U"):
            old = getattr(self, name)
            new = np.empty((rows, *old.shape[1:]))
            new[:self.n] = old[:self.n]
            setattr(self, name, new)

    @property
    def last(self):
        return self.t[self.n - 1], self.X[self.n - 1], self.Z[self.n - 1]

    def arrays(self):
        n = self.n
        return self.t[:n], self.X[:n], self.Z[:n], self.U[:n], self.T0[:n]


def simulate(model, voltage=120.0, t_step: float = 1.0, t_end: float = 6.0, dt: float = 1e-3,
             solver: str = "idas", params: SwitchParameters | None = None, rtol: float = 1e-6,
             atol: float = 1e-6, integrator: Integrator | None = None, supervise: bool = True) -> SimulationResult:
    """Simulate a throw from rest and return its named signals on the output grid.

    voltage: a number (a step to that voltage at t_step), a VoltageProfile, knots [(t, V), ...]
    or a function of time. params: parameter values for this run (default: the model's), with
    no rebuild. integrator: reuse one across runs (its integrators are cached). supervise: apply
    the cut-off logic (False keeps the motor on whatever happens).
    """
    t_step, t_end, dt = _check_times(t_step, t_end, dt)
    _check_memory(model, t_end, dt)
    params = model.params if params is None else params
    if not isinstance(params, SwitchParameters):
        raise ParameterError(f"params must be a SwitchParameters, got {type(params).__name__}")
    profile = as_profile(voltage, t_step, t_end, dt)
    integ = integrator or Integrator(model, solver, rtol, atol)
    if integ.model is not model:
        raise ParameterError("integrator was built for another model")
    check_mesh_for_tolerances(model.n_elements, integ.rtol, integ.atol)
    p = model.parameter_vector(params)
    supervisor = Supervisor(params, profile)

    wall = time.perf_counter()
    x0 = model.rest_state()
    u0 = model.input_vector(profile.value_right(0.0))
    # room for every grid sample, the events between them, and one call's samples past the end
    trace = _Trace(model, int(np.ceil(t_end / dt)) + 8 + CALL_STEP)
    trace.add(0.0, x0, integ.consistent_algebraics(x0, u0, p), u0, 0.0)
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
    horizon = supervisor.horizon if supervise else None
    for t, X, Z in integ.chunks(x, z, u, p, a, b, dt, space=trace.space, horizon=horizon):
        Y = outputs(t - a, X, Z, u, p)[0]   # rows: gap_a, current
        samples = (np.concatenate(([t_last], t)), np.concatenate(([y_last[0]], Y[0])),
                   np.concatenate(([y_last[1]], Y[1])))
        off = supervisor.observe(*samples) if supervise else supervisor.record(*samples[:2])
        if off is None:
            trace.commit(t, u, a)
            t_last, y_last = t[-1], Y[:, -1]
            continue
        trace.commit(t[t < off[0] - 1e-12], u, a)
        t_prev, x_prev, z_prev = trace.last
        if off[0] - t_prev > 1e-12:
            integ.run(x_prev, z_prev, model.shift_inputs(u, t_prev - a), p, t_prev, off[0], 1, out=trace.space(1))
            trace.commit([off[0]], u, a)
        return off
    return None


def _check_times(t_step, t_end, dt):
    """(t_step, t_end, dt) as floats; any real scalar (numpy too) is accepted."""
    checked = []
    for name, value in (("t_step", t_step), ("t_end", t_end), ("dt", dt)):
        number = real_scalar(value)
        if number is None or not np.isfinite(number):
            raise ParameterError(f"{name} = {value!r} must be a finite number of seconds")
        checked.append(number)
    t_step, t_end, dt = checked
    if t_end <= 0:
        raise ParameterError(f"t_end = {t_end!r} s must be > 0")
    if t_step < 0:
        raise ParameterError(f"t_step = {t_step!r} s must be >= 0")
    if not 1e-6 <= dt <= t_end:
        raise ParameterError(f"dt = {dt!r} s must lie in [1e-6, t_end = {t_end}]")
    return t_step, t_end, dt


MEMORY_BUDGET_GB = 2.0   # largest result simulate() allocates; $SWITCH_CASADI_MAX_RESULT_GB overrides it


def _check_memory(model, t_end: float, dt: float) -> None:
    """Refuse a run whose result (states, accelerations, inputs and outputs at every sample) would
    exceed the memory budget, before anything is allocated."""
    budget = _memory_budget()
    rows = int(np.ceil(t_end / dt)) + 8 + CALL_STEP
    columns = len(model.states) + len(model.algebraics) + len(model.inputs) + len(model.outputs) + 2
    need = 8 * rows * columns
    if need > budget * 1e9:
        dt_min = 1.01 * 8 * columns * t_end / (budget * 1e9)
        raise ParameterError(
            f"dt = {dt:g} s over t_end = {t_end:g} s is {rows:,} samples of {columns} values: {need / 1e9:.3g} GB, "
            f"above the {budget:g} GB budget per result; use dt >= {dt_min:.2g} s, a shorter t_end, or raise "
            "the budget with SWITCH_CASADI_MAX_RESULT_GB")


def _memory_budget() -> float:
    text = os.environ.get("SWITCH_CASADI_MAX_RESULT_GB")
    if text is None:
        return MEMORY_BUDGET_GB
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or not np.isfinite(value):
        raise ParameterError(f"SWITCH_CASADI_MAX_RESULT_GB = {text!r} must be a positive number of gigabytes")
    return value
