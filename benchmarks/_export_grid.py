"""The grid part of bench_export.py: a double-curvature grid's exports, cold vs warm prototype cache,
old vs new STL writer, and the floors (raw OCCT XDE, meshing alone).  See bench_export.py's docs."""

from __future__ import annotations

import os
import resource
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from bench_layout import design

__all__ = ["grid_rows", "peak_rss_mb"]


def peak_rss_mb() -> float:
    """Peak resident memory of this process (MB, resource.getrusage)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _timed(fn: Callable[[], Any]) -> tuple[Any, float, float]:
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def _layout(n: int):
    """The grid's layout (no correction, and the mechanics equilibrium prediction replaced by the tree
    prediction: neither is an export cost)."""
    import evocad.app.pipeline as pipeline
    from evocad.layout import predict

    saved = pipeline.predict_equilibrium
    pipeline.predict_equilibrium = lambda layout, d=None, eq=None: dict(predict(layout, d))
    try:
        return pipeline.solve_layout(design(n), correct=False)
    finally:
        pipeline.predict_equilibrium = saved


def _forget() -> None:
    from evocad import prototype_cache
    from evocad.export import clear_mesh_cache
    from evocad.primitives import clear_cache
    from evocad.primitives.fold import clear_solid_cache

    prototype_cache.clear_memory()
    clear_cache()
    clear_solid_cache()
    clear_mesh_cache()


def old_stl_records(asm: Any, tolerance: float = 0.01) -> dict[str, np.ndarray]:
    """The previous writer's records: a Python loop over every placement (reference for the new one)."""
    from evocad.export.mesh import mesh_solid, transform_points
    from evocad.export.stl import stl_triangles
    from evocad.model import location_matrix

    per: dict[str, list[np.ndarray]] = {}
    for pl in asm.placements():
        v, t = mesh_solid(pl.body.solid, tolerance)
        per.setdefault(pl.body.material, []).append(stl_triangles(transform_points(location_matrix(pl.location), v), t))
    return {k: np.concatenate(r) for k, r in per.items()}


def _xde_floor(asm: Any, path: Path) -> None:
    """Raw OCCT XDE: the same document (instances, hierarchy, names, colours, materials) written by
    STEPCAFControl_Writer, without evocad's material fixes and canonical order."""
    from OCP.STEPCAFControl import STEPCAFControl_Controller, STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_StepModelType

    from evocad.export.step import _quiet_occt

    doc, _ = _xde_document(asm)
    with _quiet_occt():
        STEPCAFControl_Controller.Init_s()
        w = STEPCAFControl_Writer()
        w.SetNameMode(True)
        w.SetColorMode(True)
        w.SetMaterialMode(True)
        w.Transfer(doc, STEPControl_StepModelType.STEPControl_AsIs)
        w.Write(os.fspath(path))


def _xde_document(asm: Any):
    """The XCAF document of the whole assembly (what evocad's STEP export built before it wrote the
    assembly structure itself): the export's prototype document (one product per distinct solid, with
    colour and material) plus one assembly label per placed part or sub-assembly and a component per
    placement, the same names."""
    from OCP.TDF import TDF_Label
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    from evocad.export._common import UniqueNames, collect, solid_key
    from evocad.export.step import _get_name, _prototype_document, _set_name
    from evocad.model import Assembly

    protos = collect(asm)
    names = UniqueNames()
    root_name = names(asm.name)
    doc, _, designations = _prototype_document(asm, protos, names)
    st = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    solid_labels = {}
    for key, body in protos.solids.items():
        lab = TDF_Label()
        st.FindShape(body.solid.wrapped.Located(TopLoc_Location()), lab)
        solid_labels[key] = lab
    root = st.NewShape()
    _set_name(root, root_name)

    def place(parent: Any, a: Assembly, world: Any) -> None:
        for inst in a.instances:
            lab = st.NewShape()
            _set_name(lab, names(inst.name))
            wl = world.Multiplied(inst.location.wrapped)
            if isinstance(inst.item, Assembly):
                place(lab, inst.item, wl)
            else:
                for b in inst.item.bodies:
                    loc = wl.Multiplied(b.location.wrapped).Multiplied(b.solid.wrapped.Location())
                    comp = st.AddComponent(lab, solid_labels[solid_key(b)], loc)
                    _set_name(comp, names(f"{inst.name}_{b.name}"))
            comp = st.AddComponent(parent, lab, TopLoc_Location())
            _set_name(comp, _get_name(lab))

    place(root, asm, TopLoc_Location())
    st.UpdateAssemblies()
    return doc, designations


def _mesh_floor(asm: Any) -> None:
    from evocad.export._common import collect
    from evocad.export.mesh import _tessellate, _topods

    for b in collect(asm).solids.values():
        _tessellate(_topods(b.solid), 0.01, 0.2)


def _exports(asm: Any, out: Path, n: int, tag: str, rows: list[dict]) -> None:
    from evocad.export import export_3mf, export_step, export_stl_per_material

    size = f"{n}x{n}"
    for stage, fn, files in (
        ("step", lambda: export_step(asm, out / "g.step"), lambda: [out / "g.step"]),
        ("3mf", lambda: export_3mf(asm, out / "g.3mf"), lambda: [out / "g.3mf"]),
        ("stl", lambda: export_stl_per_material(asm, out, stem="g"), lambda: sorted(out.glob("g_*.stl"))),
    ):
        _, w, c = _timed(fn)
        rows.append({"stage": f"{stage} ({tag})", "size": size, "wall_s": w, "cpu_s": c,
                     "bytes": sum(p.stat().st_size for p in files())})


def grid_rows(sizes: list[int]) -> tuple[list[dict], dict[str, dict[str, float]]]:
    """Rows and floors of the grid benchmark (and a printed table)."""
    from evocad.assembly import build_assembly
    from evocad.export import stl as stl_module

    # the per-prototype writer (its input: placed meshes, or corner arrays in older trees; a tree without
    # one skips the comparison)
    placed = getattr(stl_module, "_placed_meshes", None) or getattr(stl_module, "_placed_corners", None)

    rows: list[dict] = []
    floors: dict[str, dict[str, float]] = {}
    for n in sizes:
        layout = _layout(n)
        size = f"{n}x{n}"
        with tempfile.TemporaryDirectory(prefix="evocad-bench-") as td:
            os.environ["EVOCAD_CACHE_DIR"] = str(Path(td) / "cache")
            out = Path(td)
            for tag in ("cold", "warm"):
                _forget()
                asm, w, c = _timed(lambda: build_assembly(layout))
                rows.append({"stage": f"assembly ({tag})", "size": size, "wall_s": w, "cpu_s": c})
                _exports(asm, out, n, tag, rows)
            # old vs new STL records, same run, meshes already cached
            old, w, c = _timed(lambda: old_stl_records(asm))
            rows.append({"stage": "stl records, old per-placement loop", "size": size, "wall_s": w, "cpu_s": c})
            if placed is not None:
                new, w2, c2 = _timed(lambda: {k: stl_module.StlStream(v)[:] for k, v in placed(asm, 0.01).items()})
                rows.append({"stage": "stl records, per-prototype numpy", "size": size, "wall_s": w2, "cpu_s": c2})
                same = all(np.array_equal(old[k], new[k]) for k in old) and old.keys() == new.keys()
                del new
                print(f"{size}: old and new STL records identical: {same}")
            del old
            _, w, c = _timed(lambda: _xde_floor(asm, out / "raw.step"))
            floors[f"raw XDE STEP {size}"] = {"wall_s": w, "cpu_s": c}
            _, w, c = _timed(lambda: _mesh_floor(asm))
            floors[f"meshing alone {size}"] = {"wall_s": w, "cpu_s": c}
        os.environ.pop("EVOCAD_CACHE_DIR", None)
    print(f"\n{'stage':40s} {'size':>6s} {'wall s':>8s} {'cpu s':>8s} {'MiB':>8s}")
    for r in rows:
        b = f"{r['bytes'] / 2**20:8.1f}" if "bytes" in r else ""
        print(f"{r['stage']:40s} {r['size']:>6s} {r['wall_s']:8.2f} {r['cpu_s']:8.2f} {b}")
    for k, f in floors.items():
        print(f"floor: {k:33s} {f['wall_s']:8.2f} {f['cpu_s']:8.2f}")
    print(f"peak RSS {peak_rss_mb():.0f} MB")
    sys.stdout.flush()
    return rows, floors
