"""Sweep specifications: a TOML file read into a validated, immutable SweepSpec.

    [sweep]
    name = "friction"            # label
    method = "lhs"               # grid | random | lhs
    samples = 200                # random and lhs
    seed = 1
    scenarios = ["healthy", "dry_chairs:2"]   # fault library names ("name:k": severity k)
    traces = false               # also store current, power, toe position per case
    trace_rate = 100.0           # Hz
    flush_every = 16             # cases per Parquet part (a killed run loses at most these)
    case_timeout = 600.0         # s of simulation per case; a case still running then is stopped
                                 # and recorded as failed ("CaseTimeout")
    max_attempts = 3             # a case whose process was killed (signal, OOM) is run again on resume,
                                 # at most this many runs in all; then recorded as failed

    [throw]                      # simulate() settings shared by every case
    t_end = 8.0
    dt = 0.002
    compiled = true              # optional: the DAE as generated C (Integrator(compiled=True): IDAS with
                                 # KLU driven from C where SUNDIALS is installed), built once per machine

    [parameters.mu]              # any model parameter, or "voltage"
    low = 0.1
    high = 0.5                   # grid also takes num = 5, or values = [...]; log = true for log spacing

Every error is a ParameterError naming the key (e.g. ``parameters.mu.low``). The spec's digest
covers what defines the cases and their results; the name, flush_every, case_timeout and
max_attempts may change between a run and its resumption.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path

from ..errors import ParameterError
from ..parameters import BOM, SwitchParameters, describe
from ..supervisor import STEP_RANGE_V
from .faults import THROW_SETTINGS, scenario

METHODS = ("grid", "random", "lhs")
THROW_KEYS = {"voltage": 120.0, "t_step": 1.0, "t_end": 8.0, "dt": 2e-3, "solver": "idas", "rtol": 1e-6,
              "atol": 1e-6, "n_elements": 20}
# settings a spec may give but need not: absent, they are absent from the throw settings (and the digest)
OPTIONAL_THROW_KEYS = ("compiled",)
SWEEP_KEYS = ("name", "method", "samples", "seed", "scenarios", "traces", "trace_rate", "trace_signals",
              "flush_every", "case_timeout", "max_attempts")
CASE_TIMEOUT_S = 600.0   # default: generous (a healthy 20-element throw takes about a second)
CASE_TIMEOUT_RANGE = (1e-3, 7 * 86400.0)
MAX_ATTEMPTS = 3         # runs of a case whose process is killed (a signal, the OOM killer) before it counts as failed
TRACE_SIGNALS = ("current", "power", "toe_a")
TRACEABLE = ("current", "power", "toe_a", "toe_b", "toe_a_velocity", "toe_b_velocity", "gap_a", "supply_voltage",
             "motor_speed", "actuator_force", "contact_force_a", "contact_force_b", "obstruction_force")
BUILT_ELEMENTS = 24   # meshes up to this are built to size a case's result (every structure's nodes lie within)
VOLTAGE_RANGE = STEP_RANGE_V   # the step voltage's range of the CLI, the API and sweeps


@dataclass(frozen=True)
class ParameterRange:
    """One swept quantity: explicit values, or [low, high] (num points for a grid; log spacing)."""

    name: str
    low: float | None = None
    high: float | None = None
    num: int | None = None
    values: tuple[float, ...] | None = None
    log: bool = False


@dataclass(frozen=True)
class SweepSpec:
    name: str
    method: str
    ranges: tuple[ParameterRange, ...]
    scenarios: tuple[str, ...] = ("healthy",)
    samples: int | None = None
    seed: int = 0
    throw: tuple[tuple[str, object], ...] = tuple(THROW_KEYS.items())
    traces: bool = False
    trace_rate: float = 100.0
    trace_signals: tuple[str, ...] = TRACE_SIGNALS
    flush_every: int = 16
    case_timeout: float = CASE_TIMEOUT_S
    max_attempts: int = MAX_ATTEMPTS
    text: str = ""

    @property
    def throw_settings(self) -> dict:
        return dict(self.throw)

    @property
    def digest(self) -> str:
        """Identity of the sweep: what defines its cases and their results (not its name, part size,
        time limit or attempts, nor the TOML's layout). An output folder belongs to one sweep."""
        content = {"method": self.method, "ranges": [asdict(r) for r in self.ranges], "scenarios": self.scenarios,
                   "samples": self.samples, "seed": self.seed, "throw": self.throw_settings, "traces": self.traces,
                   "trace_rate": self.trace_rate, "trace_signals": self.trace_signals}
        return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


def load_spec(path: str | Path) -> SweepSpec:
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f"sweep spec {str(path)!r} does not exist")
    return parse_spec(path.read_text(encoding="utf-8"), origin=str(path))


def parse_spec(text: str, origin: str = "<spec>") -> SweepSpec:
    try:
        data = tomllib.loads(text.removeprefix(BOM))
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{origin} is not valid TOML: {exc}") from None
    _only(data, ("sweep", "throw", "parameters"), origin, "top level")
    sweep = _table(data, "sweep", origin)
    _only(sweep, SWEEP_KEYS, origin, "[sweep]")
    method = sweep.get("method", "grid")
    if method not in METHODS:
        raise ParameterError(f"{origin}: sweep.method = {method!r}; allowed: {', '.join(METHODS)}")
    ranges = tuple(_range(name, table, method, origin)
                   for name, table in _table(data, "parameters", origin).items())
    samples = sweep.get("samples")
    if method == "grid":
        if samples is not None:
            raise ParameterError(f"{origin}: sweep.samples is for random and lhs; a grid's size is set by "
                                 "each parameter's values or num")
    else:
        samples = _integer(samples, f"{origin}: sweep.samples", 1)
        if not ranges:
            raise ParameterError(f"{origin}: sweep.method = {method!r} needs at least one [parameters.NAME] table")
    scenarios = _scenarios(sweep.get("scenarios", ["healthy"]), origin)
    _check_not_overridden(scenarios, ranges, origin)
    throw = _throw(_table(data, "throw", origin), origin)
    _check_throw(dict(throw), scenarios, origin)
    return SweepSpec(
        name=str(sweep.get("name", Path(origin).stem)), method=method, ranges=ranges,
        scenarios=scenarios,
        samples=samples, seed=_integer(sweep.get("seed", 0), f"{origin}: sweep.seed", 0),
        throw=throw,
        traces=_boolean(sweep.get("traces", False), f"{origin}: sweep.traces"),
        trace_rate=_number(sweep.get("trace_rate", 100.0), f"{origin}: sweep.trace_rate", 1e-3, 1e6),
        trace_signals=_trace_signals(sweep.get("trace_signals", list(TRACE_SIGNALS)), origin),
        flush_every=_integer(sweep.get("flush_every", 16), f"{origin}: sweep.flush_every", 1),
        case_timeout=_number(sweep.get("case_timeout", CASE_TIMEOUT_S), f"{origin}: sweep.case_timeout",
                             *CASE_TIMEOUT_RANGE),
        max_attempts=_integer(sweep.get("max_attempts", MAX_ATTEMPTS), f"{origin}: sweep.max_attempts", 1),
        text=text)


# ----------------------------------------------------------------------------- pieces
def _table(data: dict, key: str, origin: str) -> dict:
    table = data.get(key, {})
    if not isinstance(table, dict):
        raise ParameterError(f"{origin}: {key} must be a table ([{key}])")
    return table


def _only(table: dict, allowed, origin: str, where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ParameterError(f"{origin}: unknown key {key!r} in {where}; allowed: {', '.join(allowed)}")


def _number(value, where: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"{where} = {value!r} must be a finite number")
    if not lo <= value <= hi:
        raise ParameterError(f"{where} = {value!r} must lie in [{lo:g}, {hi:g}]")
    return float(value)


def _integer(value, where: str, lo: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < lo:
        raise ParameterError(f"{where} = {value!r} must be a whole number >= {lo}")
    return value


def _boolean(value, where: str) -> bool:
    if not isinstance(value, bool):
        raise ParameterError(f"{where} = {value!r} must be true or false")
    return value


def _scenarios(value, origin: str) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, list) or not value:
        raise ParameterError(f"{origin}: sweep.scenarios must be a non-empty list of fault names")
    for item in value:
        try:
            scenario(item)
        except ParameterError as exc:
            raise ParameterError(f"{origin}: sweep.scenarios: {exc}") from None
    if len(set(value)) != len(value):
        raise ParameterError(f"{origin}: sweep.scenarios lists a scenario twice: {value}")
    return tuple(value)


def _check_not_overridden(scenarios: tuple[str, ...], ranges: tuple[ParameterRange, ...], origin: str) -> None:
    """A swept quantity must not be one a fault scenario sets: the swept value would replace the
    fault's, and the scenario's rows would be the healthy ones under a fault's label."""
    swept = {r.name for r in ranges}
    for ref in scenarios:
        fault, level = scenario(ref)
        both = sorted(swept & set(fault.settings(level)))
        if both:
            raise ParameterError(f"{origin}: sweep.scenarios: {ref!r} sets {', '.join(both)}, which the sweep also "
                                 f"sweeps ([parameters.{both[0]}]); the swept value would replace the fault's. "
                                 "Sweep another quantity, or drop the scenario")


def _trace_signals(value, origin: str) -> tuple[str, ...]:
    allowed = TRACEABLE
    if isinstance(value, str) or not isinstance(value, list) or not value:
        raise ParameterError(f"{origin}: sweep.trace_signals must be a non-empty list of output names")
    for item in value:
        if item not in allowed:
            raise ParameterError(f"{origin}: sweep.trace_signals: unknown signal {item!r}; allowed: "
                                 f"{', '.join(allowed)}")
    return tuple(value)


def _throw(table: dict, origin: str) -> tuple[tuple[str, object], ...]:
    _only(table, (*THROW_KEYS, *OPTIONAL_THROW_KEYS), origin, "[throw]")
    out = dict(THROW_KEYS)
    for key, value in table.items():
        where = f"{origin}: throw.{key}"
        if key == "compiled":
            if not isinstance(value, bool):
                raise ParameterError(f"{where} = {value!r}; allowed: true, false")
            out[key] = value
        elif key == "solver":
            if value not in ("idas", "cvodes"):
                raise ParameterError(f"{where} = {value!r}; allowed: idas, cvodes")
            out[key] = value
        elif key == "n_elements":
            out[key] = _integer(value, where, 2)
        elif key == "voltage":
            out[key] = _number(value, where, *VOLTAGE_RANGE)
        else:
            out[key] = _number(value, where, 0.0)
    if not 0 <= out["t_step"] < out["t_end"]:
        raise ParameterError(f"{origin}: throw.t_step = {out['t_step']} must lie in [0, t_end = {out['t_end']})")
    return tuple(out.items())


def _check_throw(throw: dict, scenarios: tuple[str, ...], origin: str) -> None:
    """The settings every case shares, checked as simulate() checks them: a setting that every
    case (of a scenario) would refuse stops the sweep before it starts: a mesh too fine for the
    tolerances, an output step below 1 us, a result above the memory budget, a scenario whose
    model the mesh cannot hold."""
    from ..model import check_mesh_for_tolerances
    from ..simulate import _check_times, check_result_size

    def checked(where: str, check, *args):
        try:
            return check(*args)
        except ParameterError as exc:
            raise ParameterError(f"{origin}: {where}: {exc}") from None
    n = throw["n_elements"]
    checked("[throw]", _check_times, throw["t_step"], throw["t_end"], throw["dt"])
    checked("[throw]", check_mesh_for_tolerances, n, throw["rtol"], throw["atol"])
    columns = max(checked(f"[throw] with scenario {ref!r}", _result_columns, scenario(ref)[0].structure, n)
                  for ref in scenarios)
    checked("[throw]", check_result_size, columns, throw["t_end"], throw["dt"])


@functools.cache
def _result_columns(structure, n_elements: int) -> int:
    """A case's values per sample: its model built as the case builds it, or (a mesh finer than
    BUILT_ELEMENTS) extrapolated from two such builds, since each element adds the same states, so
    that a fine mesh is not built to be measured. A structure that cannot be built on the mesh
    (a drive at a node it lacks) is refused here."""
    from ..simulate import result_columns
    small = min(n_elements, BUILT_ELEMENTS)
    columns = result_columns(structure.with_elements(small).build())
    if small == n_elements:
        return columns
    return columns + (n_elements - small) * (columns - result_columns(structure.with_elements(small - 1).build()))


def _range(name: str, table, method: str, origin: str) -> ParameterRange:
    where = f"{origin}: parameters.{name}"
    if not isinstance(table, dict):
        raise ParameterError(f"{where} must be a table ([parameters.{name}]) with low/high, num or values")
    _only(table, ("low", "high", "num", "values", "log"), origin, f"[parameters.{name}]")
    log = _boolean(table.get("log", False), f"{where}.log")
    if "values" in table:
        if method != "grid":
            raise ParameterError(f"{where}.values: explicit values are for a grid; {method} needs low and high")
        if set(table) - {"values"}:
            raise ParameterError(f"{where}: give either values or low/high(/num), not both")
        values = table["values"]
        if not isinstance(values, list) or not values:
            raise ParameterError(f"{where}.values must be a non-empty list of numbers")
        checked = tuple(_check_value(name, _number(v, f"{where}.values"), f"{where}.values") for v in values)
        return ParameterRange(name, values=checked)
    for key in ("low", "high"):
        if key not in table:
            raise ParameterError(f"{where}.{key} is missing (or give values = [...] for a grid)")
    low = _check_value(name, _number(table["low"], f"{where}.low"), f"{where}.low")
    high = _check_value(name, _number(table["high"], f"{where}.high"), f"{where}.high")
    if not low < high:
        raise ParameterError(f"{where}: low = {low} must be smaller than high = {high}")
    if log and low <= 0:
        raise ParameterError(f"{where}.log = true needs low > 0, got {low}")
    num = None
    if method == "grid":
        if "num" not in table:
            raise ParameterError(f"{where}.num is missing: a grid needs num (points from low to high) or values")
        num = _integer(table["num"], f"{where}.num", 2)
    elif "num" in table:
        raise ParameterError(f"{where}.num is for a grid; {method} draws sweep.samples points")
    return ParameterRange(name, low, high, num, log=log)


def _check_value(name: str, value: float, where: str) -> float:
    """The value must be allowed for that parameter (its range in parameters.py) or a sane voltage."""
    if name in THROW_SETTINGS:
        return _number(value, where, *VOLTAGE_RANGE)
    known = {row["name"] for row in describe()}
    if name not in known:
        raise ParameterError(f"{where}: unknown parameter {name!r}; allowed: voltage or a parameter name "
                             f"(switch-casadi params)")
    try:
        SwitchParameters().replace(**{name: value})
    except ParameterError as exc:
        raise ParameterError(f"{where}: {exc}") from None
    return value
