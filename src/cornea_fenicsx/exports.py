"""Lazy re-exports for the subpackages' `__init__`: `from cornea_fenicsx.fem import CorneaModel`
works, yet importing `cornea_fenicsx.fem.parameters` (a scene does, to validate) does not load
dolfinx or petsc4py, because a name's module is imported only when the name is first used."""

from __future__ import annotations

import importlib


def lazy_exports(package: str, names: dict[str, str]):
    """(__getattr__, __dir__, __all__) for a package whose public `names` map to submodules."""

    def __getattr__(name):
        if name not in names:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        return getattr(importlib.import_module(f"{package}.{names[name]}"), name)

    def __dir__():
        return sorted(names)

    return __getattr__, __dir__, sorted(names)
