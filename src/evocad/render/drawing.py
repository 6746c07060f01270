"""Drawing a scene with pyvista off-screen: tubes, spheres and disks for the skeleton, the target, the
colour bar and the title, and a camera that fits the structure into the free area of the window."""

from __future__ import annotations

import contextlib
import math
from typing import Any

import numpy as np

from ..errors import ExportError
from .scene import _pyvista, _Scene

__all__ = ["DISTANCE_TITLE"]

DISTANCE_TITLE = "distance to target (mm)"
_CMAP = "viridis"
_TARGET_COLOR = "#7fa6d6"
_TARGET_LINE_COLOR = "#7a7a7a"
_JOINT_COLOR = "#3a3a3a"
_STRETCH_COLOR = "#8a2be2"


def _sphere_template(pv: Any, radius: float, res: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, triangles, unit point normals) of a sphere about the origin."""
    s = pv.Sphere(radius=radius, theta_resolution=res, phi_resolution=max(4, res - 2))
    return np.asarray(s.points, float), np.asarray(s.regular_faces, int), np.asarray(s.point_data["Normals"], float)


def _with_normals(mesh: Any, normals: np.ndarray) -> Any:
    """``mesh`` with its smooth-shading point ``normals`` (the moved templates' own: the renderer then has
    none to compute per frame; measured 3 s of 15 s for the 40x40 benchmark grid's GIF)."""
    mesh.point_data["Normals"] = normals
    mesh.point_data.active_normals_name = "Normals"
    return mesh


def _spheres(pv: Any, template: tuple[np.ndarray, np.ndarray, np.ndarray], centres: np.ndarray,
             values: np.ndarray | None = None):
    v0, f0, n0 = template
    c = np.asarray(centres, float).reshape(-1, 3)
    n = len(c)
    if not n:
        return pv.PolyData()
    pts = (v0[None] + c[:, None]).reshape(-1, 3)
    faces = (f0[None] + (np.arange(n) * len(v0))[:, None, None]).reshape(-1, f0.shape[1])
    mesh = _with_normals(pv.PolyData.from_regular_faces(pts, faces), np.tile(n0, (n, 1)))
    if values is not None:
        mesh.point_data["distance"] = np.repeat(np.asarray(values, float), len(v0))
    return mesh


def _disk_template(pv: Any, radius: float, thickness: float, res: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points, triangles, point normals) of a disk about the origin, axis x (rim and caps apart)."""
    c = pv.Cylinder(center=(0, 0, 0), direction=(1, 0, 0), radius=radius, height=thickness, resolution=res,
                    capping=True).triangulate()
    return np.asarray(c.points, float), np.asarray(c.regular_faces, int), np.asarray(c.point_data["Normals"], float)


def _disks(pv: Any, template: tuple[np.ndarray, np.ndarray, np.ndarray], spans: np.ndarray):
    """A disk (axis along the span) in the middle of each (2, 3) span."""
    v0, f0, n0 = template
    s = np.asarray(spans, float).reshape(-1, 2, 3)
    n = len(s)
    if not n:
        return pv.PolyData()
    d = s[:, 1] - s[:, 0]
    ln = np.linalg.norm(d, axis=1)
    x = np.where(ln[:, None] > 1e-9, d / np.maximum(ln, 1e-12)[:, None], np.array([1.0, 0.0, 0.0]))
    ref = np.where(np.abs(x[:, 2:3]) < 0.9, np.array([0.0, 0.0, 1.0]), np.array([0.0, 1.0, 0.0]))
    y = np.cross(ref, x)
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(x, y)
    rot = np.stack([x, y, z], axis=2)  # columns: local axes
    rt = np.transpose(rot, (0, 2, 1))  # template rows times R^T: one batched matmul (einsum: 4x slower)
    pts = v0[None] @ rt + s.mean(axis=1)[:, None]
    faces = (f0[None] + (np.arange(n) * len(v0))[:, None, None]).reshape(-1, f0.shape[1])
    return _with_normals(pv.PolyData.from_regular_faces(pts.reshape(-1, 3), faces), (n0[None] @ rt).reshape(-1, 3))


def _label_format(clim) -> str:
    """Colour-bar label format with enough decimals that five evenly spaced labels stay distinct."""
    step = (float(clim[1]) - float(clim[0])) / 4 if clim is not None else 1.0
    if step <= 0:
        return "%.2f"
    digits = max(0, min(6, int(np.ceil(-np.log10(step))) + 1))
    return f"%.{digits}f"


def _tubes(pv: Any, segments: np.ndarray, values: np.ndarray | None, radius: float, sides: int = 10):
    s = np.asarray(segments, float).reshape(-1, 2, 3)
    n = len(s)
    lines = np.hstack([np.full((n, 1), 2), np.arange(2 * n).reshape(-1, 2)]).ravel()
    poly = pv.PolyData(s.reshape(-1, 3), lines=lines)
    if values is not None:
        poly.point_data["distance"] = np.asarray(values, float)
    return poly.tube(radius=radius, n_sides=sides, capping=True)


#: how far (pixels) a round thing's polygon outline may stay inside its circle
SAGITTA_PX = 0.5


def _pixels_per_mm(scene: _Scene, w: int, h: int) -> float:
    """About how many pixels a millimetre takes at most in the picture (the target's extent across the
    larger side of the image: the camera frames the target and the structure in less than that)."""
    t = scene.target
    span = float(np.ptp(t, axis=0).max()) if len(t) > 1 else 0.0
    return max(w, h) / max(span, 1e-9)


def _sides(radius_px: float, lo: int, hi: int) -> int:
    """Sides of a polygon within :data:`SAGITTA_PX` of a circle of ``radius_px`` pixels, between ``lo`` and
    ``hi``: ``r (1 - cos(pi / n)) <= SAGITTA_PX``."""
    if radius_px <= SAGITTA_PX:
        return lo
    return int(min(hi, max(lo, math.ceil(math.pi / math.acos(1.0 - SAGITTA_PX / radius_px)))))


def _lod(radius: float, px_per_mm: float, lo: int, hi: int) -> tuple[int, float]:
    """(sides, drawn radius mm) of a round thing of ``radius`` mm: :func:`_sides` and the radius that keeps
    the polygon's mean width that of the ``hi``-gon (a regular n-gon of circumradius R is on average
    ``2 R n sin(pi / n) / pi`` wide: a square drawn at the circle's radius looks a tenth thinner)."""
    n = _sides(radius * px_per_mm, lo, hi)

    def width(k: int) -> float:
        return k * math.sin(math.pi / k)

    return n, radius * width(hi) / width(n)


class _Drawing:
    """A pyvista plotter holding the scene; :meth:`update` redraws the structure for another frame."""

    def __init__(self, scene: _Scene, size: tuple[int, int], clim: tuple[float, float], anti_alias: bool,
                 title_lines: int = 1, title_chars: int = 60, log: bool = False):
        pv, _ = _pyvista()
        self.pv = pv
        self.scene = scene
        w, h = (int(size[0]), int(size[1])) if len(size) == 2 else (0, 0)
        if not (64 <= w <= 8192 and 64 <= h <= 8192):
            raise ExportError(f"size={tuple(size)!r} is invalid: width and height must be 64..8192 pixels")
        self.size = (w, h)
        theme = pv.themes.DocumentTheme()
        theme.background = "white"
        theme.font.color = "black"
        theme.font.family = "arial"
        theme.multi_samples = 4 if anti_alias else 0
        theme.anti_aliasing = "msaa" if anti_alias else None
        with pv.vtk_verbosity("off"):
            self.pl = pv.Plotter(off_screen=True, window_size=(w, h), theme=theme)
        pl = self.pl
        # level of detail: round things get as many sides as their size on screen shows (outlines within
        # SAGITTA_PX of the circle), up to the resolution of a close view (the 40x40 benchmark grid's
        # 1-pixel bars drew their 8 sides in 0.2 s a frame; a 10x10 grid keeps its full resolution)
        px = _pixels_per_mm(scene, w, h)
        self.sides, self.tube_radius = _lod(scene.bar_radius, px, 4, 12 if anti_alias else 8)
        n, r = _lod(scene.node_radius, px, 4, 10 if anti_alias else 8)
        self.sphere_node = _sphere_template(pv, r, n)
        n, r = _lod(scene.bar_radius, px, 4, 8 if anti_alias else 6)
        self.sphere_anchor = _sphere_template(pv, r, n)
        n, r = _lod(scene.marker_radius, px, 6, 16 if anti_alias else 10)
        self.disk = _disk_template(pv, r, scene.marker_thickness, n)
        lo, hi = float(clim[0]), float(clim[1])
        self.clim = (lo, hi if hi > lo else lo + 1e-3)
        self.log = bool(log)  # a logarithmic colour scale (``clim[0] > 0``; smaller distances take its bottom colour)
        # text sizes in pixels: the title as large as its longest line allows (Arial: ~0.52 em a character)
        font = int(max(10, min(round(h / (30 if anti_alias else 26)), 0.94 * w / (0.52 * max(title_chars, 10)))))
        self.font = font
        self.fit_points = [scene.target]
        self._add_target(anti_alias)
        self._add_structure()
        self._add_colour_bar()
        pad = max(4, round(0.012 * h))
        self._add_title(pad)
        if scene.look.parallel:
            pl.enable_parallel_projection()
        # the free area for the picture (normalized device coordinates): below the title, above the bar
        top = (pad + title_lines * 1.2 * font + 0.02 * h) / h  # the title's share of the height
        self.region = (-0.93, 0.93, -1.0 + 2 * 0.17, 1.0 - 2 * top)

    def _add_target(self, anti_alias: bool) -> None:
        """The target: a grey polyline (curves, lifted over the structure in the top view) or a translucent
        surface."""
        pv, pl, scene = self.pv, self.pl, self.scene
        h = self.size[1]
        if scene.curve:
            poly = scene.target_polyline()
            lift = scene.look.direction * (scene.node_radius + 0.05)  # over the structure in the top view
            pl.add_mesh(pv.lines_from_points(poly + lift), color=_TARGET_LINE_COLOR,
                        line_width=max(2, round(h / 450)), lighting=False)
            pl.add_mesh(pv.PolyData(scene.target + lift), color=_TARGET_LINE_COLOR, point_size=max(5, round(h / 130)),
                        render_points_as_spheres=True, lighting=False)
            self.fit_points.append(poly)
        else:
            surf = scene.target_surface(pv, 60 if anti_alias else 30)
            if surf is not None:
                pl.add_mesh(surf, color=_TARGET_COLOR, opacity=0.38, smooth_shading=True, specular=0.1)
                self.fit_points.append(np.asarray(surf.points, float)[:: max(1, surf.n_points // 2000)])

    def _add_structure(self) -> None:
        """The structure's meshes (at the last frame; :meth:`update` refills them) with the colour bar."""
        pv, pl, scene, font = self.pv, self.pl, self.scene, self.font
        g = scene.geometry(len(scene.poses) - 1)
        self.tubes = _tubes(pv, g["segments"], g["segment_values"], self.tube_radius, self.sides)
        self.nodes = _spheres(pv, self.sphere_node, g["nodes"], g["node_values"])
        self.anchors = _spheres(pv, self.sphere_anchor, g["anchors"], g["anchor_values"])
        self.marks = _disks(pv, self.disk, g["markers"][g["fold"]])
        self.stretch = _disks(pv, self.disk, g["markers"][~g["fold"]])
        # Phong shading on the meshes' own normals (the tube filter's, the templates'): smooth_shading would
        # recompute them in the pipeline at every frame
        look = dict(cmap=_CMAP, clim=self.clim, interpolation="phong", ambient=0.25, diffuse=0.8, specular=0.15,
                    log_scale=self.log)
        bar = dict(title=DISTANCE_TITLE, vertical=False, position_x=0.25, position_y=0.012, width=0.5,
                   height=0.08, title_font_size=font, label_font_size=font,
                   fmt="%.3g" if self.log else _label_format(self.clim),
                   color="black", n_labels=5, font_family="arial")
        pl.add_mesh(self.tubes, scalars="distance", scalar_bar_args=bar, show_scalar_bar=True, **look)
        for mesh in (self.nodes, self.anchors):
            if mesh.n_points:
                pl.add_mesh(mesh, scalars="distance", show_scalar_bar=False, **look)
        if self.marks.n_points:
            pl.add_mesh(self.marks, color=_JOINT_COLOR, interpolation="phong", specular=0.2)
        if self.stretch.n_points:
            pl.add_mesh(self.stretch, color=_STRETCH_COLOR, interpolation="phong", specular=0.2)

    def _add_colour_bar(self) -> None:
        """The colour bar: labels below it, its title as a text of its own above it (VTK's scalar bar
        squeezes title and labels into its box and lets them overlap)."""
        pl, font = self.pl, self.font
        w, h = self.size
        sb = pl.scalar_bars[DISTANCE_TITLE]
        sb.SetTextPositionToSucceedScalarBar()
        sb.SetTitle("")
        sb.SetBarRatio(0.5)
        sb.UnconstrainedFontSizeOn()  # labels at their font size, not shrunk to the box
        sb.GetLabelTextProperty().SetFontSize(max(9, round(0.62 * font)))
        label = pl.add_text(DISTANCE_TITLE, position=(0.5 * w, (0.012 + 0.08 + 0.006) * h), color="black")
        tp = label.GetTextProperty()
        tp.SetFontSize(max(9, round(0.78 * font)))
        tp.SetJustificationToCentered()
        tp.SetVerticalJustificationToBottom()

    def _add_title(self, pad: int) -> None:
        """The title text, centred ``pad`` pixels below the top edge (set per frame by :meth:`update`)."""
        w, h = self.size
        self.title = self.pl.add_text(" ", position=(0.5 * w, h - pad), color="black")
        tp = self.title.GetTextProperty()
        tp.SetFontSize(self.font)
        tp.SetJustificationToCentered()
        tp.SetVerticalJustificationToTop()

    def frame_camera(self, points: np.ndarray) -> None:
        """Point the camera along the scene's view direction so ``points`` (and the target) fill the free
        area of the window."""
        look = self.scene.look
        p = np.concatenate([np.asarray(q, float).reshape(-1, 3) for q in [points, *self.fit_points] if len(q)])
        lo, hi = p.min(0), p.max(0)
        c = (lo + hi) / 2
        r = max(float(np.linalg.norm(hi - lo)) / 2, 1e-3)
        cam = self.pl.camera
        cam.focal_point = tuple(c)
        cam.position = tuple(c + look.direction * 4 * r)
        cam.up = tuple(look.up)
        self.pl.reset_camera(render=False, bounds=[lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]])
        w, h = self.size
        aspect = w / h
        x0, x1, y0, y1 = self.region
        ph = np.hstack([p, np.ones((len(p), 1))])
        for _ in range(4):
            m = cam.GetCompositeProjectionTransformMatrix(aspect, -1, 1)
            mm = np.array([[m.GetElement(i, j) for j in range(4)] for i in range(4)])
            q = ph @ mm.T
            ndc = q[:, :2] / q[:, 3:4]
            a, b = ndc.min(0), ndc.max(0)
            ext = np.maximum(b - a, 1e-9)
            s = min((x1 - x0) / ext[0], (y1 - y0) / ext[1])
            cam.Zoom(s)
            a, b = a * s, b * s
            centre = (a + b) / 2
            goal = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            pos, foc = np.array(cam.GetPosition()), np.array(cam.GetFocalPoint())
            dop = foc - pos
            dist = float(np.linalg.norm(dop))
            dop /= dist
            cam.OrthogonalizeViewUp()
            up = np.array(cam.GetViewUp())
            right = np.cross(dop, up)
            if cam.GetParallelProjection():
                half_h = cam.GetParallelScale()
            else:
                half_h = dist * math.tan(math.radians(cam.GetViewAngle()) / 2)
            shift = (centre[0] - goal[0]) * half_h * aspect * right + (centre[1] - goal[1]) * half_h * up
            cam.SetPosition(*(pos + shift))
            cam.SetFocalPoint(*(foc + shift))
            if abs(s - 1) < 1e-3 and np.all(np.abs(centre - goal) < 1e-3):
                break
        self.pl.reset_camera_clipping_range()

    def update(self, frame: int, title: str) -> None:
        g = self.scene.geometry(frame)
        self.tubes.copy_from(_tubes(self.pv, g["segments"], g["segment_values"], self.tube_radius, self.sides))
        for mesh, tpl, key in ((self.nodes, self.sphere_node, "nodes"), (self.anchors, self.sphere_anchor, "anchors")):
            if mesh.n_points:
                mesh.copy_from(_spheres(self.pv, tpl, g[key], g[key[:-1] + "_values"]))
        if self.marks.n_points:
            self.marks.copy_from(_disks(self.pv, self.disk, g["markers"][g["fold"]]))
        if self.stretch.n_points:
            self.stretch.copy_from(_disks(self.pv, self.disk, g["markers"][~g["fold"]]))
        self.title.SetInput(title)

    def image(self) -> np.ndarray:
        self.pl.render()
        img = self.pl.screenshot(return_img=True)
        return np.ascontiguousarray(np.asarray(img)[..., :3], dtype=np.uint8)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.pl.close()
