"""The named fault library: each fault changes the physics the way the real fault does.

A fault is a change of parameters (friction, stiffness, lock, supply, an obstacle) and/or of
the model's structure (a stretcher bar gone, a second drive that has lost its supply), at a
few severities from mild to severe. Condition monitoring of point machines works from the
motor-current signature of a throw (current rise at switch-on, the friction plateau, the
end-of-stroke peak), so every fault here is chosen for what it does to that signature.

Settings are plain dicts {parameter name or "voltage": value}, so a case travels to a Dask
worker as data; the worker builds (and caches) one model per ``Structure``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..blade import StretcherBar
from ..drivetrain import Actuator
from ..errors import ParameterError
from ..model import SwitchModel
from ..parameters import SwitchParameters, names
from ..variants import FailedDriveModel

THROW_SETTINGS = ("voltage",)   # case settings that are not model parameters (simulate's supply step)


@dataclass(frozen=True)
class Structure:
    """What a model is built from (hashable: the key of each worker's model cache).

    bars: nodes of the spring-damper stretcher bars (None: the model's default, toe and node
    0.75 N); drives: (blade, node) of each drive; failed: indices of drives whose supply is lost.
    """

    bars: tuple[int, ...] | None = None
    drives: tuple[tuple[str, int | None], ...] = (("A", None),)
    failed: tuple[int, ...] = ()
    n_elements: int = 20

    def build(self, params: SwitchParameters | None = None) -> SwitchModel:
        """The model of this structure (about 0.2 s: build once per worker and reuse)."""
        bars = None if self.bars is None else tuple(StretcherBar(k) for k in self.bars)
        actuators = tuple(Actuator(b, k) for b, k in self.drives)
        if not self.failed:
            return SwitchModel(params, self.n_elements, actuators, bars)
        return FailedDriveModel(params, self.n_elements, actuators, bars, failed=self.failed)

    def with_elements(self, n_elements: int) -> Structure:
        return Structure(self.bars, self.drives, self.failed, n_elements)


HEALTHY = Structure()
# Two drives, one at each toe. A second drive further back on blade A (the node-10 "back drive")
# would need a shorter stroke than the toe; with the same screw lead it forces the mid-blade to
# the toe's travel (measured: 14.8 kN in that drive, blade bent into an S), so both drives sit
# where the travel is the stroke: blade A's toe and blade B's toe (joined by the toe bar).
DUAL_DRIVE = Structure(drives=(("A", 20), ("B", 20)))


@dataclass(frozen=True)
class Fault:
    """A named scenario: its class label, what it is, why it changes the physics, its severities.

    levels: settings per severity, mild to severe ({parameter or "voltage": value}); structure:
    the model it runs on.
    """

    name: str
    label: str
    description: str
    physics: str
    levels: tuple[dict, ...] = ({},)
    structure: Structure = field(default=HEALTHY)

    def __post_init__(self):
        for level in self.levels:
            check_settings(level, f"fault {self.name!r}")

    def settings(self, level: int | None = None) -> dict:
        """The settings of severity ``level`` (1 = mildest; None = the most severe)."""
        if level is None:
            return dict(self.levels[-1])
        if not 1 <= level <= len(self.levels):
            raise ParameterError(f"fault {self.name!r} has severities 1..{len(self.levels)}, not {level}")
        return dict(self.levels[level - 1])


def check_settings(settings: dict, where: str) -> None:
    """Every key a parameter name or a throw setting, every parameter value valid."""
    allowed = set(names()) | set(THROW_SETTINGS)
    for key in settings:
        if key not in allowed:
            raise ParameterError(f"{where}: unknown setting {key!r}; allowed: voltage or a parameter name")
    SwitchParameters().replace(**{k: v for k, v in settings.items() if k not in THROW_SETTINGS})


FAULTS: dict[str, Fault] = {f.name: f for f in (
    Fault("healthy", "healthy", "a healthy switch: greased chairs (mu 0.2), both bars, 120 V",
          "the reference throw: Table 1 with the errata of docs/model.md"),
    Fault("healthy_dual_drive", "healthy", "a healthy switch worked by two drives, one at each toe",
          "reference for the failed-drive fault (the same structure with both drives supplied)",
          structure=DUAL_DRIVE),
    Fault("dry_chairs", "chair_friction", "slide chairs gone dry (lubricant washed out or not renewed)",
          "eq 24: the friction load is mu*m*g per blade; by virtual work each element's share reaches the "
          "drive weighted by its travel (w_e/w_toe, 3/8 on average), so the current plateau during the "
          "stroke rises by about (delta mu) g 3/8 (2m) (lead/2 pi n)/K_t and the throw slows slightly; dry "
          "steel on cast-iron chairs reaches mu 0.3-0.5", ({"mu": 0.3}, {"mu": 0.4}, {"mu": 0.5})),
    Fault("contaminated_chairs", "chair_friction", "slide chairs contaminated with sand, grit or rust",
          "the same physics as dry chairs in this model (one uniform mu, eq 24), at the high end of "
          "the range: abrasive contamination gives mu 0.45-0.6", ({"mu": 0.45}, {"mu": 0.55}, {"mu": 0.6})),
    Fault("obstruction", "obstruction", "a ballast stone jammed between the closing toe and its stock rail",
          "a stiff contact (K_obstruction) obstruction_gap before the rail: the toe stops on it, the "
          "current climbs as the drive winds up its linkage against the stone until the overload trip "
          "(30 A) or the throw timeout (10 s) opens the circuit; detection (4 mm) is never made for "
          "stones thicker than 4 mm, and closure never",
          ({"obstruction_gap": 0.002}, {"obstruction_gap": 0.005}, {"obstruction_gap": 0.01})),
    Fault("toe_bar_lost", "stretcher_bar", "the stretcher bar at the toe broken or disconnected",
          "eqs 27-28 without the toe bar: blade B is pulled only through the bar at node 15, so its toe "
          "lags and does not reach full opening (88.7 mm of 100 mm, measured)", structure=Structure(bars=(15,))),
    Fault("back_bar_lost", "stretcher_bar", "the second stretcher bar (node 15) broken",
          "eqs 27-28 with the toe bar only: the toes still move together and the drive sees almost the "
          "same load, so the current signature barely changes (a hard case for current monitoring)",
          structure=Structure(bars=(20,))),
    Fault("bar_loose", "stretcher_bar", "stretcher-bar bolts loose (worn holes, slack joint)",
          "eqs 27-28 with k_bar and b_bar reduced: the bars transmit the opening blade's load with "
          "lag and play", ({"k_bar": 1e3, "b_bar": 1e6}, {"k_bar": 1e2, "b_bar": 1e5},
                           {"k_bar": 10.0, "b_bar": 1e4})),
    Fault("drive_failed", "actuator", "one of two drives (blade B's toe) has lost its supply",
          "the failed drive's screw and rotor are dragged along and its armature, across a dead "
          "supply, brakes through its back EMF; the healthy drive works the whole switch",
          structure=Structure(drives=DUAL_DRIVE.drives, failed=(1,))),
    Fault("weak_lock", "lock", "a worn lock: the screw's one-way brake holds less",
          "c_lock (the non-back-drivable screw's brake against reverse rotation) reduced: after cut-off "
          "the blades' bending force back-drives the screw against the shorted motor's braking alone: "
          "the toe creeps off its stock rail (0.15 mm in 4 s at c_lock = 0, measured) and the armature "
          "carries a small braking current (about 0.6 A) where a healthy lock shows none",
          ({"c_lock": 1e2}, {"c_lock": 1.0}, {"c_lock": 0.0})),
    Fault("low_voltage", "supply", "low supply voltage (long cable run, weak or overloaded supply)",
          "eq 1: the no-load speed is V/K_e, so the toe moves slower (throw time ~ 1/V) and the "
          "inrush peak V/R_m is lower", ({"voltage": 105.0}, {"voltage": 95.0}, {"voltage": 85.0})),
    Fault("stiff_blade", "blade_stiffness", "a stiff (cold) blade: the bending resistance the drive meets rises",
          "E*I up (eqs 18, 20): the blade pair's spring force grows with the toe travel, so the "
          "current climbs through the stroke. Steel's E itself changes only ~2 % over 60 K; the "
          "larger factors stand for a seized heel block, ice, or a heavier section",
          ({"E": 2.5e11}, {"E": 3e11}, {"E": 4e11})),
)}


def scenario(spec: str) -> tuple[Fault, int | None]:
    """Parse a scenario reference: "name" (the most severe level) or "name:k" (severity k)."""
    name, _, level = str(spec).partition(":")
    if name not in FAULTS:
        raise ParameterError(f"unknown scenario {name!r}; known: {', '.join(FAULTS)}")
    if not level:
        return FAULTS[name], None
    try:
        k = int(level)
    except ValueError:
        raise ParameterError(f"scenario {spec!r}: the severity after ':' must be a whole number") from None
    FAULTS[name].settings(k)
    return FAULTS[name], k
