"""switch-casadi: the railway track switch as one symbolic CasADi model."""

from typing import TYPE_CHECKING

from ._lazy import lazy_exports

__version__ = "0.1.0"

_EXPORTS = {
    "Actuator": ".drivetrain",
    "Integrator": ".integrate",
    "OutputError": ".errors",
    "ParameterError": ".errors",
    "SimulationError": ".errors",
    "SimulationResult": ".result",
    "StretcherBar": ".blade",
    "SwitchCasadiError": ".errors",
    "SwitchModel": ".model",
    "SwitchParameters": ".parameters",
    "simulate": ".simulate",
}
__all__ = [
    "Actuator",
    "Integrator",
    "OutputError",
    "ParameterError",
    "SimulationError",
    "SimulationResult",
    "StretcherBar",
    "SwitchCasadiError",
    "SwitchModel",
    "SwitchParameters",
    "simulate",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from .blade import StretcherBar
    from .drivetrain import Actuator
    from .errors import OutputError, ParameterError, SimulationError, SwitchCasadiError
    from .integrate import Integrator
    from .model import SwitchModel
    from .parameters import SwitchParameters
    from .result import SimulationResult
    from .simulate import simulate
