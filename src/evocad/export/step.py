"""STEP export (AP214 or AP242) and read-back.  OCCT's ``STEPCAFControl_Writer`` writes the B-rep of every
distinct solid (with its colour and material, from an XDE document); evocad writes the assembly structure
around it as Part 21 text.

File structure (mirrors :mod:`evocad.model`; units millimetres):

* one *product* per distinct body solid (the prototype shared by every instance), named after the first
  body that uses it, carrying the body's sRGB colour (surface style) and its material: written by OCCT,
  exact B-rep (its edges as 3D curves; their p-curves only with ``pcurves=True``);
* one *product* (an assembly) per placed :class:`~evocad.model.Part` or (sub-)assembly, named after its
  instance, at identity in its parent, with one component (``NEXT_ASSEMBLY_USAGE_OCCURRENCE``, its
  ``CONTEXT_DEPENDENT_SHAPE_REPRESENTATION`` and ``ITEM_DEFINED_TRANSFORMATION``) per body, named
  ``<instance>_<body>`` and placed relative to the root; written by evocad in the same entity forms
  OCCT's writer uses for assemblies (and reads back), numbered after OCCT's entities.

So the file grows with the number of distinct solids plus one small occurrence record per placement.
OCCT transfers the distinct solids :data:`TRANSFER_BATCH` at a time (its transferred model is the write's
peak memory) and evocad merges the batches' texts, numbering each batch on from the one before and
writing OCCT's application context once; a design with no more distinct solids than that is one batch.
Writing the occurrences as text instead of through the XDE document (one label per placement) cut the
30x30 double-curvature grid's STEP write from 11.1 to 5.3 s CPU and its peak memory by about 260 MB
(issue 13, measured with the same layout; files read back with the same solids, names, colours,
materials and placements to 6e-13 mm, in the same order).

Materials
---------
Each body product gets an XCAF material (``XCAFDoc_MaterialTool``): *name* = the profile's material key
(``rigid``/``expanding``), *description* = ``printer_material``, *density* in g/cm^3.  OCCT's STEP writer
(material mode, on by default) writes it as the AP214 "material property" pattern: a
``PROPERTY_DEFINITION('material property','material name', <product definition>)`` pointing at a
``DESCRIPTIVE_REPRESENTATION_ITEM(<key>, <printer material>)``, and a ``'density'`` property holding a
``MEASURE_REPRESENTATION_ITEM('density', POSITIVE_RATIO_MEASURE(<g/cm^3>), <unit>)``.  OCCT 7.9 writes
that unit as g^3 * cm^2 (hard-coded exponents 3 and 2); :func:`export_step` corrects the two
``DERIVED_UNIT_ELEMENT`` exponents to g^1 * cm^-3 in the STEP model before writing.  OCCT's reader
(``STEPCAFControl_Reader`` with material mode) reads both versions back to the same XCAF material.

Colours: OCCT's ``Quantity_Color`` stores linear RGB; evocad builds it with ``Quantity_TOC_sRGB`` from the
profile's hex colour, and the writer puts those sRGB values into ``COLOUR_RGB``.
"""

from __future__ import annotations

import os
import re
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterator, Literal

import numpy as np

from .._memory import release_memory
from ..errors import EvocadError, ExportError, ParameterError
from ..model import Assembly, location_matrix, trsf_matrix
from ._atomic import atomic_output, check_destination
from .step_canon import _TOKEN, canonical_step, statement_spans
from ._common import Prototypes, UniqueNames, collect, materials_of, resolve, solid_frame, solid_key

__all__ = ["export_step", "read_step", "SCHEMAS", "step_schema"]

#: User-facing schema names and the ``write.step.schema`` values OCCT expects for them.
SCHEMAS: dict[str, str] = {"AP214": "AP214IS", "AP242": "AP242DIS"}

Schema = Literal["AP214", "AP242"]

# Interface_Static is process-global: hold this lock from setting the parameters until the file is written.
_STATIC_LOCK = threading.RLock()

#: distinct solids OCCT transfers to STEP at a time: each batch is transferred, written and its model freed
#: before the next, and the texts are merged (:func:`_merge_batches`).  OCCT's transferred model is the
#: export's peak, about 65 KiB per solid (30x30 grid, 1,238 solids at once: +79 MiB); a design with up to
#: this many is one batch, as it was written before batches.
TRANSFER_BATCH = 320

_DENSITY_NAME = "density"
_DENSITY_TYPE = "POSITIVE_RATIO_MEASURE"


# --------------------------------------------------------------------------------------------------
# Small OCP helpers
# --------------------------------------------------------------------------------------------------


@contextmanager
def _quiet_occt() -> Iterator[None]:
    """Silence OCCT's default messenger (transfer statistics on stdout) for the block, then restore it."""
    from OCP.Message import Message, Message_Gravity

    saved = []
    for p in Message.DefaultMessenger_s().Printers():
        saved.append((p, p.GetTraceLevel()))
        p.SetTraceLevel(Message_Gravity.Message_Fail)
    try:
        yield
    finally:
        for p, level in saved:
            p.SetTraceLevel(level)


def _new_document():
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDocStd import TDocStd_Document
    from OCP.UnitsMethods import UnitsMethods_LengthUnit
    from OCP.XCAFApp import XCAFApp_Application
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    app = XCAFApp_Application.GetApplication_s()
    doc = TDocStd_Document(TCollection_ExtendedString("MDTV-XCAF"))
    app.InitDocument(doc)
    XCAFDoc_DocumentTool.SetLengthUnit_s(doc, 1.0, UnitsMethods_LengthUnit.UnitsMethods_LengthUnit_Millimeter)
    return doc


def _set_name(label: Any, name: str) -> None:
    from OCP.TCollection import TCollection_ExtendedString
    from OCP.TDataStd import TDataStd_Name

    TDataStd_Name.Set_s(label, TCollection_ExtendedString(name, True))


def _get_name(label: Any) -> str:
    from OCP.TDataStd import TDataStd_Name

    attr = TDataStd_Name()
    if label.FindAttribute(TDataStd_Name.GetID_s(), attr):
        return attr.Get().ToExtString()
    return ""


def _srgb_color(hex_color: str):
    from OCP.Quantity import Quantity_Color, Quantity_TypeOfColor

    s = hex_color.lstrip("#")
    r, g, b = (int(s[i : i + 2], 16) / 255.0 for i in (0, 2, 4))
    return Quantity_Color(r, g, b, Quantity_TypeOfColor.Quantity_TOC_sRGB)


def _hex_of(color: Any) -> str:
    from OCP.Quantity import Quantity_TypeOfColor

    r, g, b = color.Values(Quantity_TypeOfColor.Quantity_TOC_sRGB)
    return "#" + "".join(f"{min(255, max(0, round(c * 255))):02x}" for c in (r, g, b))


def step_schema(schema: str) -> str:
    """OCCT ``write.step.schema`` value for ``"AP214"`` or ``"AP242"`` (raises ParameterError otherwise)."""
    if not isinstance(schema, str) or schema.upper() not in SCHEMAS:
        raise ParameterError("schema", schema, f"must be one of {', '.join(repr(s) for s in SCHEMAS)}")
    return SCHEMAS[schema.upper()]


# --------------------------------------------------------------------------------------------------
# Building the XDE document
# --------------------------------------------------------------------------------------------------


def _prototype_document(asm: Assembly, protos: Any, names: UniqueNames,
                        seen: "dict[int, list[tuple[Any, str, str]]] | None" = None):
    """An XCAF document holding every distinct solid of ``protos`` (``asm``'s, or a batch of them) once, as
    a free shape with its name, colour and material (the part of the file OCCT writes: the B-rep
    geometry).  Returns the document, the solids' product names by prototype key and their material keys
    by product name.  ``seen``: the shapes of earlier batches, by hash (shared, and added to)."""
    from OCP.TCollection import TCollection_HAsciiString
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFDoc import XCAFDoc_ColorType, XCAFDoc_DocumentTool

    mats = materials_of(asm)
    doc = _new_document()
    main = doc.Main()
    st = XCAFDoc_DocumentTool.ShapeTool_s(main)
    ct = XCAFDoc_DocumentTool.ColorTool_s(main)
    mt = XCAFDoc_DocumentTool.MaterialTool_s(main)
    mat_labels = {}
    colors = {}
    for key, m in mats.items():
        mat_labels[key] = mt.AddMaterial(
            TCollection_HAsciiString(m.key), TCollection_HAsciiString(m.printer_material), float(m.density),
            TCollection_HAsciiString(_DENSITY_NAME), TCollection_HAsciiString(_DENSITY_TYPE),
        )
        colors[key] = _srgb_color(m.color)
    solid_names: dict[Any, str] = {}
    designations: dict[str, str] = {}
    if seen is None:
        seen = {}  # hash -> (shape, material, product name)
    for key, body in protos.solids.items():
        shape = body.solid.wrapped
        bare = shape.Located(TopLoc_Location()) if not shape.Location().IsIdentity() else shape
        # OCCT writes one product per shape: bodies whose solids are the same shape share it (two
        # wrappers of one shape, e.g. from cadquery); the same shape in another material gets a copy
        same = [(m, nm) for sh, m, nm in seen.get(hash(bare), ()) if sh.IsEqual(bare)]
        if any(m == body.material for m, _ in same):
            solid_names[key] = next(nm for m, nm in same if m == body.material)
            continue
        if same:
            from OCP.BRepBuilderAPI import BRepBuilderAPI_Copy

            bare = BRepBuilderAPI_Copy(bare).Shape()
        lab = st.AddShape(bare, False, False)
        solid_name = names(body.name)
        solid_names[key] = solid_name
        seen.setdefault(hash(bare), []).append((bare, body.material, solid_name))
        designations[solid_name] = body.material
        _set_name(lab, solid_name)
        ct.SetColor(lab, colors[body.material], XCAFDoc_ColorType.XCAFDoc_ColorSurf)
        mt.SetMaterial(lab, mat_labels[body.material])
    return doc, solid_names, designations


def _reals(x: np.ndarray) -> list[str]:
    """The values ``x`` as STEP REALs: shortest round-trip digits (Python's float repr), a decimal point
    always, ``E`` exponents (``1e-07`` -> ``1.E-07``)."""
    if not np.all(np.isfinite(x)):
        raise ExportError(f"cannot write non-finite placement values {x.tolist()} to STEP")
    return [t if "e" not in t else _real_exponent(t) for t in repr(x.tolist())[1:-1].split(", ")]


def _real_exponent(t: str) -> str:
    mant, _, exp = t.partition("e")
    return (mant if "." in mant else mant + ".") + "E" + exp


class _Products:
    """What is read back of the prototypes' STEP text (as OCCT wrote it, in any Part 21 spacing): every
    product definition with its product's name (for the material designations), and per solid product
    its product definition, its shape representation and that representation's origin placement (the
    item a component's transformation maps from), and the statement forms and contexts to share.

    ``text``: the file, or pieces that join to it (:func:`~evocad.export.step_canon.canonical_pieces`):
    it is read where it is, a span at a time, without a copy of its own (30x30 grid: 23 MB)."""

    def __init__(self, text: "str | list[str]") -> None:
        self._data = _data_spans([text] if isinstance(text, str) else text)
        # each span's first entity id: the ids increase through the file (OCCT's, then merged batches')
        self._first_ids = [int(m.group(1)) if (m := _FIRST_ID.search(p, a, b)) else 0 for p, a, b in self._data]
        # one pass over the statements of the kinds needed, each to {id: what is read of it}
        names: dict[str, str] = {}  # product -> its name
        refs: dict[str, dict[str, list[str]]] = {"formation": {}, "definition": {}, "def_shape": {}, "sdr": {}}
        first_item: dict[str, str] = {}  # shape representation -> its first item
        kinds = {"PRODUCT_DEFINITION": "definition", "PRODUCT_DEFINITION_SHAPE": "def_shape",
                 "SHAPE_DEFINITION_REPRESENTATION": "sdr"}
        # a span at a time, with its line breaks removed
        spans = (_BREAK.sub("", piece[a:b]) for piece, start, stop in self._data
                 for a, b in statement_spans(piece, start, stop))
        for flat in spans:
            for m in _NEEDED.finditer(flat):
                ident, kind, args = m.group(1), m.group(2), m.group(3)
                if kind == "PRODUCT":
                    name = re.match(r"\s*'((?:[^']|'')*)'", args)
                    if name is not None:
                        names[ident] = name.group(1).replace("''", "'")
                elif kind.startswith("PRODUCT_DEFINITION_FORMATION") or kind in kinds:
                    key = "formation" if kind.startswith("PRODUCT_DEFINITION_FORMATION") else kinds[kind]
                    refs[key][ident] = re.findall(r"#(\d+)", re.sub(_Q, "", args))
                else:  # a shape representation: its first item opens the nested list the match stops at
                    item = re.match(r"\(\s*#(\d+)", flat[m.end():m.end() + 32])
                    if item is not None:
                        first_item[ident] = item.group(1)
        def_shape = refs["def_shape"]
        rep_of = {def_shape[r[0]][0]: r[1] for r in refs["sdr"].values() if len(r) == 2 and def_shape.get(r[0])}
        self.of_name: dict[str, tuple[int, int, int]] = {}
        self.definitions: list[tuple[int, str]] = []  # (product definition, its product's name), every one
        checked: set[str] = set()
        for pd, (pdf, *_rest) in ((k, v) for k, v in refs["definition"].items() if v):
            of = refs["formation"].get(pdf)
            name = names.get(of[0]) if of else None
            if name is None:
                continue
            self.definitions.append((int(pd), name))
            rep = rep_of.get(pd)
            if rep not in first_item:
                continue
            origin = first_item[rep]
            if origin not in checked:
                self._check_origin(int(origin), name)
                checked.add(origin)
            self.of_name[name] = (int(pd), int(rep), int(origin))

    def statement(self, ident: int) -> str:
        """The right-hand side of entity ``ident`` (a statement at a line's start or after a ``;``), its
        line breaks and the indentation after them removed."""
        found = re.compile(r"(?:^[ \t]*|;)#" + str(ident) + r"\s*=\s*((?:[^';]+|'(?:[^']|'')*')*);", re.M)
        # first the span it would be in if the ids increase (a linear search of a 30x30 grid's pieces
        # for each of the batches' origins took 0.7 s), then the others
        spans = sorted(range(len(self._data)), key=lambda i: (self._first_ids[i] > ident, -self._first_ids[i]))
        for piece, start, stop in (self._data[i] for i in spans):
            m = found.search(piece, start, stop)
            if m is not None:
                return _BREAK.sub("", m.group(1))
        raise ExportError(f"OCCT's STEP text has no entity #{ident}")

    def _check_origin(self, ident: int, name: str) -> None:
        """Entity ``ident`` is an AXIS2_PLACEMENT_3D at the origin with the default axes."""
        o = self.statement(ident)
        # the point and the two directions: the numbers of each one's (x,y,z) list
        vals = [[float(v) for v in re.findall(r"\(([^()']*)\)", self.statement(int(x)))[-1].split(",")]
                for x in re.findall(r"#(\d+)", o)]
        if not o.startswith("AXIS2_PLACEMENT_3D(") or vals != [[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]:
            raise ExportError(f"OCCT wrote solid {name!r} without an origin placement (#{ident} = {o})")

    def templates(self, name: str) -> dict[str, Any]:
        """The statement forms of the solid product ``name`` (its formation and definition, with ``{}`` for
        the references) and the contexts to share: product, definition and representation contexts."""
        pd, rep, _ = self.of_name[name]
        pd_rhs = self.statement(pd)
        pdf, pdc = (int(x) for x in re.findall(r"#(\d+)", pd_rhs)[:2])
        pdf_rhs = self.statement(pdf)
        prod = int(re.findall(r"#(\d+)", pdf_rhs)[0])
        pc = int(re.findall(r"#(\d+)", self.statement(prod))[0])
        ctx = int(re.findall(r"#(\d+)", self.statement(rep))[-1])
        form = lambda rhs, n: re.sub(r"#\d+", "#{}", rhs.replace("{", "{{").replace("}", "}}"), count=n)  # noqa: E731
        return {"pdf": form(pdf_rhs, 1), "pd": form(pd_rhs, 2), "pc": pc, "pdc": pdc, "ctx": ctx}


def _assembly_statements(asm: Assembly, names: UniqueNames, root_name: str, solid_names: dict[Any, str],
                         products: _Products, first: int) -> tuple[Iterator[str], int]:
    """The assembly structure as STEP statements numbered from ``first``: one product per placed part or
    sub-assembly (at identity in its parent), one component (``NEXT_ASSEMBLY_USAGE_OCCURRENCE`` with its
    placement) per body, placed relative to the root, referring to the solid products OCCT wrote.
    Returns the statements (one or more a piece, in order, made as they are taken: a 30x30 grid's are
    28 MB) and how many entities they hold."""
    st = _Statements(asm, names, solid_names, products, first)
    count = st.plan()
    return st.pieces(root_name), count


class _Statements:
    """:func:`_assembly_statements`: a first pass numbers the entities (each product's representation
    lists its components, which come after it), the second writes them in that order."""

    def __init__(self, asm: Assembly, names: UniqueNames, solid_names: dict[Any, str], products: _Products,
                 first: int) -> None:
        some_solid = next(iter(solid_names.values()))
        self.asm, self.names, self.first = asm, names, first
        self.tpl = products.templates(some_solid)
        self.origin = products.of_name[some_solid][2]  # the assembly representations' origin item
        self.solids = {key: products.of_name[nm] for key, nm in solid_names.items()}
        self.local: dict[int, list[tuple[Any, np.ndarray, str]]] = {}  # per part: its bodies' prototype, matrix, name
        self.frames: dict[int, np.ndarray] = {}
        self.items: list[list[int]] = []  # per product, in order: its representation's items

    def _walk(self) -> Iterator[tuple]:
        """The placement tree in file order, as events: ``("part", instance)`` opens the product of a
        placed part or sub-assembly, ``("body", instance, prototype key, world matrix, body
        name)`` is a body of the open part, ``("end",)`` places the open product in the one around it."""
        stack: list[tuple[np.ndarray, Any]] = [(np.eye(4), iter(self.asm.instances))]
        while stack:
            world, todo = stack[-1]
            inst = next(todo, None)
            if inst is None:
                stack.pop()
                if stack:  # a finished sub-assembly
                    yield ("end",)
                continue
            wl = world @ location_matrix(inst.location)
            yield ("part", inst)
            if isinstance(inst.item, Assembly):
                stack.append((wl, iter(inst.item.instances)))
                continue
            for key, m, bname in self._bodies_of(inst.item):
                yield ("body", inst, key, wl @ m, bname)
            yield ("end",)

    def plan(self) -> int:
        """Number the entities (no text); returns their count."""
        top = self.first

        def product() -> int:
            nonlocal top
            self.items.append([self.origin])
            top += 7
            return len(self.items) - 1

        def component(parent: int) -> None:
            nonlocal top
            self.items[parent].append(top + 3)
            top += 9

        open_ = [product()]  # the products being filled, the root first
        for event in self._walk():
            if event[0] == "part":
                open_.append(product())
            elif event[0] == "body":
                component(open_[-1])
            else:
                open_.pop()
                component(open_[-1])
        return top - self.first

    def pieces(self, root_name: str) -> Iterator[str]:
        """The statements, numbered as :meth:`plan` did, a product or component at a time."""
        tpl, origin = self.tpl, self.origin
        top = self.first
        made = 0
        nauo = 0

        def product(name: str) -> tuple[str, tuple[int, int]]:
            nonlocal top, made
            k = top
            top += 7
            lit = _step_string(name)
            items = ",".join(f"#{i}" for i in self.items[made])
            made += 1
            text = (f"#{k} = PRODUCT({lit},{lit},'',(#{tpl['pc']}));\n"
                    f"#{k + 1} = PRODUCT_RELATED_PRODUCT_CATEGORY('part',$,(#{k}));\n"
                    f"#{k + 2} = {tpl['pdf'].format(k)};\n"
                    f"#{k + 3} = {tpl['pd'].format(k + 2, tpl['pdc'])};\n"
                    f"#{k + 4} = PRODUCT_DEFINITION_SHAPE('','',#{k + 3});\n"
                    f"#{k + 5} = SHAPE_REPRESENTATION('',({items}),#{tpl['ctx']});\n"
                    f"#{k + 6} = SHAPE_DEFINITION_REPRESENTATION(#{k + 4},#{k + 5});")
            return text, (k + 3, k + 5)

        def component(parent: tuple[int, int], child: tuple[int, int, int], M: np.ndarray, name: str) -> str:
            """``child`` (product definition, representation, its origin item) placed at ``M`` (4x4, mm) in
            ``parent`` (product definition, representation): nine statements."""
            nonlocal top, nauo
            v = _reals(M[:3, [3, 2, 0]].T.ravel())
            k = top
            top += 9
            nauo += 1
            return (f"#{k} = CARTESIAN_POINT('',({v[0]},{v[1]},{v[2]}));\n"
                    f"#{k + 1} = DIRECTION('',({v[3]},{v[4]},{v[5]}));\n"
                    f"#{k + 2} = DIRECTION('',({v[6]},{v[7]},{v[8]}));\n"
                    f"#{k + 3} = AXIS2_PLACEMENT_3D('',#{k},#{k + 1},#{k + 2});\n"
                    f"#{k + 4} = ITEM_DEFINED_TRANSFORMATION('','',#{child[2]},#{k + 3});\n"
                    f"#{k + 5} = ( REPRESENTATION_RELATIONSHIP('','',#{child[1]},#{parent[1]}) "
                    f"REPRESENTATION_RELATIONSHIP_WITH_TRANSFORMATION(#{k + 4}) SHAPE_REPRESENTATION_RELATIONSHIP() );\n"
                    f"#{k + 6} = NEXT_ASSEMBLY_USAGE_OCCURRENCE('{nauo}',{_step_string(name)},'',#{parent[0]},#{child[0]},$);\n"
                    f"#{k + 7} = PRODUCT_DEFINITION_SHAPE('Placement','Placement of an item',#{k + 6});\n"
                    f"#{k + 8} = CONTEXT_DEPENDENT_SHAPE_REPRESENTATION(#{k + 5},#{k + 7});")

        text, root = product(root_name)
        yield text
        eye = np.eye(4)
        open_: list[tuple[tuple[int, int], str]] = [(root, root_name)]  # the products being filled, and names
        for event in self._walk():
            if event[0] == "part":
                name = self.names(event[1].name)
                text, child = product(name)
                open_.append((child, name))
                yield text
            elif event[0] == "body":
                _, inst, key, M, bname = event
                yield component(open_[-1][0], self.solids[key], M, self.names(f"{inst.name}_{bname}"))
            else:
                child, name = open_.pop()
                yield component(open_[-1][0], (*child, origin), eye, name)

    def _bodies_of(self, part: Any) -> list[tuple[Any, np.ndarray, str]]:
        hit = self.local.get(id(part))
        if hit is None:
            hit = []
            for b in part.bodies:
                f = self.frames.get(id(b.solid))
                if f is None:
                    f = self.frames[id(b.solid)] = solid_frame(b)
                hit.append((solid_key(b), location_matrix(b.location) @ f, b.name))
            self.local[id(part)] = hit
        return hit


def _fix_materials(model: Any) -> tuple[int, int]:
    """Set the density unit OCCT writes (g^3 cm^2) to g cm^-3 in the transferred STEP model; returns
    (units corrected, the model's entity count: the designations are numbered on from it)."""
    from OCP.StepBasic import StepBasic_DerivedUnit, StepBasic_SiUnitAndLengthUnit, StepBasic_SiUnitAndMassUnit

    fixed = 0
    # OCCT selects the entity type (in model order) itself: a Python walk over every entity of a
    # large grid's model (hundreds of thousands) cost seconds (issue 13)
    for ent in _entities_of(model, StepBasic_DerivedUnit):
        fixed += _fix_density_unit(ent, StepBasic_SiUnitAndMassUnit, StepBasic_SiUnitAndLengthUnit)
    return fixed, model.NbEntities()


_Q = r"'(?:[^']|'')*'"
#: the id of the first statement in a span of the DATA section
_FIRST_ID = re.compile(r"(?:^[ \t]*|;)#(\d+)\s*=", re.M)
#: a line break and the indentation after it, which :class:`_Products` reads past
_BREAK = re.compile(r"\n[ \t]*")
_FORMATION_NAME = r"PRODUCT_DEFINITION_FORMATION(?:_WITH_SPECIFIED_SOURCE)?"
#: the statements :class:`_Products` reads: id, entity name, the arguments up to the first nested list
_NEEDED = re.compile(r"#(\d+)\s*=\s*(PRODUCT|" + _FORMATION_NAME + r"|PRODUCT_DEFINITION|PRODUCT_DEFINITION_SHAPE|"
                     r"SHAPE_DEFINITION_REPRESENTATION|[A-Z_]*SHAPE_REPRESENTATION)\s*\(((?:[^';()]|'(?:[^']|'')*')*)")


def _data_spans(pieces: list[str]) -> list[tuple[str, int, int]]:
    """The DATA section of the text that ``pieces`` join to, as ``(piece, start, stop)`` in order: from its
    first ``DATA;`` (else the start) to its last ``ENDSEC;`` after that (else the end), each of the two
    within one piece."""
    at, start, end = 0, -1, -1
    offsets = []
    for p in pieces:
        if start < 0 and (k := p.find("DATA;")) >= 0:
            start = at + k
        if (k := p.rfind("ENDSEC;")) >= 0:
            end = at + k
        offsets.append(at)
        at += len(p)
    lo, hi = max(start, 0), end if end > start else at
    return [(p, max(lo - o, 0), min(hi - o, len(p))) for o, p in zip(offsets, pieces) if o < hi and lo < o + len(p)]


def _designations(text: "str | list[str]", designations: "dict[str, str]", last: int,
                  products: "_Products | None" = None) -> list[str]:
    """``MATERIAL_DESIGNATION(<material key>, <product definition>)`` statements for every solid product
    of the written file ``text`` (or its pieces; the form AP214/AP242 readers look for, beside OCCT's XCAF
    material properties), in product definition order, numbered on from entity ``last``; ``products``:
    ``text``'s :class:`_Products` when already read.

    They are added as text (the same statements ``AddWithRefs`` on the model wrote): through OCP each
    ``StepData_SelectType.SetValue`` and ``AddWithRefs`` cost about 1.5 ms, seconds on a large grid
    (issue 13)."""
    table = products if products is not None else _Products(text)
    found = sorted((pd, designations[name]) for pd, name in table.definitions if name in designations)
    return [f"#{last + i} = MATERIAL_DESIGNATION({_step_string(key)},#{num});" for i, (num, key) in enumerate(found, 1)]


def _step_string(text: str) -> str:
    """``text`` as a STEP Part 21 string literal: quotes and backslashes doubled, characters outside
    printable ASCII as ``\\X2\\`` UTF-16 code units (ISO 10303-21 8.2.2)."""
    out = []
    for ch in text:
        if ch in "'\\":
            out.append(ch * 2)
        elif " " <= ch <= "~":
            out.append(ch)
        else:
            units = ch.encode("utf-16-be")
            out.append("\\X2\\" + units.hex().upper() + "\\X0\\")
    return "'" + "".join(out) + "'"


def _entities_of(model: Any, cls: type) -> Iterator[Any]:
    """The entities of ``model`` of type ``cls`` or a subtype, in model order."""
    it = model.Entities()
    it.SelectType(cls.get_type_descriptor_s(), True)
    it.Start()
    while it.More():
        yield it.Value()
        it.Next()


def _fix_density_unit(ent: Any, mass_type: type, length_type: type) -> int:
    """Exponents g^1 cm^-3 on a derived unit of one mass and one length element (1 if changed, else 0)."""
    els = ent.Elements()
    kinds = []
    for k in range(els.Lower(), els.Upper() + 1):
        el = els.Value(k)
        u = el.Unit()
        kinds.append((el, isinstance(u, mass_type), isinstance(u, length_type)))
    if len(kinds) == 2 and sum(m for _, m, _ in kinds) == 1 and sum(ln for _, _, ln in kinds) == 1:
        for el, is_mass, _ in kinds:
            el.SetExponent(1.0 if is_mass else -3.0)
        return 1
    return 0


def file_timestamp(timestamp: "str | None" = None) -> "str | None":
    """The FILE_NAME time stamp to write: ``timestamp`` if given (ISO 8601, e.g. ``2026-01-01T00:00:00``),
    else ``$SOURCE_DATE_EPOCH`` (reproducible builds) as UTC, else None (OCCT writes the current time)."""
    import datetime
    import re

    if timestamp is not None:
        if not isinstance(timestamp, str) or not re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d", timestamp):
            raise ParameterError("timestamp", timestamp, "must be an ISO 8601 time 'YYYY-MM-DDThh:mm:ss'")
        return timestamp
    env = os.environ.get("SOURCE_DATE_EPOCH", "").strip()
    if env.isdigit():
        t = datetime.datetime.fromtimestamp(int(env), tz=datetime.timezone.utc)
        return t.strftime("%Y-%m-%dT%H:%M:%S")
    return None


def _set_header(model: Any, file_name: str, asm_name: str, timestamp: "str | None" = None) -> None:
    from OCP.APIHeaderSection import APIHeaderSection_MakeHeader
    from OCP.TCollection import TCollection_HAsciiString

    from .. import __version__

    h = APIHeaderSection_MakeHeader(model)
    h.SetName(TCollection_HAsciiString(file_name))
    h.SetOriginatingSystem(TCollection_HAsciiString(f"evocad {__version__}"))
    h.SetDescriptionValue(1, TCollection_HAsciiString(asm_name))
    h.SetAuthorValue(1, TCollection_HAsciiString(""))
    h.SetOrganizationValue(1, TCollection_HAsciiString(""))
    if timestamp is not None:
        h.SetTimeStamp(TCollection_HAsciiString(timestamp))


def _write_file(writer: Any, tmp: Path) -> None:
    """Write the transferred model to ``tmp`` as OCCT writes it (separate so tests can inject a failure).

    OCCT builds the text of the whole model before writing it (30x30 grid: 58 MiB on top of the
    model), so what only the transfer needed goes first: the transfer's shape -> entity maps (12 MiB)
    and the session's graph of the model (24 MiB; the session gets an empty model, which leaves
    ``writer`` without one).  The model goes to the session's work library, as ``STEPControl_Writer::
    Write`` ends up doing, but without the model copier around it (a copy map of every entity, 7 MiB).
    The same bytes; 30x30: the write's peak 211 -> 162 MiB over the export's start, with the document
    freed before it (:func:`export_step`)."""
    from OCP.IFSelect import IFSelect_ContextWrite
    from OCP.StepData import StepData_StepModel

    session = writer.ChangeWriter().WS()
    model, library, protocol = session.Model(), session.WorkLibrary(), session.Protocol()
    session.TransferWriter().FinderProcess().Clear()
    session.SetModel(StepData_StepModel())
    if not library.WriteFile(IFSelect_ContextWrite(model, protocol, None, os.fspath(tmp))):
        raise ExportError(f"OCCT's STEP writer could not write {tmp}")


def export_step(obj: Any, path: "str | os.PathLike[str]", schema: Schema = "AP214", *,
                timestamp: "str | None" = None, pcurves: bool = False) -> Path:
    """Write ``obj`` as a STEP file with names, colours, materials and shared prototypes.

    ``obj``: a primitive, :class:`~evocad.model.Part`, :class:`~evocad.model.Body`, list of bodies or
    :class:`~evocad.model.Assembly`.  ``schema``: ``"AP214"`` (``AUTOMOTIVE_DESIGN``) or ``"AP242"``
    (``AP242_MANAGED_MODEL_BASED_3D_ENGINEERING``).  Units: millimetres.  The write is atomic: on failure
    nothing new is left at ``path`` and a previous file there is kept.  Returns the path written.

    The file is deterministic: the same input gives the same bytes except the FILE_NAME time stamp, which
    ``timestamp`` (``'YYYY-MM-DDThh:mm:ss'``) or ``$SOURCE_DATE_EPOCH`` fixes (:func:`file_timestamp`).
    Product and component names are unique identifiers (letters, digits, ``_``; no leading digit), one
    product per distinct solid and one assembly product per placed part or sub-assembly (readers such as
    ``cadquery.Assembly.importStep`` key sub-assemblies on product names).  Materials: XCAF material
    (OCCT) and ``MATERIAL_DESIGNATION`` per solid product.

    ``pcurves``: also write each edge's curve in the parameter space of its faces (``PCURVE`` in a
    ``SURFACE_CURVE``; OCCT's ``write.surfacecurve.mode``).  They repeat what the 3D curves and surfaces
    define exactly, and readers (OCCT and so cadquery, build123d, gmsh and PrusaSlicer; Rhino, KiCad's
    generator) compute them, so they are off by default: the 30x30 grid's B-rep text is 10 instead of
    23 MB, and OCCT's transferred model 79 instead of 129 MiB.  What a reader computes is exact on
    planes, cylinders and the revolved strips, and an approximation on the B-spline edges where a grid
    node's arms meet: the sine grid model's nodes read back within 2.4e-6 of their volume (with
    p-curves 2.1e-7).  Turn them on for an importer that wants them (some CAM software reads trims
    faster from them).

    Raises :class:`~evocad.errors.ParameterError` for an unknown schema or time stamp and
    :class:`~evocad.errors.ExportError` (naming the path and the cause) if the file cannot be written,
    including when ``path``'s directory does not exist.
    """
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Controller

    occt_schema = step_schema(schema)
    stamp = file_timestamp(timestamp)
    dest = check_destination(path)
    asm = resolve(obj)
    protos = collect(asm)
    if not protos.solids:
        raise ExportError(f"cannot write {dest}: {asm.name!r} places no solids (nothing to write; add a part with bodies)")
    names = UniqueNames()
    root_name = names(asm.name)
    keys = list(protos.solids)
    batches = [keys[i:i + TRANSFER_BATCH] for i in range(0, len(keys), TRANSFER_BATCH)]
    with _STATIC_LOCK, _quiet_occt():
        STEPCAFControl_Controller.Init_s()
        # process-global: the p-curve mode of a program's own STEP writes is put back afterwards
        surface_curves = Interface_Static.IVal_s("write.surfacecurve.mode")
        try:
            ok = Interface_Static.SetCVal_s("write.step.schema", occt_schema)
            ok &= Interface_Static.SetCVal_s("write.step.unit", "MM")
            ok &= Interface_Static.SetIVal_s("write.step.assembly", 1)  # always write assemblies as assemblies
            ok &= Interface_Static.SetIVal_s("write.surfacecurve.mode", 1 if pcurves else 0)
            if not ok:
                raise ExportError(f"cannot write {dest}: OCCT rejected the STEP write parameters (schema {occt_schema})")
            with atomic_output(dest) as tmp:
                solid_names: dict[Any, str] = {}
                designations: dict[str, str] = {}
                seen: dict[int, list[tuple[Any, str, str]]] = {}
                texts: list[tuple[str, int]] = []  # each batch's canonical text and its entity count
                for batch in batches:
                    try:
                        doc, batch_names, batch_designations = _prototype_document(
                            asm, Prototypes(solids={k: protos.solids[k] for k in batch}), names, seen)
                    except EvocadError:
                        raise
                    except Exception as exc:  # OCCT failure while building the document
                        raise ExportError(f"cannot write {dest}: building the STEP document failed: {exc}") from exc
                    solid_names.update(batch_names)
                    designations.update(batch_designations)
                    texts.append(_occt_text(doc, tmp, dest, asm.name, stamp))
                    del doc  # freed before the next batch is transferred
                pieces, last = _merge_batches(texts)
                _complete(tmp, pieces, asm, names, root_name, solid_names, designations, last)
        finally:
            Interface_Static.SetIVal_s("write.surfacecurve.mode", surface_curves)
    return dest


def _occt_text(doc: Any, tmp: Path, dest: Path, asm_name: str, stamp: "str | None") -> tuple[str, int]:
    """OCCT's STEP text of the prototype document ``doc`` (one batch of solids), written through ``tmp``,
    in canonical order (:func:`~evocad.export.step_canon.canonical_step`), and its entity count."""
    from OCP.STEPCAFControl import STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_StepModelType

    writer = STEPCAFControl_Writer()
    writer.SetNameMode(True)
    writer.SetColorMode(True)
    writer.SetMaterialMode(True)
    writer.SetLayerMode(False)
    writer.SetPropsMode(False)
    if not writer.Transfer(doc, STEPControl_StepModelType.STEPControl_AsIs):
        raise ExportError(f"cannot write {dest}: OCCT could not transfer the document to STEP")
    model = writer.ChangeWriter().Model()
    _, count = _fix_materials(model)
    _set_header(model, dest.name, asm_name, stamp)
    del model
    _write_file(writer, tmp)
    del writer  # OCCT's model freed before the next batch and the text pass
    release_memory()
    text = tmp.read_text(encoding="latin-1")
    _data_bounds(text, tmp)
    return canonical_step(text), count


def _data_bounds(text: str, source: "Path | None" = None) -> tuple[int, int]:
    """Where the statements of ``text``'s DATA section start and end (its last ``ENDSEC;``); an
    ExportError naming ``source`` where it has none."""
    m = re.search(r"\nDATA;\n", text)
    end = text.rfind("ENDSEC;")
    if m is None or end < m.end():
        raise ExportError(f"OCCT wrote no DATA section to {source or 'a batch of the STEP file'}")
    return m.end(), end


def _merge_batches(texts: list[tuple[str, int]]) -> tuple[list[str], int]:
    """One file of the batches' canonical texts (each with its entity count, numbered 1..count by OCCT):
    the first one's header, then every batch's statements, renumbered to follow the ones before, and the
    end.  A batch's first statements that are the first batch's, text for text, and refer only among
    themselves (OCCT's application context and protocol) are written once.  Returns the pieces that
    join to the file, the last one holding its ``ENDSEC;``, and its entity count; one batch is its text
    as it is.  ``texts`` is emptied as it is read (each text freed once it is renumbered: 30x30 grid,
    the merge +19 -> +5 MiB)."""
    texts.reverse()
    first, last = texts.pop()
    start, end = _data_bounds(first)
    pieces, tail = [first[:end]], first[end:]
    del first
    while texts:
        text, count = texts.pop()
        a, b = _data_bounds(text)
        keep, cut = _shared_head(pieces[0], start, text, a)
        base = last - keep

        def sub(m: "re.Match[str]") -> str:
            if not m.group(1):
                return m.group(0)  # a quoted string
            k = int(m.group(1))
            if not 0 < k <= count:
                raise ExportError(f"OCCT's STEP text of a batch refers to #{k}, outside its {count} entities")
            return m.group(0) if k <= keep else f"#{k + base}"

        pieces += [_TOKEN.sub(sub, text[x:y]) for x, y in statement_spans(text, cut, b)]
        del text
        last += count - keep
    pieces.append(tail)
    return pieces, last


def _shared_head(first: str, start: int, text: str, at: int) -> tuple[int, int]:
    """How many statements ``#1``, ``#2``, ... at the start of ``text``'s DATA section (from ``at``) are
    ``first``'s (from ``start``), line for line, and refer only to each other; and where ``text``'s
    statements after them start."""
    shared, shared_at, n, top = 0, at, 0, 0
    while True:
        a, b = first.find("\n", start), text.find("\n", at)
        line = text[at:b + 1]
        if a < 0 or b < 0 or first[start:a + 1] != line or not line.startswith(f"#{n + 1} = ") \
                or not line.endswith(";\n"):
            return shared, shared_at
        n += 1
        top = max([top, *(int(x) for x in _TOKEN.findall(line, line.index("=")) if x)])
        start, at = a + 1, b + 1
        if top <= n:  # the statements so far refer only among themselves
            shared, shared_at = n, at


def _complete(tmp: Path, pieces: list[str], asm: Assembly, names: UniqueNames, root_name: str,
              solid_names: dict[Any, str], designations: dict[str, str], last: int) -> None:
    """Write the prototypes' text ``pieces`` (:func:`_merge_batches`, ``last`` entities), the assembly
    structure (:func:`_assembly_statements`) after them and the solids' :func:`_designations` to ``tmp``.

    The product table reads the pieces where they are, and they are written one by one (30x30 grid,
    OCCT's 23 MB of text and 28 MB of assembly statements: the pass +146 -> +75 MiB over the memory it
    starts with).  What follows OCCT's part is numbered on from it in the (deterministic) order of the
    assembly and refers to no colour block: the same model gives the same bytes."""
    products = _Products(pieces)
    missing = [nm for nm in solid_names.values() if nm not in products.of_name]
    if missing:
        raise ExportError(f"OCCT's STEP text lacks the products of {len(missing)} solids (first: {missing[0]!r})")
    lines, count = _assembly_statements(asm, names, root_name, solid_names, products, last + 1)
    extra = _designations(pieces, designations, last + count, products)
    end = pieces[-1].rfind("ENDSEC;")  # the last piece holds it
    with open(tmp, "w", encoding="latin-1", newline="\n") as fh:  # in pieces: no second copy of the file
        for piece in pieces[:-1]:
            fh.write(piece)
        fh.write(pieces[-1][:end])
        for block in (lines, extra):
            for line in block:
                fh.write(line)
                fh.write("\n")
        fh.write(pieces[-1][end:])


# --------------------------------------------------------------------------------------------------
# Reading back
# --------------------------------------------------------------------------------------------------


def _material_of(label: Any) -> "dict[str, Any] | None":
    from OCP.TDataStd import TDataStd_TreeNode
    from OCP.XCAFDoc import XCAFDoc, XCAFDoc_Material

    node = TDataStd_TreeNode()
    if not label.FindAttribute(XCAFDoc.MaterialRefGUID_s(), node) or not node.HasFather():
        return None
    mat = XCAFDoc_Material()
    if not node.Father().Label().FindAttribute(XCAFDoc_Material.GetID_s(), mat):
        return None
    name = mat.GetName()
    desc = mat.GetDescription()
    dens = mat.GetDensity()
    return {
        "name": name.ToCString() if name is not None else "",
        "description": desc.ToCString() if desc is not None else "",
        "density": float(dens) if dens and dens > 0 else None,
    }


def _color_of(labels: list[Any]) -> "str | None":
    from OCP.Quantity import Quantity_Color
    from OCP.XCAFDoc import XCAFDoc_ColorTool, XCAFDoc_ColorType

    for lab in labels:
        for kind in (XCAFDoc_ColorType.XCAFDoc_ColorSurf, XCAFDoc_ColorType.XCAFDoc_ColorGen):
            c = Quantity_Color()
            if XCAFDoc_ColorTool.GetColor_s(lab, kind, c):
                return _hex_of(c)
    return None


def _read_document(p: Path) -> Any:
    """Read the STEP file ``p`` into a new XCAF document (names, colours and materials on); raises
    :class:`~evocad.errors.ExportError` naming ``p`` if OCCT cannot read or transfer it."""
    from OCP.IFSelect import IFSelect_ReturnStatus
    from OCP.STEPCAFControl import STEPCAFControl_Reader

    doc = _new_document()
    with _STATIC_LOCK, _quiet_occt():
        reader = STEPCAFControl_Reader()
        reader.SetNameMode(True)
        reader.SetColorMode(True)
        reader.SetMatMode(True)
        reader.SetLayerMode(False)
        status = reader.ReadFile(os.fspath(p))
        if status != IFSelect_ReturnStatus.IFSelect_RetDone:
            raise ExportError(f"cannot read {p}: OCCT STEP reader returned {status.name}")
        if not reader.Transfer(doc):
            raise ExportError(f"cannot read {p}: OCCT could not transfer the STEP data")
    return doc


def _solid_records(label: Any, loc: Any, names: tuple[str, ...], inst: Any) -> list[dict[str, Any]]:
    """One :func:`read_step` record per solid of the simple shape at ``label``, placed at ``loc``;
    ``inst`` is the component label that refers to it (None for a free shape)."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.TopAbs import TopAbs_SOLID
    from OCP.TopExp import TopExp_Explorer
    from OCP.XCAFDoc import XCAFDoc_ShapeTool

    shape = XCAFDoc_ShapeTool.GetShape_s(label)
    if shape.IsNull():
        return []
    mat = _material_of(label) or (_material_of(inst) if inst is not None else None)
    color = _color_of([lab for lab in (inst, label) if lab is not None])
    out: list[dict[str, Any]] = []
    exp = TopExp_Explorer(shape, TopAbs_SOLID)
    while exp.More():
        solid = exp.Current().Moved(loc)
        exp.Next()
        props = GProp_GProps()
        BRepGProp.VolumeProperties_s(solid, props)
        out.append({
            "name": names[-1] if names else _get_name(label),
            "product": _get_name(label),
            "material": mat["name"] if mat else None,
            "material_description": mat["description"] if mat else None,
            "density": mat["density"] if mat else None,
            "color": color,
            "volume": float(props.Mass()),
            "path": names,
            "matrix": trsf_matrix(solid.Location().Transformation()),
        })
    return out


def _walk_labels(label: Any, loc: Any, names: tuple[str, ...], inst: Any, out: list[dict[str, Any]]) -> None:
    """Append to ``out`` the records of every solid below ``label`` (depth first), ``loc`` being the
    placement accumulated from the root and ``names`` the path of names down to ``label``."""
    from OCP.TDF import TDF_Label, TDF_LabelSequence
    from OCP.XCAFDoc import XCAFDoc_ShapeTool

    if not XCAFDoc_ShapeTool.IsAssembly_s(label):
        out.extend(_solid_records(label, loc, names, inst))
        return
    comps = TDF_LabelSequence()
    XCAFDoc_ShapeTool.GetComponents_s(label, comps, False)
    for i in range(1, comps.Length() + 1):
        c = comps.Value(i)
        ref = TDF_Label()
        if not XCAFDoc_ShapeTool.GetReferredShape_s(c, ref):
            continue
        cloc = loc.Multiplied(XCAFDoc_ShapeTool.GetLocation_s(c))
        _walk_labels(ref, cloc, names + (_get_name(c) or _get_name(ref),), c, out)


def read_step(path: "str | os.PathLike[str]") -> list[dict[str, Any]]:
    """Read a STEP file through OCCT XDE and list its placed solids.

    One dict per placed solid, depth first: ``name`` (the instance name of the solid, else its product
    name), ``product`` (product name), ``material`` (material name or None), ``material_description``,
    ``density`` (g/cm^3 or None), ``color`` (sRGB hex or None), ``volume`` (mm^3), ``path`` (tuple of
    names from the root product down to the solid) and ``matrix`` (4x4 world placement, mm).

    Raises :class:`~evocad.errors.ExportError` if the file cannot be read.
    """
    from OCP.TDF import TDF_LabelSequence
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFDoc import XCAFDoc_DocumentTool

    p = Path(os.fspath(path))
    if not p.is_file():
        raise ExportError(f"cannot read {p}: no such file")
    doc = _read_document(p)
    st = XCAFDoc_DocumentTool.ShapeTool_s(doc.Main())
    out: list[dict[str, Any]] = []
    free = TDF_LabelSequence()
    st.GetFreeShapes(free)
    for i in range(1, free.Length() + 1):
        lab = free.Value(i)
        _walk_labels(lab, TopLoc_Location(), (_get_name(lab),), None, out)
    return out
