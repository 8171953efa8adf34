"""Names of a package resolved on first use (PEP 562), the one mechanism of the package and its
subpackages: a heavy dependency (numba and the compiled core, MuJoCo, Rerun, gymnasium, Dask)
loads only with the name that needs it.
"""

from __future__ import annotations

import importlib
from typing import Callable


def attach(package: str, names: dict[str, tuple[str, str | None]]) -> tuple[Callable, Callable]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` for ``names``: name -> (module, attribute),
    attribute None for the module itself. A resolved name is bound in the package's namespace."""
    namespace = importlib.import_module(package).__dict__

    def __getattr__(name: str):
        try:
            module_name, attr = names[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        module = importlib.import_module(module_name)
        value = module if attr is None else getattr(module, attr)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(names))

    return __getattr__, __dir__
