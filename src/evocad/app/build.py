"""The main job: design file -> layout -> assembly -> STEP, 3MF, STL per material, layout and report JSON.

:func:`build_design` is what ``evocad build`` runs; every output is staged and committed together, so a
failure leaves nothing behind.  :func:`compare_methods` solves one surface target with every alignment
method and tabulates the results.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from .preflight import BUILD_FORMATS, check_formats
from .progress import Progress

__all__ = ["build_design", "compare_methods", "BuildResult", "report", "format_summary", "methods_table"]


@dataclass
class BuildResult:
    layout: Any
    report: dict[str, Any]
    files: list[Path] = field(default_factory=list)
    assembly: Any = None


def report(layout: Any, assembly: Any = None, files: dict[str, int] | None = None, timing: dict[str, float] | None = None) -> dict[str, Any]:
    """The build report (``NAME.report.json``)."""
    pred = {k: v for k, v in layout.predicted.items() if k != "points_mm"}
    r: dict[str, Any] = {
        "format": "evocad-report",
        "version": 1,
        "name": layout.name,
        "kind": layout.kind,
        "method": layout.method,
        "profile": layout.profile.name,
        "design": layout.design.get("source"),
        "primitives": layout.counts(),
        "infeasible": [i.to_dict() for i in layout.issues if i.severity == "infeasible"],
        "uncalibrated": layout.uncalibrated,
        "warnings": [i.to_dict() for i in layout.issues if i.severity == "warning"],
        "predicted": pred,
        "alignment": layout.alignment,
    }
    if layout.kind == "grid":
        r["twist_max_deg"] = layout.meta.get("twist_max_deg")
    r["fold_sensitivity"] = _sensitivity(layout)
    corr = layout.meta.get("optimizer", {}).get("correction")
    if corr is not None:
        r["correction"] = {k: corr[k] for k in ("before", "after", "rounds", "equilibrium_solves", "stopped",
                                                "changed", "wall_s") if k in corr}
    if assembly is not None:
        r["assembly"] = assembly.count()
    if files is not None:
        r["files"] = files  # file name -> size in bytes (the files written before the report)
        stl = [n for n in files if n.endswith(".stl") and n.startswith(f"{layout.name}_")]
        if stl:
            r["stl_per_material_bytes"] = sum(files[n] for n in stl)
    if timing is not None:
        r["timing_s"] = timing
    return r


def _sensitivity(layout: Any) -> dict[str, Any]:
    """How much one voxel of print error in a stopper gap moves each fold joint's stop (deg/voxel)."""
    import numpy as np

    from .tolerance import fold_sensitivity

    per = fold_sensitivity(layout)
    vals = np.array(list(per.values()), float)
    return {"unit": "deg per XY voxel of stopper gap", "median": float(np.median(vals)) if vals.size else 0.0,
            "max": float(vals.max()) if vals.size else 0.0, "joints": per}


def format_summary(rep: dict[str, Any]) -> str:
    c = rep["primitives"]
    p = rep["predicted"]
    lines = [
        f"{rep['name']}: {rep['kind']} layout, method {rep['method']}, profile {rep['profile']}",
        f"  primitives   {c['fold']} fold joints ({len(rep['uncalibrated'])} uncalibrated), {c['linear']} linear, "
        f"{c['ring']} ring, {c['bar']} bars, {c['node'] + c['elbow']} nodes, {c['rigid_connection']} rigid connections",
        f"  predicted    RMS {p['rms_mm']:.3f} mm ({p['rms_pct_diag']:.2f} % of diagonal), "
        f"max {p['max_mm']:.3f} mm ({p['max_pct_diag']:.2f} %) at the elastic equilibrium",
    ]
    if "correction" in rep:
        b, a = rep["correction"]["before"], rep["correction"]["after"]
        lines.append(f"  correction   RMS {b['rms_pct_diag']:.2f} -> {a['rms_pct_diag']:.2f} % of diagonal, max "
                     f"{b['max_pct_diag']:.2f} -> {a['max_pct_diag']:.2f} % ({rep['correction']['rounds']} rounds, "
                     f"{rep['correction']['equilibrium_solves']} equilibrium solves)")
    if "stops_engaged" in p:
        lines.append(f"  mechanics    {p['stops_engaged']}/{p['stops_total']} fold stops engaged"
                     + ("" if p.get("converged", True) else "; EQUILIBRIUM NOT CONVERGED"))
    br = p.get("branch_check", {})
    if br.get("multistable"):
        lines.append(f"  MULTISTABLE  a second equilibrium (from the design configuration) is {br['max_apart_mm']:.2f} mm "
                     f"away: RMS {br['rms_pct_diag']:.2f} % of diagonal, energy {br['energy_Nmm']:.3g} vs "
                     f"{br['prediction_energy_Nmm']:.3g} N mm; the part may snap to either (run evocad simulate)")
    if rep["infeasible"]:
        ids = ", ".join(i["element"] for i in rep["infeasible"][:8])
        more = f" (+{len(rep['infeasible']) - 8} more)" if len(rep["infeasible"]) > 8 else ""
        lines.append(f"  INFEASIBLE   {len(rep['infeasible'])}: {ids}{more}; nearest printable design built (see report)")
    else:
        lines.append("  feasible     every element printable")
    if rep.get("warnings"):
        lines.append(f"  warnings     {len(rep['warnings'])} (see report)")
    if rep.get("files"):
        lines.append(f"  files        {_files_line(rep)}")
    return "\n".join(lines)


def _files_line(rep: dict[str, Any]) -> str:
    """``STEP 1.2 MiB, 3MF ..., STL per material 258 MiB (2 files), layout JSON ...`` from the report."""
    name, files = rep["name"], rep["files"]
    stl = [f for f in files if f.endswith(".stl") and f.startswith(f"{name}_")]
    sizes = [("STEP", files.get(f"{name}.step")), ("3MF", files.get(f"{name}.3mf")),
             (f"STL per material ({len(stl)} files)", rep.get("stl_per_material_bytes")),
             ("layout JSON", files.get(f"{name}.layout.json"))]
    return ", ".join(f"{label} {_mib(n)}" for label, n in sizes if n is not None) or "report only"


def _mib(n: int) -> str:
    return f"{n / 2**20:.1f} MiB" if n >= 2**20 else f"{n / 1024:.0f} KiB"


def build_design(design_path: Any, outdir: "str | Path", *, method: str | None = None, strict: bool | None = None,
                 quiet: bool = False, formats: "str | Sequence[str]" = tuple(BUILD_FORMATS),
                 correct: bool = True) -> BuildResult:
    """Run the whole job for one design and write its outputs into ``outdir``: the files of ``formats``
    (names from :data:`evocad.app.preflight.BUILD_FORMATS`, all by default) and always NAME.report.json,
    which states each file's size in bytes (``correct``: see :func:`~evocad.app.pipeline.solve_layout`)."""
    from dataclasses import replace

    from ..design import Design, load_design
    from .._memory import release_memory
    from .outputs import staged_outputs
    from .pipeline import solve_layout

    formats = check_formats(formats)
    design = design_path if isinstance(design_path, Design) else load_design(design_path)
    if method is not None and method != design.method:
        design = design.with_method(method)
    if strict is not None:
        design = replace(design, layout=replace(design.layout, strict=strict))
    prog = Progress(f"evocad build {design.name}", 3 + len(set(formats) - {"html"}), enabled=not quiet)
    timing: dict[str, float] = {}
    t = time.perf_counter()
    prog.stage("aligning and solving layout")
    layout = solve_layout(design, correct=correct)
    timing["layout"] = time.perf_counter() - t
    release_memory()  # the solver's freed heap (30x30 grid: 118 MB) back before the kernel and exporters
    # the CAD kernel (build123d, OCP: 300 MiB resident) only now: the layout solver does not need it, so
    # its peak is not stacked on the kernel's memory
    t = time.perf_counter()
    from .. import _build123d  # noqa: F401
    from ..assembly import build_assembly

    timing["kernel_import"] = time.perf_counter() - t
    t = time.perf_counter()
    prog.stage("building B-rep assembly")
    asm = build_assembly(layout, progress=prog.update)
    timing["assembly"] = time.perf_counter() - t
    release_memory()  # the B-rep builds' freed heap (a cold prototype cache: booleans, meshing)
    protect = (design.source,) if design.source else ()
    with staged_outputs(outdir, protect=protect) as out:
        _write_files(out, design.name, layout, asm, formats, prog, timing)
        from ..export.mesh import clear_mesh_cache

        clear_mesh_cache()  # the 3MF's and STL's meshes (30x30: 9 MB); the page's view meshes coarser
        release_memory()
        prog.stage("writing report")
        sizes = {f.name: f.stat().st_size for f in sorted(out.staging.iterdir()) if f.is_file()}
        rep = report(layout, asm, sizes, timing)
        out.path(f"{design.name}.report.json").write_text(json.dumps(rep, indent=2) + "\n")
        if "html" in formats:
            from ..export import write_report_html
            from ..export.gltf import gltf_pieces

            # a page to look at without a CAD program: the report's tables and the flat part in 3D (the
            # GLB in its pieces: 30x30, 18 MB not copied whole)
            write_report_html(out.path(f"{design.name}.report.html"), rep, glb=gltf_pieces(asm))
    prog.done(f"wrote {len(out.committed)} files")
    return BuildResult(layout, rep, out.committed, asm)


def _write_files(out: Any, name: str, layout: Any, asm: Any, formats: Sequence[str], prog: Progress,
                 timing: dict[str, float]) -> None:
    """Write the chosen build files (all but the report) into the staging folder, timing each."""
    from ..export import export_3mf, export_step, export_stl_per_material
    from .._memory import release_memory

    writers = {
        "step": ("writing STEP", lambda: export_step(asm, out.path(f"{name}.step"))),
        "3mf": ("writing 3MF", lambda: export_3mf(asm, out.path(f"{name}.3mf"))),
        "stl": ("writing STL per material", lambda: export_stl_per_material(asm, out.staging, stem=name)),
        "json": ("writing layout", lambda: _write_pieces(out.path(f"{name}.layout.json"), layout.json_pieces())),
    }
    for fmt, (label, write) in writers.items():
        if fmt in formats:
            t = time.perf_counter()
            prog.stage(label)
            write()
            release_memory()  # each writer's freed buffers go back before the next one's peak
            timing[fmt] = time.perf_counter() - t


def _write_pieces(path: Path, pieces: Any) -> None:
    """Write text ``pieces`` to ``path`` (UTF-8) one by one (a file of the staging folder)."""
    with open(path, "w", encoding="utf-8") as fh:
        for piece in pieces:
            fh.write(piece)


def compare_methods(design_path: Any, outdir: "str | Path | None" = None, quiet: bool = False) -> dict[str, Any]:
    """Solve a surface design with every alignment method; returns ``{method: report}`` (and writes
    ``NAME.methods.json`` plus each method's layout and report into ``outdir`` if given)."""
    from ..design import Design, load_design
    from ..errors import DesignError
    from ..target import METHODS
    from .outputs import staged_outputs
    from .pipeline import solve_layout

    design = design_path if isinstance(design_path, Design) else load_design(design_path)
    if design.kind != "surface":
        raise DesignError("--method all compares surface alignment methods; this design is a curve", key="alignment.method")
    prog = Progress(f"evocad build {design.name} --method all", len(METHODS), enabled=not quiet)
    results: dict[str, Any] = {}
    layouts = {}
    for m in METHODS:
        prog.stage(m)
        t = time.perf_counter()
        lay = solve_layout(design.with_method(m))
        layouts[m] = lay
        results[m] = report(lay, timing={"layout": time.perf_counter() - t})
    prog.done("compared")
    if outdir is not None:
        protect = (design.source,) if design.source else ()
        with staged_outputs(outdir, protect=protect) as out:
            for m, lay in layouts.items():
                out.path(f"{design.name}.{m}.layout.json").write_text(lay.to_json())
                out.path(f"{design.name}.{m}.report.json").write_text(json.dumps(results[m], indent=2) + "\n")
            out.path(f"{design.name}.methods.json").write_text(json.dumps(
                {"name": design.name, "methods": {m: _row(r) for m, r in results.items()}}, indent=2) + "\n")
    return results


def _row(r: dict[str, Any]) -> dict[str, Any]:
    c = r["primitives"]
    a = r["alignment"]
    p = r["predicted"]
    return {
        "fold": c["fold"], "linear": c["linear"], "ring": c["ring"], "rigid_connection": c["rigid_connection"],
        "infeasible": len(r["infeasible"]), "uncalibrated": len(r["uncalibrated"]),
        "stretch_min": a.get("stretch_min"), "stretch_max": a.get("stretch_max"), "shear_max_deg": a.get("shear_max_deg"),
        "twist_max_deg": r.get("twist_max_deg"),
        "rms_pct_diag": p["rms_pct_diag"], "max_pct_diag": p["max_pct_diag"],
    }


def methods_table(results: dict[str, Any]) -> str:
    """A plain-text table comparing the methods."""
    head = (f"{'method':10s} {'folds':>6s} {'linear':>6s} {'ring':>5s} {'infeas':>6s} {'uncal':>6s} {'stretch':>13s} "
            f"{'shear':>7s} {'twist':>7s} {'RMS %':>7s} {'max %':>7s}")
    lines = [head, "-" * len(head)]
    for m, r in results.items():
        w = _row(r)
        tw = f"{w['twist_max_deg']:.2f}" if w["twist_max_deg"] is not None else "-"
        lines.append(
            f"{m:10s} {w['fold']:6d} {w['linear']:6d} {w['ring']:5d} {w['infeasible']:6d} {w['uncalibrated']:6d} "
            f"{w['stretch_min']:6.3f}-{w['stretch_max']:6.3f} {w['shear_max_deg']:7.2f} {tw:>7s} "
            f"{w['rms_pct_diag']:7.3f} {w['max_pct_diag']:7.3f}")
    return "\n".join(lines)
