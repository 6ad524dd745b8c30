"""A measured throw replayed through the model: its supply voltage as the input, the model's outputs
at the sample times, and their sensitivities to the fitted parameters.

The measured supply voltage is the input (``supply``: compressed into a few linear pieces, its
switch-on and cut-off placed between samples), so the supervisor's cut-off needs no modelling.

The model is integrated on a uniform grid at the recording's median sample interval, starting at
its first sample, plus every knot of the supply; a sample on that grid reads it, a sample off it
(irregular sampling) is interpolated by a cubic through the four nearest grid times of its supply
piece. The recording must start where simulate() starts a throw, before switch-on: at rest for a
normal throw, at the normal end for a reverse one (the direction is found from where the toes
start); a missing sample (NaN) is left out of the fit, a gap is integrated through. A throw is
replayed in its direction: the drives' relay set, the supply given in the throw direction.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from ..errors import ParameterError
from ..forward_sensitivity import (
    OutputSensitivities,
    SensitivityIntegrator,
    Trajectory,
    balanced_seeds,
    sensitivity_size,
)
from ..model import as_direction
from ..supervisor import SUPPLY_LIMIT_V
from .noise import noise_level
from .supply import SupplyProfile, compress_supply, locate_cut_off, locate_switch_on, step_supply

SUPPLY = "supply_voltage"
MEASURABLE = ("current", "toe_a", "toe_b", "actuator_force")   # what a logger records beside the supply
PHYSICAL_LIMIT = 10.0               # a sample further than this many ranges outside its channel's is refused
STALL_VOLTAGE = SUPPLY_LIMIT_V      # V: the stall current's voltage when no supply is recorded
MAX_SAMPLE_INTERVAL = 0.02          # s: a recording sampled more slowly than 50 Hz cannot show a throw
REST_TOLERANCE = 0.1                # a toe within this fraction of the stroke of its start counts as at rest
CALL_SIZE = 2048                    # intervals per integrator call: one size, so one integrator is built
END_STATE_STEP = 1e-6              # relative step of the end state's central differences
ON_GRID = 1e-6                      # a time within this fraction of the interval of a grid time is on it
EVENTS = ("switch_on", "cut_off")   # the supply's events whose times a fit may refine (``Replay.evaluate``)


# ----------------------------------------------------------------------------- a measured throw
@dataclass
class MeasuredThrow:
    """A recording prepared for fitting: the signals to fit, their noise, the replayed supply.

    signals: {name: samples (NaN where missing)}, model outputs; noise: {name: estimated standard
    deviation}; supply: the compressed supply (``compress_supply``), or a step for a recording
    without a voltage column.
    """

    source: str
    t: np.ndarray
    signals: dict[str, np.ndarray]
    noise: dict[str, float]
    supply: SupplyProfile
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    direction: str = "normal"
    # {parameter: the size of its sensitivity direction in the last replay}: how a new replay of this
    # throw balances its directions from its first call on (``Replay``)
    direction_sizes: dict[str, float] = field(default_factory=dict, repr=False, compare=False)

    @property
    def t_end(self) -> float:
        return float(self.t[-1])


def measured_throw(recording, model, signals=None, voltage: float | None = None, t_step: float | None = None,
                   tolerance: float | None = None, t_off: float | None = None,
                   direction: str | None = None) -> MeasuredThrow:
    """Prepare a recording (``switch_casadi.recording.Recording``) for fitting ``model``.

    signals: the outputs to fit (default the MEASURABLE ones the recording has: what a logger
    records, never a contact force or a penetration a simulate --out file also carries). The
    supply comes from the recording's supply_voltage column, or, if it has none, from
    ``voltage``: a step at ``t_step`` (default the first sample), cut off at ``t_off`` (default:
    found in the current, ``supply.cut_off_in_current``). direction: "normal", "reverse" or None (found
    from where the toes start, else the run's metadata, else the current's sign:
    ``throw_direction``). Samples beyond PHYSICAL_LIMIT times a channel's physical range are
    refused naming the row (``check_physical``); the recording must start at rest (``check_at_rest``).
    """
    t = np.asarray(recording.t, dtype=float)
    if "current" not in recording.signals:
        raise ParameterError(f"{recording.source}: no 'current' column (time and current are required)")
    if len(t) < 3:
        raise ParameterError(f"{recording.source}: fewer than three samples")
    interval = float(np.median(np.diff(t)))
    if interval > MAX_SAMPLE_INTERVAL:
        raise ParameterError(f"{recording.source}: samples every {interval:.4g} s ({1 / interval:.3g} Hz); a throw "
                             f"needs at least {1 / MAX_SAMPLE_INTERVAL:g} Hz (its inrush lasts L_m / R_m, a few ms). "
                             "Is the time in ms under a [s] header?")
    names = default_signals(recording, model) if signals is None else list(signals)
    for name in names:
        if name not in model.outputs:
            raise ParameterError(f"signal {name!r} is not a model output; outputs: {', '.join(model.outputs)}")
        if name not in recording.signals:
            raise ParameterError(f"{recording.source}: no {name!r} column to fit; it has: "
                                 f"{', '.join(recording.signals)}")
        if name == SUPPLY:
            raise ParameterError(f"{SUPPLY} is the replayed input, not a signal to fit")
        if np.all(np.isnan(recording.signals[name])):
            raise ParameterError(f"{recording.source}: column {name!r} has no valid sample")
    check_physical(recording, model)
    direction = throw_direction(recording, model) if direction is None else as_direction(direction).name
    check_at_rest(recording, model, direction)
    sign = as_direction(direction).sign
    current = np.asarray(recording.signals["current"], dtype=float)
    if SUPPLY in recording.signals:
        supply = compress_supply(t, _polarity(recording.signals[SUPPLY]) * recording.signals[SUPPLY], tolerance)
        supply = locate_switch_on(supply, t, sign * current, model, direction)
        supply = locate_cut_off(supply, t, sign * current, model.params)
    elif voltage is not None:
        supply = step_supply(t, sign * current, float(voltage), t_step, t_off)
    else:
        raise ParameterError(f"{recording.source}: no supply_voltage column; give the supply voltage (--voltage) "
                             "and its step time (--t-step)")
    signals_ = {n: np.asarray(recording.signals[n], dtype=float) for n in names}
    noise = {n: noise_level(t, y) for n, y in signals_.items()}
    units = {n: model.outputs.units[n] for n in names}
    return MeasuredThrow(str(recording.source), t, signals_, noise, supply, units,
                         {**recording.metadata, "unused_columns": unused_columns(recording, names)}, direction)


def unused_columns(recording, fitted) -> list[str]:
    """The file's columns that neither a fit (``fitted`` signals) nor the replay (time, supply) reads."""
    headers = recording.metadata.get("headers", {})
    return [*recording.metadata.get("unused_columns", []),
            *(headers.get(n, n) for n in recording.signals if n not in fitted and n != SUPPLY)]


def default_signals(recording, model) -> list[str]:
    """The recorded channels a logger measures (MEASURABLE, and each drive's force), in the file's order."""
    measurable = {*MEASURABLE, *(f"act{j}.force" for j in range(len(model.actuators)))}
    return [n for n in recording.signals if n in measurable and n in model.outputs]


def _polarity(v: np.ndarray) -> float:
    """+1, or -1 for a supply recorded with the relay's polarity of a reverse throw (mostly negative)."""
    return -1.0 if np.nansum(v) < 0 else 1.0


def throw_direction(recording, model) -> str:
    """Which way a recorded throw goes: "reverse" where a toe starts near the normal end (toe at the
    stroke), "normal" near the reverse end (0); without toes, the run's metadata, else the sign of
    the current's largest sample (the relay reverses the motor)."""
    stroke = model.params.stroke
    for name in ("toe_a", "toe_b"):
        if name in recording.signals and np.any(recording.valid(name)):
            first = float(recording.signals[name][recording.valid(name)][0])
            return "reverse" if abs(first - stroke) < abs(first) else "normal"
    events = recording.metadata.get("events") or {}
    if events.get("direction") in ("normal", "reverse"):
        return events["direction"]
    current = np.asarray(recording.signals["current"], dtype=float)
    return "reverse" if current[np.nanargmax(np.abs(current))] < 0 else "normal"


def physical_ranges(model, recording) -> dict[str, tuple[float, float, str]]:
    """Each channel's physical range (lo, hi, why) for ``model``: the current within the stall
    current at the largest recorded (or STALL_VOLTAGE) supply, either sign; a toe within its travel,
    from the reverse end (0) to the stroke; the supply within the supply range of the model."""
    p = model.params
    supply = recording.signals.get(SUPPLY)
    volts = float(np.nanmax(np.abs(supply))) if supply is not None and np.any(~np.isnan(supply)) else STALL_VOLTAGE
    stall = max(volts, 1.0) / p.R_m * len(model.actuators)
    travel = (0.0, p.stroke, f"0 .. {p.stroke * 1e3:g} mm (the toe's travel)")
    return {"current": (-stall, stall, f"+-{stall:.4g} A (the stall current at {volts:.4g} V)"),
            "toe_a": travel, "toe_b": travel,
            SUPPLY: (-SUPPLY_LIMIT_V, SUPPLY_LIMIT_V, f"+-{SUPPLY_LIMIT_V:g} V (the model's supply range)")}


def check_physical(recording, model) -> None:
    """Refuse a sample that cannot be a measurement: further than PHYSICAL_LIMIT times its channel's
    physical range from that range (e.g. a current of 1e300 A). A sample that is wrong but
    plausible (inside that margin) is left to the fit's robust loss."""
    for name, (lo, hi, why) in physical_ranges(model, recording).items():
        if name not in recording.signals:
            continue
        y = np.asarray(recording.signals[name], dtype=float)
        margin = PHYSICAL_LIMIT * (hi - lo)
        bad = np.flatnonzero((y < lo - margin) | (y > hi + margin))
        if bad.size:
            k = int(bad[0])
            unit = recording.units.get(name, "")
            raise ParameterError(f"{recording.source}: {name}, row {k + 1} (t = {recording.t[k]:.6g} s): "
                                 f"{y[k]:.6g} {unit} is not a measurement: it lies more than {PHYSICAL_LIMIT:g} "
                                 f"widths outside the physical range {why} ({bad.size} such sample"
                                 f"{'s' * (bad.size > 1)}); remove or blank it")


def check_at_rest(recording, model, direction: str) -> None:
    """A recording is replayed from the state a throw starts in (rest for a normal throw, the
    normal end for a reverse one), before switch-on: at its first valid samples the current must
    be zero (within five noise levels, or 5 % of the largest current) and each toe within
    REST_TOLERANCE of the stroke of its start position. A recording that does not is refused,
    naming where the motion was found."""
    t = recording.t
    current = np.asarray(recording.signals["current"], dtype=float)
    valid = np.flatnonzero(~np.isnan(current))
    first = int(valid[0])
    stroke = model.params.stroke
    start = 0.0 if direction == "normal" else stroke
    toes = {n: float(recording.signals[n][recording.valid(n)][0]) for n in ("toe_a", "toe_b")
            if n in recording.signals and np.any(recording.valid(n))}
    limit = max(5 * noise_level(t, current), 0.05 * float(np.nanmax(np.abs(current))))
    tolerance = REST_TOLERANCE * stroke
    moving = [f"the current is {current[first]:.4g} A (at rest: within {limit:.3g} A of 0)"] \
        if abs(current[first]) > limit else []
    moving += [f"{n} is {y * 1e3:.4g} mm (at rest: within {tolerance * 1e3:g} mm of {start * 1e3:g} mm)"
               for n, y in toes.items() if abs(y - start) > tolerance]
    if moving:
        still = [f"{n} {y * 1e3:.4g} mm" for n, y in toes.items() if abs(y - start) <= tolerance]
        raise ParameterError(f"{recording.source}: motion at the first sample (t = {t[first]:.6g} s): "
                             f"{'; '.join(moving)}{' (' + ', '.join(still) + ')' if still else ''}; a {direction} "
                             "throw is replayed from rest before switch-on: record from before it (a pre-trigger)")


# ----------------------------------------------------------------------------- the model on the grid
@dataclass
class _Grid:
    """Model times, what each interval's inputs are, and how each sample reads the model times."""

    times: np.ndarray           # (M+1,) model times, times[0] = the first sample
    U: np.ndarray               # (M, nu) inputs over the interval ending at times[j+1]
    starts: np.ndarray          # (M,) start of that interval's supply piece
    local: np.ndarray           # (M+1,) each model time's time within its supply piece
    rows: np.ndarray            # (n, 4) model-time indices each sample reads
    weights: np.ndarray         # (n, 4) their weights


def _grid(model, throw: MeasuredThrow, supply: SupplyProfile) -> _Grid:
    t = throw.t
    dt = float(np.median(np.diff(t)))
    count = int(np.ceil((t[-1] - t[0]) / dt - ON_GRID)) + 1
    uniform = t[0] + dt * np.arange(count)
    pieces = supply.pieces(t[-1])
    knots = np.array([a for a, *_ in pieces[1:]])
    near = np.abs(knots[:, None] - uniform[None, :]).min(axis=1) <= ON_GRID * dt if len(knots) else np.zeros(0, bool)
    times = np.unique(np.r_[uniform, knots[~near]])
    # snap grid times that sit on a knot onto it exactly (the input changes there)
    for k in knots[near]:
        times[np.argmin(np.abs(times - k))] = k
    starts_of = np.array([a for a, *_ in pieces])
    piece = np.clip(np.searchsorted(starts_of, times[:-1], side="right") - 1, 0, len(pieces) - 1)
    U = np.array([model.input_vector(v, slope, on=on, direction=throw.direction)
                  for _, _, v, slope, on in pieces])[piece]
    starts = starts_of[piece]
    local = np.r_[0.0, times[1:] - starts]
    rows, weights = _reading(t, times, starts_of)
    return _Grid(times, U, starts, local, rows, weights)


def _reading(t: np.ndarray, times: np.ndarray, piece_starts: np.ndarray):
    """Each sample's model-time indices and weights: the time itself if it is on the grid, else a
    cubic (Lagrange) through the nearest grid times of the same supply piece (fewer near its ends)."""
    n = len(t)
    rows, weights = np.zeros((n, 4), dtype=int), np.zeros((n, 4))
    spacing = np.median(np.diff(times))
    piece_ends = np.r_[piece_starts[1:], times[-1]]
    after = np.minimum(np.searchsorted(times, t), len(times) - 1)
    before = np.maximum(after - 1, 0)
    nearest = np.where(np.abs(times[before] - t) < np.abs(times[after] - t), before, after)
    on = np.abs(times[nearest] - t) <= ON_GRID * spacing
    rows[on, 0], weights[on, 0] = nearest[on], 1.0
    for i in np.flatnonzero(~on):            # off the grid: irregular sampling (the loop only for these)
        ti, k = t[i], int(after[i])
        j = max(int(np.searchsorted(piece_starts, ti, side="right")) - 1, 0)
        near = [c for c in range(k - 2, k + 2) if 0 <= c < len(times) and piece_starts[j] <= times[c] <= piece_ends[j]]
        nodes = times[near]
        w = [np.prod([(ti - nodes[b]) / (nodes[a] - nodes[b]) for b in range(len(near)) if b != a])
             for a in range(len(near))]
        rows[i, :len(near)], weights[i, :len(near)] = near, w
    return rows, weights


class Replay:
    """One measured throw through one model: the fitted signals at its samples and their
    sensitivities by the directions given as seeds, and by the times of the supply's EVENTS.

    integrator: a SensitivityIntegrator of this model with as many directions as the seeds have
    columns, or len(EVENTS) more (shared between replays; its CasADi integrator is built once, of
    CALL_SIZE intervals). like: another replay of the same throw by this model, whose supply, events
    and grid this one starts from (they are made otherwise). sizes: each seed column's sensitivity
    size if known (``balanced_seeds``; else the first call is unbalanced).
    """

    def __init__(self, model, throw: MeasuredThrow, integrator: SensitivityIntegrator, like: Replay | None = None,
                 sizes: np.ndarray | None = None):
        if integrator.model is not model:
            raise ParameterError("integrator was built for another model")
        self.model, self.throw, self.integ = model, throw, integrator
        self.names = list(throw.signals)
        self.interval = float(np.median(np.diff(throw.t)))
        self.located = event_times(throw.supply)
        if like is None:
            self.shifts, self.supply = (0.0,) * len(EVENTS), throw.supply
            self.grid = _grid(model, throw, self.supply)
        else:
            if like.throw is not throw or like.model is not model:
                raise ParameterError("like: a replay of another throw or model")
            self.shifts, self.supply, self.grid = like.shifts, like.supply, like.grid
        self._outputs = OutputSensitivities(model, self.names, integrator.k)
        self.sizes = sizes                        # each direction's sensitivity size at the last call

    def evaluate(self, p: np.ndarray, seeds: np.ndarray, shifts=None) -> tuple[np.ndarray, np.ndarray]:
        """Y (n, m): the fitted signals at the samples; dY (n, m, k): their derivatives along the
        seeds (n_p, k). Directions are balanced by the sizes of the previous call (or those given,
        else unbalanced the first time): their accuracy is then each relative to its own size.

        shifts: how far each of EVENTS is moved from where ``supply`` located it, in sample
        intervals (None: not moved). With an integrator of len(EVENTS) more directions than the
        seeds, dY's last columns are the derivatives by those shifts (zero for an event the
        supply does not have): each event is a jump of the inputs, which moves the state's
        sensitivity by x'(before) - x'(after) there."""
        k = self.integ.k
        events = k - seeds.shape[1]
        if events not in (0, len(EVENTS)):
            raise ParameterError(f"the integrator has {k} directions for {seeds.shape[1]} seeds: give as many "
                                 f"or {len(EVENTS)} more (the events' times)")
        self._move(shifts)
        seeds = np.c_[seeds, np.zeros((len(seeds), events))]
        balanced, factors = balanced_seeds(seeds, self.sizes) if self.sizes is not None else (seeds, np.ones(k))
        Ym, dYm = self._model_times(p, balanced, factors[k - events:] if events else None)
        g = self.grid
        Y = np.einsum("nr,nrm->nm", g.weights, Ym[g.rows])
        dY = np.einsum("nr,nrmk->nmk", g.weights, dYm[g.rows]) * factors
        return Y, dY

    def _move(self, shifts) -> None:
        """Replay with the events moved by ``shifts`` (intervals) from where they were located."""
        shifts = (0.0,) * len(EVENTS) if shifts is None else tuple(float(s) for s in shifts)
        if shifts == self.shifts:
            return
        moved = [None if t is None or s == 0 else t + s * self.interval
                 for t, s in zip(self.located, shifts, strict=True)]
        self.supply = self.throw.supply.with_events(*moved)
        self.shifts = shifts
        self.grid = _grid(self.model, self.throw, self.supply)

    def _start(self, p: np.ndarray, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The state the throw starts from and its sensitivities along the seeds: rest for a normal
        throw (no parameter moves it); for a reverse one the normal end (model.end_state), which
        moves with the blades' and the drive's stiffness: central differences of its linear solve.
        The values are read as they are (a search may stand on the edge of a parameter's range)."""
        m, k = self.model, self.integ.k
        if self.throw.direction == "normal":
            return m.rest_state(), np.zeros((len(m.states), k))

        def end(q):
            return m.end_state("normal", SimpleNamespace(**dict(zip(m.parameters, q, strict=True))))
        Xs = np.zeros((len(m.states), k))
        for j in np.flatnonzero(np.any(seeds != 0, axis=0)):
            moved = np.flatnonzero(seeds[:, j])
            h = END_STATE_STEP * np.min(np.where(p[moved] != 0, np.abs(p[moved]), 1.0) / np.abs(seeds[moved, j]))
            Xs[:, j] = (end(p + h * seeds[:, j]) - end(p - h * seeds[:, j])) / (2 * h)
        return end(p), Xs

    def _model_times(self, p, seeds, event_factors=None):
        """Y, dY at the model times. event_factors: the balancing factors of the event directions
        (the last columns of the seeds, zero), None if the integrator has none."""
        g, m = self.grid, self.model
        k = self.integ.k
        M = len(g.times) - 1
        Y, dY = np.empty((M + 1, len(self.names))), np.empty((M + 1, len(self.names), k))
        x, Xs = self._start(p, seeds)
        z, Zs = self.integ.consistent_start(0.0, x, Xs, g.U[0], p, seeds)
        y0, dy0 = self._outputs(np.array([0.0]), Trajectory(x[None], z[None], Xs[None], Zs[None]), g.U[0], p, seeds)
        Y[0], dY[0] = y0[0], dy0[0]
        jumps = {} if event_factors is None else {
            int(np.flatnonzero(g.times == t)[0]): (k - len(EVENTS) + e, self.interval / event_factors[e])
            for e, t in enumerate(event_times(self.supply)) if t is not None and t > g.times[0]}
        sizes = np.zeros(k)
        j = 0
        while j < M:
            if j in jumps:                                 # the inputs jump here: x' before minus x' after
                column, scale = jumps[j]
                before = self.integ.state_rates(g.times[j] - g.starts[j - 1], x, g.U[j - 1], p)
                after = self.integ.state_rates(g.times[j] - g.starts[j], x, g.U[j], p)
                Xs = Xs.copy()
                Xs[:, column] += scale * (before - after)
            n = CALL_SIZE
            used = min(n, min([i for i in jumps if i > j], default=M) - j)
            times, U, starts = g.times[j + 1:j + 1 + used], g.U[j:j + used], g.starts[j:j + used]
            if used < n:            # past the chunk's end: its last inputs held (mostly the switch at rest)
                extra = times[-1] + (g.times[j + used] - g.times[j + used - 1]) * np.arange(1, n - used + 1)
                times = np.r_[times, extra]
                U, starts = np.r_[U, np.repeat(U[-1:], n - used, 0)], np.r_[starts, np.repeat(starts[-1], n - used)]
            traj = self.integ.run(x, Xs, p, seeds, g.times[j], times, U, starts)
            y, dy = self._outputs(np.r_[g.local[j + 1:j + 1 + used], times[used:] - starts[used:]], traj, U, p,
                                  seeds)
            Y[j + 1:j + 1 + used], dY[j + 1:j + 1 + used] = y[:used], dy[:used]
            sizes = np.maximum(sizes, sensitivity_size(m, traj.XS[:used]))
            x, Xs = traj.X[used - 1], traj.XS[used - 1]
            j += used
        self.sizes = sizes
        return Y, dY


def event_times(supply: SupplyProfile) -> tuple[float | None, float | None]:
    """The times of the supply's EVENTS: its switch-on and its cut-off (None where it has none)."""
    on, off = supply.switch_on, supply.cut_off
    return (None if on is None else float(supply.times[on]), None if off is None else float(supply.times[off]))
