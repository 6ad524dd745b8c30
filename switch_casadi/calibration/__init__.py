"""Calibration of the model to measured throws, its uncertainty, and model-based fault diagnosis.

Measured throws (``switch_casadi.recording``) are replayed through the model with their own
supply voltage as the input (``replay``), and parameters are fitted by weighted least squares
with exact derivatives from forward sensitivities (``estimate``); static force-displacement data
(the paper's Table 2) can join the same fit (``static``). ``diagnosis`` fits the fault parameters
of each class of the fault library and ranks the classes.
"""

from .estimate import Calibration, ConvergenceError, Settings, calibrate, profile_likelihood
from .replay import MeasuredThrow, SupplyProfile, compress_supply, measured_throw, noise_level
from .static import PairStiffness, StaticData, read_static, table2_experiment
from .synthetic import REALISTIC_NOISE, synthetic_recording

__all__ = ["REALISTIC_NOISE", "Calibration", "ConvergenceError", "MeasuredThrow", "PairStiffness", "Settings",
           "StaticData", "SupplyProfile", "calibrate", "compress_supply", "measured_throw", "noise_level",
           "profile_likelihood", "read_static", "synthetic_recording", "table2_experiment"]
