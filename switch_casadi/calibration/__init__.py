"""Calibration of the model to measured throws, its uncertainty, and model-based fault diagnosis.

Measured throws (``switch_casadi.recording``) are replayed through the model with their own
supply voltage as the input (``replay``, ``supply``), and parameters are fitted by weighted least squares
with exact derivatives from forward sensitivities (``estimate``); static force-displacement data
(the paper's Table 2) can join the same fit (``static``). ``diagnosis`` fits the fault parameters
of each class of the fault library and ranks the classes.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

_EXPORTS = {
    "Calibration": ".estimate",
    "ConvergenceError": ".estimate",
    "Settings": ".estimate",
    "calibrate": ".estimate",
    "profile_likelihood": ".estimate",
    "noise_level": ".noise",
    "resolution": ".noise",
    "MeasuredThrow": ".replay",
    "measured_throw": ".replay",
    "PairStiffness": ".static",
    "StaticData": ".static",
    "read_static": ".static",
    "table2_experiment": ".static",
    "SupplyProfile": ".supply",
    "compress_supply": ".supply",
    "REALISTIC_NOISE": ".synthetic",
    "synthetic_recording": ".synthetic",
}
__all__ = [
    "REALISTIC_NOISE",
    "Calibration",
    "ConvergenceError",
    "MeasuredThrow",
    "PairStiffness",
    "Settings",
    "StaticData",
    "SupplyProfile",
    "calibrate",
    "compress_supply",
    "measured_throw",
    "noise_level",
    "profile_likelihood",
    "read_static",
    "resolution",
    "synthetic_recording",
    "table2_experiment",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from .estimate import Calibration, ConvergenceError, Settings, calibrate, profile_likelihood
    from .noise import noise_level, resolution
    from .replay import MeasuredThrow, measured_throw
    from .static import PairStiffness, StaticData, read_static, table2_experiment
    from .supply import SupplyProfile, compress_supply
    from .synthetic import REALISTIC_NOISE, synthetic_recording
