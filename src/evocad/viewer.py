"""Show evocad objects in the VS Code OCP CAD Viewer (ocp-vscode), coloured by material.

ocp-vscode prints tracebacks when no viewer runs and can block forever on a port where something else
listens, so :func:`show` first checks that the port accepts a connection, then sends from a worker
thread it waits on for at most ``timeout`` seconds.  Either way it returns promptly, says what happened
in one line, and never raises for a missing viewer.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
from typing import Any, Callable

__all__ = ["show", "viewer_port", "viewer_listening", "viewer_ready"]

DEFAULT_PORT = 3939


def viewer_port(port: int | None = None) -> int:
    """The port to use: the argument, else ``$OCP_PORT``, else 3939."""
    if port is not None:
        return int(port)
    env = os.environ.get("OCP_PORT")
    if env and env.isdigit():
        return int(env)
    return DEFAULT_PORT


def viewer_listening(port: int, host: str = "127.0.0.1", timeout: float = 0.5) -> bool:
    """True if something accepts TCP connections on ``host:port``."""
    try:
        with socket.create_connection((host, port), timeout=timeout):
            return True
    except OSError:
        return False


def viewer_ready(port: int | None, verb: str, quiet: bool = False) -> tuple[int | None, "Callable[[str], None]"]:
    """Resolve the port and check that a viewer listens; returns ``(port, say)`` or ``(None, say)`` after
    saying in one line on stderr that nothing was ``verb`` (e.g. "shown")."""
    p = viewer_port(port)
    say = (lambda msg: None) if quiet else (lambda msg: print(f"evocad: {msg}", file=sys.stderr))
    if not viewer_listening(p):
        say(f"no OCP CAD Viewer is listening on port {p}; nothing {verb} "
            "(open it in VS Code with 'OCP CAD Viewer: Open Viewer', or pass port=)")
        return None, say
    return p, say


def _run_bounded(fn: Callable[[], Any], timeout: float) -> tuple[bool, BaseException | None]:
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            fn()
        except BaseException as exc:  # noqa: BLE001 - reported to the caller in one line
            box["exc"] = exc

    t = threading.Thread(target=target, name="evocad-show", daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        return False, None
    return True, box.get("exc")


def show(obj: Any, port: int | None = None, timeout: float = 15.0, name: str | None = None, quiet: bool = False,
         **viewer_kwargs: Any) -> bool:
    """Send ``obj`` (primitive, part, bodies, assembly, coupon or layout assembly) to the viewer.

    Returns True when the viewer took it; False (after one line on stderr) when no viewer listens on the
    port, it did not answer within ``timeout`` seconds, or it refused the model.
    """
    from .model import as_assembly

    p, say = viewer_ready(port, "shown", quiet)
    if p is None:
        return False
    assembly = as_assembly(obj)
    tree = assembly.to_build123d()
    if name:
        tree.label = name

    def send() -> None:
        import ocp_vscode

        ocp_vscode.show(tree, port=p, progress="", **viewer_kwargs)

    finished, exc = _run_bounded(send, timeout)
    if not finished:
        say(f"the program on port {p} did not answer within {timeout:g} s; is it an OCP CAD Viewer?")
        return False
    if exc is not None:
        say(f"the viewer on port {p} refused the model: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}")
        return False
    return True
