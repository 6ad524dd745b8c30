"""Studies at scale: the fault library, labelled signature datasets, parameter sweeps on Dask,
and parameter sensitivities of a throw from CasADi forward sensitivities.

The optional packages (dask[distributed], pyarrow, pandas, scipy; ``pip install
switch-casadi[studies]``) are imported only where they are needed, through ``require``, so the
fault library and the sensitivities work without them and the CLI says what is missing.
"""

from __future__ import annotations

import importlib

from ..errors import ParameterError

DEFAULT_MAX_CASES = 100_000   # a sweep of more cases is refused unless the limit is raised (sweep.check_size)
DEFAULT_MAX_GB = 4.0          # nor one whose results take more memory than this to read back
_EXTRA = {"dask": "dask[distributed]", "distributed": "dask[distributed]", "pyarrow": "pyarrow",
          "pandas": "pandas", "scipy": "scipy"}


def require(*modules: str) -> None:
    """Import check for the optional study packages: one clear error naming what to install."""
    missing = []
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            missing.append(_EXTRA.get(name, name))
    if missing:
        raise ParameterError(f"the studies need {', '.join(sorted(set(missing)))}, which is not installed; "
                             f"install with: pip install 'switch-casadi[studies]'")
