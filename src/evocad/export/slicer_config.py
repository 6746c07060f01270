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
from typing import Any, Callable, Iterator, Sequence
from xml.etree import ElementTree as ET
from xml.sax.saxutils import quoteattr

__all__ = ["Volume", "PRUSA_CONFIG", "BAMBU_CONFIG", "prusa_config", "bambu_config", "prusa_config_pieces",
           "bambu_config_pieces", "read_volumes"]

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


#: volumes formatted per piece of :func:`prusa_config_pieces` / :func:`bambu_config_pieces`
PIECE_VOLUMES = 2048


def _pieces(head: list[str], volumes: Sequence[Volume], rows: Callable[[int, Volume], list[str]],
            tail: str) -> Iterator[bytes]:
    """``head``, ``rows(i, v)`` of every volume (``i`` from 1) and ``tail``, UTF-8, :data:`PIECE_VOLUMES`
    volumes per piece (a 30x30 grid's config is 11-12 MB: whole, with its list of pieces, it was the 3MF
    stage's peak)."""
    out = list(head)
    for s in range(0, len(volumes), PIECE_VOLUMES):
        for i, v in enumerate(volumes[s:s + PIECE_VOLUMES], start=s + 1):
            out += rows(i, v)
        yield "".join(out).encode("utf-8")
        out = []
    yield "".join(out + [tail]).encode("utf-8")


def prusa_config_pieces(object_id: int, object_name: str, volumes: Sequence[Volume]) -> Iterator[bytes]:
    """:func:`prusa_config` in pieces (what the streamed 3MF writes)."""
    head = ['<?xml version="1.0" encoding="UTF-8"?>\n<config>\n',
            f' <object id="{object_id}" instances_count="1">\n', _meta("object", "name", object_name, "  ")]

    def rows(_i: int, v: Volume) -> list[str]:
        return [f'  <volume firstid="{v.first}" lastid="{v.last}">\n', _meta("volume", "name", v.name, "   "),
                _meta("volume", "volume_type", "ModelPart", "   "), _meta("volume", "extruder", v.extruder, "   "),
                _meta("volume", "material", v.material, "   "),
                '   <mesh edges_fixed="0" degenerate_facets="0" facets_removed="0" facets_reversed="0" '
                'backwards_edges="0"/>\n  </volume>\n']

    return _pieces(head, volumes, rows, " </object>\n</config>\n")


def prusa_config(object_id: int, object_name: str, volumes: Sequence[Volume]) -> bytes:
    """``Slic3r_PE_model.config`` for one object of one instance."""
    return b"".join(prusa_config_pieces(object_id, object_name, volumes))


def bambu_config_pieces(object_id: int, object_name: str, volumes: Sequence[Volume]) -> Iterator[bytes]:
    """:func:`bambu_config` in pieces (what the streamed 3MF writes)."""
    first_extruder = volumes[0].extruder if volumes else 1
    head = ['<?xml version="1.0" encoding="UTF-8"?>\n<config>\n', f'  <object id="{object_id}">\n',
            _meta(None, "name", object_name, "    "), _meta(None, "extruder", first_extruder, "    ")]

    def rows(i: int, v: Volume) -> list[str]:
        return [f'    <part id="{i}" subtype="normal_part">\n', _meta(None, "name", v.name, "      "),
                _meta(None, "matrix", _IDENTITY, "      "), _meta(None, "extruder", v.extruder, "      "),
                _meta(None, "source_first_triangle", v.first, "      "),
                _meta(None, "source_last_triangle", v.last, "      "),
                '      <mesh_stat edges_fixed="0" degenerate_facets="0" facets_removed="0" '
                'facets_reversed="0" backwards_edges="0"/>\n    </part>\n']

    return _pieces(head, volumes, rows, "  </object>\n</config>\n")


def bambu_config(object_id: int, object_name: str, volumes: Sequence[Volume]) -> bytes:
    """``model_settings.config`` (Bambu Studio / OrcaSlicer) for one object."""
    return b"".join(bambu_config_pieces(object_id, object_name, volumes))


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
