"""The online monitor: samples in one at a time, the switch's estimated state and health out.

``Monitor.update(t, voltage, current, ...)`` takes one sample and returns an ``Estimate``: both
toes with standard deviations, the load on the drive, the tracked parameters, a probability per
class and the alarm. Every sample is one call of the bank's step Function (bank.py), compiled to C
when a compiler is there (switch_casadi.compiled: built once, cached), else CasADi's virtual machine.
"""

from __future__ import annotations

import gc
import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from .. import compiled
from ..calibration.replay import check_at_rest
from ..errors import ParameterError
from ..model import SwitchModel
from .bank import FED_FRACTION, BankSettings, FilterBank
from .filter import PARAMETERS, NoiseSettings
from .native import NativeFunction
from .reduced import MEASURED

log = logging.getLogger(__name__)
OPTIONAL = MEASURED[1:]    # signals beside the current a machine may have


@dataclass(frozen=True)
class Estimate:
    """The monitor's view after one sample (SI units)."""

    t: float
    toe_a: float
    toe_a_sd: float
    toe_b: float
    toe_b_sd: float
    load: float
    load_sd: float
    parameters: dict          # {tracked parameter: (estimate, standard deviation)}
    probabilities: dict       # {class: probability}, summing to 1
    alarm: bool
    alarm_class: str | None


class Monitor:
    """An online estimator for ``model`` throwing in ``direction`` (see the package docstring).

    noise, settings: NoiseSettings and BankSettings; params: the machine's baseline parameters
    (default the model's); compiled: run the step as compiled C (falls back to the virtual machine
    with a warning when it cannot be built); signals: what the machine measures (the current and any
    of OPTIONAL); a sample may still leave any of them out.
    """

    def __init__(self, model: SwitchModel, direction="normal", noise: NoiseSettings | None = None,
                 settings: BankSettings | None = None, params=None, compiled: bool = True,
                 n_elements: int | None = None, bank=None, signals: tuple[str, ...] = ("current",)):
        self.bank = FilterBank(model, direction, noise, settings, params, n_elements, bank, signals)
        self.signals = self.bank.signals
        self.classes = self.bank.classes
        self.ambiguous = self.bank.ambiguous       # classes these signals cannot tell from healthy: never alarmed
        self.step_function = self.bank.step
        self._runner = self._compile() if compiled else _VirtualMachine(self.step_function)
        self._names = self.bank.output_names
        self._index = {name: k for k, name in enumerate(self._names)}
        self._optional = set(self.signals[1:])
        self.reset()

    def _compile(self):
        """The step as compiled C, called through ctypes (native.py); CasADi's virtual machine when no
        library can be built."""
        fn = self.step_function
        key = fn.serialize().encode()
        functions, status = compiled.library("monitor", key, lambda: [fn], [fn.name()])
        path = compiled.library_path("monitor", key)
        if functions is None or not path.exists():
            log.warning("monitor: %s", status)
            return _VirtualMachine(fn)
        return _Native(NativeFunction(path, fn))

    def reset(self) -> None:
        """Forget the throw: the next sample starts a new one, the switch at rest in its end position."""
        self.started, self.t_last = False, -math.inf

    @property
    def memory(self) -> np.ndarray | None:
        """The bank's memory after the last sample (None before the first)."""
        return self._runner.memory.copy() if self.started else None

    def update(self, t: float, voltage: float, current: float = math.nan, **signals) -> Estimate:
        """Take in one sample: time (s), supply voltage (V, as recorded: signed in the throw
        direction), current (A) and any of toe_a, toe_b (m), motor_speed (rad/s), actuator_force (N);
        NaN (or leaving one out) means not measured in this sample."""
        out = self.update_vector(t, voltage, current, **signals)
        return self.estimate(t, out)

    def update_vector(self, t: float, voltage: float, current: float = math.nan, **signals) -> np.ndarray:
        """As update(), the outputs as a vector laid out by ``output_names`` (the fast path)."""
        if signals and not self._optional.issuperset(signals):
            unknown = sorted(set(signals) - self._optional)[0]
            raise ParameterError(f"signal {unknown!r} is not among those this monitor was built for "
                                 f"({', '.join(self.signals)})")
        if not (math.isfinite(t) and t > self.t_last):
            raise ParameterError(f"t = {t!r} s: sample times must be finite and increasing (last {self.t_last!r} s)")
        if not math.isfinite(voltage):
            raise ParameterError(f"voltage = {voltage!r} V at t = {t} s must be finite")
        values = [float(current)] + [float(signals.get(name, math.nan)) for name in self.signals[1:]]
        if any(math.isinf(v) for v in values):
            measured = dict(zip(self.signals, values, strict=True))
            raise ParameterError(f"an infinite measurement at t = {t} s: {measured}")
        mask = [0.0 if math.isnan(v) else 1.0 for v in values]
        if not self.started:
            self._check_before_switch_on(t, voltage)
            self._runner.start(self.bank.start(t))
            self.started = True
        self.t_last = t
        return self._runner.step(t, voltage, [0.0 if math.isnan(v) else v for v in values], mask)

    def _check_before_switch_on(self, t: float, voltage: float) -> None:
        """A throw's first sample must come before its switch-on: the filters start at rest, which
        a switch already fed (and perhaps moving) is not."""
        fed = FED_FRACTION * self.bank.settings.rated_voltage
        if abs(voltage) > fed:
            raise ParameterError(f"the first sample of the throw (t = {t:.6g} s) has the supply on ({voltage:.4g} V, "
                                 f"above {fed:.4g} V): the monitor watches a throw from before its switch-on; "
                                 "record from before it (a pre-trigger)")

    @property
    def output_names(self) -> list[str]:
        return list(self._names)

    def estimate(self, t: float, out: np.ndarray) -> Estimate:
        """An Estimate from an output vector."""
        g = {name: float(out[k]) for name, k in self._index.items()}
        alarm = g["alarm"] > 0.5
        return Estimate(t, g["toe_a"], g["toe_a_sd"], g["toe_b"], g["toe_b_sd"], g["load"], g["load_sd"],
                        {n: (g[n], g[f"{n}_sd"]) for n in PARAMETERS},
                        {c: g[f"p_{c}"] for c in self.classes}, alarm,
                        self.classes[round(g["alarm_class"])] if alarm else None)

    def replay(self, recording) -> dict:
        """Stream a Recording through the monitor from a fresh start: {"t", each output name: array,
        "per_sample_s": the CPU time of each update (this thread's), "wall_s": its wall time,
        "alarm_at_s", "alarm_fault", "ambiguous": the classes these signals cannot tell from healthy}.
        A recording that starts with the switch already moving is refused (check_at_rest)."""
        if "supply_voltage" not in recording or "current" not in recording:
            raise ParameterError(f"{recording.source}: the monitor needs supply_voltage and current; "
                                 f"it has {', '.join(recording.names) or 'none'}")
        check_at_rest(recording, self.bank.model, self.bank.direction.name)   # the filters start at rest
        self.reset()
        present = [name for name in self.signals[1:] if name in recording]
        V, I = recording["supply_voltage"], recording["current"]
        extra = {name: recording[name] for name in present}
        n = len(recording.t)
        rows, cpu, wall = np.zeros((n, len(self._names))), np.zeros(n), np.zeros(n)
        v, collecting = 0.0, gc.isenabled()
        gc.disable()          # as a real-time loop would: no collection pauses between samples
        try:
            for k, t in enumerate(recording.t):
                v = float(V[k]) if math.isfinite(V[k]) else v          # a missing voltage sample: the last one held
                start, start_cpu = time.perf_counter(), time.thread_time()
                rows[k] = self.update_vector(float(t), v, float(I[k]),
                                             **{name: float(x[k]) for name, x in extra.items()})
                cpu[k], wall[k] = time.thread_time() - start_cpu, time.perf_counter() - start
        finally:
            if collecting:
                gc.enable()
        result = {"t": np.asarray(recording.t), **{name: rows[:, k] for k, name in enumerate(self._names)},
                  "per_sample_s": cpu, "wall_s": wall}
        hits = np.flatnonzero(rows[:, self._index["alarm"]] > 0.5)
        result["alarm_at_s"] = float(recording.t[hits[0]]) if len(hits) else None
        result["alarm_fault"] = self.classes[round(rows[hits[0], self._index["alarm_class"]])] if len(hits) else None
        result["ambiguous"] = list(self.ambiguous)
        return result


class _VirtualMachine:
    """The step Function evaluated by CasADi, the memory kept here."""

    def __init__(self, fn):
        self.fn, self.memory = fn, None

    def start(self, memory: np.ndarray) -> None:
        self.memory = memory

    def step(self, t, voltage, y, mask) -> np.ndarray:
        memory, out = self.fn(self.memory, t, voltage, y, mask)
        self.memory = np.asarray(memory).ravel()
        return np.asarray(out).ravel()


class _Native:
    """The compiled step on its own buffers: the memory stays in the C function's input buffer."""

    def __init__(self, native: NativeFunction):
        self.native = native
        self.memory, self._t, self._v, self._y, self._mask = native.inputs
        self._memory_next, self._out = native.outputs

    def start(self, memory: np.ndarray) -> None:
        self.memory[:] = memory

    def step(self, t, voltage, y, mask) -> np.ndarray:
        self._t[0], self._v[0], self._y[:], self._mask[:] = t, voltage, y, mask
        self.native.run()
        self.memory[:] = self._memory_next
        return self._out.copy()

