"""Variants of the switch model that differ from SwitchModel in how its inputs reach the physics."""

from __future__ import annotations

from .errors import ParameterError
from .model import SwitchModel


class FailedDriveModel(SwitchModel):
    """A switch with several drives, some of which have lost their supply.

    A failed drive stays mechanically coupled (its nut, screw, gearbox and rotor are dragged
    along by the blade) and its armature sits across a dead supply (0 V: shorted through R_m),
    so its back EMF brakes the throw; the healthy drives carry the load. Only the inputs
    differ from SwitchModel: ``input_vector`` gives the failed drives 0 V, so simulate() and
    every other user of the model API see the fault without knowing of it. Its supply_voltage is
    the supply the machine is fed (a supplied drive's), which a logger at its terminals records.
    """

    def __init__(self, *args, failed: tuple[int, ...], **kwargs):
        self.failed = tuple(failed)         # before the build: its supply_voltage is a supplied drive's
        super().__init__(*args, **kwargs)
        bad = [j for j in failed if not 0 <= j < len(self.actuators)]
        if bad or len(failed) >= len(self.actuators):
            raise ParameterError(f"failed = {tuple(failed)}: drive indices must lie in 0..{len(self.actuators) - 1} "
                                 f"and at least one drive must work")

    def input_vector(self, voltage: float = 0.0, voltage_rate: float = 0.0, on: float = 1.0,
                     loads: dict[str, float] | None = None, direction=1.0):
        u = super().input_vector(voltage, voltage_rate, on, loads, direction)
        for j in self.failed:
            u[self.inputs.index(f"act{j}.voltage")] = 0.0
            u[self.inputs.index(f"act{j}.voltage_rate")] = 0.0
        return u
