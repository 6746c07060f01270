"""build123d, imported without scikit-learn.

build123d's package import runs ``from sklearn.cluster import DBSCAN`` in ``build123d.brep_from_stl``
(mesh-to-B-rep primitive detection, which evocad never calls), and scikit-learn pulls in
``scipy.stats``: about 50 MiB of resident memory and a second of CPU on every build (issue 13).  Import
build123d through this module: ``from evocad._build123d import Location, Solid`` (importing this module
runs :func:`load`; its other names are build123d's).  Modules that only sometimes need a shape (the data
model, the primitives, the geometry helpers) import those names inside the functions that build one, so
that the layout solver runs without the CAD kernel loaded.  While build123d's modules execute,
``sklearn.cluster`` is a stand-in whose ``DBSCAN`` imports the real class on first use, so
``build123d.detect_primitives`` still works.
The stand-in is removed as soon as build123d is imported; if build123d or ``sklearn.cluster`` was
already imported, nothing is done.
"""

from __future__ import annotations

import sys
import types
from typing import Any

__all__ = ["load", "DBSCAN"]  # and, through __getattr__, every name of build123d


def DBSCAN(*args: Any, **kwargs: Any) -> Any:  # noqa: N802  (stands in for the class of that name)
    """``sklearn.cluster.DBSCAN(*args, **kwargs)``, scikit-learn imported now (it is only needed here)."""
    from sklearn.cluster import DBSCAN as real

    return real(*args, **kwargs)


def load() -> types.ModuleType:
    """The ``build123d`` module, imported (once) without importing scikit-learn."""
    if "build123d" in sys.modules or "sklearn.cluster" in sys.modules:
        import build123d

        return build123d
    stand_in = types.ModuleType("sklearn.cluster", "evocad's stand-in while build123d is imported")
    stand_in.DBSCAN = DBSCAN  # type: ignore[attr-defined]
    sys.modules["sklearn.cluster"] = stand_in
    try:
        import build123d
    finally:
        if sys.modules.get("sklearn.cluster") is stand_in:
            del sys.modules["sklearn.cluster"]
    return build123d


def __getattr__(name: str) -> Any:
    """build123d's ``name`` (``from evocad._build123d import Location``), the module imported by :func:`load`."""
    if name.startswith("__"):
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(load(), name)
    globals()[name] = value  # later imports of the name skip this function
    return value


load()
