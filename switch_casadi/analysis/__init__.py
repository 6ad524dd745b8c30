"""Linear analysis of the switch: operating points, exact linearisation, poles, reduction.

    op = operating_point_moving(model, speed=0.035)
    sys = linearise(model, op, inputs=("act0.voltage",), outputs=("toe_a", "current"))
    red = reduce_model(sys, order=12, method="balanced")
    save_linear_model("moving.npz", sys, model=model, op=op)   # load_linear_model(...).system

Signal names in the control.StateSpace objects are the model's with '.' as '_'.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

_EXPORTS = {
    "LinearModelFile": ".export",
    "load_linear_model": ".export",
    "save_linear_model": ".export",
    "FRICTION": ".linearise",
    "linearise": ".linearise",
    "signal_name": ".linearise",
    "analytic_blade_modes": ".modes",
    "blade_modes": ".modes",
    "pole_meanings": ".modes",
    "OperatingPoint": ".operating",
    "operating_point": ".operating",
    "operating_point_closed": ".operating",
    "operating_point_held": ".operating",
    "operating_point_moving": ".operating",
    "controllability_observability": ".reduce",
    "frequency_error": ".reduce",
    "reduce_model": ".reduce",
    "visible_states": ".reduce",
    "step_validation": ".validate",
}
__all__ = [
    "FRICTION",
    "LinearModelFile",
    "OperatingPoint",
    "analytic_blade_modes",
    "blade_modes",
    "controllability_observability",
    "frequency_error",
    "linearise",
    "load_linear_model",
    "operating_point",
    "operating_point_closed",
    "operating_point_held",
    "operating_point_moving",
    "pole_meanings",
    "reduce_model",
    "save_linear_model",
    "signal_name",
    "step_validation",
    "visible_states",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from .export import LinearModelFile, load_linear_model, save_linear_model
    from .linearise import FRICTION, linearise, signal_name
    from .modes import analytic_blade_modes, blade_modes, pole_meanings
    from .operating import (
        OperatingPoint,
        operating_point,
        operating_point_closed,
        operating_point_held,
        operating_point_moving,
    )
    from .reduce import controllability_observability, frequency_error, reduce_model, visible_states
    from .validate import step_validation
