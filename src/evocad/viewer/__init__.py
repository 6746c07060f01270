"""Show evocad objects in an OCP CAD Viewer (the ocp-vscode panel or the standalone ``ocp_viewer``).

:func:`show` tells the truth: it returns True only when the viewer confirms that a browser displays the
model.  The viewer's websocket protocol has no acknowledgement for a model, so evocad asks for the
viewer's status before and after sending: the browser reports the object tree it rendered (``states``,
keyed by object path), and the model counts as shown once that tree holds the model's root label.

ocp-vscode prints tracebacks when no viewer runs and can block forever on a port where something else
listens, so every exchange runs in a worker thread that :func:`run_bounded` waits on for a bounded time.
Either way :func:`show` returns promptly, says in one line on stderr what happened, and never raises
for a missing or silent viewer.
"""

from __future__ import annotations

from .core import DEFAULT_PORT, run_bounded, send_bounded, viewer_listening, viewer_port, viewer_ready, viewer_status
from .display import confirm_shown, fresh_label, show, shown_roots

#: Old private name, kept for callers of the earlier API.
_run_bounded = run_bounded

__all__ = ["show", "confirm_shown", "fresh_label", "shown_roots", "viewer_port", "viewer_listening", "viewer_ready", "viewer_status", "run_bounded", "send_bounded", "DEFAULT_PORT"]
