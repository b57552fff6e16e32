"""Lazy re-exports for packages (PEP 562): a package names its public objects, each imported on first use.

``import formationkit`` and ``import formationkit.network`` then stay cheap (the command line starts
fast), while ``from formationkit.network import open_channel`` works as users expect.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping

__all__ = ["lazy_exports"]


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[list[str], Callable, Callable]:
    """``(__all__, __getattr__, __dir__)`` for ``package``, re-exporting ``exports``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : mapping of name to module
        Each public name and the module that defines it: relative to ``package`` (``"channel"``) or
        absolute (``"formationkit.sim.simulate"``).

    Returns
    -------
    tuple
        The package's sorted ``__all__``, and the module-level ``__getattr__`` and ``__dir__`` to assign.

    Raises
    ------
    ValueError
        A name is also one of the package's submodules (importing the submodule would shadow it).
    """
    from importlib.util import find_spec

    clash = sorted(name for name in exports if find_spec(f"{package}.{name}") is not None)
    if clash:
        raise ValueError(f"{package}: exports {clash} are also submodules; export them from their parent package")

    def __getattr__(name: str):
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        full = module if module.startswith("formationkit") else f"{package}.{module}"
        value = getattr(importlib.import_module(full), name)
        sys.modules[package].__dict__[name] = value  # later lookups skip __getattr__
        return value

    def __dir__() -> list[str]:
        return sorted(set(sys.modules[package].__dict__) | set(exports))

    return sorted(exports), __getattr__, __dir__
