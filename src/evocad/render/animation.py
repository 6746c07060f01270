"""The fold played in the VS Code OCP CAD Viewer: keyframe tracks for ocp-vscode's Animation API (pure,
:func:`viewer_tracks`) and :func:`animate_in_viewer`, which shows the assembly and plays them."""

from __future__ import annotations

import contextlib
import io
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import ExportError
from ..assembly import assembly_placements
from .frames import sample_frames

__all__ = ["ViewerTracks", "viewer_tracks", "assembly_placements", "add_tracks", "animate_in_viewer"]


@dataclass
class ViewerTracks:
    """Keyframes for ocp-vscode's ``Animation.add_track``, one ``"t"`` and one ``"q"`` track per object.

    ``times`` (s of animation, first 0); ``frames`` the trajectory frames they come from; for every object
    key (``"<group>/<instance>"``, the object's path below the shown root), ``translations[key]`` the
    ``"t"`` values (offset of the object's position from its shown position, parent frame, mm) and
    ``rotations[key]`` the ``"q"`` values (quaternion ``(x, y, z, w)`` applied on the right of its shown
    rotation), so that at keyframe ``k`` the object sits at ``D_k @ M0`` with ``M0`` its shown location and
    ``D_k = W_k @ inv(W_0)`` the motion of the body carrying it since the first (printed) frame.
    """

    times: list[float]
    frames: list[int]
    translations: dict[str, list[list[float]]] = field(default_factory=dict)
    rotations: dict[str, list[list[float]]] = field(default_factory=dict)

    @property
    def keys(self) -> list[str]:
        return list(self.translations)


def _quat_xyzw(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    u, _, vt = np.linalg.svd(r)  # re-orthonormalise against round-off
    q = Rotation.from_matrix(u @ vt).as_quat()  # (x, y, z, w)
    return q / np.linalg.norm(q)


def _default_placements(layout: Any) -> dict[str, tuple[str, np.ndarray]]:
    out = {}
    for b in layout.bodies:
        group = "bars" if b.kind == "bar" else "nodes"
        out[f"{group}/{b.id}"] = (b.id, np.asarray(b.flat, float))
    return out


def viewer_tracks(traj: Any, placements: "Mapping[str, tuple[str, np.ndarray]] | None" = None, *,
                  keyframes: int = 40, duration: float = 4.0) -> ViewerTracks:
    """The keyframes of the fold for ocp-vscode's Animation API (pure; see :class:`ViewerTracks`).

    ``placements`` maps object keys to (carrying body id, 4x4 location as shown); default: every layout
    body at its flat pose under ``"nodes/<id>"`` / ``"bars/<id>"`` (see :func:`assembly_placements` for
    the whole printable assembly).  Up to ``keyframes`` trajectory frames (spread in activation, first
    and last always) are used; animation time is proportional to the simulated time and the whole fold
    takes ``duration`` seconds (at speed 1).  At the first frame every transform is the identity.
    """
    layout = traj.layout
    if placements is None:
        placements = _default_placements(layout)
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise ExportError(f"duration={duration!r} is invalid: must be > 0 seconds")
    idx = sample_frames(traj, max(2, int(keyframes)))
    if len(idx) == 1:
        idx = [0, 0]
    t = np.asarray(traj.times, float)[idx]
    span = t[-1] - t[0]
    if np.all(np.isfinite(t)) and span > 0 and np.all(np.diff(t) >= 0):
        times = (t - t[0]) / span * duration
    else:
        times = np.linspace(0.0, duration, len(idx))
    poses = np.asarray(traj.poses, float)
    index = {b.id: i for i, b in enumerate(layout.bodies)}
    out = ViewerTracks([float(x) for x in times], [int(i) for i in idx])
    inv0 = {}
    for key, (body, m0) in placements.items():
        bi = index[body]
        if bi not in inv0:
            inv0[bi] = np.linalg.inv(poses[0, bi])
        m0 = np.asarray(m0, float)
        r0t = m0[:3, :3].T
        tv, qv = [], []
        prev = None
        for f in idx:
            mf = poses[f, bi] @ inv0[bi] @ m0
            q = _quat_xyzw(r0t @ mf[:3, :3])
            if prev is not None and float(np.dot(q, prev)) < 0:  # keep the keyframes on one hemisphere
                q = -q
            prev = q
            tv.append([float(x) for x in (mf[:3, 3] - m0[:3, 3])])
            qv.append([float(x) for x in q])
        out.translations[key] = tv
        out.rotations[key] = qv
    return out


def add_tracks(animation: Any, tracks: ViewerTracks) -> int:
    """Add a ``"t"`` and a ``"q"`` track for every object of ``tracks`` found among ``animation.paths``
    (an ocp-vscode ``Animation`` created right after showing the assembly; an object ``"<group>/<name>"``
    is the path ``/<root>/<group>/<name>`` whatever the root is called).  Returns how many objects got
    tracks."""
    by_key: dict[str, str] = {}
    for path in animation.paths:
        parts = str(path).split("/")
        if len(parts) == 4 and not parts[0]:
            by_key.setdefault(f"{parts[2]}/{parts[3]}", path)
    added = 0
    for key in tracks.keys:
        path = by_key.get(key)
        if path is None:
            continue
        animation.add_track(path, "t", tracks.times, tracks.translations[key])
        animation.add_track(path, "q", tracks.times, tracks.rotations[key])
        added += 1
    return added


def animate_in_viewer(traj: Any, port: int | None = None, timeout: float = 15.0, *, duration: float = 4.0,
                      speed: float = 1.0, keyframes: int = 40, quiet: bool = False) -> bool:
    """Show the layout's printable assembly in the OCP CAD Viewer and play the fold on it.

    Every node and bar moves with its body's simulated pose relative to the first (printed) frame; fold
    joints and stretch primitives move with their joint's first body (see :func:`viewer_tracks`).  Like
    :func:`evocad.show` this never hangs and never raises for a missing viewer: it returns True when the
    viewer took the model and the animation, False (after one line on stderr) when no viewer listens on
    the port (argument, ``$OCP_PORT``, else 3939), it did not answer within ``timeout`` seconds, or it
    refused the model.
    """
    from ..viewer import confirm_shown, fresh_label, send_bounded, shown_roots, viewer_ready, viewer_status

    p, say = viewer_ready(port, "animated", quiet)
    if p is None:
        return False
    try:
        from ..assembly import build_assembly

        assembly = build_assembly(traj.layout)
        tracks = viewer_tracks(traj, assembly_placements(traj.layout, assembly), keyframes=keyframes,
                               duration=duration)
        tree = assembly.to_build123d()
        # a root label the viewer does not show yet, so that its browser's report tells this model apart
        tree.label = fresh_label(str(tree.label or traj.layout.name), shown_roots(viewer_status(p)))
    except Exception as exc:  # noqa: BLE001 - one line, never a traceback
        say(f"cannot prepare the animation: {type(exc).__name__}: {exc}")
        return False

    def send() -> None:
        import ocp_vscode

        ocp_vscode.show(tree, port=p, progress="", reset_camera=ocp_vscode.Camera.RESET)  # fit to the model
        # Animation() lists every path on stdout; it only reads the last show's paths (no I/O that could
        # block, so the redirection cannot outlive this call)
        with contextlib.redirect_stdout(io.StringIO()):
            anim = ocp_vscode.Animation()
        added = add_tracks(anim, tracks)
        if not added:
            raise RuntimeError(f"none of the {len(tracks.keys)} objects was found in the shown tree")
        session = getattr(getattr(getattr(anim, "_viewer", None), "config", None), "session", None)
        if session is not None and hasattr(session, "begin") and hasattr(session, "clear"):
            session.begin({"port": p})  # address the animation to the same viewer as the show
            try:
                anim.animate(speed)
            finally:
                session.clear()
        else:  # pragma: no cover - older ocp-vscode
            ocp_vscode.set_port(p)
            anim.animate(speed)

    if not send_bounded(send, timeout, say,
                        silent=f"the program on port {p} did not answer within {timeout:g} s; is it an OCP CAD Viewer?",
                        refused=f"the viewer on port {p} refused the animation"):
        return False
    if not confirm_shown(p, tree.label, timeout):
        say(f"the viewer on port {p} did not confirm it shows the model within {timeout:g} s "
            "(is a browser or VS Code attached to it?)")
        return False
    return True
