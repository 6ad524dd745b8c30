"""Sampled-data closed loop around the full nonlinear switch model.

Every controller runs through this one loop, for a throw in either direction. At each sample t_k
(default 100 Hz) the sensors read the closing blade's gap, the motor current and the motor speed
(with optional noise and quantisation; current and speed as the supply sees them through the
direction relay, positive when driving the throw), the controller returns a supply voltage in
the throw direction, the actuator saturates it to the supply (|V| <= 120 V, or the scenario's
lower supply), and the full plant (SwitchModel, IDAS) is integrated with that voltage held
constant until t_{k+1} (zero-order hold), with output samples on a sub-grid (substeps).

Supervision is shared by all controllers and reuses switch_casadi.supervisor: closure (gap <= 0),
detection, the cut-off ``cutoff_delay`` after closure, the overload trip, the throw timeout and an
obstruction's contact and release. The harness adds the two protections a controlled drive has:
a protective current limit (the motor circuit opens the moment |I| exceeds it) and a stall
watchdog (at a sample before closure, the measured gap has closed by less than
``stall_distance`` over the last ``stall_time``: the toe is blocked; the motor itself keeps
turning for seconds against an obstruction, compressing the linkage spring K_b). Events between
samples are located on the integrator's solution (Integrator.locate steps to them), not
interpolated on the sub-grid; the watchdog is part of the digital drive and decides at its
samples. After any cut-off the armature is shorted (dynamic braking) and the non-back-drivable
screw holds, as in simulate().
"""

from __future__ import annotations

import gc
import time
from collections import deque
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from switch_casadi.errors import ParameterError
from switch_casadi.integrate import Integrator
from switch_casadi.model import as_direction
from switch_casadi.result import SimulationResult
from switch_casadi.simulate import start_state
from switch_casadi.supervisor import Supervisor, step

from .scenarios import Scenario


@dataclass(frozen=True)
class SensorFault:
    """A sensor that fails: ``signal`` ("gap", "current" or "speed") reads ``value`` (NaN, inf, a
    number stuck far outside the range) at the samples from t_from to t_to (s)."""

    signal: str
    value: float
    t_from: float = 0.0
    t_to: float = float("inf")

    def __post_init__(self):
        if self.signal not in ("gap", "current", "speed"):
            raise ParameterError(f"signal = {self.signal!r}; allowed: gap, current, speed")
        if not self.t_from <= self.t_to:
            raise ParameterError(f"t_from = {self.t_from!r} s must not be after t_to = {self.t_to!r} s")


@dataclass(frozen=True)
class Sensors:
    """Measurement noise (standard deviations) and quantisation steps; 0 = ideal; ``faults``:
    SensorFaults, applied last. The position sensor (toe_*) reads the closing blade's gap."""

    toe_noise_m: float = 0.0
    current_noise_A: float = 0.0
    speed_noise_rad_s: float = 0.0
    toe_step_m: float = 0.0
    current_step_A: float = 0.0
    speed_step_rad_s: float = 0.0
    seed: int = 0
    faults: tuple[SensorFault, ...] = ()

    def read(self, rng: np.random.Generator, toe: float, current: float, speed: float,
             t: float = 0.0) -> tuple[float, float, float]:
        out = []
        for value, noise, q in ((toe, self.toe_noise_m, self.toe_step_m),
                                (current, self.current_noise_A, self.current_step_A),
                                (speed, self.speed_noise_rad_s, self.speed_step_rad_s)):
            value = value + (rng.normal(0.0, noise) if noise > 0 else 0.0)
            out.append(float(np.round(value / q) * q) if q > 0 else float(value))
        for fault in self.faults:
            if fault.t_from <= t <= fault.t_to:
                out[("gap", "current", "speed").index(fault.signal)] = fault.value
        return tuple(out)


@dataclass(frozen=True)
class Measurement:
    """What a controller sees at a sample: time (s), the closing blade's gap to its stock rail (m,
    <= 0 once closed), motor current (A) and motor speed (rad/s), both in the throw direction (as
    the supply sees them through the direction relay)."""

    t: float
    gap: float
    current: float
    speed: float


@dataclass(frozen=True)
class HarnessConfig:
    """Loop settings. rate_hz: control rate; t_start: switch-on (the paper's 1 s); t_end: last time
    simulated; current_limit_A: the protective limit; substeps: plant output samples per period."""

    rate_hz: float = 100.0
    t_start: float = 1.0
    t_end: float = 6.0
    v_max: float = 120.0
    current_limit_A: float = 45.0
    stall_distance_m: float = 5e-4
    stall_time_s: float = 0.3
    settle_s: float = 1.0
    substeps: int = 10
    sensors: Sensors = field(default_factory=Sensors)

    def __post_init__(self):
        for name in ("rate_hz", "t_end", "v_max", "current_limit_A", "stall_distance_m", "stall_time_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and np.isfinite(value) and value > 0):
                raise ParameterError(f"{name} = {value!r} must be a positive number")
        if not 0 <= self.t_start < self.t_end:
            raise ParameterError(f"t_start = {self.t_start!r} s must lie in [0, t_end = {self.t_end}]")
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 256):
            raise ParameterError(f"substeps = {self.substeps!r} must be a whole number in 1..256")

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class ControlContext:
    """What a controller is told before a throw: the nominal design model, the actuator limits, the
    throw's direction ("normal", "reverse") and the drive's nut position at the start (m, the
    model's act0.x_nut; None: the end position the throw leaves, the toe just on its rail)."""

    model: object
    dt: float
    v_max: float
    current_limit_A: float
    t_start: float
    direction: str = "normal"
    start_nut: float | None = None


@dataclass
class ClosedLoopResult:
    """A closed-loop throw: the plant's signals (a SimulationResult), the commands, the row for the table."""

    controller: str
    scenario: Scenario
    direction: str
    sim: SimulationResult
    command_t: np.ndarray
    command_V: np.ndarray
    solve_times_s: np.ndarray
    current_limit_A: float
    wall_s: float

    def row(self) -> dict:
        """The comparison row, JSON-ready."""
        s = self.sim.summary()
        return {"controller": self.controller, "scenario": self.scenario.name, "direction": self.direction,
                "success": self.success(),
                "closed_at_s": s["closed_at_s"], "peak_current_A": s["peak_current_A"],
                "peak_drive_current_A": self.peak_drive_current(), "energy_J": s["energy_J"],
                "landing_speed_m_s": s["landing_speed_m_s"], "peak_contact_force_N": s["peak_contact_force_N"],
                "motor_off_at_s": s["motor_off_at_s"], "off_reason": s["off_reason"],
                "throw_time_s": s["throw_time_s"]}

    def peak_drive_current(self) -> float:
        """Peak |current| (A) while the supply drives the motor, up to the cut-off: what the controller's
        current limit governs. After the cut-off the armature is shorted (dynamic braking) and the
        current is K_e omega / (R_m + R_brake) from the speed at cut-off, outside the controller's reach."""
        off = self.sim.events.motor_off_at
        on = self.sim.t <= (np.inf if off is None else off)
        return float(np.max(np.abs(self.sim["current"][on])))

    def reached_obstruction(self) -> bool:
        """True if the closing toe came to the obstruction in its gap (the supervisor's contact event)."""
        return self.sim.events.obstruction_contact_at is not None

    def success(self) -> bool:
        """Closed and cut off at the end of stroke, never above the current limit; with an obstruction:
        the toe reached it, did not close, and the stall watchdog stopped the motor."""
        ev, s = self.sim.events, self.sim.summary()
        within = s["peak_current_A"] <= self.current_limit_A
        if self.scenario.expect_closure:
            return bool(ev.closed_at is not None and ev.off_reason == "end of stroke" and within)
        return bool(ev.closed_at is None and ev.off_reason == "toe blocked" and self.reached_obstruction() and within)


class _Watch:
    """The supervisor of switch_casadi plus the harness's current limit and stall watchdog."""

    def __init__(self, params, config: HarnessConfig, v_max: float, direction):
        self.supervisor = Supervisor(params, step(v_max, config.t_start), direction)
        self.config, self.params = config, params
        self.history: deque[tuple[float, float]] = deque()

    def check_period(self, t, signals: dict, locate) -> tuple[float, str] | None:
        """Cut-off within the samples t of one period (the first of the supervisor's and the current
        limit's); signals: the supervisor's watched outputs, the period's first sample included."""
        sup = self.supervisor
        others = {name: signals[name] for name in sup.watched[2:]}
        off = sup.observe(t, signals[sup.gap], signals["current"], locate, others)
        over = np.flatnonzero(np.abs(signals["current"]) > self.config.current_limit_A)
        trip = None
        if len(over):
            k = int(over[0])
            level = float(np.copysign(self.config.current_limit_A, signals["current"][k]))
            trip = (float(t[0]) if k == 0 else locate(k, "current", level)[0], "current limit")
        hits = [c for c in (off, trip) if c is not None]
        return min(hits) if hits else None

    def record(self, t, signals: dict, locate) -> None:
        """Closure and obstacle contacts in samples t after the cut-off (the toe may still move)."""
        sup = self.supervisor
        sup.record(t, signals[sup.gap], locate=locate, others={name: signals[name] for name in sup.watched[2:]})

    def check_stall(self, m: Measurement) -> bool:
        """True once the measured gap has closed by less than stall_distance in the last stall_time,
        before closure and after the inrush blanking: the toe is blocked (an obstruction)."""
        c = self.config
        self.history.append((m.t, m.gap))
        while self.history and self.history[0][0] < m.t - c.stall_time_s - 1e-9:
            self.history.popleft()
        armed = m.t >= c.t_start + self.params.trip_blanking and self.supervisor.events.closed_at is None
        span = self.history[-1][0] - self.history[0][0]
        return bool(armed and span >= c.stall_time_s - 1e-9
                    and abs(self.history[-1][1] - self.history[0][1]) < c.stall_distance_m)


class _Plant:
    """The full model stepped with piecewise-constant inputs, recording every sample and the energy terms.

    x0: the state it starts from (default rest, the reverse end: model.end_state("normal") is the other).
    """

    def __init__(self, model, integ: Integrator, p, x0=None):
        self.model, self.integ, self.p = model, integ, p
        self.x = model.rest_state() if x0 is None else np.asarray(x0, dtype=float)
        u = model.input_vector(0.0)
        self.t = 0.0
        self.ts, self.X, self.Z, self.U = [0.0], [self.x], [model.consistent_algebraics(self.x, u, p)], [u]
        self.Q = [np.zeros(len(model.powers))]   # the energy terms (J) since the start, per sample
        self._advanced = self.Q[0][None]
        self._y = {n: model.outputs.index(n) for n in ("toe_a", "current", "motor_speed", "gap_a", "gap_b")}

    def advance(self, u, t1: float, n: int):
        """Integrate to t1 with inputs u over n samples; return (times, outputs (ny, n))."""
        z = self.model.consistent_algebraics(self.x, u, self.p)
        m = self.model
        X, Z, Q = np.empty((n, len(m.states))), np.empty((n, len(m.algebraics))), np.empty((n, len(m.powers)))
        self.integ.run(self.x, z, u, self.p, self.t, t1, n, out=(X, Z, Q), q0=self.Q[-1])
        self._advanced = Q
        times = self.t + (t1 - self.t) * np.arange(1, n + 1) / n
        Y = np.asarray(self.model.output_function(0.0, X.T, Z.T, u, self.p))
        return times, X, Z, Y

    def commit(self, u, times, X, Z):
        """Keep the first len(times) samples of the last advance()."""
        self.ts.extend(times)
        self.X.extend(X)
        self.Z.extend(Z)
        self.U.extend([u] * len(times))
        self.Q.extend(self._advanced[:len(times)])
        self.t, self.x = float(times[-1]), X[-1]

    def output(self, name: str, Y) -> np.ndarray:
        return Y[self._y[name]]

    def now(self, u) -> dict:
        z = self.model.consistent_algebraics(self.x, u, self.p)
        y = np.asarray(self.model.output_function(0.0, self.x, z, u, self.p)).ravel()
        return {n: float(y[i]) for n, i in self._y.items()}


@contextmanager
def _no_gc_pauses():
    """Pause Python's cyclic garbage collector for the control loop, as real-time Python loops do:
    left on, its collections add 10-20 ms to random control steps (benchmarks/bench_mpc.py)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


def run_closed_loop(model, controller, scenario: Scenario, config: HarnessConfig | None = None,
                    integrator: Integrator | None = None, direction="normal", start=None) -> ClosedLoopResult:
    """One throw of ``controller`` on the full plant in ``scenario``.

    controller: an object with ``name``, ``reset(ControlContext)``, ``step(Measurement) -> V``
    and ``solve_times`` (list of seconds, may stay empty). direction: "normal" (blade A closes on
    its rail at toe_a = +stroke) or "reverse" (blade B on its rail at toe_b = 0); start: the
    plant's state at the start (start_state).
    """
    config = config or HarnessConfig()
    d = as_direction(direction)
    params = scenario.params(model.params, d)
    integ = integrator or Integrator(model)
    x0 = start_state(model, params, d, start)
    plant = _Plant(model, integ, model.parameter_vector(params), x0)
    v_max = min(config.v_max, scenario.supply_V)
    watch = _Watch(params, config, v_max, d)
    rng = np.random.default_rng(config.sensors.seed)
    nut = float(x0[model.states.index("act0.x_nut")])
    controller.reset(ControlContext(model, config.dt, v_max, config.current_limit_A, config.t_start, d.name, nut))
    wall = time.perf_counter()

    u_rest = model.input_vector(0.0, direction=d.opposite.sign)   # the relay as the last throw left it
    _hold(plant, watch, u_rest, config.t_start)
    off, cmd_t, cmd_v = None, [], []
    k = 0
    with _no_gc_pauses():
        while off is None and plant.t < config.t_end - 1e-9:
            t_next = min(config.t_start + (k + 1) * config.dt, config.t_end)
            y = plant.now(u_rest)
            m = Measurement(plant.t, *config.sensors.read(rng, y[d.gap], d.sign * y["current"],
                                                          d.sign * y["motor_speed"], plant.t))
            if watch.check_stall(m):
                off = (plant.t, "toe blocked")
                break
            volts = float(np.clip(controller.step(m), -v_max, v_max))
            cmd_t.append(plant.t)
            cmd_v.append(volts)
            off = _on_period(plant, watch, model.input_vector(volts, direction=d.sign), t_next, config.substeps)
            k += 1
    if off is not None:
        watch.supervisor.events.motor_off_at, watch.supervisor.events.off_reason = off
        _hold(plant, watch, model.input_vector(0.0, 0.0, on=0.0, direction=d.sign),
              min(config.t_end, off[0] + config.settle_s))
    watch.supervisor.events.ended_at = plant.t
    wall = time.perf_counter() - wall

    t = np.asarray(plant.ts)
    sim = SimulationResult.from_run(model, t, np.vstack(plant.X), np.vstack(plant.Z), np.vstack(plant.U), t,
                                    plant.p, params, watch.supervisor.events, integ, wall,
                                    f"closed loop: {controller.name}", quadratures=np.vstack(plant.Q))
    return ClosedLoopResult(controller.name, scenario, d.name, sim, np.asarray(cmd_t), np.asarray(cmd_v),
                            np.asarray(getattr(controller, "solve_times", [])), config.current_limit_A, wall)


def _period_signals(plant: _Plant, watch: _Watch, u, times, X, Z, Y):
    """The supervisor's watched outputs over a period (its first sample, then the new ones) and a
    locate(k, signal, level) that steps the integrator from sample k - 1 to the crossing."""
    model, sup = plant.model, watch.supervisor
    first = plant.now(u)
    t = np.r_[plant.t, times]
    signals = {name: np.r_[first[name], Y[model.outputs.index(name)]] for name in sup.watched}
    x_first, z_first = plant.x, model.consistent_algebraics(plant.x, u, plant.p)

    def locate(k: int, signal: str, level: float) -> tuple[float, float]:
        x, z = (x_first, z_first) if k == 1 else (X[k - 2], Z[k - 2])
        y = signals[signal]
        estimate = t[k - 1] + (t[k] - t[k - 1]) * (level - y[k - 1]) / (y[k] - y[k - 1])
        return plant.integ.locate(x, z, u, plant.p, t[k - 1], t[k], signal, level, estimate)
    return t, signals, locate


def _on_period(plant: _Plant, watch: _Watch, u, t_next: float, n: int):
    """One sample period with the motor on; stops at a cut-off inside it and returns (time, reason)."""
    times, X, Z, Y = plant.advance(u, t_next, n)
    off = watch.check_period(*_period_signals(plant, watch, u, times, X, Z, Y))
    if off is None:
        plant.commit(u, times, X, Z)
        return None
    keep = times < off[0] - 1e-12
    if keep.any():
        plant.commit(u, times[keep], X[keep], Z[keep])
    if off[0] - plant.t > 1e-12:   # a sample at the cut-off itself
        times, X, Z, _ = plant.advance(u, off[0], 1)
        plant.commit(u, times, X, Z)
    return off


HOLD_SAMPLE_S = 1e-3   # IDAS sizes its first step by the first output: from a held end position at 20
                       # elements a first output 10 ms away fails (IDA_ERR_FAIL at t = 0), 1 ms does not


def _hold(plant: _Plant, watch: _Watch, u, t1: float):
    """Constant inputs until t1 in one integrator call sampled every HOLD_SAMPLE_S, with closure and
    obstacle contacts recorded."""
    if plant.t < t1 - 1e-9:
        times, X, Z, Y = plant.advance(u, t1, max(2, round((t1 - plant.t) / HOLD_SAMPLE_S)))
        watch.record(*_period_signals(plant, watch, u, times, X, Z, Y))
        plant.commit(u, times, X, Z)
