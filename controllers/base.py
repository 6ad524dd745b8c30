"""Controllers whose control step is one CasADi Function, so that Python and generated C compute
the same thing.

The step is ``step_function(y, memory) -> (voltage, memory_next, status, *diagnostics)`` with
y = (gap m, motor speed rad/s, current A), the measurement order of the harness and of the C API
(export.py): the closing blade's gap, and speed and current in the throw's direction (as the
supply sees them through the direction relay), and the voltage is the supply in that direction.
``memory`` is everything the controller keeps between samples (an integrator, an estimator's
state, a warm start); ``start_function(direction, nut) -> memory`` gives it before switch-on, for
the throw's direction (+1 normal, -1 reverse) and the drive's nut position (m). Python evaluates
both Functions in CasADi's virtual machine; export.py generates them as C.

Each controller's own law sits behind the same fail-safe (``fail_safe_step``): a measurement that is
not a number within the range the drive can physically produce (``MeasurementLimits``) is not
trusted; nor is a law's result that is not finite. A sample not trusted leaves the controller's
memory exactly as it was (the PID's integrator, the MPC's EKF estimate, covariance and warm start:
the last good ones), holds the last voltage applied, and after ``bad_sample_limit`` such samples in a
row gives 0 V until a trusted one arrives; ``status`` names the causes (STATUS_CODES). So the
voltage is finite and within +-v_max whatever the measurement, in Python and in C alike.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from switch_casadi.errors import ParameterError, SwitchCasadiError

# the status of a step: the sum of the codes of its causes (0: the sample was trusted), C's <PREFIX>_STATUS_*
STATUS_CODES = (
    ("GAP", 1, "y[0], the gap, is not a number within [GAP_MIN, GAP_MAX] m: the sample is not trusted"),
    ("SPEED", 2, "y[1], the motor speed, is not a number within +-SPEED_MAX rad/s: the sample is not trusted"),
    ("CURRENT", 4, "y[2], the motor current, is not a number within +-CURRENT_MAX A: the sample is not trusted"),
    ("LAW", 8, "the measurement was within range but the control law gave a non-finite voltage or memory: "
               "the result is discarded"),
    ("FAIL_SAFE", 16, "BAD_SAMPLE_LIMIT or more samples in a row were not trusted: 0 V until a trusted one"),
    ("NOT_EVALUATED", 32, "C only: the step was not evaluated (no valid reset yet, y is NULL or the generated "
                          "code failed): 0 V, the memory unchanged"),
)
STATUS = {name: code for name, code, _ in STATUS_CODES}
BAD_SAMPLE_LIMIT = 3   # samples in a row not trusted before the fail-safe 0 V (30 ms at 100 Hz)


@dataclass(frozen=True)
class MeasurementLimits:
    """The measurements a controller trusts: what the drive can physically produce with this design
    model and supply (a sample outside is a sensor fault, not a state to act on).

    gap (m): within [-0.1, 1.5] strokes (the closed toe presses sub-millimetre into its rail; the open
    one is a stroke away); speed (rad/s): within twice the no-load speed at v_max, 2 v_max/K_e (the
    screw lock forbids back-driving it faster); current (A): within twice the stall current at v_max,
    2 v_max/R (the most |V - K_e omega|/R reaches, reversing at full speed); nut (m, the reset's): within
    [-1, 2] strokes of the reverse end. ``nominal``: the measurement a rejected sample is replaced by
    for the law's (discarded) evaluation, the start of a throw: a stroke open, at rest.
    """

    gap: tuple[float, float]
    speed: float
    current: float
    nut: tuple[float, float]
    nominal: tuple[float, float, float]

    @classmethod
    def of(cls, c, v_max: float) -> MeasurementLimits:
        """The limits for reduced-model constants ``c`` (reduced.ReducedParameters) and the supply limit."""
        return cls((-0.1 * c.stroke, 1.5 * c.stroke), 2 * v_max / c.K_e, 2 * v_max / c.R, (-c.stroke, 2 * c.stroke),
                   (c.stroke, 0.0, 0.0))

    def checks(self, y):
        """(gap, speed, current) within range, each 1 or 0 (False for NaN: every comparison with it is)."""
        return (ca.logic_and(y[0] >= self.gap[0], y[0] <= self.gap[1]), ca.fabs(y[1]) <= self.speed,
                ca.fabs(y[2]) <= self.current)


def _all_finite(x):
    """1 if every entry of x is finite (NaN and +-inf fail |x| < inf), else 0."""
    return ca.sum1(ca.fabs(ca.vec(x)) < ca.inf) == x.numel()


def clip_to_window(command, lo, hi, v_max: float):
    """``command`` clipped to the window [lo, hi] with both ends first clipped to the supply range, so
    the window never crosses (a window wholly outside the supply leaves the nearest supply limit) and
    the result lies within +-v_max for any finite input."""
    lo, hi = ca.fmin(ca.fmax(lo, -v_max), v_max), ca.fmin(ca.fmax(hi, -v_max), v_max)
    return ca.fmin(ca.fmax(command, lo), hi), lo, hi


def fail_safe_step(law: ca.Function, limits: MeasurementLimits, v_max: float,
                   bad_sample_limit: int = BAD_SAMPLE_LIMIT) -> ca.Function:
    """The control step: ``law`` (y, memory) -> (voltage, memory_next, *diagnostics) behind the
    measurement checks, as (y, memory) -> (voltage, memory_next, status, *diagnostics).

    The memory is the law's with the voltage last applied and the count of samples not trusted in a
    row after it. The law is evaluated on every sample (on a rejected one with a harmless nominal y
    and its result discarded), so a step's work does not depend on the measurement; a diagnostic is
    NaN on a sample not trusted.
    """
    S = ca.MX if law.is_a("MXFunction") else ca.SX
    n = law.nnz_in(1)
    y, mem = S.sym("y", 3), S.sym("memory", n + 2)
    inner, held, streak = mem[:n], mem[n], mem[n + 1]
    gap_ok, speed_ok, current_ok = limits.checks(y)
    y_ok = ca.logic_and(gap_ok, ca.logic_and(speed_ok, current_ok))
    out = law(ca.if_else(y_ok, y, ca.DM(limits.nominal)), inner)
    law_ok = ca.logic_and(_all_finite(out[0]), _all_finite(out[1]))
    trusted = ca.logic_and(y_ok, law_ok)
    streak_next = ca.if_else(trusted, 0, ca.fmin(streak + 1, bad_sample_limit))
    fail_safe = streak_next >= bad_sample_limit
    volts = ca.if_else(trusted, ca.fmin(ca.fmax(out[0], -v_max), v_max), ca.if_else(fail_safe, 0.0, held))
    status = (STATUS["GAP"] * (1 - gap_ok) + STATUS["SPEED"] * (1 - speed_ok) + STATUS["CURRENT"] * (1 - current_ok)
              + STATUS["LAW"] * ca.logic_and(y_ok, 1 - law_ok) + STATUS["FAIL_SAFE"] * fail_safe)
    memory_next = ca.vertcat(ca.if_else(trusted, out[1], inner), volts, streak_next)
    diagnostics = [ca.if_else(trusted, d, np.nan) for d in out[2:]]
    return ca.Function(law.name(), [y, mem], [volts, memory_next, status, *diagnostics], ["y", "memory"],
                       ["voltage", "memory_next", "status", *law.name_out()[2:]])


def with_fail_safe_memory(start: ca.Function) -> ca.Function:
    """The start Function with the fail-safe's memory appended: 0 V applied, no sample rejected."""
    S = ca.MX if start.is_a("MXFunction") else ca.SX
    args = [S.sym(name) for name in start.name_in()]
    return ca.Function(start.name(), args, [ca.vertcat(start(*args), 0.0, 0.0)], start.name_in(), ["memory"])


class PlanningError(SwitchCasadiError):
    """A controller cannot plan a throw in this context (its design problem has no solution, e.g. a
    throw time the supply cannot reach): the comparison reports the throw as not run, with this reason."""


def measurement_vector(m) -> list[float]:
    """The step Function's input y from a harness Measurement."""
    return [m.gap, m.speed, m.current]


class StepFunctionController:
    """Base of the controllers built as a step Function: ``reset`` builds it (``build``: the law) behind
    the fail-safe (fail_safe_step), ``step`` evaluates it and keeps the memory; wall and CPU time per
    step in ``solve_times`` and ``solve_cpu_times`` (s); each step's status in ``statuses``
    (STATUS_CODES); each diagnostic output per step in ``diagnostics[name]`` (a number, or an array
    for a vector output)."""

    name = "step function"
    bad_sample_limit = BAD_SAMPLE_LIMIT

    def __init__(self):
        self.solve_times: list[float] = []
        self.solve_cpu_times: list[float] = []
        self.diagnostics: dict[str, list] = {}
        self.statuses: list[int] = []
        self.step_function: ca.Function | None = None

    def build(self, context) -> tuple[ca.Function, ca.Function]:
        """The law's step Function (y, memory) -> (voltage, memory_next, *diagnostics) and its start
        Function for this context (its limits and period); sets ``self.reduced``."""
        raise NotImplementedError

    def resting_nut(self, direction) -> float:
        """The nut position (m) a throw in ``direction`` starts from when the context gives none."""
        return self.reduced.resting_nut(direction)

    def reset(self, context) -> None:
        law, start = self.build(context)
        self.limits = MeasurementLimits.of(self.reduced.c, context.v_max)
        self.step_function = fail_safe_step(law, self.limits, context.v_max, self.bad_sample_limit)
        self.start_function = with_fail_safe_memory(start)
        sign, _ = self.reduced.frame(context.direction)
        nut = self.resting_nut(context.direction) if context.start_nut is None else context.start_nut
        lo, hi = self.limits.nut
        if not (isinstance(nut, int | float | np.floating) and lo <= nut <= hi):
            raise ParameterError(f"start_nut = {nut!r} m must be a number within [{lo:g}, {hi:g}] m")
        self.start = (sign, float(nut))
        self.memory0 = np.asarray(self.start_function(sign, nut), dtype=float).ravel()
        self.memory = self.memory0.copy()
        self.solve_times, self.solve_cpu_times, self.statuses = [], [], []
        self.diagnostics = {name: [] for name in self.step_function.name_out()[3:]}

    @property
    def status(self) -> int:
        """The last step's status (0: trusted; else the sum of STATUS_CODES of its causes)."""
        return self.statuses[-1] if self.statuses else 0

    def step(self, m) -> float:
        t0, c0 = time.perf_counter(), time.thread_time()
        out = self.step_function(measurement_vector(m), self.memory)
        self.solve_times.append(time.perf_counter() - t0)
        self.solve_cpu_times.append(time.thread_time() - c0)
        self.memory = np.asarray(out[1]).ravel()
        self.statuses.append(int(out[2]))
        for name, value in zip(self.step_function.name_out()[3:], out[3:], strict=True):
            value = np.asarray(value).ravel()
            self.diagnostics[name].append(float(value[0]) if value.size == 1 else value)
        return float(out[0])
