"""The hypotheses the monitor weighs: healthy and each fault class of the library, on the user's switch.

Each class of ``studies.faults`` becomes one or more hypotheses on the monitored machine's own
structure: a parameter fault as a tracked parameter whose prior covers the library's severities
(chair friction mu, blade stiffness E; an obstruction's gap before the closing rail, the same
way), a stretcher-bar fault as the model without that bar (loose bars, which lag, look
like it), a failed drive (machines with several) as the model with that drive's
supply lost. The supply and lock classes have no filter of their own (SHARED): the supply is an
input, so its evidence is the recorded voltage's level (bank.py), and the lock brakes only a
back-drive, which a throw's travel never is; both run on the healthy filter's dynamics. One more
filter is not of the library: the healthy model with the drive's constants R_m and J_m off their file
by far more than a healthy machine's spread (OFF_FILE), a class of its own, ``unexplained``, with the
bank's catch-all (bank.py): a winding fault or a dragging rotor is learnt by the healthy filter at the
inrush, which leaves the probabilities nothing to tell them by afterwards, and this filter keeps the
weight they earned there. K_e and K_t are not widened: free, they let the toe's progress drift, and
the filter took the weight of an obstruction's stall from the obstruction's own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model import SwitchModel, as_direction
from ..studies.faults import FAULTS
from ..variants import FailedDriveModel
from .filter import Prior

# classes that share the healthy filter, with why: what tells them apart is not in the dynamics of a throw
SHARED = {"supply": "weak supply",     # the supply is an input: its evidence is the recorded level (bank.py)
          "lock": "weak lock"}         # the lock brakes only back-drive, after cut-off
OWN_EVIDENCE = ("supply",)             # shared classes the bank weighs by evidence of their own
UNEXPLAINED = "unexplained"            # a throw no class of the library explains
# the drive's constants of the unexplained class's filter, with prior standard deviations (fractions) wide
# enough for a winding fault (R_m), a drag or damage on the rotor (J_m), weakened magnets (K_t, K_e)
OFF_FILE = {"R_m": 0.3, "J_m": 0.5}
# The stone's contact in its hypothesis: in series with the linkage (K_b) the drive feels it 3 % softer than
# a rigid one, and the filter's linearisation holds over the toe's uncertainty of a millimetre or two, which a
# 1e9 N/m stone turns into a meganewton: a filter whose toe met its stone that early would lose all weight.
STONE_OVER_LINKAGE = 30.0


@dataclass(frozen=True)
class Hypothesis:
    """One way the throw could be going: its class label, a name, the model it runs on (None: the
    monitored model), parameter changes from the baseline and the tracked parameters' prior."""

    label: str
    name: str
    changes: dict = field(default_factory=dict)
    prior: Prior = field(default_factory=Prior.healthy)
    model: SwitchModel | None = None


def classes(model: SwitchModel) -> list[str]:
    """The class labels in the order the monitor reports them: healthy first."""
    labels = list(dict.fromkeys(f.label for f in FAULTS.values()))
    if len(model.actuators) < 2:
        labels.remove("actuator")
    return labels


def hypotheses(model: SwitchModel, direction="normal") -> list[Hypothesis]:
    """The bank for ``model`` throwing in ``direction`` (see the module docstring)."""
    d = as_direction(direction)
    out = [Hypothesis("healthy", "healthy")]
    out.append(_tracked("chair_friction", "mu", model))
    out.append(_tracked("blade_stiffness", "E", model))
    out.append(_obstruction(model, d))
    out += _bars_lost(model)
    if len(model.actuators) > 1:
        out += [Hypothesis("actuator", f"drive {j} failed", model=_failed(model, j))
                for j in range(len(model.actuators))]
    out.append(Hypothesis(UNEXPLAINED, "drive constants off their file",
                          prior=Prior.healthy(**{name: (1.0, sd) for name, sd in OFF_FILE.items()})))
    return out


def _tracked(label: str, name: str, model: SwitchModel) -> Hypothesis:
    """A parameter fault with the parameter tracked, its prior spanning the library's severities."""
    levels = [level[name] for f in FAULTS.values() if f.label == label for level in f.levels]
    base = getattr(model.params, name)
    ratios = np.array(levels) / base
    spread = max(float(np.std(ratios)), float(ratios.mean() - 1) / 2)
    return Hypothesis(label, f"{label} ({name} tracked)", prior=Prior.healthy(**{name: (float(ratios.mean()), spread)}))


def _obstruction(model: SwitchModel, d) -> Hypothesis:
    """A stone in the closing blade's gap, its distance to the rail tracked, the prior spanning the library's
    stones beyond the detection gap (a thinner one lets the detection contact make, as in a healthy throw),
    its contact STONE_OVER_LINKAGE times as stiff as the drive's linkage it is in series with."""
    levels = np.array([level["obstruction_gap"] for f in FAULTS.values() if f.label == "obstruction"
                       for level in f.levels if level["obstruction_gap"] > model.params.detection_gap])
    gap = float(levels.mean())
    stiffness = min(model.params.K_obstruction, STONE_OVER_LINKAGE * model.params.K_b)
    return Hypothesis("obstruction", "obstruction (gap tracked)", {d.obstruction: gap, "K_obstruction": stiffness},
                      prior=Prior.healthy(**{d.obstruction: (1.0, float(levels.std()) / gap)}))


def _bars_lost(model: SwitchModel) -> list[Hypothesis]:
    """One hypothesis per stretcher bar: the model without it."""
    bars = model.mesh.bars
    out = []
    for k, bar in enumerate(bars):
        kept = bars[:k] + bars[k + 1:]
        out.append(Hypothesis("stretcher_bar", f"bar at node {bar.node} lost", model=_rebuilt(model, bars=kept)))
    return out


def _rebuilt(model: SwitchModel, **changes) -> SwitchModel:
    """The model with some of its structure changed (same class, parameters, mesh)."""
    kwargs = {"actuators": model.actuators, "bars": model.mesh.bars, "tapered": model.mesh.tapered, **changes}
    if isinstance(model, FailedDriveModel) and "failed" not in changes:
        kwargs["failed"] = model.failed
    cls = FailedDriveModel if "failed" in kwargs else type(model)
    return cls(model.params, model.n_elements, **kwargs)


def _failed(model: SwitchModel, j: int) -> SwitchModel:
    return _rebuilt(model, failed=(j,))

