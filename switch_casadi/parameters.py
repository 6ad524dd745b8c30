"""The switch's physical parameters: immutable, typed, with unit, source and validity range.

Defaults are Table 1 of Li, Dutta, Dixon & Stewart (2023) with the errata of
``docs/model.md`` applied; every value the paper leaves out is marked
``assumed`` with its reasoning. Parameter files are TOML, one table per group.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ParameterError
from .io import write_text_atomic

BOM = "\ufeff"   # the byte-order mark some Windows editors put first in a UTF-8 file; TOML readers drop it
GROUPS = ("motor", "drive", "blade", "friction", "stretcher", "contact", "supervisor")

# Named parameter sets: changes to the defaults (Table 1, corrected), each with why it exists.
PRESETS = {
    "paper": ({}, "Table 1 as printed (with the errata of docs/model.md): K_t = 0.75 N*m/A and K_e = 0.2865 V*s/rad, "
                  "so the motor delivers (K_t - K_e) i omega of mechanical power its back EMF does not draw"),
    "power_consistent": ({"K_t": 0.2865}, "a physical DC motor: K_t = K_e = 0.2865 (SI units), the back EMF "
                                          "constant kept, so the no-load speed V/K_e, the throw speed the paper "
                                          "reports, stays"),
}


def _p(default, unit, lo, hi, group, source, *, lo_open=True):
    """A parameter field: default, unit, allowed range [lo, hi] (lo excluded if lo_open)."""
    meta = dict(unit=unit, lo=lo, hi=hi, lo_open=lo_open, group=group, source=source)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class SwitchParameters:
    """All scalar parameters of the switch model (SI units throughout)."""

    # --- DC motor, eqs 1-3 -------------------------------------------------
    R_m: float = _p(2.6, "ohm", 1e-3, 1e3, "motor", "Table 1")
    L_m: float = _p(0.0108, "H", 1e-6, 10.0, "motor", "Table 1 (printed as 'area moment of inertia'; unit H)")
    K_e: float = _p(0.2865, "V*s/rad", 1e-3, 100.0, "motor", "Table 1 (K_t != K_e kept as printed)")
    K_t: float = _p(0.75, "N*m/A", 1e-3, 100.0, "motor",
                    "Table 1; not power-consistent with K_e (preset 'power_consistent': K_t = K_e)")
    J_m: float = _p(7.5e-3, "kg*m^2", 1e-7, 10.0, "motor", "Table 1")
    D_m: float = _p(4.01e-4, "N*m*s/rad", 0.0, 100.0, "motor", "Table 1 (unit corrected)", lo_open=False)
    R_brake: float = _p(0.0, "ohm", 0.0, 1e6, "motor",
                        "assumed: armature shorted through R_brake at cut-off (snubbing/dynamic braking "
                        "of DC point machines); 1e6 approximates an open circuit", lo_open=False)
    # --- shaft, gearbox, ball screw, linkage: eqs 4-8 ----------------------
    K_s: float = _p(1e3, "N*m/rad", 1.0, 1e8, "drive", "assumed: shaft torsion mode near 120 Hz")
    C_s: float = _p(1.0, "N*m*s/rad", 0.0, 1e4, "drive", "assumed", lo_open=False)
    J_g: float = _p(2.1e-3, "kg*m^2", 1e-7, 10.0, "drive", "Table 1")
    D_g: float = _p(3e-4, "N*m*s/rad", 0.0, 100.0, "drive", "Table 1", lo_open=False)
    n_gear: float = _p(15.0, "-", 1.0, 1e3, "drive", "Table 1", lo_open=False)
    J_b: float = _p(0.2, "kg*m^2", 1e-7, 100.0, "drive", "Table 1 (unit kg*m^2)")
    D_b: float = _p(1e-5, "N*m*s/rad", 0.0, 100.0, "drive", "Table 1", lo_open=False)
    lead: float = _p(0.008, "m", 1e-4, 0.1, "drive", "Table 1")
    K_b: float = _p(1e6, "N/m", 1e3, 1e10, "drive", "assumed: far stiffer than the blade pair (8.6e3 N/m)")
    C_b: float = _p(1e3, "N*s/m", 0.0, 1e7, "drive", "assumed", lo_open=False)
    c_lock: float = _p(1e4, "N*m*s/rad", 0.0, 1e8, "drive",
                       "assumed: one-way viscous brake of the non-back-drivable screw against reverse "
                       "rotation; back-drive creep = T_load/c_lock", lo_open=False)
    lock_smoothing: float = _p(1e-2, "rad/s", 1e-8, 10.0, "drive", "assumed: width of the lock's one-way switch")
    # --- switch blade, eqs 18-23, 25-26 --------------------------------------
    length: float = _p(9.21, "m", 0.5, 50.0, "blade", "Table 1 L")
    I: float = _p(5.6e-6, "m^4", 1e-9, 1e-2, "blade", "Table 1 (printed 5.6e6; 5.6e-6 gives Table 2's 8 N/mm)")
    A: float = _p(9.334e-3, "m^2", 1e-5, 1.0, "blade", "Table 1")
    E: float = _p(2e11, "Pa", 1e9, 1e12, "blade", "Table 1")
    mass: float = _p(276.58, "kg", 1.0, 1e4, "blade",
                     "Table 1 m; the mass matrix carries it through an effective density over the "
                     "tapered volume (rho*A*L would give 675 kg)")
    planed_length: float = _p(5.037, "m", 0.0, 50.0, "blade",
                              "text under eq 21: the tapered length nearest the toe (Z = L - 5.037 m from "
                              "the heel)", lo_open=False)
    a0: float = _p(1.0, "1/s", 0.0, 1e3, "blade", "eq 26 (mass coefficient)", lo_open=False)
    a1: float = _p(0.6, "s", 0.0, 10.0, "blade", "eq 26 (stiffness coefficient)", lo_open=False)
    g: float = _p(9.81, "m/s^2", 0.1, 30.0, "blade", "Table 1")
    # --- slide-chair friction, eq 24 -----------------------------------------
    mu: float = _p(0.2, "-", 0.0, 0.6, "friction",
                   "assumed: greased/coated slide chairs 0.1-0.3 (the paper gives none)", lo_open=False)
    friction_smoothing: float = _p(1e-3, "m/s", 1e-6, 0.1, "friction",
                                   "assumed: f = mu*m_e*g*v/sqrt(v^2+eps^2); viscous mu*m_e*g/eps near rest")
    # --- stretcher bars, eqs 27-28 --------------------------------------------
    k_bar: float = _p(1e4, "N/m", 1.0, 1e10, "stretcher", "text under eq 28")
    b_bar: float = _p(1e7, "N*s/m", 0.0, 1e10, "stretcher", "text under eq 28 (b >> k as printed)",
                      lo_open=False)
    # --- stock-rail contact, eq 9 (corrected) ---------------------------------
    K_r: float = _p(1e7, "N/m", 1e3, 1e11, "contact", "assumed: penetration under ~0.9 kN about 0.1 mm")
    C_r: float = _p(1e4, "N*s/m", 0.0, 1e8, "contact", "assumed", lo_open=False)
    contact_smoothing: float = _p(2e-5, "m", 1e-8, 1e-3, "contact",
                                  "assumed: width of the C1 quadratic onset of the contact force")
    stroke: float = _p(0.1, "m", 1e-3, 0.5, "contact", "paper: toe travel 0.1 m")
    obstruction_gap: float = _p(0.0, "m", 0.0, 0.5, "contact",
                                "fault scenarios: a stiff obstacle (ballast stone) this far before blade A's "
                                "stock rail; 0 = no obstruction", lo_open=False)
    obstruction_gap_b: float = _p(0.0, "m", 0.0, 0.5, "contact",
                                  "fault scenarios: an obstacle this far before blade B's stock rail (in the gap "
                                  "a reverse throw closes); 0 = no obstruction", lo_open=False)
    K_obstruction: float = _p(1e9, "N/m", 1e3, 1e12, "contact",
                              "assumed: a ballast stone jammed between blade and rail is far stiffer than the "
                              "rail's lateral support; the drive stalls on it rather than crushing it")
    # --- supervisory logic ----------------------------------------------------
    detection_gap: float = _p(4e-3, "m", 0.0, 0.05, "supervisor",
                              "railway practice: detection makes within 4 mm of the stock rail", lo_open=False)
    cutoff_delay: float = _p(0.05, "s", 0.0, 5.0, "supervisor",
                             "assumed: the end-of-stroke contact opens the motor circuit this long after the "
                             "toe reaches the stock rail (the paper: 'the current rises and the motor is "
                             "switched off')", lo_open=False)
    trip_current: float = _p(30.0, "A", 0.1, 1e3, "supervisor",
                             "assumed: overload trip (stall protection) after the inrush blanking time")
    trip_blanking: float = _p(0.5, "s", 0.0, 10.0, "supervisor",
                              "assumed: overload trip ignored this long after switch-on (inrush)", lo_open=False)
    throw_timeout: float = _p(10.0, "s", 0.1, 1e3, "supervisor",
                              "assumed: motor cut if not closed this long after switch-on")
    # --- load positions for the static checks (Table 1, from the toe) ----------
    z_p1: float = _p(2.3, "m", 0.0, 50.0, "blade", "Table 1 Z1, distance of P1 from the toe", lo_open=False)
    z_p2: float = _p(0.92, "m", 0.0, 50.0, "blade", "Table 1 Z2, distance of P2 from the toe", lo_open=False)
    z_p3: float = _p(0.0, "m", 0.0, 50.0, "blade", "Table 1 Z3, distance of P3 from the toe", lo_open=False)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            object.__setattr__(self, f.name, _check_value(f, getattr(self, f.name)))   # numpy scalars -> float
        if self.planed_length > self.length:
            raise ParameterError(
                f"planed_length = {self.planed_length} m is longer than the blade (length = {self.length} m); "
                f"allowed: 0 <= planed_length <= length")
        for name in ("obstruction_gap", "obstruction_gap_b"):
            if getattr(self, name) >= self.stroke:
                raise ParameterError(f"{name} = {getattr(self, name)} m must be smaller than the stroke "
                                     f"({self.stroke} m); 0 means no obstruction")
        for name in ("z_p1", "z_p2", "z_p3"):
            if getattr(self, name) > self.length:
                raise ParameterError(f"{name} = {getattr(self, name)} m lies beyond the blade "
                                     f"(length = {self.length} m); allowed: 0 <= {name} <= length")

    # --- derived quantities (one place, so no module recomputes them) ----------
    @property
    def load_positions_from_heel(self) -> tuple[float, float, float]:
        """P1, P2, P3 measured from the clamped heel (Table 1 gives them from the toe)."""
        return (self.length - self.z_p1, self.length - self.z_p2, self.length - self.z_p3)

    @property
    def screw_ratio(self) -> float:
        """Nut travel per radian of the gearbox input shaft: lead / (2 pi n), m/rad."""
        return self.lead / (2.0 * math.pi * self.n_gear)

    @classmethod
    def preset(cls, name: str, **changes) -> SwitchParameters:
        """A named parameter set (PRESETS: "paper", "power_consistent"), with further changes."""
        if name not in PRESETS:
            raise ParameterError(f"preset = {name!r} is unknown; known: {', '.join(PRESETS)}")
        return cls().replace(**{**PRESETS[name][0], **changes})

    @property
    def motor_is_power_consistent(self) -> bool:
        """True if K_t = K_e (SI): the motor converts exactly the power its back EMF draws."""
        return math.isclose(self.K_t, self.K_e, rel_tol=1e-12)

    def replace(self, **changes) -> SwitchParameters:
        """A copy with some values changed (validated like any other)."""
        unknown = sorted(set(changes) - set(names()))
        if unknown:
            raise ParameterError(f"unknown parameter {unknown[0]!r}; known: {', '.join(names())}")
        return dataclasses.replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    def to_toml(self, sources: dict[str, str] | None = None) -> str:
        """TOML text, one table per group, each value with its unit and source as a comment;
        sources: {name: text} in place of the table's source (e.g. where a value was fitted)."""
        sources = sources or {}
        lines = ["# switch-casadi parameters (SI units). Defaults: Li et al. 2023, Table 1, corrected."]
        for group in GROUPS:
            lines += ["", f"[{group}]"]
            for f in _fields_of(group):
                lines.append(f"{f.name} = {float(getattr(self, f.name))!r}  "
                             f"# [{f.metadata['unit']}] {sources.get(f.name, f.metadata['source'])}")
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path, sources: dict[str, str] | None = None) -> None:
        write_text_atomic(Path(path), self.to_toml(sources), make_parents=False)

    @classmethod
    def from_toml(cls, text: str, *, origin: str = "<string>") -> SwitchParameters:
        try:
            data = tomllib.loads(text.removeprefix(BOM))
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"{origin} is not valid TOML: {exc}") from None
        if not data:
            raise ParameterError(f"{origin} holds no parameters (empty, or comments only); write a complete file "
                                 "with 'switch-casadi params --out FILE.toml'")
        values = {}
        for group, table in data.items():
            if group not in GROUPS or not isinstance(table, dict):
                raise ParameterError(f"{origin}: unknown table or key {group!r}; allowed tables: {', '.join(GROUPS)}")
            allowed = {f.name for f in _fields_of(group)}
            for key, value in table.items():
                if key not in allowed:
                    raise ParameterError(f"{origin}: unknown key {key!r} in [{group}]; "
                                         f"allowed: {', '.join(sorted(allowed))}")
                if real_scalar(value) is None:
                    raise ParameterError(f"{origin}: {key} = {value!r} is not a number")
                values[key] = float(value)
        return cls(**values)

    @classmethod
    def load(cls, path: str | Path) -> SwitchParameters:
        path = Path(path)
        if not path.exists():
            raise ParameterError(f"parameter file {str(path)!r} does not exist")
        if not path.is_file():
            raise ParameterError(f"parameter file {str(path)!r} is not a file (a folder?); give a .toml file")
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ParameterError(f"cannot read parameter file {str(path)!r}: {getattr(exc, 'strerror', None) or exc}"
                                 ) from None
        return cls.from_toml(text, origin=str(path))


def real_scalar(value) -> float | None:
    """``value`` as a float if it is one real number (int, float, numpy scalar, 0-d array), else None.

    Booleans are not numbers here (True is not 1 ohm)."""
    kind = getattr(getattr(value, "dtype", None), "kind", "f")
    if isinstance(value, bool | complex) or kind in "bcOUSV":
        return None
    if getattr(value, "shape", None) == ():
        value = value[()]
    if isinstance(value, numbers.Real) and not isinstance(value, bool):
        return float(value)
    return None


def _check_value(f: dataclasses.Field, value) -> float:
    meta = f.metadata
    unit = "" if meta["unit"] == "-" else f" {meta['unit']}"
    number = real_scalar(value)
    if number is None:
        raise ParameterError(f"{f.name} = {value!r} is not a number" + (f" (unit{unit})" if unit else ""))
    lo, hi = meta["lo"], meta["hi"]
    below = number <= lo if meta["lo_open"] else number < lo
    if not math.isfinite(number) or below or number > hi:
        bracket = "(" if meta["lo_open"] else "["
        raise ParameterError(f"{f.name} = {number!r}{unit} is outside the allowed range "
                             f"{bracket}{lo:g}, {hi:g}]{unit}")
    return number


def _fields_of(group: str) -> list[dataclasses.Field]:
    return [f for f in dataclasses.fields(SwitchParameters) if f.metadata["group"] == group]


def names() -> list[str]:
    """Names of all parameters, in declaration order (the order of the symbolic vector p)."""
    return [f.name for f in dataclasses.fields(SwitchParameters)]


def describe() -> list[dict]:
    """One row per parameter: name, default, unit, range, group, source (for docs and the CLI)."""
    defaults = SwitchParameters()
    return [dict(name=f.name, default=getattr(defaults, f.name), **f.metadata)
            for f in dataclasses.fields(SwitchParameters)]
