"""The plant as an FMI 2.0 model-exchange FMU, generated from the symbolic model.

``export_fmu(model, "switch.fmu")`` writes an FMU whose derivatives, outputs and Jacobian-vector
products are CasADi's C of the model (functions.py), with the supervisor's cut-off logic as
event indicators and time events (switch_plant_fmu.c, a C template shipped as package data) and
every scalar parameter as a tunable FMU parameter with its unit, range and source (description.py).
"""

from .build import FmuBuildError, FmuExport, export_fmu
from .functions import plant_functions

__all__ = ["FmuBuildError", "FmuExport", "export_fmu", "plant_functions"]
