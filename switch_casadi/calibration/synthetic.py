"""Synthetic recordings: a simulated throw recorded the way a data logger records it.

``synthetic_recording`` samples simulate()'s throw (supervisor and all: its cut-off shows in the
supply voltage, as in a real recording) with white noise. ``degrade`` turns any simulated throw
into what a logger writes: resampled at the logger's rate, a pre-trigger before switch-on, white
noise, a sensor's zero offset, an ADC's quantisation and saturation over its stated range, and
single outliers. ``sagging_supply_throw`` simulates a throw from a supply with an internal
resistance: the model has no supply impedance, so the terminal voltage V0 - R_s I is found by a
fixed-point iteration and the recorded throw is simulated with that sagged voltage itself (the
current, the motion and the voltage on the file are one consistent solution). Everything is
seeded, so a recording is reproducible.
"""

from __future__ import annotations

import numpy as np

from ..errors import ParameterError
from ..recording import Recording
from ..simulate import simulate
from ..supervisor import VoltageProfile
from .supply import douglas_peucker

REALISTIC_NOISE = {"current": 0.1, "toe_a": 1e-4}   # 0.1 A, 0.1 mm
LOGGER_SIGNALS = ("supply_voltage", "current", "toe_a", "toe_b")

# The ADC's input range of each channel (SI units): a 12-bit converter over it resolves
# 200 A / 4096 = 0.049 A, 0.15 m / 4096 = 0.037 mm and 400 V / 4096 = 0.098 V. Beyond it a
# sample saturates at the range's end, as a converter's does.
LOGGER_RANGES = {"current": (-100.0, 100.0), "toe_a": (-0.025, 0.125), "toe_b": (-0.025, 0.125),
                 "supply_voltage": (-200.0, 200.0), "actuator_force": (-20e3, 20e3)}
OUTLIER_SIZE = 40.0       # an outlier is this many noise levels (or quantisation steps) off, either sign
SAG_TOLERANCE = 0.01      # V: the sagged supply's knots follow V0 - R_s I within this
SAG_ITERATIONS = 8


def synthetic_recording(model, params=None, voltage: float = 120.0, t_step: float = 0.5, t_end: float = 5.0,
                        rate: float = 1000.0, noise: dict | None = None, seed: int = 0,
                        signals=("supply_voltage", "current", "toe_a"), rtol: float = 1e-8,
                        source: str | None = None, direction: str = "normal") -> Recording:
    """A Recording of the throw with ``params`` (default the model's): ``signals`` at ``rate`` Hz with
    noise {signal: standard deviation} (default REALISTIC_NOISE; {} for none)."""
    noise = REALISTIC_NOISE if noise is None else noise
    for name in noise:
        if name not in signals:
            raise ParameterError(f"noise: {name!r} is not among the recorded signals {signals}")
    res = simulate(model, voltage=voltage, t_step=t_step, t_end=t_end, dt=1.0 / rate, params=params, rtol=rtol,
                   atol=rtol, direction=direction)
    rng = np.random.default_rng(seed)
    values = {}
    for name in signals:
        y = np.array(res[name], dtype=float)
        if noise.get(name):
            y = y + rng.normal(0.0, noise[name], len(y))
        values[name] = y
    units = {name: res.units[name] for name in signals}
    metadata = {"synthetic": True, "voltage": voltage, "t_step": t_step, "noise": dict(noise), "seed": seed,
                "events": res.events_dict()}
    return Recording(np.array(res.t), values, units, source or f"synthetic {voltage:g} V, seed {seed}", metadata)


# ----------------------------------------------------------------------------- a sagging supply
def sagging_supply_throw(model, voltage: float, internal_resistance: float, *, t_step: float = 0.5,
                         t_end: float = 5.0, dt: float = 5e-4, params=None, rtol: float = 1e-8,
                         direction: str = "normal"):
    """simulate() of a throw from a source of EMF ``voltage`` [V] behind ``internal_resistance`` [ohm].

    The terminal voltage is V(t) = V0 - R_s i(t) while the motor circuit is closed (i the supply
    current in the throw direction). Starting from the stiff supply, each pass simulates with the
    terminal voltage of the last pass's current as a piecewise-linear profile (knots within
    SAG_TOLERANCE of it); the map contracts by about R_s / (R_s + R_m), so a few passes settle it.
    The result's ``metadata["sag"]`` holds R_s, the passes and ``consistency_V``: the largest
    |V - (V0 - R_s i)| of the returned throw over its closed-circuit samples.
    """
    if not (isinstance(internal_resistance, int | float) and 0 <= internal_resistance < 100):
        raise ParameterError(f"internal_resistance = {internal_resistance!r} ohm must be a number in [0, 100)")
    run = dict(t_end=t_end, dt=dt, params=params, rtol=rtol, atol=rtol, direction=direction)
    res = simulate(model, voltage=voltage, t_step=t_step, **run)
    change, passes = np.inf, 0
    while internal_resistance > 0 and change > 2 * SAG_TOLERANCE and passes < SAG_ITERATIONS:
        t_prev, v_prev, off_prev = _times(res), _terminal_voltage(res, voltage, internal_resistance, t_step), _off(res)
        res = simulate(model, voltage=_sag_profile(t_prev, v_prev, t_step, voltage), t_step=t_step, **run)
        t_new, v_new = _times(res), _terminal_voltage(res, voltage, internal_resistance, t_step)
        both = (t_new > t_step) & (t_new < min(off_prev, _off(res)) - dt)
        change = float(np.max(np.abs(np.interp(t_new, t_prev, v_prev) - v_new)[both], initial=0.0))
        passes += 1
    closed = np.abs(np.asarray(res["supply_voltage"])) > 0
    error = np.abs(np.abs(np.asarray(res["supply_voltage"])) - _terminal_voltage(res, voltage, internal_resistance,
                                                                                 t_step))
    res.metadata["sag"] = {"internal_resistance_ohm": float(internal_resistance), "emf_V": float(voltage),
                           "passes": passes, "consistency_V": float(np.max(error[closed], initial=0.0))}
    return res


def _off(res) -> float:
    off = res.events.motor_off_at
    return float(res.t[-1]) if off is None else float(off)


def _times(res) -> np.ndarray:
    return np.asarray(res.t, dtype=float)


def _terminal_voltage(res, emf: float, resistance: float, t_step: float) -> np.ndarray:
    """V0 - R_s i in the throw direction while the circuit is closed; 0 before the step; after the
    cut-off its last closed value held (the open circuit draws nothing from it, and a next pass
    whose cut-off comes a little later meets no jump)."""
    t = _times(res)
    sign = np.sign(np.sum(np.asarray(res["supply_voltage"]))) or 1.0
    closed = np.abs(np.asarray(res["supply_voltage"])) > 0
    v = np.where(closed, emf - resistance * sign * np.asarray(res["current"], dtype=float), np.nan)
    last = np.flatnonzero(closed)
    if last.size:
        v[last[-1] + 1:] = v[last[-1]]
    v[t < t_step] = 0.0
    return np.where(np.isnan(v), emf, v)


def _sag_profile(t: np.ndarray, v: np.ndarray, t_step: float, emf: float) -> VoltageProfile:
    """Knots through the terminal voltage: 0 up to the step, a jump to the EMF (no current flows yet
    through the winding's inductance), then Douglas-Peucker knots through V0 - R_s i."""
    after = np.flatnonzero(t > t_step)
    ta, va = np.r_[t_step, t[after]], np.r_[emf, v[after]]
    keep = sorted(douglas_peucker(ta, va, SAG_TOLERANCE))
    times = np.r_[0.0, t_step, ta[keep]] if t_step > 0 else ta[keep]
    values = np.r_[0.0, 0.0, va[keep]] if t_step > 0 else va[keep]
    return VoltageProfile(times, values, f"{emf:g} V behind a resistance, sagging")


# ----------------------------------------------------------------------------- what a logger writes
def degrade(throw, *, rate_hz: float = 2000.0, current_noise: float = 0.15, toe_noise: float = 2e-4,
            voltage_noise: float = 0.2, force_noise: float = 0.0, current_offset: float = 0.0,
            toe_offset: float = 0.0, bits: int | None = 12, ranges: dict | None = None,
            pre_trigger_s: float | None = None, outliers: int | dict = 0, signals=None, seed: int = 0,
            source: str | None = None) -> Recording:
    """The Recording a data logger makes of ``throw`` (a SimulationResult or a Recording).

    rate_hz: the logger's rate; its samples are the throw's own samples at t0 + k / rate_hz, so
    the throw must be sampled on a uniform grid whose rate is a whole multiple of it (simulate with
    dt = 1 / (n rate_hz)); nothing is interpolated. pre_trigger_s: the logger starts this long
    before switch-on (None: at the throw's first sample). Then, in this order, as in a logger:
    white noise (standard deviations in SI units: current_noise A, toe_noise m on toe_a and toe_b,
    voltage_noise V, force_noise N), a zero offset (current_offset A, toe_offset m), quantisation
    to ``bits`` over each channel's range (``ranges`` or LOGGER_RANGES; saturating at its ends;
    None: no quantisation), and ``outliers`` single-sample outliers on the current (or
    {signal: count}), each OUTLIER_SIZE noise levels off. signals: the channels recorded
    (default LOGGER_SIGNALS that the throw has, and actuator_force if force_noise is given).
    ``metadata["logger"]`` records every setting and the outliers' rows; ``metadata["events"]``
    the throw's events.
    """
    rng = np.random.default_rng(seed)
    t_all = np.asarray(throw.t, dtype=float)
    rows = _logger_rows(t_all, rate_hz, _switch_on(throw), pre_trigger_s)
    names = _logger_signals(throw, signals, force_noise)
    ranges = {**LOGGER_RANGES, **(ranges or {})}
    noise = {"current": current_noise, "toe_a": toe_noise, "toe_b": toe_noise, "supply_voltage": voltage_noise,
             "actuator_force": force_noise}
    offsets = {"current": current_offset, "toe_a": toe_offset, "toe_b": toe_offset}
    counts = {"current": outliers} if isinstance(outliers, int) else dict(outliers)
    for kind, table in (("noise", noise), ("offset", offsets)):
        for name, value in table.items():
            if not (isinstance(value, int | float) and np.isfinite(value)) or (kind == "noise" and value < 0):
                raise ParameterError(f"degrade: the {name} {kind} = {value!r} must be a finite number"
                                     + (" >= 0" if kind == "noise" else ""))
    values, outlier_rows, steps = {}, {}, {}
    for name in names:
        y = np.array(throw[name], dtype=float)[rows]
        y = y + rng.normal(0.0, noise.get(name, 0.0), len(y)) + offsets.get(name, 0.0)
        if bits is not None:
            y, steps[name] = _quantise(y, ranges, name, bits)
        count = counts.pop(name, 0)
        if count:
            size = OUTLIER_SIZE * max(noise.get(name, 0.0), steps.get(name, 0.0), 1e-12)
            picked = np.sort(rng.choice(np.arange(1, len(y) - 1), size=count, replace=False))
            y[picked] += size * rng.choice([-1.0, 1.0], size=count)
            outlier_rows[name] = picked.tolist()
        values[name] = y
    if counts:
        raise ParameterError(f"degrade: outliers on {', '.join(counts)}, which is not recorded; recorded: "
                             f"{', '.join(names)}")
    events = throw.events_dict() if hasattr(throw, "events_dict") else throw.metadata.get("events", {})
    logger = {"rate_hz": rate_hz, "noise": {n: noise.get(n, 0.0) for n in names},
              "offsets": {n: offsets.get(n, 0.0) for n in names}, "bits": bits,
              "quantisation_step": steps, "pre_trigger_s": pre_trigger_s, "outlier_rows": outlier_rows,
              "seed": seed, **({"sag": throw.metadata["sag"]} if "sag" in throw.metadata else {})}
    units = {n: throw.units[n] for n in names}
    return Recording(t_all[rows], values, units, source or f"logger {rate_hz:g} Hz, seed {seed}",
                     {"synthetic": True, "logger": logger, "events": events})


def _switch_on(throw) -> float | None:
    if hasattr(throw, "events"):
        return float(throw.events.switched_on_at)
    events = throw.metadata.get("events") or {}
    return events.get("switched_on_at")


def _logger_rows(t: np.ndarray, rate_hz, switch_on, pre_trigger_s) -> np.ndarray:
    """The rows of the throw's samples at the logger's times (exactly on its grid, none between)."""
    if not (isinstance(rate_hz, int | float) and 0 < rate_hz <= 1e6):
        raise ParameterError(f"degrade: rate_hz = {rate_hz!r} must be in (0, 1e6] Hz")
    dt = float(np.median(np.diff(t)))
    stride = 1.0 / (rate_hz * dt)
    if abs(stride - round(stride)) > 1e-6 * stride or round(stride) < 1:
        raise ParameterError(f"degrade: the throw is sampled at {1 / dt:.6g} Hz, not a whole multiple of "
                             f"rate_hz = {rate_hz:g} Hz; simulate with dt = 1 / (n * rate_hz)")
    start = t[0]
    if pre_trigger_s is not None:
        if switch_on is None:
            raise ParameterError("degrade: pre_trigger_s needs the throw's switch-on time (its events)")
        if not (isinstance(pre_trigger_s, int | float) and 0 <= pre_trigger_s <= switch_on - t[0] + 1e-9 * dt):
            raise ParameterError(f"degrade: pre_trigger_s = {pre_trigger_s!r} s must be in [0, "
                                 f"{switch_on - t[0]:g}] s (the throw starts {switch_on - t[0]:g} s before "
                                 "switch-on)")
        start = t[0] + dt * np.floor((switch_on - pre_trigger_s - t[0]) / dt + 1e-6)
    k = (t - t[0]) / dt
    on_grid = np.abs(k - np.round(k)) < 1e-6
    logger = on_grid & (np.round(k).astype(int) % round(stride) == 0) & (t >= start - 1e-9 * dt)
    return np.flatnonzero(logger)


def _logger_signals(throw, signals, force_noise) -> list[str]:
    available = throw.signals if hasattr(throw.signals, "keys") else {}
    if signals is None:
        wanted = [*LOGGER_SIGNALS, *(["actuator_force"] if force_noise else [])]
        return [n for n in wanted if n in available]
    for name in signals:
        if name not in available:
            raise ParameterError(f"degrade: the throw has no signal {name!r}")
    return list(signals)


def _quantise(y: np.ndarray, ranges: dict, name: str, bits) -> tuple[np.ndarray, float]:
    """y rounded to the nearest of 2**bits levels over the channel's range, saturating at its ends."""
    if not (isinstance(bits, int) and 1 <= bits <= 32):
        raise ParameterError(f"degrade: bits = {bits!r} must be an integer in [1, 32]")
    if name not in ranges:
        raise ParameterError(f"degrade: no range for {name!r} to quantise over; give ranges={{{name!r}: (lo, hi)}}")
    lo, hi = ranges[name]
    step = (hi - lo) / 2**bits
    return np.clip(lo + step * np.round((y - lo) / step), lo, hi), float(step)
