"""``show``: send a model to the viewer and wait until its browser reports the model's object tree."""

from __future__ import annotations

import time
from typing import Any

from .core import send_bounded, viewer_ready, viewer_status

__all__ = ["show", "confirm_shown", "shown_roots", "fresh_label"]


def shown_roots(status: "dict[str, Any] | None") -> set[str]:
    """Root labels of the object tree the viewer's browser reports (``states`` keys are ``/root/...``)."""
    states = (status or {}).get("states") or {}
    return {k.split("/")[1] for k in states if isinstance(k, str) and k.startswith("/") and len(k) > 1}


def fresh_label(label: str, shown: set[str]) -> str:
    """``label``, or ``label_2``, ``label_3`` ... if the viewer already shows a model with that root, so
    that the new model's tree can be told from the old one."""
    if label not in shown:
        return label
    k = 2
    while f"{label}_{k}" in shown:
        k += 1
    return f"{label}_{k}"


def confirm_shown(port: int, label: str, timeout: float) -> bool:
    """Poll the viewer's status for up to ``timeout`` seconds until its browser reports an object tree
    whose root is ``label``; True when it did (the model is on screen)."""
    deadline = time.monotonic() + timeout
    while True:
        status = viewer_status(port, max(0.5, deadline - time.monotonic()))
        if label in shown_roots(status):
            return True
        if time.monotonic() >= deadline:
            return False
        time.sleep(0.2)


def show(obj: Any, port: int | None = None, timeout: float = 15.0, name: str | None = None, quiet: bool = False,
         fit_camera: bool = False, **viewer_kwargs: Any) -> bool:
    """Send ``obj`` to the viewer and return True once the viewer confirms a browser displays it.

    ``obj``: anything :func:`evocad.model.as_assembly` takes (primitives, parts, bodies, assemblies,
    coupons, build123d shapes, cadquery workplanes/assemblies).  ``name`` labels the model's root (default:
    the assembly name; a suffix ``_2``... is added if the viewer already shows that root).
    ``fit_camera=True`` resets the camera to fit the model (``reset_camera=Camera.RESET``); other keyword
    arguments go to ``ocp_vscode.show``.  ``timeout`` (s) bounds each exchange and the wait for the
    browser's report.

    Returns False, after one line on stderr, when no viewer listens on the port, the program there does
    not answer like an OCP CAD Viewer, it refuses the model, or no browser reports the model within
    ``timeout`` (e.g. the viewer page is not open).
    """
    from ..model import as_assembly

    p, say = viewer_ready(port, "shown", quiet)
    if p is None:
        return False
    before = viewer_status(p, timeout)
    if before is None:
        say(f"the program on port {p} did not answer a status request within {timeout:g} s; is it an OCP CAD Viewer?")
        return False
    assembly = as_assembly(obj)
    tree = assembly.to_build123d()
    label = fresh_label(name or tree.label or assembly.name, shown_roots(before))
    tree.label = label
    if fit_camera:
        from ocp_vscode import Camera

        viewer_kwargs.setdefault("reset_camera", Camera.RESET)

    def send() -> None:
        import ocp_vscode

        ocp_vscode.show(tree, port=p, progress="", **viewer_kwargs)

    if not send_bounded(send, timeout, say, silent=f"the viewer on port {p} did not take the model within {timeout:g} s",
                        refused=f"the viewer on port {p} refused the model"):
        return False
    if confirm_shown(p, label, timeout):
        return True
    say(f"the viewer on port {p} took the model, but no browser reported showing it within {timeout:g} s "
        "(is the viewer page open? refresh it)")
    return False
