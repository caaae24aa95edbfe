"""Public names of a package imported from their modules on first use (PEP 562).

A package root lists its public names and the modules that hold them; ``import dem`` then costs
nothing beyond the package itself, and Numba, gmsh or scikit-fem load only when a name that needs
them is first used.
"""

from __future__ import annotations

import importlib

__all__ = ["lazy_exports"]


def lazy_exports(namespace: dict, exports: dict[str, str]):
    """``(__getattr__, __dir__)`` for a package whose ``exports`` (name -> module) load on first
    use; a loaded name is stored in ``namespace`` (the package's globals), so it is looked up once."""

    def __getattr__(name):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {namespace['__name__']!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__():
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
