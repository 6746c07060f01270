"""STEP canonical order (evocad.export.step_canon): the colour blocks OCCT numbers by memory address are
put in one order whatever order they came in; files of another structure take the general Merkle path."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from evocad import Assembly, FoldJoint, RingStretch
from evocad.export import export_step, read_step
from evocad.export import step_canon
from evocad.export.step_canon import _MDGPR, _statements, canonical_step, merkle_canonical

_REF = re.compile(r"'(?:[^']|'')*'|#(\d+)")


@pytest.fixture(scope="module")
def step_text(tmp_path_factory) -> str:
    from build123d import Location

    asm = Assembly("canon")
    for i, prim in enumerate([FoldJoint.for_angle(120), RingStretch.for_extension(8), FoldJoint.for_angle(100)]):
        asm.add(prim.prototype(), Location((20.0 * i, 0.0, 0.0)), f"p{i}")
    path = tmp_path_factory.mktemp("canon") / "canon.step"
    export_step(asm, path, timestamp="2026-01-01T00:00:00")
    return path.read_text(encoding="latin-1")


def _blocks(text: str) -> tuple[int, list[list[int]], list[int], dict[int, str]]:
    """(first id of the colour region, the blocks' ids, the ids after them, every region rhs)."""
    first = _MDGPR.search(text)
    end = text.rfind("ENDSEC;")
    ids, rhs = _statements(text[first.start() + 1:end])
    table = dict(zip(ids, rhs))
    heads = [k for k in ids if table[k].startswith("MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION(")]
    tail_start = next(k for k in ids if k > heads[-1] and not table[k].startswith(
        ("STYLED_ITEM", "PRESENTATION_STYLE", "SURFACE_", "FILL_AREA", "COLOUR_RGB")))
    blocks = [list(range(a, b)) for a, b in zip(heads, heads[1:] + [tail_start])]
    return ids[0], blocks, [k for k in ids if k >= tail_start], table


def _permuted(text: str) -> str:
    """``text`` with its colour blocks written in reverse order (what another process's addresses give)."""
    lo, blocks, tail, table = _blocks(text)
    order = [k for b in reversed(blocks) for k in b]
    new = {old: lo + i for i, old in enumerate(order)}
    sub = lambda t: f"#{new[int(t.group(1))]}" if t.group(1) and int(t.group(1)) in new else t.group(0)  # noqa: E731
    body = "".join(f"#{new[k]} = {_REF.sub(sub, table[k])};\n" for k in order)
    body += "".join(f"#{k} = {table[k]};\n" for k in tail)
    first = _MDGPR.search(text)
    return text[:first.start() + 1] + body + text[text.rfind("ENDSEC;"):]


def test_evocad_output_takes_the_fast_path_and_is_canonical(step_text: str) -> None:
    assert step_canon._style_blocks(step_text) is not None
    assert canonical_step(step_text) == step_text
    _, blocks, _, _ = _blocks(step_text)
    assert len(blocks) >= 3


def test_block_order_does_not_change_the_result(step_text: str, tmp_path: Path) -> None:
    shuffled = _permuted(step_text)
    assert shuffled != step_text
    assert canonical_step(shuffled) == step_text
    # and the shuffled file is the same model: OCCT reads the same solids, colours and materials
    (tmp_path / "a.step").write_text(step_text, encoding="latin-1")
    (tmp_path / "b.step").write_text(shuffled, encoding="latin-1")
    key = lambda r: (r["path"], r["material"], r["color"], round(r["volume"], 6))  # noqa: E731
    assert sorted(map(key, read_step(tmp_path / "a.step"))) == sorted(map(key, read_step(tmp_path / "b.step")))


def test_other_structures_fall_back_to_the_merkle_order(step_text: str) -> None:
    lo, blocks, tail, table = _blocks(step_text)
    # something after the blocks refers into one of them: the fast path's check fails
    extra = f"#{tail[-1] + 1} = DRAUGHTING_MODEL('',(#{blocks[0][1]}),#{lo - 1});\n"
    end = step_text.rfind("ENDSEC;")
    odd = step_text[:end] + extra + step_text[end:]
    assert step_canon._style_blocks(odd) is None
    assert canonical_step(odd) == merkle_canonical(odd)
    assert merkle_canonical(merkle_canonical(odd)) == merkle_canonical(odd)


def test_references_into_the_colour_blocks_are_found():
    from evocad.export.step_canon import _refers_into

    assert _refers_into(["12", "", "40"], 40, 45) and _refers_into(["44"], 40, 45)
    assert not _refers_into(["39", "", "45", "7"], 40, 45)
    assert not _refers_into([], 40, 45) and not _refers_into(["", ""], 40, 45)
