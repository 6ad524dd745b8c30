"""switch-casadi: the railway track switch as one symbolic CasADi model."""

from .blade import StretcherBar
from .drivetrain import Actuator
from .errors import OutputError, ParameterError, SimulationError, SwitchCasadiError
from .integrate import Integrator
from .model import SwitchModel
from .parameters import SwitchParameters
from .simulate import simulate

__all__ = [
           "Actuator",
           "Integrator",
           "OutputError",
           "ParameterError",
           "SimulationError",
           "StretcherBar",
           "SwitchCasadiError",
           "SwitchModel",
           "SwitchParameters",
           "simulate",
]
__version__ = "0.1.0"
