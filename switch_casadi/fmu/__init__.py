"""The plant as an FMI 2.0 model-exchange FMU, generated from the symbolic model.

``export_fmu(model, "switch.fmu")`` writes an FMU whose derivatives, outputs, energy terms and
Jacobian-vector products are CasADi's C of the model (functions.py), with the direction relay
and the supervisor's cut-off logic as event indicators and time events (switch_plant_fmu.c, a C
template shipped as package data) and every scalar parameter as a tunable FMU parameter with its
unit, range and source (description.py). It throws both ways: the input ``direction`` picks the
closing blade, and ``start`` picks the end position the states start at.
"""

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

_EXPORTS = {
    "FmuBuildError": ".build",
    "FmuExport": ".build",
    "export_fmu": ".build",
    "plant_functions": ".functions",
}
__all__ = [
    "FmuBuildError",
    "FmuExport",
    "export_fmu",
    "plant_functions",
]
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from .build import FmuBuildError, FmuExport, export_fmu
    from .functions import plant_functions
