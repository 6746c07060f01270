"""The self-contained report page and the notebook views, checked in a real headless chromium: the page
loads with no console errors and no network request, and the canvas draws the model."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest

import evocad
from evocad import FoldJoint
from evocad.errors import ParameterError
from evocad.export import export_gltf
from evocad.export.html import notebook_html, report_html, write_report_html

from _browser import browser, needs_browser

BACKGROUND = np.array([245, 245, 245])  # the viewer's clear colour (0.96 grey)


def _tiny_png(path: Path) -> Path:
    import imageio.v3 as iio

    img = np.zeros((8, 8, 3), np.uint8)
    img[:, :, 0] = 200
    iio.imwrite(path, img)
    return path


def _open(page_html: str, tmp_path: Path) -> tuple[list[str], list[str], np.ndarray]:
    """Load the page from a file in chromium; returns (console errors, network requests, canvas pixels)."""
    import imageio.v3 as iio

    f = tmp_path / "page.html"
    f.write_text(page_html, encoding="utf-8")
    with browser() as b:
        page = b.new_page(viewport={"width": 1000, "height": 800})
        errors: list[str] = []
        requests: list[str] = []
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url) if not r.url.startswith(("file:", "data:")) else None)
        page.goto(f.as_uri())
        page.wait_for_function("() => [...document.querySelectorAll('canvas')].every(c => c.dataset.drawn)",
                               timeout=30000)
        png = page.locator("canvas").first.screenshot()
    return errors, requests, iio.imread(io.BytesIO(png))[:, :, :3]


def _model_pixels(img: np.ndarray) -> float:
    return float(np.mean(np.abs(img.astype(int) - BACKGROUND).sum(axis=2) > 30))


@pytest.mark.browser
def test_report_page_loads_and_draws_the_model(tmp_path: Path) -> None:
    needs_browser()
    from test_slicer import small_grid

    asm = small_grid()
    glb = export_gltf(asm, tmp_path / "grid2.glb")
    rep = {"name": "grid2", "feasible": True, "rms_mm": 0.123, "bodies": 45,
           "joints": [{"id": "j0", "angle_deg": 170.0}, {"id": "j1", "angle_deg": 165.5}],
           "files": {"grid2.step": 123456}}
    out = write_report_html(tmp_path / "grid2.report.html", [rep, {"kind": "simulation", "rms_mm": 0.5}],
                            images=[_tiny_png(tmp_path / "final.png")], glb=glb)
    text = out.read_text()
    assert "http://" not in text and "https://" not in text.replace("https://evocad", "")
    assert "<table>" in text and "j1" in text and "data:image/png;base64," in text
    errors, requests, img = _open(text, tmp_path)
    assert errors == [] and requests == []
    share = _model_pixels(img)
    assert share > 0.02, f"only {share:.1%} of the canvas shows the model"
    # both materials are visible: rigid (near black) and expanding (red)
    assert np.any((img[:, :, 0] > 150) & (img[:, :, 1] < 90))
    assert np.any(img.max(axis=2) < 80)


@pytest.mark.browser
def test_notebook_views_of_primitive_assembly_and_layout(tmp_path: Path) -> None:
    needs_browser()
    from evocad.design import load_design
    from evocad import solve_layout

    j = FoldJoint.for_angle(109, plane_rotation=30.0)
    lay = solve_layout(load_design({"name": "g1", "target": {"surface": "2*sin(2*pi*x/40)"},
                                    "grid": {"size": [10.0, 10.0], "cells": [1, 1]},
                                    "alignment": {"method": "length"}, "layout": {"stretch": "none"}}))
    views = [j._repr_html_(), evocad.as_assembly(j)._repr_mimebundle_()["text/html"], lay._repr_html_()]
    assert len({v.split('id="')[1].split('"')[0] for v in views}) == 3  # distinct element ids
    page = "<!DOCTYPE html><html><body>" + "".join(views) + "</body></html>"
    errors, requests, img = _open(page, tmp_path)
    assert errors == [] and requests == []
    assert _model_pixels(img) > 0.01


def test_report_refuses_bad_input(tmp_path: Path) -> None:
    with pytest.raises(ParameterError, match="reports"):
        report_html([])
    with pytest.raises(ParameterError, match="images"):
        write_report_html(tmp_path / "r.html", {"name": "x"}, images=[tmp_path / "a.bmp"])
    assert not (tmp_path / "r.html").exists()


def test_notebook_html_is_self_contained() -> None:
    h = notebook_html(FoldJoint.for_angle(109))
    assert "<canvas" in h and "evocadGlbView" in h and "http" not in h


def test_the_page_is_written_in_pieces_with_the_glb_base64_in_chunks(tmp_path: Path, monkeypatch) -> None:
    """The written page is the page as one string byte for byte, and the GLB's base64 (encoded a chunk
    at a time, here 6 bytes per chunk) decodes to the GLB; a bad image still leaves no file behind."""
    import base64
    import re

    from evocad.export import html as H

    monkeypatch.setattr(H, "_B64_CHUNK", 6)
    glb = bytes(range(256)) * 3 + b"\x00\x01"  # 770 bytes: not a multiple of the chunk or of 3
    reps = [{"name": "grid <1>", "rms_mm": 0.5}, {"kind": "simulation", "rms_mm": 0.25}]
    page = report_html(reps, glb=glb, images=[_tiny_png(tmp_path / "a.png")])
    out = write_report_html(tmp_path / "r.html", reps, glb=glb, images=[tmp_path / "a.png"])
    assert out.read_bytes() == page.encode("utf-8")
    b64 = re.search(r"evocadGlbView\(c,'([A-Za-z0-9+/=]*)'\)", page).group(1)
    assert base64.b64decode(b64) == glb and b64 == base64.b64encode(glb).decode("ascii")
    with pytest.raises(ParameterError, match="images"):
        write_report_html(tmp_path / "s.html", reps, glb=glb, images=[tmp_path / "b.bmp"])
    assert not (tmp_path / "s.html").exists()


@pytest.mark.parametrize("cuts", [(), (1,), (2, 3), (1, 2, 3, 4, 5, 6, 7), (5, 6, 400, 401, 769), (3, 300, 303)])
def test_the_glb_in_pieces_gives_the_page_of_the_glb_whole(tmp_path: Path, monkeypatch, cuts) -> None:
    """The GLB given as pieces (:func:`evocad.export.gltf.gltf_pieces`, as the build writes it) encodes to
    the same base64, and so the same page, wherever the pieces are cut: lengths not multiples of 3,
    empty pieces, bytes, bytearrays and memoryviews of arrays."""
    from evocad.export import html as H

    monkeypatch.setattr(H, "_B64_CHUNK", 6)
    glb = bytes(range(256)) * 3 + b"\x00\x01"
    edges = [0, *cuts, len(glb)]
    kinds = (bytes, bytearray, lambda b: memoryview(np.frombuffer(b, dtype=np.uint8)))
    pieces = [kinds[i % 3](glb[a:b]) for i, (a, b) in enumerate(zip(edges, edges[1:]))]
    reps = {"name": "grid", "rms_mm": 0.5}
    assert report_html(reps, glb=pieces) == report_html(reps, glb=glb) == report_html(reps, glb=iter(pieces))


def test_gltf_pieces_join_to_the_file(tmp_path: Path) -> None:
    """The GLB's pieces (headers, JSON, the vertex arrays) join to what gltf_bytes gives and export_gltf
    writes, a valid GLB whose nodes place every body."""
    from evocad.export.gltf import gltf_bytes, gltf_pieces, read_glb

    asm = evocad.as_assembly(FoldJoint.for_angle(120))
    pieces = list(gltf_pieces(asm))
    assert len(pieces) > 5  # not one copy of the file: headers, JSON pieces, one array per view
    data = b"".join(pieces)
    assert data == gltf_bytes(asm) == export_gltf(asm, tmp_path / "j.glb").read_bytes()
    js, blob = read_glb(tmp_path / "j.glb")
    assert len(js["nodes"]) == len(asm.bodies()) + 1 and len(blob) == js["buffers"][0]["byteLength"]
