"""Package attributes imported on first use, so that ``switch-casadi --help`` and a subcommand's
own imports do not pay for CasADi, python-control and matplotlib until something needs them."""

from __future__ import annotations

import importlib


def lazy_exports(package: str, exports: dict[str, str]):
    """``__getattr__`` and ``__dir__`` for ``package`` whose public names (name -> module relative to
    the package) are imported when first read (PEP 562)."""

    def attribute(name: str):
        if name not in exports:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(exports[name], package), name)
        globals_of_package = importlib.import_module(package).__dict__
        globals_of_package[name] = value   # later reads skip __getattr__
        return value

    def names() -> list[str]:
        return sorted({*importlib.import_module(package).__dict__, *exports})

    return attribute, names
