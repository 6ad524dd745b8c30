"""The plant variations every controller is tested on.

A scenario changes the plant only: the controllers are designed on the nominal parameters
and must cope. The changes are parameter edits (no model rebuild, every parameter is a
symbolic input of the model) and the supply voltage the drive can give.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from switch_casadi.errors import ParameterError
from switch_casadi.parameters import SwitchParameters


@dataclass(frozen=True)
class Scenario:
    """A named plant variation: parameter scale factors / values and the supply limit (V).

    scale: {parameter: factor} applied to the nominal value; set: {parameter: value};
    obstruction_gap: an obstacle this far (m) before the closing blade's stock rail, in the throw's
    direction (obstruction_gap for a normal throw, obstruction_gap_b for a reverse one); 0: none;
    expect_closure: False where the switch must not close (an obstruction).
    """

    name: str
    description: str
    scale: dict = field(default_factory=dict)
    set: dict = field(default_factory=dict)
    supply_V: float = 120.0
    obstruction_gap: float = 0.0
    expect_closure: bool = True

    def params(self, nominal: SwitchParameters, direction="normal") -> SwitchParameters:
        """The plant's parameters in this scenario, for a throw in ``direction``."""
        changes = {name: getattr(nominal, name) * f for name, f in self.scale.items()}
        changes.update(self.set)
        if self.obstruction_gap:
            from switch_casadi.model import as_direction  # CasADi: only once a throw is set up
            changes[as_direction(direction).obstruction] = self.obstruction_gap
        return nominal.replace(**changes)


SCENARIOS = {s.name: s for s in (
    Scenario("nominal", "Table 1 parameters, 120 V supply"),
    Scenario("friction_low", "slide-chair friction x0.5 (mu 0.1)", scale={"mu": 0.5}),
    Scenario("friction_high", "slide-chair friction x1.5 (mu 0.3)", scale={"mu": 1.5}),
    Scenario("supply_90V", "supply limited to 90 V", supply_V=90.0),
    Scenario("stiff_blade", "blade stiffness +20 % (E x1.2)", scale={"E": 1.2}),
    Scenario("soft_blade", "blade stiffness -20 % (E x0.8)", scale={"E": 0.8}),
    Scenario("obstruction", "a stiff object 5 mm before the stock rail at the closing toe",
             obstruction_gap=0.005, expect_closure=False),
)}


def get(names) -> list[Scenario]:
    """Scenarios by name (None or 'all': every one), with a clear error for an unknown name."""
    if names is None or list(names) == ["all"]:
        return list(SCENARIOS.values())
    out = []
    for name in names:
        if name not in SCENARIOS:
            raise ParameterError(f"scenario {name!r} is unknown; allowed: {', '.join(SCENARIOS)}, all")
        out.append(SCENARIOS[name])
    return out
