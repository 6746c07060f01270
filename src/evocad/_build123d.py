"""build123d, imported without scikit-learn.

build123d's package import runs ``from sklearn.cluster import DBSCAN`` in ``build123d.brep_from_stl``
(mesh-to-B-rep primitive detection, which evocad never calls), and scikit-learn pulls in
``scipy.stats``: about 50 MiB of resident memory and a second of CPU on every build (issue 13).  Import
build123d through :func:`load` (every evocad module that needs it does, before its own
``from build123d import ...``): while build123d's modules execute, ``sklearn.cluster`` is a stand-in
whose ``DBSCAN`` imports the real class on first use, so ``build123d.detect_primitives`` still works.
The stand-in is removed as soon as build123d is imported; if build123d or ``sklearn.cluster`` was
already imported, nothing is done.
"""

from __future__ import annotations

import sys
import types
from typing import Any

__all__ = ["load", "DBSCAN"]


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


load()
