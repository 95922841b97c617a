"""Names of a package that load their module on first use (PEP 562), plain Python.

A package whose modules import scipy's signal/stats or filterpy (1-2 s each on this
kind of machine) exports their names this way, so that a process that needs one light
module of the package (the run configuration, a node's parameter check) does not pay
for all of them::

    __getattr__, __dir__ = lazy_attributes(__name__, globals(), {"Name": "module"})
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, MutableMapping
from typing import Any

__all__ = ["lazy_attributes"]


def lazy_attributes(package: str, namespace: MutableMapping[str, Any],
                    module_of: Mapping[str, str]
                    ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of ``package`` (its ``globals()`` is
    ``namespace``) for the names of ``module_of`` (name -> submodule); a loaded name is
    kept in ``namespace``, so each is looked up once."""

    def __getattr__(name: str) -> Any:
        module = module_of.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *module_of})

    return __getattr__, __dir__
