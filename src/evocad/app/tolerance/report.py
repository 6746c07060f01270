"""The outputs of a tolerance run: ``NAME.tolerance.json`` and ``NAME.tolerance.png``.

The JSON (format ``evocad-tolerance``, version 1, strict: no NaN or infinity) holds the settings (samples,
seed, workers or scheduler, the spreads drawn from), the nominal error, the percentiles of the
per-sample errors, the dominating elements, per-node error percentiles and every sample's error and
draw.  The PNG shows the error band: the nominal final shape coloured by each node's 95th-percentile
distance to the target, the per-node error percentiles, and the distribution of the per-sample RMS
error.  Both files are staged and committed together; a failure writes neither.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from evocad.errors import ExportError

from .analysis import noise_floor, varying_elements

__all__ = ["FORMAT", "VERSION", "tolerance_json", "render_tolerance", "write_tolerance"]

FORMAT = "evocad-tolerance"
VERSION = 1


def _f(x: Any) -> Any:
    if isinstance(x, (float, np.floating)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def tolerance_json(res: Any) -> dict[str, Any]:
    """The JSON document of a :class:`~evocad.app.tolerance.ToleranceResult`."""
    n = len(res.samples)
    pct = res.percentiles()
    nom = {k: _f(res.nominal[k]) for k in ("rms_mm", "max_mm", "rms_pct_diag", "max_pct_diag", "diag_mm")}
    kinds: dict[str, list[str]] = {}
    for e in res.elements:
        kinds.setdefault(e.kind, []).append(e.id)
    gap_ids = kinds.get("fold_gap", [])
    layer_ids = [e.id for e in res.elements if e.kind in ("linear_layer", "ring_layer")]
    node = res.node_percentiles()
    ratio = pct["rms_mm"]["p95"] / nom["rms_mm"] if nom["rms_mm"] > 0 else None
    return {
        "format": FORMAT,
        "version": VERSION,
        "name": res.name,
        "units": {"length": "mm", "angle": "deg", "relative": "fraction"},
        "settings": res.settings,
        "nominal": nom,
        "percentiles": pct,
        "p95_rms_over_nominal_rms": ratio,
        "elements": {"fold_gaps": len(gap_ids), "linear_layers": len(kinds.get("linear_layer", [])),
                     "ring_layers": len(kinds.get("ring_layer", [])), "materials": len(kinds.get("material", []))},
        "dominating": {
            "method": "screening: least-squares slope of the per-sample RMS error on each element's perturbation "
                      "(effect_mm_per_unit: mm per voxel, or per unit relative change) and their correlation r, "
                      "ranked by r^2 (share of the error variance); check: each listed element simulated alone "
                      "(+1 voxel, materials +1 SD), one_at_a_time_mm_per_unit = (its RMS - nominal RMS) / step; "
                      "listed by contribution_mm = |one_at_a_time_mm_per_unit| x perturbation_sd",
            "noise_floor_correlation": noise_floor(n, int(varying_elements(res.draws).sum())),
            "top": res.dominating,
        },
        "fused": {"samples_with_fused_joint": sum(1 for s in res.samples if s.fused),
                  "fused_joints_total": sum(s.fused for s in res.samples),
                  "note": "a fold joint whose stopper gap is printed at zero voxels cannot fold"},
        "converged": all(s.converged for s in res.samples),
        "per_node": {"points": int(len(res.target)),
                     **{f"{k}_mm": np.round(v, 9).tolist() for k, v in node.items()}},
        "element_ids": {"fold_gaps": gap_ids, "layers": layer_ids,
                        "materials": kinds.get("material", [])},
        "samples": [
            {"index": s.index, **{k: _f(s.error[k]) for k in ("rms_mm", "max_mm", "rms_pct_diag", "max_pct_diag")},
             "converged": s.converged, "fused_joints": s.fused, "seconds": s.seconds,
             "gap_offsets_voxels": list(d.gap_offsets), "layer_offsets_voxels": list(d.layer_offsets),
             "material": {"rigid_modulus": d.rigid_modulus, "expanding_modulus": d.expanding_modulus,
                          "swelling": d.swelling}}
            for s, d in zip(res.samples, res.draws)
        ],
        "timing_s": res.seconds,
    }


def _edges(layout_kind: str, grid_index: Sequence[Any] | None, n: int) -> list[tuple[int, int]]:
    if layout_kind == "curve" or not grid_index:
        return [(k, k + 1) for k in range(n - 1)]
    at = {tuple(ij): k for k, ij in enumerate(grid_index) if ij is not None}
    out = []
    for (i, j), k in at.items():
        for nb in ((i + 1, j), (i, j + 1)):
            if nb in at:
                out.append((k, at[nb]))
    return out


def render_tolerance(res: Any, path: "str | Path", *, kind: str = "grid", grid_index: Sequence[Any] | None = None) -> Path:
    """Write the error-band PNG of ``res`` to ``path`` (matplotlib, headless)."""
    try:
        import matplotlib
    except ImportError:  # pragma: no cover - the render extra
        raise ExportError(f"cannot render {path}: needs matplotlib (pip install 'evocad[render]')") from None

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors
    from matplotlib.ticker import MaxNLocator

    node = res.node_percentiles()
    pct = res.percentiles()
    nom = res.nominal
    pts = np.asarray(res.nominal_positions, float)
    fig = plt.figure(figsize=(15, 5.2), dpi=110)
    try:
        ax = fig.add_subplot(1, 3, 1, projection="3d")
        hi = max(float(node["p95"].max()), 1e-6)
        norm = colors.Normalize(0.0, hi)
        cmap = matplotlib.colormaps["viridis"]
        for a, b in _edges(kind, grid_index, len(pts)):
            c = cmap(norm(0.5 * (node["p95"][a] + node["p95"][b])))
            ax.plot(*pts[[a, b]].T, color=c, lw=1.6)
        ax.scatter(*pts.T, c=node["p95"], cmap=cmap, norm=norm, s=14, depthshade=False)
        lo, hi_p = pts.min(0), pts.max(0)
        pad = np.maximum(hi_p - lo, 0.02 * float((hi_p - lo).max()) + 1e-6) * 0.04
        lo, hi_p = lo - pad, hi_p + pad  # no empty range for a flat (planar) shape
        for setter, a, b in zip((ax.set_xlim, ax.set_ylim, ax.set_zlim), lo, hi_p):
            setter(a, b)
        ext = hi_p - lo
        ax.set_box_aspect(np.maximum(ext / ext.max(), 0.25))  # true proportions, flat shapes kept readable
        ax.zaxis.set_major_locator(MaxNLocator(3))
        ax.view_init(elev=28, azim=-60)
        ax.set_xlabel("x (mm)")
        ax.set_ylabel("y (mm)")
        ax.set_zlabel("z (mm)")
        ax.set_title("nominal final shape, coloured by\nper-node 95th-percentile distance to target", fontsize=10)
        fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=ax, shrink=0.7, pad=0.08, orientation="horizontal",
                     label="95th-percentile distance to target (mm)")

        ax2 = fig.add_subplot(1, 3, 2)
        order = np.argsort(node["p95"], kind="stable")
        x = np.arange(len(order))
        ax2.fill_between(x, node["p5"][order], node["p95"][order], color="#9ecae1", alpha=0.8, label="5-95 % of samples")
        ax2.plot(x, node["p50"][order], color="#08519c", lw=1.2, label="median")
        ax2.plot(x, node["nominal"][order], color="black", lw=1.2, ls="--", label="nominal")
        ax2.plot(x, node["max"][order], ".", color="#de2d26", ms=3, label="max")
        ax2.set_xlabel("node (sorted by its 95th-percentile error)")
        ax2.set_ylabel("distance to target (mm)")
        ax2.set_title("error band per node", fontsize=10)
        ax2.legend(fontsize=8, loc="upper left")

        ax3 = fig.add_subplot(1, 3, 3)
        rms = res.rms
        ax3.hist(rms, bins=max(5, min(40, len(rms) // 2)), color="#bdbdbd", edgecolor="#636363")
        for v, lab, col in ((nom["rms_mm"], "nominal", "black"), (pct["rms_mm"]["p50"], "p50", "#08519c"),
                            (pct["rms_mm"]["p95"], "p95", "#de2d26")):
            ax3.axvline(v, color=col, lw=1.5, ls="--" if lab == "nominal" else "-", label=f"{lab} {v:.3f} mm")
        ax3.set_xlabel("RMS distance to target (mm)")
        ax3.set_ylabel("samples")
        ax3.set_title("per-sample RMS error", fontsize=10)
        ax3.legend(fontsize=8)
        fig.suptitle(
            f"{res.name}: {len(rms)} samples (seed {res.settings['seed']}), nominal RMS {nom['rms_mm']:.3f} mm "
            f"({nom['rms_pct_diag']:.2f} % diag), p95 {pct['rms_mm']['p95']:.3f} mm "
            f"({pct['rms_pct_diag']['p95']:.2f} %), max {pct['rms_mm']['max']:.3f} mm", fontsize=11)
        fig.tight_layout(rect=(0, 0, 1, 0.94))
        fig.savefig(path, format="png")
    except Exception as exc:  # noqa: BLE001 - any drawing failure is an export error
        raise ExportError(f"cannot render {path}: {type(exc).__name__}: {exc}") from exc
    finally:
        plt.close(fig)
    return Path(path)


def write_tolerance(res: Any, layout: Any, outdir: "str | Path", protect: Sequence[str] = ()) -> list[Path]:
    """Write ``NAME.tolerance.json`` and ``NAME.tolerance.png`` into ``outdir`` (together, or neither)."""
    from evocad.app.outputs import staged_outputs

    doc = tolerance_json(res)
    try:
        text = json.dumps(doc, indent=1, allow_nan=False) + "\n"
    except ValueError as exc:
        raise ExportError(f"tolerance result of {res.name} is not finite: {exc}") from None
    gi = [layout.body(b).grid_index for b in layout.point_bodies] if layout.kind == "grid" else None
    with staged_outputs(outdir, protect=tuple(protect)) as out:
        out.path(f"{res.name}.tolerance.json").write_text(text, encoding="utf-8")
        render_tolerance(res, out.path(f"{res.name}.tolerance.png"), kind=layout.kind, grid_index=gi)
    return out.committed
