"""Simulate throws: the supply profile, the supervisor's cut-off, and SUNDIALS in between.

A throw is integrated piece by piece: each linear piece of the supply profile with the
motor on, then, from the cut-off, the rest with the motor off. Within each piece inputs are
constant, so the integrator never restarts inside it but where a call ends; the supervisor
sizes those calls (its horizon: a predicted cut-off) so that little is computed past the
cut-off with the motor wrongly on. At every discontinuity (voltage step, cut-off) the
integrator restarts from the exact state there. Every event (detection, closure, the
cut-off, an overload trip, an obstacle's contact) is located on the integrator's solution
itself: from the sample before it, the integrator steps to the event (Integrator.locate).
The samples and the energy terms go straight into arrays allocated once for the whole grid
(_Trace).

A throw goes either way (``direction``): the drives' relay reverses the motor and sets the
screw lock, the supervisor watches the closing blade. throw_sequence() runs throws one after
the other on one time axis, each from the state the last one left.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .integrate import CALL_STEP, Integrator, sample_evaluator
from .model import Direction, SwitchModel, as_direction, check_mesh_for_tolerances
from .parameters import SwitchParameters, real_scalar
from .result import SimulationResult
from .supervisor import Supervisor, VoltageProfile, as_profile

# what simulate() takes as a supply: a step's voltage, a profile, knots [(t, V), ...] or a function of time
VoltageSpec = float | VoltageProfile | Sequence[tuple[float, float]] | Callable[[float], float]


@dataclass(frozen=True)
class Throw:
    """One throw of a sequence: its direction ("normal": blade A closes on its rail; "reverse":
    blade B closes on its), its supply (anything simulate() takes as ``voltage``, given in the
    throw direction), and its switch-on time and length, both counted from the throw's start."""

    direction: str = "normal"
    voltage: object = 120.0
    t_step: float = 1.0
    duration: float = 6.0


class _Trace:
    """The samples of a run: times, states, algebraics, energy terms, inputs and piece start times,
    in arrays allocated once for the whole grid and written in place by the integrator (no stacking)."""

    def __init__(self, model, rows: int):
        self.t, self.T0 = np.empty(rows), np.empty(rows)
        self.X, self.Z = np.empty((rows, len(model.states))), np.empty((rows, len(model.algebraics)))
        self.Q = np.empty((rows, len(model.powers)))
        self.U = np.empty((rows, len(model.inputs)))
        self.n = 0

    def space(self, rows: int):
        """Writable (X, Z, Q) views of the next rows (kept only once commit()ted)."""
        if self.n + rows > len(self.t):
            self._grow(self.n + rows)
        return tuple(a[self.n:self.n + rows] for a in (self.X, self.Z, self.Q))

    def commit(self, t, u, t_piece):
        """Keep the first len(t) rows written since the last commit, at times t with inputs u."""
        rows = slice(self.n, self.n + len(t))
        self.t[rows], self.U[rows], self.T0[rows] = t, u, t_piece
        self.n += len(t)

    def add(self, t, x, z, q, u, t_piece):
        X, Z, Q = self.space(1)
        X[0], Z[0], Q[0] = x, z, q
        self.commit([t], u, t_piece)

    def _grow(self, rows: int):
        rows = max(rows, len(self.t) + len(self.t) // 2)
        for name in ("t", "T0", "X", "Z", "Q", "U"):
            old = getattr(self, name)
            new = np.empty((rows, *old.shape[1:]))
            new[:self.n] = old[:self.n]
            setattr(self, name, new)

    @property
    def last(self):
        """(t, x, z, q) of the last sample kept."""
        k = self.n - 1
        return self.t[k], self.X[k], self.Z[k], self.Q[k]

    def arrays(self):
        n = self.n
        return self.t[:n], self.X[:n], self.Z[:n], self.U[:n], self.T0[:n], self.Q[:n]


def simulate(model: SwitchModel, voltage: VoltageSpec = 120.0, t_step: float = 1.0, t_end: float = 6.0,
             dt: float = 1e-3, solver: str = "idas", params: SwitchParameters | None = None, rtol: float = 1e-6,
             atol: float = 1e-6, integrator: Integrator | None = None, supervise: bool = True,
             direction: str | Direction = "normal", start: np.ndarray | SimulationResult | None = None
             ) -> SimulationResult:
    """Simulate a throw and return its named signals on the output grid.

    voltage: a number (a step to that voltage at t_step), a VoltageProfile, knots [(t, V), ...]
    or a function of time, given in the throw direction (a reverse throw reverses the motor's
    polarity). direction: "normal" (blade A closes on its stock rail at toe_a = +stroke) or
    "reverse" (blade B closes on its rail at toe_b = 0). start: the state to start from (a state
    vector, or a SimulationResult whose final state is taken); default: the end position the
    throw leaves, rest_state() for a normal throw, model.end_state("normal") for a reverse one.
    params: parameter values for this run (default: the model's), with no rebuild. integrator:
    reuse one across runs (its integrators are cached). supervise: apply the cut-off logic
    (False keeps the motor on whatever happens).
    """
    return throw_sequence(model, [Throw(direction, voltage, t_step, t_end)], dt, solver, params, rtol, atol,
                          integrator, supervise, start)


def throw_sequence(model, throws, dt: float = 1e-3, solver: str = "idas", params: SwitchParameters | None = None,
                   rtol: float = 1e-6, atol: float = 1e-6, integrator: Integrator | None = None,
                   supervise: bool = True, start=None) -> SimulationResult:
    """Throws one after the other, each from the state the last one left, as one result.

    throws: Throw specs (or dicts of their fields), e.g. [Throw("normal"), Throw("reverse"), ...];
    each starts where the previous one's duration ended, on one time axis. Between switch-on and
    the end of its window a throw's relay sets its direction; before its switch-on the relay still
    holds the previous throw's (the first throw's start position is the other end, so the
    opposite of its own direction). The result's ``throws`` are each throw's events (``events``
    the last one's), its energy balance covers them all. Other arguments as simulate().
    """
    throws = [_as_throw(spec) for spec in throws]
    if not throws:
        raise ParameterError("throws: give at least one throw")
    for spec in throws:
        dt = _check_times(spec.t_step, spec.duration, dt)[2]
        as_direction(spec.direction)
    _check_memory(model, sum(spec.duration for spec in throws), dt)
    params = model.params if params is None else params
    if not isinstance(params, SwitchParameters):
        raise ParameterError(f"params must be a SwitchParameters, got {type(params).__name__}")
    if integrator is not None and integrator.model is not model:
        raise ParameterError("integrator was built for another model")
    check_mesh_for_tolerances(model.n_elements, *((integrator.rtol, integrator.atol) if integrator else (rtol, atol)))
    integ = integrator or Integrator.shared(model, solver, rtol, atol)
    profiles = [as_profile(spec.voltage, spec.t_step, spec.duration, dt) for spec in throws]
    x0 = start_state(model, params, throws[0].direction, start)
    p = model.parameter_vector(params)

    wall = time.perf_counter()
    total = sum(spec.duration for spec in throws)
    run = _Run(model, integ, p, dt, int(np.ceil(total / dt)) + 8 * len(throws) + CALL_STEP)
    hold = as_direction(throws[0].direction).opposite
    relay = as_direction(throws[0].direction) if profiles[0].switch_on_time() <= 0 else hold
    u0 = model.input_vector(profiles[0].value_right(0.0), direction=relay.sign)
    run.trace.add(0.0, x0, integ.consistent_algebraics(x0, u0, p), np.zeros(len(model.powers)), u0, 0.0)
    events, t0 = [], 0.0
    for spec, profile in zip(throws, profiles, strict=True):
        shifted = VoltageProfile(profile.times + t0, profile.values, profile.description)
        events.append(run.throw(Supervisor(params, shifted, spec.direction, started_at=t0), shifted, hold,
                                t0, t0 + spec.duration, supervise))
        hold, t0 = as_direction(spec.direction), t0 + spec.duration
    wall = time.perf_counter() - wall
    t, X, Z, U, T0, Q = run.trace.arrays()
    res = SimulationResult.from_run(model, t, X, Z, U, T0, p, params, events if len(events) > 1 else events[0],
                                    integ, wall, _describe(throws, profiles), quadratures=Q)
    res.check_energy(check_residual=integ.energy_mode == "controlled")   # a run that breaks it is no solution
    return res


def _describe(throws, profiles) -> str:
    """The supply of a run in words: the profile of a normal throw, else each throw's with its direction."""
    if len(throws) == 1 and throws[0].direction == "normal":
        return profiles[0].description
    return "; ".join(f"{spec.direction}: {prof.description}" for spec, prof in zip(throws, profiles, strict=True))


def _as_throw(spec) -> Throw:
    if isinstance(spec, Throw):
        return spec
    if isinstance(spec, dict):
        unknown = sorted(set(spec) - set(Throw.__dataclass_fields__))
        if unknown:
            raise ParameterError(f"throw {spec!r}: unknown key {unknown[0]!r}; allowed: "
                                 f"{', '.join(Throw.__dataclass_fields__)}")
        return Throw(**spec)
    if isinstance(spec, str):
        return Throw(spec)
    raise ParameterError(f"throw = {spec!r}: give a Throw, a dict of its fields or a direction name")


def start_state(model, params, direction, start=None) -> np.ndarray:
    """The state a throw in ``direction`` starts from: ``start`` (a state, or a SimulationResult whose
    final state is taken), else the end position the throw leaves: rest for a normal throw, the
    normal end (model.end_state) for a reverse one."""
    if start is None:
        return model.rest_state() if as_direction(direction).name == "normal" else model.end_state("normal", params)
    if isinstance(start, SimulationResult):
        return start.final_state()
    x = np.asarray(start, dtype=float)
    if x.shape != (len(model.states),) or not np.all(np.isfinite(x)):
        raise ParameterError(f"start: a state needs {len(model.states)} finite values (model.states), "
                             f"got shape {x.shape}")
    return x


class _Run:
    """One run's integration: its trace, the supervisor's signals and the event locator."""

    def __init__(self, model, integ, p, dt, rows: int):
        self.model, self.integ, self.p, self.dt = model, integ, p, dt
        self.trace = _Trace(model, rows)

    def throw(self, supervisor, profile, hold, t0: float, t1: float, supervise: bool):
        """One throw over [t0, t1] (motor on, then off from the cut-off); its events."""
        m, on_at, sign = self.model, profile.switch_on_time(), supervisor.direction.sign
        off = None
        for a, b, v0, slope in profile.pieces(t0, t1):
            relay = sign if a >= on_at else hold.sign
            off = self.piece(supervisor, supervise, m.input_vector(v0, slope, direction=relay), a, b)
            if off is not None:
                break
        if off is not None:
            supervisor.events.motor_off_at, supervisor.events.off_reason = off
            if off[0] < t1:   # motor off: the toe may still coast to the rail, so closure is still watched
                self.piece(supervisor, False, m.input_vector(0.0, 0.0, on=0.0, direction=sign), off[0], t1)
        supervisor.events.ended_at = t1
        return supervisor.events

    def piece(self, supervisor, supervise, u, a, b):
        """Integrate [a, b] with inputs u (one linear piece of the supply), recording closure and
        detection; if supervise, stop at the supervisor's cut-off and return (time, reason)."""
        model, integ, trace, p = self.model, self.integ, self.trace, self.p
        watched = supervisor.watched   # the closing gap, the current, the gaps of obstacles
        outputs = sample_evaluator(model, "output_function", (True, True, True, False, False),
                                   rows=tuple(model.outputs.index(n) for n in watched))
        t_last, x, _, q = trace.last
        z = integ.consistent_algebraics(x, u, p, t_last - a)
        y_last = outputs([t_last - a], x, z, u, p)[0][:, 0]
        horizon = supervisor.horizon if supervise else None
        for t, X, Z, _ in integ.chunks(x, z, u, p, a, b, self.dt, space=trace.space, horizon=horizon, q0=q):
            Y = outputs(t - a, X, Z, u, p)[0]
            times = np.concatenate(([t_last], t))   # the last sample kept, then the chunk's
            signals = dict(zip(watched, np.hstack((y_last[:, None], Y)), strict=True))
            others = {name: signals[name] for name in watched[2:]}
            locate = self._locator(times, signals, (x, z), X, Z, u, a)
            if supervise:
                off = supervisor.observe(times, signals[watched[0]], signals["current"], locate, others)
            else:
                off = supervisor.record(times, signals[watched[0]], locate=locate, others=others)
            if off is None:
                trace.commit(t, u, a)
                t_last, y_last, x, z = t[-1], Y[:, -1], X[-1], Z[-1]
                continue
            trace.commit(t[t < off[0] - 1e-12], u, a)
            t_prev, x_prev, z_prev, q_prev = trace.last
            if off[0] - t_prev > 1e-12:
                integ.run(x_prev, z_prev, model.shift_inputs(u, t_prev - a), p, t_prev, off[0], 1,
                          out=trace.space(1), q0=q_prev)
                trace.commit([off[0]], u, a)
            return off
        return None

    def _locator(self, t, values, first, X, Z, u, a):
        """locate(k, signal, level) for the supervisor on samples t of the signals ``values``: the
        integrator steps from sample k - 1 (the previous call's last for k = 1) to the crossing,
        estimated linearly."""
        def locate(k: int, signal: str, level: float) -> tuple[float, float]:
            x, z = first if k == 1 else (X[k - 2], Z[k - 2])
            y = values[signal]
            estimate = t[k - 1] + (t[k] - t[k - 1]) * (level - y[k - 1]) / (y[k] - y[k - 1])
            return self.integ.locate(x, z, self.model.shift_inputs(u, t[k - 1] - a), self.p, t[k - 1], t[k],
                                     signal, level, estimate)
        return locate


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
    """Refuse a run whose result would exceed the memory budget, before anything is allocated."""
    check_result_size(result_columns(model), t_end, dt)


def result_columns(model) -> int:
    """Values a result holds per sample: states, algebraics, energy terms, inputs, outputs, times."""
    return (len(model.states) + len(model.algebraics) + len(model.powers) + len(model.inputs)
            + len(model.outputs) + 2)


def check_result_size(columns: int, t_end: float, dt: float) -> None:
    """Refuse a result of ``columns`` values per sample over t_end at dt above the memory budget."""
    budget = _memory_budget()
    rows = int(np.ceil(t_end / dt)) + 8 + CALL_STEP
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
