"""Supply voltage profiles and the supervisory cut-off logic of a throw.

Every profile is piecewise linear in time, so that within one piece the supply is
``voltage + voltage_rate * t`` with constant inputs and the integrator never restarts
inside it; a constant, a step, a list of knots or any function of time (sampled) all reduce
to that. The cut-off rule (paper: "once the blade closes the gap ... the current will rise
and the motor will be switched off"):

* closure: the closing toe (blade A in a normal throw, B in a reverse one) reaches its stock
  rail (gap <= 0);
* detection: the closing toe within ``detection_gap`` (4 mm) of the rail;
* the motor circuit opens ``cutoff_delay`` after closure (end-of-stroke contact), or at an
  overload (|current| > ``trip_current`` later than ``trip_blanking`` after switch-on), or
  ``throw_timeout`` after switch-on if the switch has not closed; after that the armature
  is shorted through R_brake and the non-back-drivable screw holds the toes.

Each event's time is where its signal crosses its level; simulate() finds it by stepping the
integrator to it (Integrator.locate), so it is the solution's own, at any output interval.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .errors import ParameterError
from .model import as_direction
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
NO_LOAD_MARGIN = 0.05      # a closure predicted from the no-load speed is stretched by this fraction
PREDICTION_MARGIN = 0.02   # the predicted time to closure is stretched by this fraction
PREDICTION_SLACK = 5e-3   # s, and this added
RATE_WINDOW = 0.01         # s: the toe speed for the prediction is taken over the last samples this long


@dataclass
class ThrowEvents:
    """What the supervisor saw during a throw (times in s, None if it did not happen).

    landing_speed_m_s: the closing toe's speed towards its rail at closure; obstruction_*: the
    closing toe meeting an obstacle in its gap and leaving it again; started_at, ended_at: the
    throw's time window (a sequence of throws shares one time axis).
    """

    switched_on_at: float
    closed_at: float | None = None
    detected_at: float | None = None
    motor_off_at: float | None = None
    off_reason: str | None = None
    direction: str = "normal"
    landing_speed_m_s: float | None = None
    obstruction_contact_at: float | None = None
    obstruction_released_at: float | None = None
    started_at: float = 0.0
    ended_at: float | None = None


# locate(k, signal, level) -> (time, rate): where ``signal`` (a model output named in
# model.event_signals) crosses ``level`` between samples k - 1 and k, and its rate there
Locate = Callable[[int, str, float], tuple[float, float]]


class Supervisor:
    """Watches the closing toe and the current, and decides when the motor circuit opens.

    direction: the throw's (a model Direction or its name): the supervisor watches the closing
    blade's gap, the output named ``self.gap`` ("gap_a" normal, "gap_b" reverse), the motor
    current (output "current", either sign) and, where the parameters put an obstacle in a gap
    (obstruction_gap: blade A's, obstruction_gap_b: B's), that blade's gap too: ``self.watched``
    names them all. Event times come from ``locate`` where it is given (simulate() steps the
    integrator to each event), else from linear interpolation of the samples.
    """

    def __init__(self, params, profile: VoltageProfile, direction="normal", started_at: float = 0.0):
        self.p = params
        self.direction = as_direction(direction)
        self.gap = self.direction.gap
        self.events = ThrowEvents(switched_on_at=profile.switch_on_time(), direction=self.direction.name,
                                  started_at=started_at)
        self.scheduled_off: tuple[float, str] = (self.events.switched_on_at + params.throw_timeout, "timeout")
        self._motion: tuple[float, float, float] | None = None   # (time, gap, gap rate) last seen
        self.obstacles = {gap: level for gap, level in (("gap_a", params.obstruction_gap),
                                                        ("gap_b", params.obstruction_gap_b)) if level > 0}
        self.watched = (self.gap, "current", *[g for g in self.obstacles if g != self.gap])
        self._blocked_by: str | None = None   # the gap whose obstacle the toe is against
        on_at = self.events.switched_on_at
        volts = abs(profile.value_right(on_at)) if np.isfinite(on_at) else 0.0
        self._no_load_speed = volts / params.K_e * params.screw_ratio   # the toe's, m/s

    def horizon(self) -> float:
        """The time of the next decision as far as it can be foreseen: the scheduled cut-off once the
        switch has closed (or tripped), else the closure predicted from the toe's latest speed plus
        the cut-off delay and a margin; before the toe moves, from the drive's no-load speed at the
        switch-on voltage (V / K_e at the motor: the load only slows it, so the prediction is early,
        and NO_LOAD_MARGIN later), or LOOKAHEAD ahead where neither says anything.

        It only sizes the integrator's calls (a call that ends just past the cut-off computes little
        with the motor wrongly on); every decision is still made on the samples.
        """
        off, reason = self.scheduled_off
        if reason != "timeout":
            return off
        if self._motion is None:
            return min(off, self.events.switched_on_at + LOOKAHEAD)
        t, gap, rate = self._motion
        if rate >= 0 and gap > 0 and self._no_load_speed > 0:
            start = max(t, self.events.switched_on_at)
            return min(off, start + gap / self._no_load_speed * (1 + NO_LOAD_MARGIN) + self.p.cutoff_delay)
        if rate >= 0 or gap <= 0:
            return min(off, t + LOOKAHEAD)
        remaining = gap / -rate
        return min(off, t + remaining * (1 + PREDICTION_MARGIN) + PREDICTION_SLACK + self.p.cutoff_delay)

    def record(self, t: np.ndarray, gap: np.ndarray, until: float = np.inf, locate: Locate | None = None,
               others: dict | None = None) -> None:
        """Note detection, closure and obstacle contacts (up to time ``until``) in samples t of the closing
        toe's gap (and of the other watched gaps, ``others``: {output name: samples})."""
        ev, p = self.events, self.p
        gaps = {self.gap: gap, **(others or {})}
        locate = locate or _interpolator(t, gaps)
        if ev.detected_at is None:
            ev.detected_at = self._first(t, p.detection_gap - gap, locate, self.gap, p.detection_gap, until)[0]
        self._record_obstacles(t, gaps, locate, until)
        if ev.closed_at is None:
            ev.closed_at, rate = self._first(t, -gap, locate, self.gap, 0.0, until)
            if ev.closed_at is not None:
                ev.landing_speed_m_s = -rate
                self.scheduled_off = min(self.scheduled_off, (ev.closed_at + p.cutoff_delay, "end of stroke"))

    def _record_obstacles(self, t, gaps, locate, until) -> None:
        """The first contact of a toe with the obstacle in its gap (gap <= its level), and its end."""
        ev = self.events
        if ev.obstruction_contact_at is None:
            hits = [(self._first(t, level - gaps[g], locate, g, level, until)[0], g)
                    for g, level in self.obstacles.items()]
            hits = [h for h in hits if h[0] is not None]
            if hits:
                ev.obstruction_contact_at, self._blocked_by = min(hits)
        if self._blocked_by is not None and ev.obstruction_released_at is None:
            g, level = self._blocked_by, self.obstacles[self._blocked_by]
            after = np.where(t > ev.obstruction_contact_at, gaps[g] - level, -1.0)
            ev.obstruction_released_at = self._first(t, after, locate, g, level, until, strict=True)[0]

    def observe(self, t: np.ndarray, gap: np.ndarray, current: np.ndarray, locate: Locate | None = None,
                others: dict | None = None) -> tuple[float, str] | None:
        """Record closure/detection in samples t; return (time, reason) of a cut-off within them.

        gap, current: samples of the closing gap and the current; others: of the other watched
        gaps ({output name: samples}). Samples past an earlier cut-off (timeout, trip) were computed
        with the motor still on, so events found there are not recorded.
        """
        locate = locate or _interpolator(t, {self.gap: gap, "current": current, **(others or {})})
        first = min(int(np.searchsorted(t, t[-1] - RATE_WINDOW)), len(t) - 2)   # at least the last two
        if len(t) >= 2 and t[-1] > t[first]:
            self._motion = (float(t[-1]), float(gap[-1]), float((gap[-1] - gap[first]) / (t[-1] - t[first])))
        trip = self._trip(t, current, locate)
        if trip is not None:
            self.scheduled_off = min(self.scheduled_off, (trip, "overload trip"))
        self.record(t, gap, until=self.scheduled_off[0], locate=locate, others=others)
        return self.scheduled_off if self.scheduled_off[0] <= t[-1] else None

    def _trip(self, t, current, locate) -> float | None:
        """The overload trip: |current| >= trip_current, armed trip_blanking after switch-on (a current
        already above the limit when the trip arms trips it then)."""
        armed_at = self.events.switched_on_at + self.p.trip_blanking
        over = np.abs(current) - self.p.trip_current
        k = _first_index(np.where(t >= armed_at, over, -1.0))
        if k is None:
            return None
        if k == 0 or over[k - 1] >= 0:
            return float(max(t[max(k - 1, 0)], armed_at))
        return max(locate(k, "current", float(np.copysign(self.p.trip_current, current[k])))[0], armed_at)

    @staticmethod
    def _first(t, g, locate, signal, level, until=np.inf, strict=False) -> tuple[float | None, float]:
        """(time, rate) of the first crossing of guard g into g >= 0 (g > 0 if strict) in samples t, where
        ``signal`` crosses ``level``; (None, nan) if there is none up to ``until``."""
        k = _first_index(g, strict)
        if k is None:
            return None, np.nan
        when, rate = (float(t[0]), np.nan) if k == 0 else locate(k, signal, level)
        return (when, rate) if when <= until else (None, np.nan)


def _first_index(g: np.ndarray, strict: bool = False) -> int | None:
    """Index of the first sample with g >= 0 (g > 0 if strict), or None."""
    hits = np.flatnonzero(g > 0 if strict else g >= 0)
    return int(hits[0]) if len(hits) else None


def _interpolator(t: np.ndarray, signals: dict[str, np.ndarray]) -> Locate:
    """A locate() by linear interpolation between the samples (when no integrator is at hand)."""
    def locate(k: int, signal: str, level: float) -> tuple[float, float]:
        y = signals[signal]
        rate = (y[k] - y[k - 1]) / (t[k] - t[k - 1])
        return float(t[k - 1] + (level - y[k - 1]) / rate), float(rate)
    return locate



def first_crossing(t: np.ndarray, g: np.ndarray) -> float | None:
    """First time samples g reach g >= 0, linearly interpolated (None if they never do): for
    recordings, where no integrator can locate the event."""
    k = _first_index(g)
    if k is None:
        return None
    return float(t[0]) if k == 0 else _interpolator(t, {"g": g})(k, "g", 0.0)[0]
