"""STEP export (AP214 or AP242) through OCCT's XDE document and ``STEPCAFControl_Writer``, and read-back.

File structure (mirrors :mod:`evocad.model`; units millimetres):

* one *product* per distinct body solid (the prototype shared by every instance), named after the first
  body that uses it, carrying the body's sRGB colour (surface style) and its material;
* one *product* (an assembly) per distinct :class:`~evocad.model.Part`, named after the part, with one
  component (``NEXT_ASSEMBLY_USAGE_OCCURRENCE`` + placement) per body, named after the body;
* one *product* per distinct (sub-)assembly, with one component per instance, named after the instance.

So the file grows with the number of distinct solids plus one small occurrence record per placement.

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

from ..errors import EvocadError, ExportError, ParameterError
from ..model import Assembly, trsf_matrix
from ._atomic import atomic_output, check_destination
from .step_canon import canonical_step
from ._common import UniqueNames, collect, materials_of, release_memory, resolve, solid_key

__all__ = ["export_step", "read_step", "SCHEMAS", "step_schema"]

#: User-facing schema names and the ``write.step.schema`` values OCCT expects for them.
SCHEMAS: dict[str, str] = {"AP214": "AP214IS", "AP242": "AP242DIS"}

Schema = Literal["AP214", "AP242"]

# Interface_Static is process-global: hold this lock from setting the parameters until the file is written.
_STATIC_LOCK = threading.RLock()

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


def _build_document(asm: Assembly):
    """An XCAF document holding ``asm``: one product per distinct solid, one assembly product per placed
    part or sub-assembly, a component per placement; every product and component name a unique identifier."""
    from OCP.TCollection import TCollection_HAsciiString
    from OCP.TopLoc import TopLoc_Location
    from OCP.XCAFDoc import XCAFDoc_ColorType, XCAFDoc_DocumentTool

    mats = materials_of(asm)
    protos = collect(asm)
    doc = _new_document()
    main = doc.Main()
    st = XCAFDoc_DocumentTool.ShapeTool_s(main)
    ct = XCAFDoc_DocumentTool.ColorTool_s(main)
    mt = XCAFDoc_DocumentTool.MaterialTool_s(main)
    names = UniqueNames()

    mat_labels = {}
    colors = {}
    for key, m in mats.items():
        mat_labels[key] = mt.AddMaterial(
            TCollection_HAsciiString(m.key), TCollection_HAsciiString(m.printer_material), float(m.density),
            TCollection_HAsciiString(_DENSITY_NAME), TCollection_HAsciiString(_DENSITY_TYPE),
        )
        colors[key] = _srgb_color(m.color)

    root = st.NewShape()
    _set_name(root, names(asm.name))
    designations: dict[str, str] = {}
    solid_labels = {}
    for key, body in protos.solids.items():
        shape = body.solid.wrapped
        bare = shape.Located(TopLoc_Location()) if not shape.Location().IsIdentity() else shape
        lab = st.AddShape(bare, False, False)
        solid_name = names(body.name)
        designations[solid_name] = body.material
        _set_name(lab, solid_name)
        ct.SetColor(lab, colors[body.material], XCAFDoc_ColorType.XCAFDoc_ColorSurf)
        mt.SetMaterial(lab, mat_labels[body.material])
        solid_labels[key] = lab

    def place(parent: Any, a: Assembly, world: Any) -> None:
        # Each placed part / sub-assembly gets its own product, at identity, and every body component
        # carries its location relative to the root: OCCT's writer maps located shapes to occurrences, so
        # a solid at the same local location in two products would lose one occurrence name.
        for inst in a.instances:
            lab = st.NewShape()  # one product per placement: readers key sub-assemblies on product names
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
_FORMATION_NAME = r"PRODUCT_DEFINITION_FORMATION(?:_WITH_SPECIFIED_SOURCE)?"
#: the three statements as OCCT writes them (``#id = NAME(``: a literal to search for, fast) and in any
#: Part 21 spacing (the fallback when the first finds fewer than expected)
_PATTERNS = {
    "occt": [re.compile(r" = PRODUCT\((" + _Q + ")"),
             re.compile(r" = " + _FORMATION_NAME + r"\(" + _Q + "," + _Q + r",#(\d+)"),
             re.compile(r" = PRODUCT_DEFINITION\(" + _Q + "," + _Q + r",#(\d+)")],
    "any": [re.compile(r"#(\d+)\s*=\s*PRODUCT\s*\(\s*(" + _Q + ")"),
            re.compile(r"#(\d+)\s*=\s*" + _FORMATION_NAME + r"\s*\(\s*" + _Q + r"\s*,\s*" + _Q + r"\s*,\s*#(\d+)"),
            re.compile(r"#(\d+)\s*=\s*PRODUCT_DEFINITION\s*\(\s*" + _Q + r"\s*,\s*" + _Q + r"\s*,\s*#(\d+)")],
}


def _statements_of(text: str, pattern: "re.Pattern[str]", spaced: bool) -> "Iterator[tuple[str, str]]":
    """(entity id, first group) of every match of ``pattern``; ``spaced`` patterns carry the id as their
    first group, the others start at `` = `` after it."""
    for m in pattern.finditer(text):
        if spaced:
            yield m.group(1), m.group(2)
            continue
        h = text.rfind("#", 0, m.start())
        ident = text[h + 1:m.start()]
        if h < 0 or not ident.isdigit():
            continue
        yield ident, m.group(1)


def _designations(text: str, designations: "dict[str, str]", last: int) -> list[str]:
    """``MATERIAL_DESIGNATION(<material key>, <product definition>)`` statements for every solid product
    of the written file ``text`` (the form AP214/AP242 readers look for, beside OCCT's XCAF material
    properties), in product definition order, numbered on from entity ``last``.

    They are added as text (the same statements ``AddWithRefs`` on the model wrote): through OCP each
    ``StepData_SelectType.SetValue`` and ``AddWithRefs`` cost about 1.5 ms, seconds on a large grid
    (issue 13)."""
    for kind in ("occt", "any"):
        product, formation, definition = (_statements_of(text, p, kind == "any") for p in _PATTERNS[kind])
        names = {i: q[1:-1].replace("''", "'") for i, q in product}
        of_product = {i: names.get(ref) for i, ref in formation}
        found = sorted((int(i), designations[of_product[ref]]) for i, ref in definition
                       if of_product.get(ref) in designations)
        if len(found) >= len(designations):
            break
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
    """Write the transferred model to ``tmp`` as OCCT writes it (separate so tests can inject a failure)."""
    from OCP.IFSelect import IFSelect_ReturnStatus

    status = writer.Write(os.fspath(tmp))
    if status != IFSelect_ReturnStatus.IFSelect_RetDone:
        raise ExportError(f"OCCT STEP writer returned {status.name}")


def _canonicalize(tmp: Path, designations: "dict[str, str]", last: int) -> None:
    """Rewrite ``tmp`` in canonical entity order, occurrence ids numbered in file order, with the
    solids' :func:`_designations` appended after its last entity (``last``)."""
    text = tmp.read_text(encoding="latin-1")
    extra = _designations(text, designations, last)
    if extra:
        end = text.rfind("ENDSEC;")
        if end < 0 or text.rfind("DATA;", 0, end) < 0:
            raise ExportError(f"OCCT wrote no DATA section to {tmp}")
        text = text[:end] + "".join(line + "\n" for line in extra) + text[end:]
    # occurrence ids come from a process-wide counter in OCCT: number them in (deterministic) file order
    counter = iter(range(1, 1 << 62))
    text = re.sub(r"NEXT_ASSEMBLY_USAGE_OCCURRENCE\('\d+'", lambda _m: f"NEXT_ASSEMBLY_USAGE_OCCURRENCE('{next(counter)}'", text)
    tmp.write_text(canonical_step(text), encoding="latin-1")


def export_step(obj: Any, path: "str | os.PathLike[str]", schema: Schema = "AP214", *,
                timestamp: "str | None" = None) -> Path:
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

    Raises :class:`~evocad.errors.ParameterError` for an unknown schema or time stamp and
    :class:`~evocad.errors.ExportError` (naming the path and the cause) if the file cannot be written,
    including when ``path``'s directory does not exist.
    """
    from OCP.Interface import Interface_Static
    from OCP.STEPCAFControl import STEPCAFControl_Controller, STEPCAFControl_Writer
    from OCP.STEPControl import STEPControl_StepModelType

    occt_schema = step_schema(schema)
    stamp = file_timestamp(timestamp)
    dest = check_destination(path)
    asm = resolve(obj)
    try:
        doc, designations = _build_document(asm)
    except EvocadError:
        raise
    except Exception as exc:  # OCCT failure while building the document
        raise ExportError(f"cannot write {dest}: building the STEP document failed: {exc}") from exc
    with _STATIC_LOCK, _quiet_occt():
        STEPCAFControl_Controller.Init_s()
        ok = Interface_Static.SetCVal_s("write.step.schema", occt_schema)
        ok &= Interface_Static.SetCVal_s("write.step.unit", "MM")
        ok &= Interface_Static.SetIVal_s("write.step.assembly", 1)  # always write assemblies as assemblies
        if not ok:
            raise ExportError(f"cannot write {dest}: OCCT rejected the STEP write parameters (schema {occt_schema})")
        writer = STEPCAFControl_Writer()
        writer.SetNameMode(True)
        writer.SetColorMode(True)
        writer.SetMaterialMode(True)
        writer.SetLayerMode(False)
        writer.SetPropsMode(False)
        with atomic_output(dest) as tmp:
            if not writer.Transfer(doc, STEPControl_StepModelType.STEPControl_AsIs):
                raise ExportError(f"cannot write {dest}: OCCT could not transfer the document to STEP")
            model = writer.ChangeWriter().Model()
            _, last = _fix_materials(model)
            _set_header(model, dest.name, asm.name, stamp)
            _write_file(writer, tmp)
            del model, writer, doc  # free OCCT's model (hundreds of MB on a large grid) before the text pass
            release_memory()
            _canonicalize(tmp, designations, last)
    return dest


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
