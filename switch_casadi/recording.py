"""Throw recordings from disk: CSV (as ``SimulationResult.to_csv`` writes it) or Parquet, in SI units.

A recording is a time column and any number of signals, each column named ``name [unit]``
(``t [s]``, ``current [A]``, ``toe_a [mm]``). Units are converted to SI on reading (mm -> m,
ms -> s, mA -> A, kN -> N, ...); a unit this module does not know is refused, naming the column,
rather than guessed. Time must be finite and strictly increasing; the sampling may be irregular
and have gaps. A missing sample in a signal (an empty cell or NaN) stays NaN, so a fit can mask it,
and is counted in ``metadata["nan_counts"]``; an infinite or non-numeric value is an error naming
the row. Every error is one line naming the file, the column and the row. A logger's own column
names are mapped to the model's signals with ``columns`` ({"t": "Time [ms]", "current": "I_motor
[A]"}, ``apply_columns``); the columns a mapping leaves without a unit are dropped and named in
``metadata["unused_columns"]``.

A CSV may start with comment lines; one of the form ``# switch-casadi: {json}`` carries the
metadata of the run that wrote it (``to_csv`` writes it, :func:`metadata_line` makes it).
Parquet files carry theirs in the schema metadata under the key ``switch_casadi``.
"""

from __future__ import annotations

import io
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ParameterError

METADATA_PREFIX = "# switch-casadi:"
PARQUET_METADATA_KEY = b"switch_casadi"
TIME_NAMES = ("t", "time")

# unit as written -> (SI unit, factor, offset): value_SI = value * factor + offset
_PREFIXED = {
    "m": {"m": 1.0, "mm": 1e-3, "cm": 1e-2, "um": 1e-6, "km": 1e3},
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6, "min": 60.0, "h": 3600.0},
    "A": {"A": 1.0, "mA": 1e-3, "kA": 1e3},
    "V": {"V": 1.0, "mV": 1e-3, "kV": 1e3},
    "N": {"N": 1.0, "mN": 1e-3, "kN": 1e3, "MN": 1e6},
    "W": {"W": 1.0, "mW": 1e-3, "kW": 1e3},
    "J": {"J": 1.0, "kJ": 1e3, "Wh": 3600.0},
    "m/s": {"m/s": 1.0, "mm/s": 1e-3, "cm/s": 1e-2, "km/h": 1 / 3.6},
    "rad": {"rad": 1.0, "deg": math.pi / 180, "rev": 2 * math.pi},
    "rad/s": {"rad/s": 1.0, "deg/s": math.pi / 180, "rpm": 2 * math.pi / 60, "rev/min": 2 * math.pi / 60,
              "rev/s": 2 * math.pi},
    "N*m": {"N*m": 1.0, "Nm": 1.0, "m*N": 1.0, "kN*m": 1e3},
    "N/m": {"N/m": 1.0, "N/mm": 1e3, "kN/m": 1e3, "kN/mm": 1e6},
    "ohm": {"ohm": 1.0, "mohm": 1e-3, "kohm": 1e3},
    "Pa": {"Pa": 1.0, "kPa": 1e3, "MPa": 1e6, "GPa": 1e9, "bar": 1e5},
    "Hz": {"Hz": 1.0, "kHz": 1e3},
    "-": {"-": 1.0, "1": 1.0, "%": 1e-2},
}
UNITS: dict[str, tuple[str, float, float]] = {
    unit: (si, factor, 0.0) for si, table in _PREFIXED.items() for unit, factor in table.items()}
UNITS.update({"K": ("K", 1.0, 0.0), "degC": ("K", 1.0, 273.15)})

# SI unit -> (unit shown to people, factor from SI): lengths in mm, speeds in mm/s, the rest as they are
DISPLAY = {"m": ("mm", 1e3), "m/s": ("mm/s", 1e3)}

_HEADER = re.compile(r"^\s*(?P<name>[^\[\]]*?)\s*(?:\[(?P<unit>[^\[\]]*)\])?\s*$")


@dataclass(frozen=True)
class Recording:
    """Measured (or simulated) signals on one time base, in SI units, reached by name."""

    t: np.ndarray                    # s, finite, strictly increasing
    signals: dict[str, np.ndarray]   # SI units, keyed by the model's signal names
    units: dict[str, str]            # SI unit of each signal after conversion
    source: str                      # the path (or a description)
    metadata: dict = field(default_factory=dict)   # what the file carried beyond the columns

    def __getitem__(self, name: str) -> np.ndarray:
        if name in TIME_NAMES:
            return self.t
        try:
            return self.signals[name]
        except KeyError:
            raise ParameterError(f"{self.source}: no signal {name!r}; it has: {', '.join(self.signals) or 'none'}"
                                 ) from None

    def __contains__(self, name: str) -> bool:
        return name in self.signals or name in TIME_NAMES

    @property
    def names(self) -> list[str]:
        return list(self.signals)

    def valid(self, name: str) -> np.ndarray:
        """Boolean mask of the samples of ``name`` that are not missing (NaN)."""
        return ~np.isnan(self[name])


def convert_unit(values: np.ndarray, unit: str, where: str) -> tuple[np.ndarray, str]:
    """Values in ``unit`` -> (values in SI, the SI unit); an unknown unit is refused naming ``where``."""
    key = _normalise_unit(unit)
    if key not in UNITS:
        raise ParameterError(f"{where}: unknown unit {unit!r}; known: {', '.join(sorted(UNITS))}")
    si, factor, offset = UNITS[key]
    if factor == 1.0 and offset == 0.0:
        return values, si
    return values * factor + offset, si


def display_unit(unit: str) -> tuple[str, float]:
    """The unit a quantity in SI ``unit`` is shown in (tables, summaries, plots) and the factor to it."""
    return DISPLAY.get(unit, (unit, 1.0))


def metadata_line(metadata: dict) -> str:
    """The first line of a CSV that carries ``metadata`` (JSON on one line)."""
    return f"{METADATA_PREFIX} {json.dumps(metadata, default=_json_default, separators=(',', ':'))}"


def read_recording(path, *, required: tuple[str, ...] = (), columns: dict[str, str] | None = None) -> Recording:
    """Read a recording from ``path`` (.csv or .parquet); ``required`` names signals that must be there.

    columns: a logger's own column names, {signal: header}, e.g. {"t": "Time [ms]", "current":
    "I_motor [A]", "toe_a": "Toe position [mm]"} (``apply_columns``).
    """
    path = Path(path)
    source = str(path)
    if not path.exists():
        raise ParameterError(f"recording {source!r} does not exist")
    if not path.is_file():
        raise ParameterError(f"recording {source!r} is not a regular file")
    suffix = path.suffix.lower()
    if suffix == ".csv":
        headers, data, metadata, row_of = _read_csv(path, source)
    elif suffix in (".parquet", ".pq"):
        headers, data, metadata, row_of = _read_parquet(path, source)
    else:
        raise ParameterError(f"recording {source!r}: unknown file type {path.suffix!r}; use .csv or .parquet")
    headers, data, unused = apply_columns(headers, data, columns, source) if columns else (headers, data, [])
    recording = _assemble(headers, data, metadata, row_of, source, tuple(required))
    recording.metadata["unused_columns"] = unused
    return recording


def parse_columns(text: str) -> dict[str, str]:
    """``"t=Time [ms],current=I_motor [A]"`` -> {"t": "Time [ms]", "current": "I_motor [A]"}."""
    mapping = {}
    for item in (part for part in text.split(",") if part.strip()):
        name, sep, header = item.partition("=")
        name, header = name.strip(), header.strip()
        if not sep or not name or not header:
            raise ParameterError(f"columns: {item.strip()!r} is not signal=column header, e.g. t=Time [ms]")
        if name in mapping:
            raise ParameterError(f"columns: {name!r} is mapped twice")
        mapping[name] = header
    if not mapping:
        raise ParameterError("columns: give signal=column header pairs, e.g. t=Time [ms],current=I_motor [A]")
    return mapping


def apply_columns(headers: list[str], data: list, columns: dict[str, str], source: str):
    """Rename a logger's columns to the model's signals: (headers as 'signal [unit]', their data,
    the headers left unused).

    columns: {signal (or t): header}. A header is matched as written, or by its name without its
    unit; the unit is the one the mapping writes (``current=I_motor [mA]``), else the header's own
    in brackets or parentheses (``Time [ms]``, ``Time (ms)``), else a suffix after the last
    underscore (``time_s``, ``I_motor_mA``). A header that is not in the file, a header mapped
    twice and an unknown unit are refused naming them. Of the columns not mapped, those in the
    form 'name [unit]' stay; the others are dropped and listed as unused.
    """
    stripped = [h.strip() for h in headers]
    chosen: dict[int, str] = {}
    for name, spec in columns.items():
        k = _find_column(stripped, spec, source)
        if k in chosen:
            raise ParameterError(f"{source}: column {headers[k]!r} is mapped twice ({chosen[k]} and {name})")
        written, own = _unit_of(spec), _unit_of(stripped[k])
        if written and own and _normalise_unit(written) != _normalise_unit(own):
            raise ParameterError(f"{source}: the mapping {name}={spec} gives the unit {written!r}, but column "
                                 f"{headers[k]!r} is in {own!r}")
        unit = written or own or _suffix_unit(stripped[k])
        if unit is None:
            raise ParameterError(f"{source}: column {headers[k]!r} (for {name}) has no unit; write it in the "
                                 f"mapping, e.g. {name}={_name_of(spec)} [unit]")
        convert_unit(np.zeros(1), unit, f"{source}: column {headers[k]!r} (for {name})")
        chosen[k] = f"{name} [{unit}]"
    out_headers, out_data, unused = [], [], []
    for k, header in enumerate(headers):
        if k in chosen:
            out_headers.append(chosen[k])
        elif _unit_of(stripped[k]) is not None:
            out_headers.append(header)
        else:
            unused.append(header)
            continue
        out_data.append(data[k])
    return out_headers, out_data, unused


_PARENS = re.compile(r"^\s*(?P<name>.*?)\s*[\[(](?P<unit>[^\[\]()]*)[\])]\s*$")


def _name_of(header: str) -> str:
    match = _PARENS.match(header)
    return match["name"] if match else header.strip()


def _unit_of(header: str) -> str | None:
    match = _PARENS.match(header)
    return match["unit"].strip() if match else None


def _suffix_unit(header: str) -> str | None:
    stem, sep, unit = header.rpartition("_")
    return unit if sep and stem and _normalise_unit(unit) in UNITS else None


def _find_column(headers: list[str], spec: str, source: str) -> int:
    for candidates in ([spec.strip()], [_name_of(spec)]):
        for k, header in enumerate(headers):
            if header in candidates or _name_of(header) in candidates:
                return k
    raise ParameterError(f"{source}: no column {spec!r} to map; columns: {', '.join(headers)}")


# --------------------------------------------------------------------------- assembly and checks
def _assemble(headers, columns, metadata, row_of, source, required) -> Recording:
    parsed = [_parse_header(h, source) for h in headers]
    names = [name for name, _ in parsed]
    for name in names:
        if names.count(name) > 1:
            raise ParameterError(f"{source}: column {name!r} appears twice")
    time_names = [n for n in names if n in TIME_NAMES]
    if not time_names:
        raise ParameterError(f"{source}: no time column (a column named 't [s]' or 'time [s]'); "
                             f"columns: {', '.join(headers)}")
    if len(time_names) > 1:
        raise ParameterError(f"{source}: two time columns ({', '.join(time_names)})")
    missing = [r for r in required if r not in names and r not in TIME_NAMES]
    if missing:
        raise ParameterError(f"{source}: required column {missing[0]!r} is missing; "
                             f"columns: {', '.join(headers)}")
    if not columns or len(columns[0]) == 0:
        raise ParameterError(f"{source}: no data rows")
    t, signals, units, converted, nan_counts = None, {}, {}, {}, {}
    for header, (name, unit), values in zip(headers, parsed, columns, strict=True):
        where = f"{source}: column {header!r}"
        if unit is None:
            raise ParameterError(f"{where} has no unit; write it as '{name} [unit]' (e.g. [s], [A], [mm])")
        _check_finite(values, name in TIME_NAMES, where, row_of)
        values, si = convert_unit(values, unit, where)
        if _normalise_unit(unit) != si:
            converted[name] = f"{unit} -> {si}"
        if name in TIME_NAMES:
            if si != "s":
                raise ParameterError(f"{where}: time must be in a unit of time (s, ms, ...), not {unit!r}")
            t = values
            continue
        signals[name], units[name] = values, si
        if np.isnan(values).any():
            nan_counts[name] = int(np.isnan(values).sum())
    _check_increasing(t, f"{source}: column {headers[names.index(time_names[0])]!r}", row_of)
    metadata = {**metadata, "columns": list(headers), "rows": len(t), "nan_counts": nan_counts,
                "headers": {name: header for header, name in zip(headers, names, strict=True) if name in signals},
                "converted": converted, **_sampling(t)}
    return Recording(t, signals, units, source, metadata)


def _parse_header(header: str, source: str) -> tuple[str, str | None]:
    match = _HEADER.match(header)
    if match is None or not match["name"]:
        raise ParameterError(f"{source}: column header {header!r} is not of the form 'name [unit]'")
    return match["name"], match["unit"]


def _normalise_unit(unit: str) -> str:
    text = unit.strip().replace("·", "*").replace("µ", "u").replace("μ", "u").replace("Ω", "ohm")
    return text.replace(" ", "").replace("°C", "degC").replace("°", "deg") or "-"


def _check_finite(values, is_time, where, row_of) -> None:
    bad = np.isinf(values) | (np.isnan(values) if is_time else False)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        what = "missing or not finite" if is_time else "infinite"
        raise ParameterError(f"{where}, {row_of(row)}: value {float(values[row])!r} is {what}"
                             + ("" if is_time else " (a missing sample may be left empty or NaN)"))


def _check_increasing(t, where, row_of) -> None:
    steps = np.diff(t)
    bad = np.flatnonzero(~(steps > 0))
    if bad.size:
        row = int(bad[0]) + 1
        raise ParameterError(f"{where}, {row_of(row)}: time {t[row]:.9g} s does not increase "
                             f"(previous {t[row - 1]:.9g} s); time must be strictly increasing")


def _sampling(t) -> dict:
    if len(t) < 2:
        return {"dt_median_s": None, "dt_max_s": None}
    steps = np.diff(t)
    return {"dt_median_s": float(np.median(steps)), "dt_max_s": float(np.max(steps))}


# --------------------------------------------------------------------------- CSV
def _read_csv(path: Path, source: str):
    import csv  # imported here: only reading a recording needs it, not every simulate()

    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{source} is not a text (UTF-8) CSV file: {exc.reason} at byte {exc.start}") from None
    except OSError as exc:
        raise ParameterError(f"cannot read {source}: {exc.strerror}") from None
    lines = text.splitlines()
    metadata, comments, first = {}, [], 0
    while first < len(lines) and (lines[first].startswith("#") or not lines[first].strip()):
        line = lines[first]
        if line.startswith(METADATA_PREFIX):
            try:
                metadata.update(json.loads(line[len(METADATA_PREFIX):]))
            except json.JSONDecodeError as exc:
                raise ParameterError(f"{source}, line {first + 1}: metadata line is not valid JSON: {exc.msg}"
                                     ) from None
        elif line.strip():
            comments.append(line[1:].strip())
        first += 1
    if comments:
        metadata["comments"] = comments
    if first == len(lines):
        raise ParameterError(f"{source} is empty (no header line)")
    delimiter = _delimiter(lines[first])
    headers = next(csv.reader([lines[first]], delimiter=delimiter))
    header_line = first + 1   # 1-based line number of the header
    body = [(k + header_line + 1, line) for k, line in enumerate(lines[first + 1:]) if line.strip()]
    data = _parse_rows(body, headers, delimiter, source)

    def row_of(k: int) -> str:
        return f"row {k + 1} (line {body[k][0]})"
    return headers, [np.ascontiguousarray(column) for column in data.T], metadata, row_of


def _delimiter(header: str) -> str:
    for candidate in (",", ";", "\t"):
        if candidate in header:
            return candidate
    return ","


def _parse_rows(body, headers, delimiter, source) -> np.ndarray:
    """The data rows as a float array; an empty cell is NaN, text or a short row an error."""
    import csv

    n = len(headers)
    if not body:
        return np.empty((0, n))
    try:
        data = np.loadtxt(io.StringIO("\n".join(line for _, line in body)), delimiter=delimiter, ndmin=2)
        if data.shape == (len(body), n):
            return data
    except ValueError:
        pass
    data = np.empty((len(body), n))
    rows = csv.reader([line for _, line in body], delimiter=delimiter)
    for k, ((lineno, _), row) in enumerate(zip(body, rows, strict=True)):
        if len(row) != n:
            raise ParameterError(f"{source}, row {k + 1} (line {lineno}): {len(row)} values for {n} columns")
        for j, cell in enumerate(row):
            cell = cell.strip()
            try:
                data[k, j] = float(cell) if cell else np.nan
            except ValueError:
                raise ParameterError(f"{source}: column {headers[j]!r}, row {k + 1} (line {lineno}): "
                                     f"{cell!r} is not a number") from None
    return data


# --------------------------------------------------------------------------- Parquet
def _read_parquet(path: Path, source: str):
    try:
        import pyarrow.parquet as pq
    except ModuleNotFoundError:
        raise ParameterError("reading Parquet needs pyarrow: pip install 'switch-casadi[studies]'") from None
    import pyarrow as pa
    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        raise ParameterError(f"{source} is not a readable Parquet file: {str(exc).splitlines()[0]}") from None
    metadata = {}
    raw = (table.schema.metadata or {}).get(PARQUET_METADATA_KEY)
    if raw:
        try:
            metadata = json.loads(raw)
        except json.JSONDecodeError:
            raise ParameterError(f"{source}: the switch_casadi metadata is not valid JSON") from None
    headers = [h for h in table.column_names if not h.startswith("__index_level_")]
    columns = []
    for header in headers:
        column = table.column(header)
        if not (pa.types.is_floating(column.type) or pa.types.is_integer(column.type)):
            raise ParameterError(f"{source}: column {header!r} has type {column.type}, not numbers")
        columns.append(column.to_numpy(zero_copy_only=False).astype(float))

    def row_of(k: int) -> str:
        return f"row {k + 1}"
    return headers, columns, metadata, row_of


def _json_default(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)
