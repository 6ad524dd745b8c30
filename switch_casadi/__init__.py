"""switch-casadi: the railway track switch as one symbolic CasADi model."""

from .blade import StretcherBar
from .drivetrain import Actuator
from .errors import ParameterError, SimulationError, SwitchCasadiError
from .model import SwitchModel
from .parameters import SwitchParameters
from .simulate import simulate
from .integrate import Integrator

__all__ = ["Actuator", "ParameterError", "SimulationError", "StretcherBar", "SwitchCasadiError",
           "SwitchModel", "SwitchParameters", "Integrator", "simulate"]
__version__ = "0.1.0"
