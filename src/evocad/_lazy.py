"""Lazy module attributes: a package exports names whose modules are imported on first use (so that
``import evocad`` stays light; the B-rep kernel, exporters and solvers load only when needed)."""

from __future__ import annotations

from typing import Any, Callable, MutableMapping


def lazy_getattr(module: str, table: "dict[str, tuple[str, str]]",
                 namespace: "MutableMapping[str, Any]") -> Callable[[str], Any]:
    """A module-level ``__getattr__`` for ``module`` resolving ``table[name] = (module path, attribute)``
    on first access and caching the value in ``namespace`` (the module's ``globals()``)."""

    def __getattr__(name: str) -> Any:
        if name in table:
            import importlib

            mod, attr = table[name]
            value = getattr(importlib.import_module(mod), attr)
            namespace[name] = value
            return value
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    return __getattr__
