"""Pages a person can open without a CAD program: the self-contained ``NAME.report.html`` and the
notebook view of primitives, assemblies and layouts.

Everything is embedded (data URIs for PNG/GIF, the GLB as base64 and evocad's own small WebGL viewer,
``glb_viewer.js`` beside this module): the page needs no network and no other file.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from pathlib import Path
from typing import Any, Iterable, Iterator, Mapping, Sequence

from ..errors import ExportError, ParameterError
from ._atomic import atomic_output, check_destination

__all__ = ["write_report_html", "report_html", "model_view_html", "viewer_script", "notebook_html"]

_CSS = """body{font:14px/1.45 system-ui,sans-serif;margin:24px;color:#222;max-width:1100px}
h1{font-size:22px}h2{font-size:17px;margin-top:28px;border-bottom:1px solid #ddd}
table{border-collapse:collapse;margin:8px 0}td,th{border:1px solid #ddd;padding:3px 8px;text-align:left;
vertical-align:top}th{background:#f3f3f3}td.num{text-align:right;font-variant-numeric:tabular-nums}
canvas.evocad-glb{width:100%;height:480px;border:1px solid #ddd;display:block;cursor:grab}
img{max-width:100%;border:1px solid #ddd}figure{margin:12px 0}figcaption{color:#666;font-size:12px}"""

_ROWS_MAX = 200  # longer tables are cut, saying how many rows were left out


def viewer_script() -> str:
    """The inline JavaScript of the GLB viewer (defines ``window.evocadGlbView(canvas, base64)``)."""
    return (Path(__file__).with_name("glb_viewer.js")).read_text(encoding="utf-8")


def _esc(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _cell(v: Any) -> str:
    if isinstance(v, bool) or v is None:
        return f"<td>{_esc(v)}</td>"
    if isinstance(v, (int, float)):
        text = f"{v:.6g}" if isinstance(v, float) and math.isfinite(v) else str(v)
        return f'<td class="num">{_esc(text)}</td>'
    if isinstance(v, (list, tuple)) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) and len(v) <= 6:
        return "<td>" + _esc(", ".join(f"{x:.6g}" if isinstance(x, float) else str(x) for x in v)) + "</td>"
    if isinstance(v, (dict, list, tuple)):
        text = json.dumps(v, default=str)
        return f"<td><code>{_esc(text[:300] + ('...' if len(text) > 300 else ''))}</code></td>"
    return f"<td>{_esc(v)}</td>"


def _table(rows: Sequence[Mapping[str, Any]]) -> str:
    cols: list[str] = []
    for r in rows[:_ROWS_MAX]:
        cols += [k for k in r if k not in cols]
    out = ["<table><tr>" + "".join(f"<th>{_esc(c)}</th>" for c in cols) + "</tr>"]
    for r in rows[:_ROWS_MAX]:
        out.append("<tr>" + "".join(_cell(r.get(c, "")) for c in cols) + "</tr>")
    out.append("</table>")
    if len(rows) > _ROWS_MAX:
        out.append(f"<p>{len(rows) - _ROWS_MAX} more rows not shown (see the JSON report).</p>")
    return "".join(out)


def _kv(d: Mapping[str, Any]) -> str:
    return "<table>" + "".join(f"<tr><th>{_esc(k)}</th>{_cell(v)}</tr>" for k, v in d.items()) + "</table>"


def _report_section(rep: Mapping[str, Any]) -> str:
    """Scalars as a summary table, then one table per list of records or nested mapping."""
    scalars = {k: v for k, v in rep.items() if not isinstance(v, (dict, list, tuple))
               or (isinstance(v, (list, tuple)) and len(v) <= 6 and all(isinstance(x, (int, float)) for x in v))}
    parts = [_kv(scalars)] if scalars else []
    for k, v in rep.items():
        if k in scalars:
            continue
        if isinstance(v, Mapping):
            parts.append(f"<h3>{_esc(k)}</h3>" + _kv(v))
        elif isinstance(v, (list, tuple)) and v and all(isinstance(r, Mapping) for r in v):
            parts.append(f"<h3>{_esc(k)}</h3>" + _table(list(v)))
        else:
            parts.append(f"<h3>{_esc(k)}</h3><table><tr>{_cell(v)}</tr></table>")
    return "".join(parts)


def _image(path: Path) -> str:
    kind = {".png": "image/png", ".gif": "image/gif", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}.get(path.suffix.lower())
    if kind is None:
        raise ParameterError("images", str(path), "must be .png, .gif or .jpg files")
    if not path.is_file():
        raise ExportError(f"cannot write the report: image {path} does not exist")
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<figure><img alt="{_esc(path.name)}" src="data:{kind};base64,{data}"><figcaption>{_esc(path.name)}</figcaption></figure>'


def model_view_html(glb: bytes, element_id: str = "evocad-glb", height: int = 480, script: bool = True) -> str:
    """A canvas that shows ``glb`` (GLB bytes) with the inline viewer; ``script=False`` leaves out the
    viewer code (when the page already holds it)."""
    return "".join(_model_view_pieces(glb, element_id, height, script))


#: GLB bytes base64-encoded at a time (a multiple of 3: the pieces join into the one encoding)
_B64_CHUNK = 3 << 18  # 768 KiB: 1 MB of text a piece


def _model_view_pieces(glb: Any, element_id: str, height: int, script: bool) -> Iterator[str]:
    """:func:`model_view_html` in pieces, the base64 of ``glb`` (bytes-like, or a sequence of bytes-like
    pieces that join to the file: :func:`evocad.export.gltf.gltf_pieces`) under 1 MB at a time (a big grid's
    GLB is tens of MB: whole, its base64 and the strings around it were the build's report-stage peak)."""
    eid = _esc(element_id)
    js = f"<script>{viewer_script()}</script>" if script else ""
    yield (f'<canvas class="evocad-glb" id="{eid}" style="height:{int(height)}px" width="800" height="{int(height)}">'
           f"</canvas>{js}<script>(function(){{var c=document.getElementById('{eid}');"
           f"try{{window.evocadGlbView(c,'")
    yield from _base64_pieces([glb] if isinstance(glb, (bytes, bytearray, memoryview)) else glb)
    yield "');}catch(e){c.insertAdjacentText('afterend','3D view failed: '+e.message);}})();</script>"


def _base64_pieces(pieces: Iterable[Any]) -> Iterator[str]:
    """The base64 of the bytes that ``pieces`` (bytes-like) join to, about :data:`_B64_CHUNK` bytes at a
    time: each run encoded is a multiple of 3 bytes long but the last, so the texts join to the encoding
    of the whole."""
    carry = b""
    for piece in pieces:
        data = memoryview(piece).cast("B")
        if carry:  # complete the carried bytes to a multiple of 3 first
            take = min(len(data), -len(carry) % 3 or 3)
            carry += bytes(data[:take])
            data = data[take:]
            if len(carry) % 3:
                continue
            yield base64.b64encode(carry).decode("ascii")
            carry = b""
        whole = len(data) - len(data) % 3
        for s in range(0, whole, _B64_CHUNK):
            yield base64.b64encode(data[s:min(s + _B64_CHUNK, whole)]).decode("ascii")
        carry = bytes(data[whole:])
    if carry:
        yield base64.b64encode(carry).decode("ascii")


def report_html(reports: "Mapping[str, Any] | Sequence[Mapping[str, Any]]", *, images: Iterable[Any] = (),
                glb: "Any | None" = None, title: str | None = None) -> str:
    """The report page as a string; see :func:`write_report_html`."""
    return "".join(_page_pieces(reports, images, glb, title))


def _page_pieces(reports: "Mapping[str, Any] | Sequence[Mapping[str, Any]]", images: Iterable[Any],
                 glb: "Any | None", title: str | None) -> Iterator[str]:
    """The report page in pieces (:func:`write_report_html` writes them as they come); the arguments are
    checked before the first piece."""
    reps = [reports] if isinstance(reports, Mapping) else list(reports)
    if not reps or not all(isinstance(r, Mapping) for r in reps):
        raise ParameterError("reports", type(reports).__name__, "must be a report dict or a non-empty list of them")
    name = title or str(reps[0].get("name") or reps[0].get("design") or "evocad report")
    data = None
    if glb is not None:
        if isinstance(glb, (str, os.PathLike)):
            data = Path(os.fspath(glb)).read_bytes()
        else:  # GLB bytes, or its pieces
            data = glb
    imgs = [Path(os.fspath(p)) for p in images]
    pictures = "<h2>Pictures</h2>" + "".join(_image(p) for p in imgs) if imgs else ""
    sections = []
    for i, r in enumerate(reps):
        heading = r.get("kind") or r.get("stage") or ("report" if len(reps) == 1 else f"report {i + 1}")
        sections.append(f"<h2>{_esc(heading)}</h2>" + _report_section(r))
    yield (f'<!DOCTYPE html><html lang="en"><head><meta charset="utf-8"><title>{_esc(name)}</title>'
           f'<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; img-src data:; '
           f'style-src \'unsafe-inline\'; script-src \'unsafe-inline\'">'
           f"<style>{_CSS}</style></head><body><h1>{_esc(name)}</h1>")
    if data is not None:
        yield "<h2>3D view</h2><p>Drag to orbit, wheel to zoom, double-click to refit.</p>"
        yield from _model_view_pieces(data, "evocad-glb", 480, True)
    yield pictures
    yield "".join(sections)
    yield "</body></html>\n"


def write_report_html(path: "str | os.PathLike[str]", reports: "Mapping[str, Any] | Sequence[Mapping[str, Any]]", *,
                      images: Iterable[Any] = (), glb: "Any | None" = None, title: str | None = None) -> Path:
    """Write a self-contained HTML report (no network, no other file): the summary and tables of each
    report dict (``evocad build``'s and ``simulate``'s JSON reports), the PNG/GIF ``images`` and, if
    ``glb`` (a path, GLB bytes, e.g. from :func:`evocad.export.export_gltf`, or the GLB's bytes-like pieces
    in order, e.g. from :func:`evocad.export.gltf.gltf_pieces`) is given, an interactive 3D view.  Written
    in pieces (the GLB's base64 under 1 MB at a time: no copy of the whole page);
    atomic.  Returns the path.  Raises ExportError / ParameterError naming what is wrong.
    """
    dest = check_destination(path)
    pieces = _page_pieces(reports, images, glb, title)
    first = next(pieces)  # the arguments are checked before the file is opened
    with atomic_output(dest) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(first)
        for piece in pieces:
            fh.write(piece)
    return dest


_VIEWS = iter(range(1, 1 << 62))


def notebook_html(obj: Any, height: int = 420) -> str:
    """The notebook view of a primitive, part, assembly or layout: a one-line summary and an interactive
    3D view of the flat part (a layout is built into its printable assembly first)."""
    import uuid

    from .gltf import gltf_bytes

    if hasattr(obj, "bodies") and hasattr(obj, "joints") and hasattr(obj, "profile") and not hasattr(obj, "part"):
        from ..assembly import build_assembly

        shown = build_assembly(obj)
        summary = f"layout {getattr(obj, 'name', '')}: {len(obj.bodies)} bodies, {len(obj.joints)} joints"
    else:
        from ..model import as_assembly

        shown = as_assembly(obj)
        c = shown.count()
        summary = f"{shown.name}: {c['bodies']} bodies, {c['distinct_solids']} distinct solids"
    eid = f"evocad-glb-{next(_VIEWS)}-{uuid.uuid4().hex[:8]}"
    return (f"<div><p style=\"font:13px system-ui,sans-serif\">{_esc(repr(obj))} &mdash; {_esc(summary)}</p>"
            + model_view_html(gltf_bytes(shown), eid, height) + "</div>")
