"""Sampled-data closed loop around the full nonlinear switch model.

Every controller runs through this one loop. At each sample t_k (default 100 Hz) the sensors
read the toe position, motor current and motor speed (with optional noise and quantisation),
the controller returns a supply voltage, the actuator saturates it to the supply (|V| <= 120 V,
or the scenario's lower supply), and the full plant (SwitchModel, IDAS) is integrated with that
voltage held constant until t_{k+1} (zero-order hold), on a fine sub-grid so that the
supervisor sees the toe and the current at 1 ms resolution.

Supervision is shared by all controllers and reuses switch_casadi.supervisor: closure (gap <= 0),
detection, the cut-off ``cutoff_delay`` after closure, the overload trip and the throw timeout.
The harness adds the two protections a controlled drive has: a protective current limit (the
motor circuit opens the moment |I| exceeds it) and a stall watchdog (the measured toe moving less
than ``stall_distance`` in ``stall_time`` before closure: the toe is blocked; the motor itself
keeps turning for seconds against an obstruction, compressing the linkage spring K_b). After any cut-off the
armature is shorted (dynamic braking) and the non-back-drivable screw holds, as in simulate().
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
from switch_casadi.result import SimulationResult
from switch_casadi.supervisor import Supervisor, step

from .scenarios import Scenario


@dataclass(frozen=True)
class Sensors:
    """Measurement noise (standard deviations) and quantisation steps; 0 = ideal."""

    toe_noise_m: float = 0.0
    current_noise_A: float = 0.0
    speed_noise_rad_s: float = 0.0
    toe_step_m: float = 0.0
    current_step_A: float = 0.0
    speed_step_rad_s: float = 0.0
    seed: int = 0

    def read(self, rng: np.random.Generator, toe: float, current: float, speed: float) -> tuple[float, float, float]:
        out = []
        for value, noise, q in ((toe, self.toe_noise_m, self.toe_step_m),
                                (current, self.current_noise_A, self.current_step_A),
                                (speed, self.speed_noise_rad_s, self.speed_step_rad_s)):
            value = value + (rng.normal(0.0, noise) if noise > 0 else 0.0)
            out.append(float(np.round(value / q) * q) if q > 0 else float(value))
        return tuple(out)


@dataclass(frozen=True)
class Measurement:
    """What a controller sees at a sample: time (s), toe A position (m), current (A), motor speed (rad/s)."""

    t: float
    toe: float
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
    """What a controller is told before a throw: the nominal design model and the actuator limits."""

    model: object
    dt: float
    v_max: float
    current_limit_A: float
    t_start: float


@dataclass
class ClosedLoopResult:
    """A closed-loop throw: the plant's signals (a SimulationResult), the commands, the row for the table."""

    controller: str
    scenario: Scenario
    sim: SimulationResult
    command_t: np.ndarray
    command_V: np.ndarray
    solve_times_s: np.ndarray
    current_limit_A: float
    wall_s: float

    def row(self) -> dict:
        """The comparison row, JSON-ready."""
        s = self.sim.summary()
        return {"controller": self.controller, "scenario": self.scenario.name, "success": self.success(),
                "closed_at_s": s["closed_at_s"], "peak_current_A": s["peak_current_A"], "energy_J": s["energy_J"],
                "landing_speed_m_s": s["landing_speed_m_s"], "peak_contact_force_N": s["peak_contact_force_N"],
                "motor_off_at_s": s["motor_off_at_s"], "off_reason": s["off_reason"],
                "throw_time_s": s["throw_time_s"]}

    def success(self) -> bool:
        """Closed and cut off at the end of stroke (or, with an obstruction: not closed, motor off),
        never above the current limit."""
        ev, s = self.sim.events, self.sim.summary()
        within = s["peak_current_A"] <= self.current_limit_A
        if self.scenario.expect_closure:
            return bool(ev.closed_at is not None and ev.off_reason == "end of stroke" and within)
        return bool(ev.closed_at is None and ev.motor_off_at is not None and within)


class _Watch:
    """The supervisor of switch_casadi plus the harness's current limit and stall watchdog."""

    def __init__(self, params, config: HarnessConfig, v_max: float):
        self.supervisor = Supervisor(params, step(v_max, config.t_start))
        self.config, self.params = config, params
        self.history: deque[tuple[float, float]] = deque()

    def check_period(self, t, gap, current) -> tuple[float, str] | None:
        """Cut-off within the samples of one period (first of the supervisor's and the current limit)."""
        off = self.supervisor.observe(t, gap, current)
        over = np.flatnonzero(np.abs(current) > self.config.current_limit_A)
        trip = (float(t[over[0]]), "current limit") if len(over) else None
        hits = [c for c in (off, trip) if c is not None]
        return min(hits) if hits else None

    def check_stall(self, m: Measurement) -> bool:
        """True once the measured toe has moved less than stall_distance in the last stall_time, before
        closure and after the inrush blanking: the toe is blocked (an obstruction)."""
        c = self.config
        self.history.append((m.t, m.toe))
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
        self._y = {n: model.outputs.index(n) for n in ("toe_a", "current", "motor_speed", "gap_a")}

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
                    integrator: Integrator | None = None) -> ClosedLoopResult:
    """One throw of ``controller`` on the full plant in ``scenario``.

    controller: an object with ``name``, ``reset(ControlContext)``, ``step(Measurement) -> V``
    and ``solve_times`` (list of seconds, may stay empty).
    """
    config = config or HarnessConfig()
    params = scenario.params(model.params)
    integ = integrator or Integrator(model)
    plant = _Plant(model, integ, model.parameter_vector(params))
    v_max = min(config.v_max, scenario.supply_V)
    watch = _Watch(params, config, v_max)
    rng = np.random.default_rng(config.sensors.seed)
    controller.reset(ControlContext(model, config.dt, v_max, config.current_limit_A, config.t_start))
    wall = time.perf_counter()

    u_rest = model.input_vector(0.0)
    _hold(plant, u_rest, config.t_start, config.dt)
    off, cmd_t, cmd_v = None, [], []
    k = 0
    with _no_gc_pauses():
        while off is None and plant.t < config.t_end - 1e-9:
            t_next = min(config.t_start + (k + 1) * config.dt, config.t_end)
            y = plant.now(u_rest)
            m = Measurement(plant.t, *config.sensors.read(rng, y["toe_a"], y["current"], y["motor_speed"]))
            if watch.check_stall(m):
                off = (plant.t, "toe blocked")
                break
            volts = float(np.clip(controller.step(m), -v_max, v_max))
            cmd_t.append(plant.t)
            cmd_v.append(volts)
            off = _on_period(plant, watch, model.input_vector(volts), t_next, config.substeps)
            k += 1
    if off is not None:
        watch.supervisor.events.motor_off_at, watch.supervisor.events.off_reason = off
        _hold(plant, model.input_vector(0.0, 0.0, on=0.0), min(config.t_end, off[0] + config.settle_s), config.dt)
    wall = time.perf_counter() - wall

    t = np.asarray(plant.ts)
    sim = SimulationResult.from_run(model, t, np.vstack(plant.X), np.vstack(plant.Z), np.vstack(plant.U), t,
                                    plant.p, params, watch.supervisor.events, integ, wall,
                                    f"closed loop: {controller.name}", quadratures=np.vstack(plant.Q))
    return ClosedLoopResult(controller.name, scenario, sim, np.asarray(cmd_t), np.asarray(cmd_v),
                            np.asarray(getattr(controller, "solve_times", [])), config.current_limit_A, wall)


def _on_period(plant: _Plant, watch: _Watch, u, t_next: float, n: int):
    """One sample period with the motor on; stops at a cut-off inside it and returns (time, reason)."""
    t_prev, y_prev = plant.t, plant.now(u)
    times, X, Z, Y = plant.advance(u, t_next, n)
    off = watch.check_period(np.r_[t_prev, times], np.r_[y_prev["gap_a"], plant.output("gap_a", Y)],
                             np.r_[y_prev["current"], plant.output("current", Y)])
    if off is None:
        plant.commit(u, times, X, Z)
        return None
    keep = times < off[0] - 1e-12
    if keep.any():
        plant.commit(u, times[keep], X[keep], Z[keep])
    if off[0] - plant.t > 1e-9:
        times, X, Z, _ = plant.advance(u, off[0], 1)
        plant.commit(u, times, X, Z)
    return off


def _hold(plant: _Plant, u, t1: float, dt: float):
    """Constant inputs until t1, sampled every dt."""
    while plant.t < t1 - 1e-9:
        t_next = min(plant.t + dt, t1)
        times, X, Z, _ = plant.advance(u, t_next, 1)
        plant.commit(u, times, X, Z)
