"""Exporters: STEP (AP214/AP242, via OCCT XDE), 3MF (via lib3mf), per-material binary STL and GLB
(glTF 2.0, :func:`export_gltf`, also of simulated states).

All exporters accept a primitive, a :class:`~evocad.model.Part`, a :class:`~evocad.model.Body`, a list
of bodies or an :class:`~evocad.model.Assembly` (see :func:`evocad.model.as_assembly`), work in
millimetres, write atomically (temporary file in the destination directory, then ``os.replace``) and
raise :class:`~evocad.errors.ExportError` naming the path and the cause.  Geometry is shared: each
distinct prototype solid is written (or tessellated) once, however often it is placed.

:func:`read_step` and :func:`read_3mf` read the files back (tests, the CLI's inspection commands).
"""

from .gltf import export_gltf, read_glb
from .html import write_report_html
from .mesh import MeshData, clear_mesh_cache, mesh_solid
from .step import SCHEMAS, export_step, read_step
from .stl import export_stl_per_material
from .threemf import export_3mf, read_3mf

__all__ = [
    "export_step",
    "export_3mf",
    "export_gltf",
    "read_glb",
    "write_report_html",
    "export_stl_per_material",
    "read_step",
    "read_3mf",
    "mesh_solid",
    "MeshData",
    "clear_mesh_cache",
    "SCHEMAS",
]
