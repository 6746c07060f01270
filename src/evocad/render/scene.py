"""The scene: everything about a trajectory that does not change from frame to frame (validated poses,
registrations, skeleton, colour interpolation, view direction, the target surface or polyline)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ..errors import ExportError
from .frames import _transform, frame_registrations
from .skeleton import _Interpolator, Skeleton

__all__: list[str] = []


def _pyvista():
    try:
        import imageio.v3 as iio
        import pyvista as pv
    except ImportError as exc:  # pragma: no cover - depends on the installation
        raise ExportError(f"rendering needs pyvista and imageio ({exc}); install them with "
                          "pip install 'evocad[render]'") from None
    return pv, iio


def _resolve_design(traj: Any, design: Any) -> Any:
    if design is not None:
        return design
    raw = getattr(traj.layout, "design", None)
    if not isinstance(raw, Mapping) or not raw:
        return None
    try:
        from .design import load_design

        return load_design(raw)
    except Exception:  # noqa: BLE001 - a picture without the exact target surface is still useful
        return None


@dataclass
class _Look:
    direction: np.ndarray  # from the focal point toward the camera (unit)
    up: np.ndarray
    parallel: bool



class _Scene:
    """Everything about a trajectory that does not change from frame to frame."""

    def __init__(self, traj: Any, design: Any = None):
        if traj is None or getattr(traj, "layout", None) is None:
            raise ExportError("cannot render: the trajectory has no layout")
        self.traj = traj
        self.layout = traj.layout
        self.poses = np.asarray(traj.poses, float)
        self.positions = np.asarray(traj.positions, float)
        self.target = np.asarray(traj.target, float).reshape(-1, 3)
        self.reg = np.asarray(traj.registration, float)
        F = len(traj.times)
        if F == 0 or self.poses.ndim != 4 or self.poses.shape[0] != F or self.poses.shape[1] != len(self.layout.bodies):
            raise ExportError(f"cannot render: trajectory poses have shape {self.poses.shape}, expected "
                              f"({F}, {len(self.layout.bodies)}, 4, 4)")
        if self.positions.shape[:1] != (F,) or self.positions.shape[1:] != self.target.shape:
            raise ExportError(f"cannot render: trajectory positions {self.positions.shape} do not match "
                              f"{F} frames of the {self.target.shape[0]} target points")
        if self.reg.shape != (4, 4) or not np.all(np.isfinite(self.reg)):
            raise ExportError("cannot render: the trajectory's registration is not a finite 4x4 matrix")
        if not (np.all(np.isfinite(self.poses)) and np.all(np.isfinite(self.positions))):
            raise ExportError("cannot render: the trajectory holds non-finite poses or positions")
        self.design = _resolve_design(traj, design)
        self.name = str(getattr(self.design, "name", None) or getattr(self.layout, "name", "design"))
        prof = self.layout.profile
        self.bar_radius = float(prof.bar.diameter) / 2.0
        self.node_radius = float(prof.bar.node_diameter) / 2.0
        # fold joints are drawn as a dark disk (like their stoppers) in the middle of their span
        self.marker_radius = max(0.85 * float(prof.fold.stopper_diameter) / 2.0, 1.25 * self.bar_radius)
        self.marker_thickness = max(0.35 * self.bar_radius * 2.0, 0.3)
        self.skel = Skeleton(self.layout)
        self.curve = self.layout.kind == "curve"
        self.regs: dict[int, np.ndarray] = {F - 1: self.reg}
        flat = self.poses[0]
        seg0 = self.skel.segments(flat)
        segl = self.skel.segments(self.poses[-1])
        self.keep = ((np.linalg.norm(seg0[:, 1] - seg0[:, 0], axis=1) > 1e-6)
                     | (np.linalg.norm(segl[:, 1] - segl[:, 0], axis=1) > 1e-6))
        # colour interpolation weights, from the flat (printed) geometry where the grid is regular
        k = 2 if self.curve else 3
        pts0 = self.positions[0]
        self.seg_interp = _Interpolator(pts0, seg0[self.keep].reshape(-1, 3), k)
        self.node_interp = _Interpolator(pts0, self.skel.nodes(flat), k)
        self.anchor_interp = _Interpolator(pts0, self.skel.anchors(flat), k)
        self.look = self._look()

    def follow(self, frames: Sequence[int]) -> None:
        """Register every one of ``frames`` on its own (see :func:`frame_registrations`)."""
        self.regs.update(frame_registrations(self.traj, frames))

    # ---- per-frame geometry (in the target frame) ---------------------------------------------------

    def registration(self, frame: int) -> np.ndarray:
        return self.regs.get(frame % len(self.poses), self.reg)

    def errors(self, frame: int) -> np.ndarray:
        return np.linalg.norm(_transform(self.registration(frame), self.positions[frame]) - self.target, axis=1)

    def geometry(self, frame: int) -> dict[str, np.ndarray]:
        poses = self.poses[frame]
        reg = self.registration(frame)
        e = self.errors(frame)
        seg = self.skel.segments(poses)[self.keep]
        return {
            "segments": _transform(reg, seg.reshape(-1, 3)).reshape(-1, 2, 3),
            "segment_values": self.seg_interp(e),
            "nodes": _transform(reg, self.skel.nodes(poses)),
            "node_values": self.node_interp(e),
            "anchors": _transform(reg, self.skel.anchors(poses)),
            "anchor_values": self.anchor_interp(e),
            "markers": _transform(reg, self.skel.markers(poses).reshape(-1, 3)).reshape(-1, 2, 3),
            "fold": self.skel.mark_kind == "fold",
            "errors": e,
        }

    def structure_points(self, frames: Iterable[int]) -> np.ndarray:
        pts = []
        for f in frames:
            g = self.geometry(f)
            pts += [g["segments"].reshape(-1, 3), g["nodes"]]
        pts = [p for p in pts if len(p)]
        return np.concatenate(pts) if pts else self.target

    # ---- view -------------------------------------------------------------------------------------

    def _look(self) -> _Look:
        if self.curve:
            n = self.reg[:3, :3] @ np.array([0.0, 0.0, 1.0])  # print normal, in the target frame
            tn = self.layout.meta.get("target_normal") if isinstance(self.layout.meta, Mapping) else None
            if _planar(self.target) and tn is not None and np.linalg.norm(tn) > 0:
                n = np.asarray(tn, float)
            n = n / np.linalg.norm(n)
            if n[2] < 0 or (abs(n[2]) < 1e-9 and n[1] < 0):
                n = -n
            up = np.array([0.0, 1.0, 0.0]) - n * n[1]
            if np.linalg.norm(up) < 1e-6:
                up = np.array([1.0, 0.0, 0.0]) - n * n[0]
            return _Look(n, up / np.linalg.norm(up), True)
        az, el = math.radians(30.0), math.radians(32.0)
        d = np.array([math.sin(az) * math.cos(el), -math.cos(az) * math.cos(el), math.sin(el)])
        return _Look(d, np.array([0.0, 0.0, 1.0]), False)

    # ---- target -----------------------------------------------------------------------------------

    def target_surface(self, pv: Any, n: int = 60):
        """The target surface patch (pyvista mesh) over the target points' extent, or None."""
        t = self.target
        if len(t) < 3:
            return None
        lo, hi = t[:, :2].min(0), t[:, :2].max(0)
        span = float(max(hi - lo))
        margin = max(0.06 * span, 2.0 * self.node_radius)
        ext = [lo[0] - margin, hi[0] + margin, lo[1] - margin, hi[1] + margin]
        tgt = getattr(self.design, "target", None)
        if tgt is not None and hasattr(tgt, "triangulate"):
            dom = getattr(tgt, "domain", None)
            if dom is not None:
                ext = [max(ext[0], dom[0]), min(ext[1], dom[1]), max(ext[2], dom[2]), min(ext[3], dom[3])]
            try:
                m = tgt.triangulate(tuple(ext), n)
                if len(m.faces):
                    return pv.PolyData.from_regular_faces(np.asarray(m.vertices, float), np.asarray(m.faces, int))
            except Exception:  # noqa: BLE001 - fall back to the target points
                pass
        try:
            surf = pv.PolyData(t).delaunay_2d()
            return surf if surf.n_cells else None
        except Exception:  # noqa: BLE001
            return None

    def target_polyline(self) -> np.ndarray:
        """The target curve (n, 3): the design's polyline (scaled as the alignment did) when it passes
        through the target points, else the target points themselves."""
        tgt = getattr(self.design, "target", None)
        pl = getattr(tgt, "target", None)
        if pl is not None:
            p = np.asarray(pl, float).reshape(-1, 3)
            al = self.layout.alignment if isinstance(self.layout.alignment, Mapping) else {}
            k = al.get("target_scale")
            if isinstance(k, (int, float, np.floating)) and math.isfinite(float(k)) and float(k) > 0:
                c = p.mean(axis=0)
                p = c + (p - c) * float(k)
            tol = 0.02 * max(_diag(self.target), 1e-9) + 1e-6
            if len(p) >= 2 and np.max(_polyline_distance(self.target, p)) <= tol:
                return p
        return self.target


def _diag(p: np.ndarray) -> float:
    p = np.asarray(p, float).reshape(-1, 3)
    return float(np.linalg.norm(p.max(0) - p.min(0))) if len(p) else 0.0


def _planar(p: np.ndarray) -> bool:
    p = np.asarray(p, float).reshape(-1, 3)
    return len(p) >= 2 and float(np.ptp(p[:, 2])) <= 1e-6 * max(_diag(p), 1.0)


def _polyline_distance(q: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    d = b - a
    L2 = np.maximum((d * d).sum(1), 1e-18)
    t = np.clip(((q[:, None, :] - a[None]) * d[None]).sum(-1) / L2[None], 0.0, 1.0)
    c = a[None] + t[..., None] * d[None]
    return np.linalg.norm(q[:, None, :] - c, axis=-1).min(axis=1)
