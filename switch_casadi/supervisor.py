"""Supply voltage profiles and the supervisory cut-off logic of a throw.

Every profile is piecewise linear in time, so that within one piece the supply is
``voltage + voltage_rate * t`` with constant inputs and the integrator never restarts
inside it; a constant, a step, a list of knots or any function of time (sampled) all reduce
to that. The cut-off rule (paper: "once the blade closes the gap ... the current will rise
and the motor will be switched off"):

* closure: the closing toe (blade A) reaches its stock rail (gap <= 0);
* detection: the closing toe within ``detection_gap`` (4 mm) of the rail;
* the motor circuit opens ``cutoff_delay`` after closure (end-of-stroke contact), or at an
  overload (|current| > ``trip_current`` later than ``trip_blanking`` after switch-on), or
  ``throw_timeout`` after switch-on if the switch has not closed; after that the armature
  is shorted through R_brake and the non-back-drivable screw holds the toes.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .parameters import real_scalar

SUPPLY_LIMIT_V = 1000.0                 # |supply| allowed anywhere, V (no point machine's is near it)
SUPPLY_RANGE_V = (-SUPPLY_LIMIT_V, SUPPLY_LIMIT_V)   # a profile (controllers brake with negative volts)
STEP_RANGE_V = (0.0, SUPPLY_LIMIT_V)                 # a throw's step voltage: CLI --voltage, simulate(), sweeps


def check_supply(value, where: str = "voltage", allowed: tuple[float, float] = SUPPLY_RANGE_V) -> float:
    """A supply voltage as a float, refused outside ``allowed``."""
    v = real_scalar(value)
    if v is None or not np.isfinite(v):
        raise ParameterError(f"{where} = {value!r} must be a finite number of volts")
    lo, hi = allowed
    if not lo <= v <= hi:
        raise ParameterError(f"{where} = {v:g} V is outside the allowed range [{lo:g}, {hi:g}] V")
    return v


class VoltageProfile:
    """A piecewise-linear supply voltage through knots (t_i, V_i); equal times make a jump."""

    def __init__(self, times, values, description: str = "piecewise-linear"):
        times, values = np.asarray(times, dtype=float), np.asarray(values, dtype=float)
        if times.ndim != 1 or times.shape != values.shape or len(times) == 0:
            raise ParameterError("voltage profile: times and values must be 1-D arrays of the same length")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(values))):
            raise ParameterError("voltage profile: times and values must be finite")
        if np.any(np.diff(times) < 0):
            raise ParameterError("voltage profile: times must not decrease")
        outside = np.flatnonzero((values < SUPPLY_RANGE_V[0]) | (values > SUPPLY_RANGE_V[1]))
        if outside.size:
            k = outside[0]
            check_supply(values[k], f"voltage profile at t = {times[k]:g} s")
        self.times, self.values, self.description = times, values, description

    def pieces(self, t_start: float, t_end: float) -> list[tuple[float, float, float, float]]:
        """Linear pieces (start, end, voltage at start, slope) covering [t_start, t_end]."""
        cuts = sorted({t_start, t_end, *(t for t in self.times if t_start < t < t_end)})
        out = []
        for a, b in itertools.pairwise(cuts):
            va, vb = self.value_right(a), self.value_left(b)
            out.append((a, b, va, (vb - va) / (b - a)))
        return out

    def value_right(self, t: float) -> float:
        """V(t+): the value just after t (after a jump at t)."""
        k = np.searchsorted(self.times, t, side="right")
        return self._interp(t, k)

    def value_left(self, t: float) -> float:
        """V(t-): the value just before t."""
        k = np.searchsorted(self.times, t, side="left")
        return self._interp(t, k)

    def _interp(self, t: float, k: int) -> float:
        if k == 0:
            return float(self.values[0])
        if k >= len(self.times):
            return float(self.values[-1])
        t0, t1, v0, v1 = self.times[k - 1], self.times[k], self.values[k - 1], self.values[k]
        return float(v0 + (v1 - v0) * (t - t0) / (t1 - t0)) if t1 > t0 else float(v1)

    def switch_on_time(self) -> float:
        """First time the supply is non-zero (start of the throw), or inf."""
        nonzero = np.flatnonzero(self.values != 0)
        if len(nonzero) == 0:
            return float("inf")
        k = nonzero[0]
        return float(self.times[k - 1] if k > 0 and self.times[k - 1] < self.times[k] else self.times[k])


def constant(voltage: float) -> VoltageProfile:
    return VoltageProfile([0.0], [voltage], f"constant {voltage:g} V")


def step(voltage: float, t_step: float) -> VoltageProfile:
    """0 V until t_step, then ``voltage`` (the paper's Fig 7 input: 120 V at 1 s)."""
    return VoltageProfile([0.0, t_step, t_step], [0.0, 0.0, voltage], f"{voltage:g} V step at {t_step:g} s")


def sampled(function: Callable[[float], float], t_end: float, dt: float) -> VoltageProfile:
    """Any function of time, sampled every dt and joined linearly between samples."""
    times = np.linspace(0.0, t_end, round(t_end / dt) + 1)
    values = np.array([_sample(function, t) for t in times])
    return VoltageProfile(times, values, f"sampled {getattr(function, '__name__', 'function')}")


def _sample(function, t: float) -> float:
    """One value of a voltage function of time: a real number (a 1-element array is taken as one)."""
    value = function(t)
    array = np.asarray(value)
    if array.size != 1 or real_scalar(array.reshape(())[()]) is None:
        what = f"an array of shape {array.shape}" if array.size != 1 else f"{value!r}"
        raise ParameterError(f"voltage function {getattr(function, '__name__', function)!r} returned {what} at "
                             f"t = {t:g} s; it must return one number (V) for one time (s)")
    return float(array.reshape(())[()])


def as_profile(voltage, t_step: float, t_end: float, dt: float) -> VoltageProfile:
    """Turn the simulate() voltage argument (number, profile, knots or callable) into a profile.

    A number is a step at t_step (constant from 0 if t_step = 0), within STEP_RANGE_V (0-1000 V); a
    profile may be negative (braking) down to -1000 V. A step at or after t_end would
    simulate a throw that never starts, and is refused (pass a VoltageProfile to simulate one).
    """
    if isinstance(voltage, VoltageProfile):
        return voltage
    if real_scalar(voltage) is not None:
        v = check_supply(voltage, "voltage", STEP_RANGE_V)
        if v != 0 and t_step >= t_end:
            raise ParameterError(f"t_step = {t_step:g} s is not before t_end = {t_end:g} s: the {v:g} V step "
                                 "never happens and no throw is simulated (to simulate rest only, use voltage = 0)")
        return step(v, t_step) if t_step > 0 else constant(v)
    if callable(voltage):
        return sampled(voltage, t_end, dt)
    try:
        times, values = zip(*voltage, strict=True)
    except (TypeError, ValueError):
        raise ParameterError(f"voltage = {voltage!r}: give a number (V), a VoltageProfile, "
                             "[(t, V), ...] knots, or a function of time") from None
    return VoltageProfile(times, values)


LOOKAHEAD = 0.5            # s: how far ahead the supervisor looks while it cannot predict closure
PREDICTION_MARGIN = 0.02   # the predicted time to closure is stretched by this fraction
PREDICTION_SLACK = 5e-3   # s, and this added
RATE_WINDOW = 0.01         # s: the toe speed for the prediction is taken over the last samples this long


@dataclass
class ThrowEvents:
    """What the supervisor saw during a throw (times in s, None if it did not happen)."""

    switched_on_at: float
    closed_at: float | None = None
    detected_at: float | None = None
    motor_off_at: float | None = None
    off_reason: str | None = None


class Supervisor:
    """Watches the closing toe and the current, and decides when the motor circuit opens."""

    def __init__(self, params, profile: VoltageProfile):
        self.p = params
        self.events = ThrowEvents(switched_on_at=profile.switch_on_time())
        self.scheduled_off: tuple[float, str] = (self.events.switched_on_at + params.throw_timeout, "timeout")
        self._motion: tuple[float, float, float] | None = None   # (time, gap, gap rate) last seen

    def horizon(self) -> float:
        """The time of the next decision as far as it can be foreseen: the scheduled cut-off once the
        switch has closed (or tripped), else the closure predicted from the toe's latest speed plus
        the cut-off delay and a margin, or LOOKAHEAD ahead while the toe is not closing.

        It only sizes the integrator's calls (a call that ends just past the cut-off computes little
        with the motor wrongly on); every decision is still made on the samples.
        """
        off, reason = self.scheduled_off
        if reason != "timeout":
            return off
        if self._motion is None:
            return min(off, self.events.switched_on_at + LOOKAHEAD)
        t, gap, rate = self._motion
        if rate >= 0 or gap <= 0:
            return min(off, t + LOOKAHEAD)
        remaining = gap / -rate
        return min(off, t + remaining * (1 + PREDICTION_MARGIN) + PREDICTION_SLACK + self.p.cutoff_delay)

    def record(self, t: np.ndarray, gap: np.ndarray, until: float = np.inf) -> None:
        """Note detection and closure (up to time ``until``) in samples t of the closing toe's gap."""
        ev, p = self.events, self.p
        if ev.detected_at is None:
            ev.detected_at = _first_crossing(t, p.detection_gap - gap, until)
        if ev.closed_at is None:
            ev.closed_at = _first_crossing(t, -gap, until)
            if ev.closed_at is not None:
                self.scheduled_off = min(self.scheduled_off, (ev.closed_at + p.cutoff_delay, "end of stroke"))

    def observe(self, t: np.ndarray, gap: np.ndarray, current: np.ndarray) -> tuple[float, str] | None:
        """Record closure/detection in samples t; return (time, reason) of a cut-off within them.

        Samples past an earlier cut-off (timeout, trip) were computed with the motor still on, so
        events found there are not recorded.
        """
        first = min(int(np.searchsorted(t, t[-1] - RATE_WINDOW)), len(t) - 2)   # at least the last two
        if len(t) >= 2 and t[-1] > t[first]:
            self._motion = (float(t[-1]), float(gap[-1]), float((gap[-1] - gap[first]) / (t[-1] - t[first])))
        armed = t >= self.events.switched_on_at + self.p.trip_blanking
        trip = _first_crossing(t, np.where(armed, np.abs(current) - self.p.trip_current, -1.0))
        if trip is not None:
            self.scheduled_off = min(self.scheduled_off, (trip, "overload trip"))
        self.record(t, gap, until=self.scheduled_off[0])
        return self.scheduled_off if self.scheduled_off[0] <= t[-1] else None


def _first_crossing(t: np.ndarray, g: np.ndarray, until: float = np.inf) -> float | None:
    """First time g becomes >= 0, linearly interpolated between samples (None if after until)."""
    hits = np.flatnonzero(g >= 0)
    if len(hits) == 0:
        return None
    k = hits[0]
    when = float(t[0]) if k == 0 else float(t[k - 1] + (t[k] - t[k - 1]) * (-g[k - 1]) / (g[k] - g[k - 1]))
    return when if when <= until else None
