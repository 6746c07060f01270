"""Surface alignment methods.

``sectional``
    The paper's "bars remain within a single plane": node ``(i, j)`` goes to ``(x_i, y_j, h(x_i, y_j))``,
    so every x-line lies in the plane ``y = y_j`` and every y-line in ``x = x_i``.  ``x_i`` is found by
    walking outward from the centre so that the shortest chord between neighbouring y-lines, over all the
    x-lines, equals the flat spacing (and ``y_j`` likewise; the two are iterated to a fixed point): the
    flattest section keeps its length exactly and every other bar stretches - none has to shrink, which
    the material could not do.
``conformal``
    Least-squares conformal map (libigl ``lscm``) of a triangulation of the target, scaled so that no bar
    needs to shrink (the material only swells), centred on the target's centre and turned to its x axis.
``length``
    Length preserving: the nodes' surface coordinates are solved by sparse nonlinear least squares
    (scipy ``least_squares`` with an analytic Jacobian) so every bar's *chord* equals its flat length,
    starting from the sectional map and weakly held to it (weight ``regularization``) to fix the in-plane
    freedom.  The layout solver then re-solves the node chords so that the *bars* (which run between the
    joints on the node arms) keep their flat lengths.  ARAP/SLIM would preserve triangle shapes, i.e. arc lengths on the surface; bars are straight
    chords, so evocad solves for chords directly.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from ..errors import DesignError
from ..target import METHODS, SurfaceTarget
from .grid import FlatGrid, SurfaceAlignment

__all__ = ["align_surface", "METHODS", "sectional", "conformal", "length_preserving"]



def align_surface(target: SurfaceTarget, grid: FlatGrid, method: str = "sectional", **options: Any) -> SurfaceAlignment:
    """Map ``grid`` onto ``target`` with ``method`` (one of :data:`METHODS`)."""
    if method not in METHODS:
        raise DesignError(f"unknown alignment method {method!r}; use one of {', '.join(METHODS)}", key="alignment.method")
    fn: Callable[..., SurfaceAlignment] = {"sectional": sectional, "conformal": conformal, "length": length_preserving}[method]
    return fn(target, grid, **options)


def _finish(target: SurfaceTarget, grid: FlatGrid, method: str, xy: np.ndarray, info: dict[str, Any]) -> SurfaceAlignment:
    target.check_defined(xy[..., 0], xy[..., 1], f"the {method} alignment of the grid")
    pts = target.point(xy[..., 0], xy[..., 1])
    nrm = target.normal(xy[..., 0], xy[..., 1])
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(nrm))):
        raise DesignError("the target surface is not finite over the grid", key="target")
    return SurfaceAlignment(grid, method, xy, pts, nrm, info)


# --------------------------------------------------------------------------------------------------
# sectional
# --------------------------------------------------------------------------------------------------


def _walk(target: SurfaceTarget, coords: np.ndarray, across: np.ndarray, along_x: bool) -> np.ndarray:
    """Surface coordinates for the flat coordinates ``coords`` of one grid direction.

    Walking out from 0 in both directions, each new line is placed so that the *shortest* chord to the
    previous line, over every section ``across`` (the other direction's lines), equals the flat spacing:
    no bar shrinks, the flattest section keeps its length exactly and the others stretch.
    """
    from scipy.optimize import brentq

    acr = np.asarray(across, float)

    def pts(t: float) -> np.ndarray:
        x, y = (np.full_like(acr, t), acr) if along_x else (acr, np.full_like(acr, t))
        z = target.height(x, y)
        if not np.all(np.isfinite(z)):
            raise DesignError(f"the surface is undefined along the grid line at {t:.4g} mm", key="target")
        return np.stack([x, y, z], -1)

    out = np.zeros(len(coords))
    for sign in (1.0, -1.0):
        prev_c, prev_t, prev_p = 0.0, 0.0, pts(0.0)
        for k in np.argsort(sign * coords):
            if sign * coords[k] <= 0:
                continue
            step = abs(coords[k] - prev_c)

            def f(t: float) -> float:
                return float(np.min(np.linalg.norm(pts(t) - prev_p, axis=1)) - step)

            t_hi = prev_t + sign * step  # every chord >= |dt|, so f(t_hi) >= 0; f(prev_t) = -step
            t = t_hi if f(t_hi) <= 1e-14 else brentq(f, min(prev_t, t_hi), max(prev_t, t_hi), xtol=1e-14, rtol=1e-15)
            out[k] = t
            prev_c, prev_t, prev_p = coords[k], t, pts(t)
    return out


def sectional(target: SurfaceTarget, grid: FlatGrid, **_: Any) -> SurfaceAlignment:
    # the two directions depend on each other (each walk looks across the other's lines): iterate
    xs = _walk(target, grid.X, np.array([0.0]), along_x=True)
    ys = _walk(target, grid.Y, np.array([0.0]), along_x=False)
    for it in range(20):
        xs_n = _walk(target, grid.X, ys, along_x=True)
        ys_n = _walk(target, grid.Y, xs_n, along_x=False)
        change = max(np.abs(xs_n - xs).max(), np.abs(ys_n - ys).max())
        xs, ys = xs_n, ys_n
        if change < 1e-12:
            break
    Xg, Yg = np.meshgrid(xs, ys)
    return _finish(target, grid, "sectional", np.stack([Xg, Yg], -1), {"iterations": it + 1})


# --------------------------------------------------------------------------------------------------
# conformal (LSCM)
# --------------------------------------------------------------------------------------------------


def _lscm(mesh) -> np.ndarray:
    import igl

    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    bnd = igl.boundary_loop(f)
    if len(bnd) < 2:
        raise DesignError("the target surface has no boundary; conformal mapping needs a surface patch", key="target")
    # pin two boundary vertices far apart
    d = np.linalg.norm(v[bnd] - v[bnd[0]], axis=1)
    b = np.array([bnd[0], bnd[int(np.argmax(d))]], dtype=np.int64)
    bc = np.array([[0.0, 0.0], [1.0, 0.0]])
    res = igl.lscm(v, f, b, bc)
    uv = res[0] if isinstance(res, tuple) else res
    uv = np.asarray(uv, float)
    if uv.shape != (len(v), 2) or not np.all(np.isfinite(uv)):
        raise DesignError("conformal mapping (LSCM) failed on the target surface", key="target")
    return uv


def _similarity_to(uv: np.ndarray, xy: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity (scale s, rotation R, translation t) with xy ~ s R uv + t."""
    mu, mx = uv.mean(0), xy.mean(0)
    a, b = uv - mu, xy - mx
    h = a.T @ b
    u, sv, vt = np.linalg.svd(h)
    r = (u @ vt).T
    if np.linalg.det(r) < 0:
        vt[-1] *= -1
        r = (u @ vt).T
    s = sv.sum() / (a * a).sum()
    return s, r, mx - s * r @ mu


def conformal(target: SurfaceTarget, grid: FlatGrid, mesh_resolution: int = 64, no_shrink: bool = True, **_: Any) -> SurfaceAlignment:
    from scipy.interpolate import LinearNDInterpolator

    W, H = grid.size
    if target.mesh_source is not None:
        mesh = target.mesh_source
    else:
        m = 0.75
        mesh = target.triangulate((-W * m, W * m, -H * m, H * m), n=mesh_resolution)
    v = np.asarray(mesh.vertices, float)
    uv = _lscm(mesh)
    # orient and centre: a similarity taking uv to the vertices' (x, y), then area-preserving scale
    s, r, t = _similarity_to(uv, v[:, :2])
    uv = (uv @ (s * r).T) + t
    area3 = float(mesh.area)
    tri = uv[np.asarray(mesh.faces)]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area2 = float(np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() / 2)
    k = math.sqrt(area3 / area2)
    # the point of the map above the target origin (0, 0) is the grid centre
    from scipy.spatial import Delaunay

    centre_uv = LinearNDInterpolator(Delaunay(v[:, :2]), uv)(np.array([[0.0, 0.0]]))[0]
    if not np.all(np.isfinite(centre_uv)):
        raise DesignError("the target surface does not cover its own origin; centre the target on (0, 0)", key="target")
    uv_c = (uv - centre_uv) * k
    to_xy = LinearNDInterpolator(Delaunay(uv_c), v[:, :2])
    flat = grid.flat_points()
    bars = grid.bars()
    L = grid.flat_lengths()

    def place(scale: float) -> np.ndarray:
        return to_xy(flat.reshape(-1, 2) / scale).reshape(flat.shape)

    def min_ratio(scale: float) -> float:
        xy = place(scale)
        if not np.all(np.isfinite(xy)):
            return -np.inf
        p = target.point(xy[..., 0], xy[..., 1])
        ch = np.linalg.norm(p[bars[:, 2], bars[:, 3]] - p[bars[:, 0], bars[:, 1]], axis=1)
        return float(np.min(ch / L) - 1.0)

    scale = 1.0
    if no_shrink:
        f1 = min_ratio(1.0)
        if not math.isfinite(f1):
            raise DesignError("the grid extends beyond the target surface under the conformal map; "
                              "make the grid smaller or the target larger", key="grid.size")
        if f1 < 0:
            # chords scale about like 1/scale: start there, then secant steps to round-off
            k0, g0 = 1.0, f1
            k1 = 1.0 + f1
            g1 = min_ratio(k1)
            for _ in range(40):
                if not math.isfinite(g1):
                    k1 = 0.5 * (k0 + k1)
                    g1 = min_ratio(k1)
                    continue
                if abs(g1) < 1e-13 or g1 == g0:
                    break
                k0, k1, g0 = k1, k1 - g1 * (k1 - k0) / (g1 - g0), g1
                g1 = min_ratio(k1)
            if not (math.isfinite(g1) and abs(g1) < 1e-9):
                raise DesignError("the conformal map cannot avoid shrinking bars inside the target", key="alignment.method")
            scale = k1
    xy = place(scale)
    if not np.all(np.isfinite(xy)):
        raise DesignError("the grid extends beyond the target surface under the conformal map; "
                          "make the grid smaller or the target larger", key="grid.size")
    return _finish(target, grid, "conformal", xy, {"conformal_scale": float(k / scale), "mesh_vertices": len(v)})


# --------------------------------------------------------------------------------------------------
# length preserving
# --------------------------------------------------------------------------------------------------


def length_preserving(target: SurfaceTarget, grid: FlatGrid, regularization: float = 1e-3,
                      chord_lengths: np.ndarray | None = None, start: SurfaceAlignment | None = None,
                      **_: Any) -> SurfaceAlignment:
    from scipy.optimize import least_squares
    from scipy.sparse import coo_matrix

    init = start if start is not None else sectional(target, grid)
    x0 = init.domain.reshape(-1, 2).copy()
    n = len(x0)
    rows, cols = grid.shape
    b = grid.bars()
    ia = b[:, 0] * cols + b[:, 1]
    ib = b[:, 2] * cols + b[:, 3]
    L = grid.flat_lengths() if chord_lengths is None else np.asarray(chord_lengths, float)
    w = float(regularization)
    nb = len(b)

    def unpack(z: np.ndarray) -> np.ndarray:
        return z.reshape(n, 2)

    def pts(xy: np.ndarray) -> np.ndarray:
        return target.point(xy[:, 0], xy[:, 1])

    def fun(z: np.ndarray) -> np.ndarray:
        xy = unpack(z)
        p = pts(xy)
        d = p[ib] - p[ia]
        r1 = np.linalg.norm(d, axis=1) - L
        r2 = w * (xy - x0).ravel()
        return np.concatenate([r1, r2])

    def jac(z: np.ndarray):
        xy = unpack(z)
        p = pts(xy)
        gx, gy = target.gradient(xy[:, 0], xy[:, 1])
        d = p[ib] - p[ia]
        ln = np.linalg.norm(d, axis=1)
        u = d / ln[:, None]
        # d|d|/dx_b = u . (1, 0, gx_b); d/dx_a = -u . (1, 0, gx_a)
        dxb = u[:, 0] + u[:, 2] * gx[ib]
        dyb = u[:, 1] + u[:, 2] * gy[ib]
        dxa = -(u[:, 0] + u[:, 2] * gx[ia])
        dya = -(u[:, 1] + u[:, 2] * gy[ia])
        r = np.arange(nb)
        rr = np.concatenate([r, r, r, r, nb + np.arange(2 * n)])
        cc = np.concatenate([2 * ib, 2 * ib + 1, 2 * ia, 2 * ia + 1, np.arange(2 * n)])
        vv = np.concatenate([dxb, dyb, dxa, dya, np.full(2 * n, w)])
        return coo_matrix((vv, (rr, cc)), shape=(nb + 2 * n, 2 * n)).tocsr()

    sol = least_squares(fun, x0.ravel(), jac=jac, method="trf", x_scale="jac", ftol=1e-15, xtol=1e-15, gtol=1e-15,
                        max_nfev=200)
    xy = unpack(sol.x).reshape(rows, cols, 2)
    r = fun(sol.x)[:nb]
    return _finish(target, grid, "length", xy, {"chord_rms_mm": float(np.sqrt(np.mean(r**2))),
                                                 "chord_max_mm": float(np.abs(r).max()), "solver_status": int(sol.status)})
