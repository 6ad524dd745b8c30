"""Controllers whose control step is one CasADi Function, so that Python and generated C compute
the same thing.

The step is ``step_function(y, memory) -> (voltage, memory_next, *diagnostics)`` with
y = (gap m, motor speed rad/s, current A), the measurement order of the harness and of the C API
(export.py): the closing blade's gap, and speed and current in the throw's direction (as the
supply sees them through the direction relay), and the voltage is the supply in that direction.
``memory`` is everything the controller keeps between samples (an integrator, an estimator's
state, a warm start); ``start_function(direction, nut) -> memory`` gives it before switch-on, for
the throw's direction (+1 normal, -1 reverse) and the drive's nut position (m). Python evaluates
both Functions in CasADi's virtual machine; export.py generates them as C.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np


def measurement_vector(m) -> list[float]:
    """The step Function's input y from a harness Measurement."""
    return [m.gap, m.speed, m.current]


class StepFunctionController:
    """Base of the controllers built as a step Function: ``reset`` builds it (``build``), ``step``
    evaluates it and keeps the memory; wall and CPU time per step in ``solve_times`` and
    ``solve_cpu_times`` (s); each diagnostic output per step in ``diagnostics[name]`` (a number, or
    an array for a vector output)."""

    name = "step function"

    def __init__(self):
        self.solve_times: list[float] = []
        self.solve_cpu_times: list[float] = []
        self.diagnostics: dict[str, list] = {}
        self.step_function: ca.Function | None = None

    def build(self, context) -> tuple[ca.Function, ca.Function]:
        """The step Function and the start Function for this context (its limits and period)."""
        raise NotImplementedError

    def resting_nut(self, direction) -> float:
        """The nut position (m) a throw in ``direction`` starts from when the context gives none."""
        return self.reduced.resting_nut(direction)

    def reset(self, context) -> None:
        self.step_function, self.start_function = self.build(context)
        sign, _ = self.reduced.frame(context.direction)
        nut = self.resting_nut(context.direction) if context.start_nut is None else context.start_nut
        self.start = (sign, float(nut))
        self.memory0 = np.asarray(self.start_function(sign, nut), dtype=float).ravel()
        self.memory = self.memory0.copy()
        self.solve_times, self.solve_cpu_times = [], []
        self.diagnostics = {name: [] for name in self.step_function.name_out()[2:]}

    def step(self, m) -> float:
        t0, c0 = time.perf_counter(), time.thread_time()
        out = self.step_function(measurement_vector(m), self.memory)
        self.solve_times.append(time.perf_counter() - t0)
        self.solve_cpu_times.append(time.thread_time() - c0)
        self.memory = np.asarray(out[1]).ravel()
        for name, value in zip(self.step_function.name_out()[2:], out[2:], strict=True):
            value = np.asarray(value).ravel()
            self.diagnostics[name].append(float(value[0]) if value.size == 1 else value)
        return float(out[0])
