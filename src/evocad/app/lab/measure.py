"""``evocad measure``: an activated print (markers or a scan) against the target and evocad's prediction.

``SCAN`` is either

* a **markers CSV** ``id,x,y,z``: ids are the layout's grid node ids (``layout.point_bodies``) or curve
  vertex indices; any pose; markers may be missing.  Registration: robust (Huber IRLS) Kabsch on the
  matched markers, separately onto the prediction and onto the target points; or
* a **mesh or point cloud** (``.stl``, ``.ply``, ``.obj``: meshes are sampled area-uniformly; ``.xyz``:
  ``x y z`` per line) in any pose.  Registration: PCA global alignment over the sign ambiguities with
  several starts, refined by trimmed, Huber-weighted point-to-plane ICP against the predicted activated
  part (:func:`evocad.app.lab.parts.skeleton_mesh`), then against the target part from there.

The scan's unit is ``units`` (mm, cm, m or inch; converted to mm).  The prediction is the simulated final
state when ``NAME.markers.csv`` / ``NAME.final.stl`` (written by ``evocad simulate``) sit beside the
layout file, else the layout's own forward kinematics of the printed (quantized) design.  Writes
``STEM.measure.json`` (``vs_target``, ``vs_prediction``: rms_mm, max_mm, rms_pct_diag, max_pct_diag;
``registration``) and ``STEM.measure.png`` (the scan coloured by its distance to the prediction) into
``outdir``, together or not at all; ``STEM`` is the scan file's stem.
"""

from __future__ import annotations

import json

import os
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import EvocadError
from .registration import FINE_POINTS, SurfaceSamples, global_align, icp, robust_kabsch

__all__ = ["measure", "ScanError", "UNITS_MM", "read_markers", "read_scan_points"]

UNITS_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4}
MESH_EXTENSIONS = (".stl", ".ply", ".obj")
SCAN_SAMPLES = 30000


class ScanError(EvocadError):
    """A scan or markers file is unreadable, empty, non-finite, of an unknown kind or does not match."""

    def __init__(self, message: str, source: str | None = None):
        super().__init__(f"{source}: {message}" if source else message)
        self.source = source


# --------------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------------


def read_markers(path: "str | os.PathLike[str]", scale: float = 1.0) -> dict[str, np.ndarray]:
    """``{id: point (mm)}`` from an ``id,x,y,z`` CSV (blank rows skipped; duplicate ids refused)."""
    import csv

    src = str(path)
    try:
        rows = list(csv.reader(Path(path).read_text(encoding="utf-8-sig").splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise ScanError(f"cannot read markers: {exc}", src) from None
    rows = [(i + 1, r) for i, r in enumerate(rows) if any(c.strip() for c in r)]
    if not rows:
        raise ScanError("empty markers file (expected a header id,x,y,z and one row per marker)", src)
    header = [c.strip().lower() for c in rows[0][1]]
    missing = [c for c in ("id", "x", "y", "z") if c not in header]
    if missing:
        raise ScanError(f"missing column(s) {', '.join(missing)}; a markers file has columns id,x,y,z", src)
    col = {c: header.index(c) for c in ("id", "x", "y", "z")}
    out: dict[str, np.ndarray] = {}
    for line, r in rows[1:]:
        try:
            key = r[col["id"]].strip()
            p = np.array([float(r[col[c]]) for c in "xyz"])
        except (IndexError, ValueError):
            raise ScanError(f"row {line}: expected an id and three numbers, got {','.join(r)!r}", src) from None
        if not np.all(np.isfinite(p)):
            raise ScanError(f"row {line}: coordinates must be finite numbers, got {','.join(r)!r}", src)
        if key in out:
            raise ScanError(f"row {line}: marker id {key!r} appears twice", src)
        out[key] = p * scale
    if not out:
        raise ScanError("no markers: the file has a header but no rows", src)
    return out


def read_scan_points(path: "str | os.PathLike[str]", scale: float = 1.0, samples: int = SCAN_SAMPLES) -> np.ndarray:
    """Points (mm) of a scan: area-uniform samples of a mesh, or the points of a point cloud."""
    src = str(path)
    ext = Path(path).suffix.lower()
    if ext == ".xyz":
        import warnings

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)  # an empty file: reported below as no points
                pts = np.loadtxt(path, ndmin=2, usecols=(0, 1, 2), comments="#")
        except (OSError, ValueError, IndexError) as exc:
            raise ScanError(f"cannot read the point cloud (x y z per line): {exc}", src) from None
    elif ext in MESH_EXTENSIONS:
        pts = _mesh_points(path, samples)
    else:
        raise ScanError(f"unknown scan extension {ext or '(none)'!r}; use a markers .csv or a .stl, .ply, .obj or .xyz scan", src)
    pts = np.asarray(pts, float).reshape(-1, 3)
    if len(pts) == 0:
        raise ScanError("the scan holds no points", src)
    if not np.all(np.isfinite(pts)):
        raise ScanError(f"the scan holds {int((~np.isfinite(pts)).any(axis=1).sum())} non-finite (NaN/inf) point(s)", src)
    if len(pts) < 10 or np.linalg.matrix_rank(pts - pts.mean(0), tol=1e-9) < 2:
        raise ScanError(f"the scan has too few distinct points ({len(pts)}) to register", src)
    return pts * scale


def _mesh_points(path: "str | os.PathLike[str]", samples: int) -> np.ndarray:
    import trimesh

    src = str(path)
    try:
        geo = trimesh.load(path, process=False)
    except Exception as exc:  # trimesh raises many kinds on a bad file
        raise ScanError(f"cannot read the scan: {type(exc).__name__}: {exc}", src) from None
    if isinstance(geo, trimesh.Scene):
        geo = geo.dump(concatenate=True) if geo.geometry else None
    if geo is None:
        raise ScanError("the scan holds no geometry", src)
    v = np.asarray(getattr(geo, "vertices", np.zeros((0, 3))), float)
    faces = np.asarray(getattr(geo, "faces", np.zeros((0, 3))), int)
    if len(v) and not np.all(np.isfinite(v)):
        raise ScanError(f"the scan holds {int((~np.isfinite(v)).any(axis=1).sum())} non-finite (NaN/inf) vertices", src)
    if len(faces) == 0:
        return v  # a point cloud (PLY without faces)
    return SurfaceSamples(v, faces, count=samples, seed=7).points


# --------------------------------------------------------------------------------------------------
# references
# --------------------------------------------------------------------------------------------------


def _reference(layout_path: Path, layout: Any) -> dict[str, Any]:
    """Prediction and target: marker points (by id) and part meshes (mm)."""
    from .parts import marker_ids, skeleton_mesh

    ids = marker_ids(layout)
    order = [b.id for b in layout.bodies]
    pose_pred = layout.pose(1.0, "realized")
    poses_pred = np.array([pose_pred[b] for b in order])
    pred_pts = layout.points(pose_pred)
    pred_mesh = skeleton_mesh(layout, poses_pred)
    source = "layout forward kinematics (realized, fraction 1)"
    sim_markers = layout_path.with_name(f"{layout.name}.markers.csv")
    sim_stl = layout_path.with_name(f"{layout.name}.final.stl")
    if sim_markers.is_file():
        m = read_markers(sim_markers)
        if all(i in m for i in ids):
            pred_pts = np.array([m[i] for i in ids])
            source = f"simulation ({sim_markers.name})"
    if sim_stl.is_file():
        import trimesh

        g = trimesh.load(sim_stl, process=False)
        pred_mesh = (np.asarray(g.vertices, float), np.asarray(g.faces, int))
        source += f", surface {sim_stl.name}"
    tgt_poses = np.array([b.target for b in layout.bodies])
    return {"ids": ids, "pred_points": np.asarray(pred_pts, float), "target_points": np.asarray(layout.target_points, float),
            "pred_mesh": pred_mesh, "target_mesh": skeleton_mesh(layout, tgt_poses), "source": source}


def _errors(d: np.ndarray, diag: float) -> dict[str, float]:
    rms = float(np.sqrt(np.mean(d**2)))
    mx = float(d.max())
    return {"rms_mm": rms, "max_mm": mx, "rms_pct_diag": 100 * rms / diag, "max_pct_diag": 100 * mx / diag,
            "diag_mm": diag, "points": int(len(d))}


def _diag(p: np.ndarray) -> float:
    return float(np.linalg.norm(p.max(0) - p.min(0)))


def _measure_markers(markers: dict[str, np.ndarray], ref: dict[str, Any], src: str) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    ids = ref["ids"]
    known = [i for i in ids if i in markers]
    unknown = sorted(set(markers) - set(ids))
    if not known:
        raise ScanError(f"no marker id matches the layout (got {', '.join(unknown[:5])}...; layout ids are e.g. "
                        f"{', '.join(ids[:3])})", src)
    if len(known) < 3:
        raise ScanError(f"only {len(known)} marker(s) match the layout ({', '.join(known)}); registration needs >= 3", src)
    sel = [ids.index(i) for i in known]
    m = np.array([markers[i] for i in known])
    if np.linalg.matrix_rank(m - m.mean(0), tol=1e-9) < 2:
        raise ScanError("the matched markers are collinear: their pose cannot be found", src)
    out: dict[str, Any] = {}
    for key, pts in (("vs_prediction", ref["pred_points"][sel]), ("vs_target", ref["target_points"][sel])):
        reg = robust_kabsch(m, pts)
        d = np.linalg.norm(reg.apply(m) - pts, axis=1)
        out[key] = _errors(d, _diag(ref["pred_points"] if key == "vs_prediction" else ref["target_points"]))
        out[key]["per_marker_mm"] = {i: float(x) for i, x in zip(known, d)}
        out[key]["registration"] = {"method": "robust Kabsch (Huber IRLS)", "residual_rms_mm": reg.rms,
                                    "inlier_fraction": reg.inlier_fraction}
        if key == "vs_prediction":
            reg_p, d_p = reg, d
    out["registration"] = {"method": "robust Kabsch (Huber IRLS) on matched markers", "matched": len(known),
                           "missing": [i for i in ids if i not in markers], "unknown": unknown,
                           "residual_rms_mm": reg_p.rms, "inlier_fraction": reg_p.inlier_fraction}
    return out, reg_p.apply(m), d_p


def _measure_scan(points: np.ndarray, ref: dict[str, Any]) -> tuple[dict[str, Any], np.ndarray, np.ndarray]:
    pred = SurfaceSamples(*ref["pred_mesh"], count=20000, seed=3)
    reg = global_align(points, pred, pred.points)
    x = reg.apply(points)
    d_pred = pred.distance(x)
    tgt = SurfaceSamples(*ref["target_mesh"], count=20000, seed=4)
    sub = points[np.random.default_rng(5).choice(len(points), size=min(len(points), FINE_POINTS), replace=False)]
    reg_t = icp(sub, tgt, reg.rotation, reg.translation, iterations=80, trim=0.9)
    d_tgt = tgt.distance(reg_t.apply(points))
    out = {"vs_prediction": _errors(d_pred, pred.diagonal()), "vs_target": _errors(d_tgt, tgt.diagonal())}
    out["vs_target"]["registration"] = {"method": "trimmed Huber point-to-plane ICP", "residual_rms_mm": reg_t.rms,
                                        "inlier_fraction": reg_t.inlier_fraction}
    out["registration"] = {"method": "PCA global alignment (sign ambiguities, several starts) + trimmed Huber "
                           "point-to-plane ICP against the predicted part", "scan_points": int(len(points)), "icp_points": int(min(len(points), FINE_POINTS)),
                           "residual_rms_mm": reg.rms, "inlier_fraction": reg.inlier_fraction,
                           "iterations": reg.iterations, "transform": reg.matrix.round(9).tolist()}
    return out, x, d_pred


def measure(layout_json_path: "str | os.PathLike[str]", scan_path: "str | os.PathLike[str]",
            outdir: "str | os.PathLike[str]", units: str = "mm") -> dict[str, Any]:
    """Compare a scan or markers file with the layout's target and prediction (see the module docs);
    returns the JSON summary written to ``outdir/STEM.measure.json``."""
    from ...errors import DesignError
    from ...layout import Layout
    from ..outputs import staged_outputs
    from .plots import plot_measure

    if units not in UNITS_MM:
        raise ScanError(f"unknown units {units!r}; use one of {', '.join(UNITS_MM)}")
    lp, sp = Path(layout_json_path), Path(scan_path)
    if not lp.is_file():
        raise DesignError("layout file not found", source=str(lp))
    if not sp.is_file():
        raise ScanError("scan file not found", str(sp))
    try:
        layout = Layout.from_json(lp.read_text(encoding="utf-8"))
    except DesignError as exc:
        raise DesignError(str(exc), source=str(lp)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DesignError(f"cannot read layout: {exc}", source=str(lp)) from None
    scale = UNITS_MM[units]
    ref = _reference(lp, layout)
    if sp.suffix.lower() == ".csv":
        res, shown, dist = _measure_markers(read_markers(sp, scale), ref, str(sp))
        kind, backdrop = "markers", ref["pred_points"]
    else:
        res, shown, dist = _measure_scan(read_scan_points(sp, scale), ref)
        kind, backdrop = "scan", None
    summary = {"format": "evocad-measure", "version": 1, "layout": str(lp), "scan": str(sp), "kind": kind,
               "units_in": units, "units": "mm", "prediction": ref["source"], **res}
    text = json.dumps(summary, indent=2, allow_nan=False) + "\n"
    with staged_outputs(outdir, protect=(str(lp), str(sp))) as out:
        out.path(f"{sp.stem}.measure.json").write_text(text)
        vp = res["vs_prediction"]
        plot_measure(out.path(f"{sp.stem}.measure.png"), shown, dist,
                     f"{sp.name} vs prediction of {layout.name}: RMS {vp['rms_mm']:.3f} mm, max {vp['max_mm']:.3f} mm",
                     reference=backdrop)
    summary["files"] = [str(p) for p in out.committed]
    return summary


