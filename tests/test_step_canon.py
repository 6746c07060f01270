"""STEP canonical order (evocad.export.step_canon): the colour blocks OCCT numbers by memory address are
put in one order whatever order they came in; files of another structure take the general Merkle path."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from evocad import Assembly, FoldJoint, RingStretch
from evocad.export import export_step, read_step
from evocad.export import step_canon
from evocad.export.step_canon import (_MDGPR, _TOKEN, _statements, canonical_pieces, canonical_step,
                                      merkle_canonical, statement_spans)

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


#: statements whose quoted strings hold what looks like a statement end, references and quotes
_TRICKY = ("DATA;\n#1 = PRODUCT('a;\n#41 = X(#41);','it''s',(#2));\n#2 = Y('',#3,\n  #4);\n"
           "#3 = Z('q;\n#42',(#40,#5));\n#4 = W('''',#12345);\n#5 = V(#44);\n")


def _whole_text_refers_into(text: str, start: int, stop: int, lo: int, hi: int) -> bool:
    """The reading of the whole text at once, which the spans must agree with."""
    return any(lo <= int(x) < hi for x in _TOKEN.findall(text, start, stop) if x)


@pytest.mark.parametrize("span", [1, 2, 7, 20, 1 << 20])
def test_statement_spans_split_outside_quoted_strings(span: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """Spans end only after a statement, outside quoted strings (the ';', line break and '#' inside the
    strings are no end), and cover the text: the references read span by span are the whole text's."""
    monkeypatch.setattr(step_canon, "_SPAN", span)
    spans = list(statement_spans(_TRICKY, 6, len(_TRICKY)))
    assert spans[0][0] == 6 and spans[-1][1] == len(_TRICKY)
    assert all(b == c for (_, b), (c, _) in zip(spans, spans[1:]))
    for _, b in spans[:-1]:
        assert _TRICKY[b - 2:b + 1] == ";\n#" and _TRICKY[6:b].count("'") % 2 == 0
    if span <= 7:
        assert len(spans) == 5  # one statement each, #1 to #5
    assert [t for a, b in spans for t in _TOKEN.findall(_TRICKY, a, b)] == _TOKEN.findall(_TRICKY, 6, len(_TRICKY))
    # quotes that stop pairing up (at #6): one span from before there to the end
    odd = _TRICKY + "#6 = U('x);\n#7 = T(#40);\n#8 = S(#6);\n"
    last = list(statement_spans(odd, 6, len(odd)))[-1]
    assert last[1] == len(odd) and last[0] <= len(_TRICKY) and (span > 7 or last[0] == len(_TRICKY))


@pytest.mark.parametrize("span", [1, 3, 20, 1 << 20])
def test_references_into_the_colour_blocks_are_found(span: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """The same answer as reading the whole text at once: '#41' and '#42' inside quoted strings are no
    references, the real ones (#40, #44, #12345) are found in whichever span they are."""
    from evocad.export.step_canon import _refers_into

    monkeypatch.setattr(step_canon, "_SPAN", span)
    n = len(_TRICKY)
    for lo, hi in [(41, 44), (40, 41), (44, 45), (12345, 12346), (12344, 12345), (6, 12), (1, 2), (2, 6)]:
        assert _refers_into(_TRICKY, 6, n, lo, hi) == _whole_text_refers_into(_TRICKY, 6, n, lo, hi), (lo, hi)
    assert not _refers_into(_TRICKY, 6, n, 41, 44) and _refers_into(_TRICKY, 6, n, 44, 45)
    assert _refers_into(_TRICKY, 6, n, 12345, 12346) and not _refers_into(_TRICKY, 6, 6, 0, 1 << 40)


def test_canonical_pieces_in_small_spans_give_the_same_file(step_text: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Spans of a few hundred characters (hundreds of them in this file): the pieces still join to the
    canonical file, shuffled blocks or not, and the last one holds the end of the DATA section; OCCT's
    wrapped lines in a file without colour blocks are unwrapped span by span as in one pass."""
    shuffled = _permuted(step_text)
    monkeypatch.setattr(step_canon, "_SPAN", 300)
    pieces = canonical_pieces(shuffled)
    assert len(pieces) > 50 and "".join(pieces) == step_text and pieces[-1].startswith("ENDSEC;")
    data = re.search(r"\nDATA;\n", step_text).end()
    wrapped = (step_text[:data] + step_text[data:_MDGPR.search(step_text).start() + 1].replace(",#", ",\n    #")
               + step_text[step_text.rfind("ENDSEC;"):])
    end = wrapped.rfind("ENDSEC;")
    whole = wrapped[:data] + re.sub(r"\n[ \t]+", "", wrapped[data:end]) + wrapped[end:]
    assert whole != wrapped and canonical_step(wrapped) == whole and "\n    #" not in whole
