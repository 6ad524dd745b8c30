"""The project's unit strings ("N*m*s/rad", "kg*m^2") as FMI units: a Modelica-style name and SI base exponents.

FMI 2.0 gives each unit a name and its exponents of the SI base units (plus rad), which is what
importers convert with; names follow the Modelica convention that Modelica tools and Simulink
display ("N.m.s/rad", "kg.m2", "Ohm").
"""

from __future__ import annotations

from ..errors import ParameterError

BASE = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
# every symbol the parameters and signals use, as exponents of BASE
_SYMBOLS = {
    "kg": {"kg": 1}, "m": {"m": 1}, "s": {"s": 1}, "A": {"A": 1}, "rad": {"rad": 1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "J": {"kg": 1, "m": 2, "s": -2},
    "W": {"kg": 1, "m": 2, "s": -3},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "ohm": {"kg": 1, "m": 2, "s": -3, "A": -2},
    "H": {"kg": 1, "m": 2, "s": -2, "A": -2},
}
_MODELICA_NAMES = {"ohm": "Ohm"}
DIMENSIONLESS = ("-", "", "1")


def _factors(unit: str) -> list[tuple[str, int]]:
    """("N*m/rad") -> [("N", 1), ("m", 1), ("rad", -1)]: every part after a '/' is in the denominator."""
    out = []
    for k, part in enumerate(unit.split("/")):
        for factor in part.split("*"):
            symbol, _, power = factor.strip().partition("^")
            try:
                exponent = int(power) if power else 1
            except ValueError:
                raise ParameterError(f"unit {unit!r}: exponent {power!r} is not a whole number") from None
            if symbol == "1" and not power:
                continue
            if symbol not in _SYMBOLS:
                raise ParameterError(f"unit {unit!r}: unknown symbol {symbol!r}; known: {', '.join(_SYMBOLS)}")
            out.append((symbol, exponent if k == 0 else -exponent))
    return out


def base_exponents(unit: str) -> dict[str, int]:
    """The exponents of the SI base units (and rad) of ``unit``, zero ones left out."""
    total = dict.fromkeys(BASE, 0)
    for symbol, exponent in _factors(unit):
        for base, e in _SYMBOLS[symbol].items():
            total[base] += e * exponent
    return {b: e for b, e in total.items() if e}


def modelica_name(unit: str) -> str | None:
    """The unit's name in Modelica syntax ("kg*m^2" -> "kg.m2", "1/s" -> "1/s"); None if dimensionless."""
    if unit.strip() in DIMENSIONLESS:
        return None
    factors = _factors(unit)
    def word(items):
        return ".".join(_MODELICA_NAMES.get(s, s) + (str(abs(e)) if abs(e) != 1 else "") for s, e in items)
    num = [(s, e) for s, e in factors if e > 0]
    den = [(s, e) for s, e in factors if e < 0]
    text = word(num) or "1"
    if not den:
        return text
    return f"{text}/{word(den)}" if len(den) == 1 else f"{text}/({word(den)})"
