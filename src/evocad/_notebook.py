"""Notebook display mixin (kept free of heavy imports: layouts use it without loading OCP)."""

from __future__ import annotations

from typing import Any

__all__ = ["NotebookDisplay"]


class NotebookDisplay:
    """Mixin: Jupyter shows the object as an interactive 3D view (self-contained HTML, no network) with
    a one-line summary; see :func:`evocad.export.html.notebook_html`."""

    def _repr_html_(self) -> str:
        from .export.html import notebook_html

        return notebook_html(self)

    def _repr_mimebundle_(self, include: Any = None, exclude: Any = None) -> dict[str, str]:
        return {"text/html": self._repr_html_(), "text/plain": repr(self)}
