"""Port discovery, bounded calls and the viewer's status query (no model handling here)."""

from __future__ import annotations

import os
import socket
import sys
import threading
from typing import Any, Callable

__all__ = ["DEFAULT_PORT", "viewer_port", "viewer_listening", "viewer_ready", "run_bounded", "send_bounded",
           "viewer_status"]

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
    from .. import viewer as package  # looked up on the package, so callers and tests can substitute it

    p = viewer_port(port)
    say = (lambda msg: None) if quiet else (lambda msg: print(f"evocad: {msg}", file=sys.stderr))
    if not package.viewer_listening(p):
        say(f"no OCP CAD Viewer is listening on port {p}; nothing {verb} "
            "(open it in VS Code with 'OCP CAD Viewer: Open Viewer', run 'python -m ocp_viewer', or pass port=)")
        return None, say
    return p, say


def run_bounded(fn: Callable[[], Any], timeout: float) -> tuple[bool, BaseException | None]:
    """Run ``fn`` in a daemon thread and wait at most ``timeout`` seconds.

    Returns ``(finished, exception)``: ``finished`` is False when ``fn`` still runs (it is left behind, as
    a daemon thread); ``exception`` is what ``fn`` raised, if anything.
    """
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["result"] = fn()
        except BaseException as exc:  # noqa: BLE001 - reported to the caller in one line
            box["exc"] = exc

    t = threading.Thread(target=target, name="evocad-viewer", daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        return False, None
    return True, box.get("exc")


def send_bounded(send: Callable[[], Any], timeout: float, say: "Callable[[str], None]", *, silent: str,
                 refused: str) -> bool:
    """Run ``send`` (an exchange with the viewer) for at most ``timeout`` seconds; True if it finished
    without raising.  Otherwise says one line: ``silent`` when it did not finish in time, ``refused``
    followed by the exception's type and first line when it raised."""
    finished, exc = run_bounded(send, timeout)
    if not finished:
        say(silent)
        return False
    if exc is not None:
        first = str(exc).splitlines()[0] if str(exc) else ""
        say(f"{refused}: {type(exc).__name__}: {first}")
        return False
    return True


def viewer_status(port: int, timeout: float = 5.0) -> "dict[str, Any] | None":
    """The viewer's status (what its browser last reported), or None if the port did not answer a
    status request within ``timeout`` seconds like an OCP CAD Viewer would."""
    box: dict[str, Any] = {}

    def ask() -> None:
        import contextlib
        import io

        from ocp_vscode.comms import send_command

        with contextlib.redirect_stdout(io.StringIO()):  # the client prints its own connection warnings
            box["status"] = send_command("status", port=port)

    finished, exc = run_bounded(ask, timeout)
    status = box.get("status")
    if not finished or exc is not None or not isinstance(status, dict):
        return None
    return status
