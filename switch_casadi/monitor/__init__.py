"""The online twin: the throw estimated as it happens, from the motor's own signals.

A bank of extended Kalman filters, one per hypothesis (healthy and each fault class of the
library), runs on the SwitchModel reduced by Galerkin projection (reduced.py); after each sample
it gives both toes with standard deviations, the load on the drive, the tracked parameters, a
probability per class and an alarm (docs/monitor.md).
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

_EXPORTS = {
    "BankSettings": ".bank",
    "FilterBank": ".bank",
    "NoiseSettings": ".filter",
    "Estimate": ".online",
    "Monitor": ".online",
    "ReducedSwitch": ".reduced",
    "reduction_error": ".reduced",
}
__all__ = [
    "BankSettings",
    "Estimate",
    "FilterBank",
    "Monitor",
    "NoiseSettings",
    "ReducedSwitch",
    "reduction_error",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from .bank import BankSettings, FilterBank
    from .filter import NoiseSettings
    from .online import Estimate, Monitor
    from .reduced import ReducedSwitch, reduction_error
