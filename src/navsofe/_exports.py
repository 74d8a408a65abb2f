"""Lazy public names of a subpackage: each name is imported from its module on first use.

A subpackage ``__init__`` lists its public names by module and calls :func:`lazy_exports`::

    __all__, __getattr__, __dir__ = lazy_exports(__name__, {"spp": ("solve_spp",), ...})

so that ``from navsofe.gnss import solve_spp`` works while ``import navsofe.gnss`` (and the
start-up of ``navsofe --help``) imports none of the modules.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence


def lazy_exports(package: str, where: Mapping[str, Sequence[str]]) -> tuple[list[str], Callable, Callable]:
    """``__all__``, the module ``__getattr__`` and ``__dir__`` of a package with lazy names.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    where : mapping of str to sequence of str
        Module (relative to the package) -> the public names it defines.

    Returns
    -------
    tuple
        (``__all__`` sorted, ``__getattr__(name)``, ``__dir__()``) for the package's namespace.
    """
    module_of = {name: module for module, names in where.items() for name in names}
    names = sorted(module_of)

    def getattr_(name: str):
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        setattr(importlib.import_module(package), name, value)
        return value

    def dir_() -> list[str]:
        return sorted(set(vars(importlib.import_module(package))) | set(names))

    return names, getattr_, dir_
