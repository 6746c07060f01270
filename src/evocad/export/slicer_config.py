"""Slicer metadata inside a 3MF: which volume of the print object goes to which extruder.

FFF slicers ignore the 3MF Materials extension (PrusaSlicer issue #4503), so a multi-material print
needs their own project metadata beside the model:

* PrusaSlicer: ``Metadata/Slic3r_PE_model.config``: per object, one ``<volume firstid lastid>`` per
  body (inclusive triangle index range inside the object's single mesh) with ``name``, ``volume_type``
  and ``extruder`` (1-based) metadata.
* Bambu Studio / OrcaSlicer: ``Metadata/model_settings.config``: per object, one ``<part>`` per body
  with ``name``, ``matrix`` (identity: the triangles are in object coordinates) and ``extruder``, plus
  the same triangle range as ``source_first_triangle``/``source_last_triangle`` metadata.

Both are plain XML written here (deterministically, attribute order fixed) and read back by
:func:`read_volumes` for tests and inspection.
"""

from __future__ import annotations

import zipfile
from functools import lru_cache
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence
from xml.etree import ElementTree as ET
from xml.sax.saxutils import quoteattr

__all__ = ["Volume", "PRUSA_CONFIG", "BAMBU_CONFIG", "prusa_config", "bambu_config", "read_volumes"]

PRUSA_CONFIG = "Metadata/Slic3r_PE_model.config"
BAMBU_CONFIG = "Metadata/model_settings.config"
_IDENTITY = "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"


@dataclass(frozen=True)
class Volume:
    """One body of the print object: its triangles ``first..last`` (inclusive), name, material, extruder."""

    name: str
    material: str
    extruder: int
    first: int
    last: int


@lru_cache(maxsize=256)
def _meta_head(kind: str | None, key: str, indent: str) -> str:
    t = f" type={quoteattr(kind)}" if kind else ""
    return f"{indent}<metadata{t} key={quoteattr(key)} value="


def _meta(kind: str | None, key: str, value: object, indent: str) -> str:
    if isinstance(value, int):  # numbers need no quoting (a large grid has hundreds of thousands)
        return f'{_meta_head(kind, key, indent)}"{value}"/>\n'
    return f"{_meta_head(kind, key, indent)}{quoteattr(str(value))}/>\n"


def prusa_config(object_id: int, object_name: str, volumes: Sequence[Volume]) -> bytes:
    """``Slic3r_PE_model.config`` for one object of one instance."""
    out = ['<?xml version="1.0" encoding="UTF-8"?>\n<config>\n',
           f' <object id="{object_id}" instances_count="1">\n', _meta("object", "name", object_name, "  ")]
    for v in volumes:
        out.append(f'  <volume firstid="{v.first}" lastid="{v.last}">\n')
        out.append(_meta("volume", "name", v.name, "   "))
        out.append(_meta("volume", "volume_type", "ModelPart", "   "))
        out.append(_meta("volume", "extruder", v.extruder, "   "))
        out.append(_meta("volume", "material", v.material, "   "))
        out.append('   <mesh edges_fixed="0" degenerate_facets="0" facets_removed="0" facets_reversed="0" '
                   'backwards_edges="0"/>\n  </volume>\n')
    out.append(" </object>\n</config>\n")
    return "".join(out).encode("utf-8")


def bambu_config(object_id: int, object_name: str, volumes: Sequence[Volume]) -> bytes:
    """``model_settings.config`` (Bambu Studio / OrcaSlicer) for one object."""
    first_extruder = volumes[0].extruder if volumes else 1
    out = ['<?xml version="1.0" encoding="UTF-8"?>\n<config>\n', f'  <object id="{object_id}">\n',
           _meta(None, "name", object_name, "    "), _meta(None, "extruder", first_extruder, "    ")]
    for i, v in enumerate(volumes, start=1):
        out.append(f'    <part id="{i}" subtype="normal_part">\n')
        out.append(_meta(None, "name", v.name, "      "))
        out.append(_meta(None, "matrix", _IDENTITY, "      "))
        out.append(_meta(None, "extruder", v.extruder, "      "))
        out.append(_meta(None, "source_first_triangle", v.first, "      "))
        out.append(_meta(None, "source_last_triangle", v.last, "      "))
        out.append('      <mesh_stat edges_fixed="0" degenerate_facets="0" facets_removed="0" '
                   'facets_reversed="0" backwards_edges="0"/>\n    </part>\n')
    out.append("  </object>\n</config>\n")
    return "".join(out).encode("utf-8")


def read_volumes(path: "str | Path") -> dict[str, list[dict[str, object]]]:
    """The volumes the slicer metadata of a 3MF declares: ``{"prusa": [...], "bambu": [...]}``.

    Each entry: ``{"object": id, "name", "extruder": int, "first", "last"}`` (triangle range, inclusive).
    A file without that metadata gives an empty list for it.
    """
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
        prusa: list[dict[str, object]] = []
        bambu: list[dict[str, object]] = []
        if PRUSA_CONFIG in names:  # PrusaSlicer: the triangle range is on the volume element
            prusa = _config_volumes(z, PRUSA_CONFIG, "volume", lambda vol, md: (vol.get("firstid"), vol.get("lastid")))
        if BAMBU_CONFIG in names:  # Bambu Studio: it is in the part's metadata
            bambu = _config_volumes(z, BAMBU_CONFIG, "part", lambda vol, md: (
                md.get("source_first_triangle", -1), md.get("source_last_triangle", -1)))
    return {"prusa": prusa, "bambu": bambu}


def _config_volumes(z: zipfile.ZipFile, member: str, tag: str,
                    triangle_range: "Callable[[ET.Element, dict], tuple[Any, Any]]") -> list[dict[str, object]]:
    """The volumes (elements ``tag`` inside each ``object``) of the slicer config ``member``;
    ``triangle_range(element, metadata)`` gives the first and last triangle index of each."""
    out: list[dict[str, object]] = []
    root = ET.fromstring(z.read(member))
    for obj in root.iter("object"):
        for vol in obj.iter(tag):
            md = {m.get("key"): m.get("value") for m in vol.iter("metadata")}
            first, last = triangle_range(vol, md)
            out.append({"object": int(obj.get("id")), "name": md.get("name"),
                        "extruder": int(md.get("extruder", 0)), "first": int(first), "last": int(last)})
    return out
