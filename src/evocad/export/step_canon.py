"""Canonical entity order for STEP files, so that the same model always gives the same bytes.

OCCT's writer numbers the colour presentation of the solids in an order that depends on memory
addresses, which changes from run to run; everything else it writes in an order fixed by the document.
Each solid's colour is one self-contained block at the end of the DATA section: a
``MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION`` (nothing refers to it) followed by its
``STYLED_ITEM`` and the style chain down to the ``COLOUR_RGB``, all referring only into the block or to
the (deterministically numbered) geometry and contexts before it.

:func:`canonical_step` (the fast path) checks that structure - contiguous blocks, no reference into a
block from outside it - and sorts the blocks by their content (internal references made relative,
external ones kept), renumbering only them: a few thousand entities instead of the whole file.  Where the
check fails (another writer version, another layout) it falls back to :func:`merkle_canonical`: every
entity gets a content hash that includes the hashes of the entities it refers to (a Merkle hash,
independent of numbering); the entities are then written depth first (children before parents, in
argument order) starting from the entities nothing refers to, ordered by type name and hash.  Either way
the result references exactly the same graph, so any reader sees the same model.

The fast path reads the geometry before the blocks (nearly all of the file) a span at a time
(:func:`statement_spans`) and returns the file as pieces (:func:`canonical_pieces`), so that it holds no
second copy of the text (30x30 grid, a 23 MB OCCT file: with :mod:`evocad.export.step` reading the pieces
where they are, its text pass +146 -> +75 MiB over the memory it starts with, the same bytes).
"""

from __future__ import annotations

import hashlib
import re
from typing import Iterator

__all__ = ["canonical_pieces", "canonical_step", "merkle_canonical", "statement_spans"]

_TOKEN = re.compile(r"'(?:[^']|'')*'|#(\d+)")
#: a statement ``#id = rhs;``: the rhs is runs of characters other than quote and ';' or quoted strings
_STMT = re.compile(r"\s*#(\d+)\s*=\s*((?:[^';]+|'(?:[^']|'')*')*);", re.S)
#: text / quoted string / reference pieces of a right-hand side
_PIECES = re.compile(r"('(?:[^']|'')*')|#(\d+)")
#: a line break and the indentation of the continuation line after it (how OCCT wraps long entities)
_WRAP = re.compile(r"\n[ \t]+")
#: about how many characters :func:`statement_spans` puts in a span
_SPAN = 1 << 20


def statement_spans(text: str, start: int, stop: int) -> Iterator[tuple[int, int]]:
    """Consecutive spans ``(a, b)`` covering ``text[start:stop]``, each of about ``_SPAN`` characters and
    ending after a statement: after a ``;`` and line break that a ``#`` follows, outside quoted strings
    (an even number of quotes from ``start``, which must be outside one; a file whose quotes do not pair
    up is one span from there).  No quoted string, reference, statement or line break with its
    indentation straddles two spans, so a pass over the spans reads what a pass over the whole text
    reads, with a span's worth of text and matches at a time."""
    a = start
    while a < stop:
        b, quotes = a, 0
        while True:
            end = text.find(";\n#", max(b, a + _SPAN), stop)
            if end < 0:
                b = stop
                break
            quotes += text.count("'", b, end)
            b = end + 2
            if quotes % 2 == 0:
                break
        yield a, b
        a = b


def _statements(body: str) -> tuple[list[int], list[str]]:
    """Ids and right-hand sides (newlines and the indentation after them removed) of a DATA section."""
    flat = re.sub(r"\n\s*", "", body)
    ids: list[int] = []
    rhs: list[str] = []
    pos = 0
    for m in _STMT.finditer(flat):
        if m.start() != pos and flat[pos:m.start()].strip():
            raise ValueError(f"unexpected statement in the DATA section: {flat[pos:m.start()].strip()[:60]!r}")
        ids.append(int(m.group(1)))
        rhs.append(m.group(2).strip())
        pos = m.end()
    rest = flat[pos:].strip()
    if rest:
        if ";" in rest:
            raise ValueError(f"unexpected statement in the DATA section: {rest[:60]!r}")
        raise ValueError("unterminated entity in the DATA section")
    return ids, rhs


def merkle_canonical(text: str) -> str:
    """``text`` (a STEP Part 21 file) with its whole DATA section renumbered canonically by content hashes
    (see the module docs; the general method, used when :func:`canonical_step`'s fast path does not apply)."""
    m = re.search(r"\nDATA;\n", text)
    end = text.rfind("ENDSEC;")
    if m is None or end < m.end():
        return text
    ids, rhs_list = _statements(text[m.end():end])
    pos = {k: i for i, k in enumerate(ids)}
    n = len(ids)
    # pieces[i]: split of rhs i into [text, quoted, ref, text, quoted, ref, ..., text]
    pieces = [_PIECES.split(r) for r in rhs_list]
    refs: list[list[int]] = []
    for p in pieces:
        refs.append([pos.get(int(x), -1 - int(x)) for x in p[2::3] if x is not None])

    # post-order (children first, argument order) from every entity in file order, cycles cut
    state = bytearray(n)  # 0 new, 1 on the stack, 2 done
    digest: list[str] = [""] * n
    sha1 = hashlib.sha1

    def finish(e: int) -> None:
        p = pieces[e]
        if len(p) == 1:
            s = p[0]
        else:
            out = [p[0]]
            for j in range(1, len(p), 3):
                q, r = p[j], p[j + 1]
                if q is not None:
                    out.append(q)
                else:
                    c = pos.get(int(r))
                    out.append("#" + digest[c] if c is not None and state[c] == 2 else "#" + r)
                out.append(p[j + 2])
            s = "".join(out)
        digest[e] = sha1(s.encode("utf-8")).hexdigest()[:16]
        state[e] = 2

    for k in range(n):
        if state[k]:
            continue
        state[k] = 1
        stack = [(k, 0)]
        while stack:
            e, i = stack[-1]
            rs = refs[e]
            while i < len(rs) and (rs[i] < 0 or state[rs[i]]):
                i += 1
            if i < len(rs):
                stack[-1] = (e, i + 1)
                c = rs[i]
                state[c] = 1
                stack.append((c, 0))
            else:
                stack.pop()
                finish(e)
    return _renumber(text, m.end(), end, ids, rhs_list, refs, digest)


def _renumber(text: str, start: int, end: int, ids: list[int], rhs_list: list[str], refs: list[list[int]],
              digest: list[str]) -> str:
    n = len(ids)
    referenced = bytearray(n)
    for rs in refs:
        for c in rs:
            if c >= 0:
                referenced[c] = 1
    roots = sorted((k for k in range(n) if not referenced[k]), key=lambda k: (rhs_list[k].split("(", 1)[0], digest[k]))
    order = [0] * n  # new number (1-based) of each entity, 0 not yet placed
    seq: list[int] = []
    for root in roots:
        stack = [(root, False)]
        while stack:
            e, done = stack.pop()
            if order[e]:
                continue
            if done:
                seq.append(e)
                order[e] = len(seq)
                continue
            stack.append((e, True))
            for c in reversed(refs[e]):
                if c >= 0 and not order[c]:
                    stack.append((c, False))
    new_id = {str(ids[k]): str(order[k]) for k in range(n) if order[k]}
    lines = _TOKEN.sub(lambda t: "#" + new_id[t.group(1)] if t.group(1) and t.group(1) in new_id else t.group(0),
                       "".join(f"{rhs_list[e]};\n" for e in seq))
    out = [f"#{i + 1} = {line}" for i, line in enumerate(lines.splitlines(keepends=True))]
    return text[:start] + "".join(out) + text[end:]


_MDGPR = re.compile(r"\n#(\d+)\s*=\s*MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION\(")


def _refs(rhs: str) -> list[int]:
    return [int(x) for x in _TOKEN.findall(rhs) if x]


def _refers_into(text: str, start: int, stop: int, lo: int, hi: int) -> bool:
    """Whether a reference in ``text[start:stop]`` (outside quoted strings, as ``_TOKEN`` reads them) is
    one of ``lo .. hi - 1``: vectorized, a :func:`statement_spans` span at a time (the head of the 30x30
    grid's file has millions of references: as one list of strings they held 83 MiB)."""
    import numpy as np

    for a, b in statement_spans(text, start, stop):
        # the ids, and '' for each quoted string: just one more space
        v = np.fromstring(" ".join(_TOKEN.findall(text, a, b)), dtype=np.int64, sep=" ")
        if np.any((v >= lo) & (v < hi)):
            return True
    return False


def _unwrapped(text: str, start: int, stop: int) -> list[str]:
    """``text[start:stop]`` with its line breaks and continuation indentation removed (one entity per
    line), in :func:`statement_spans` pieces: ``re.sub`` over the whole of it holds every line of it as
    a string of its own until it joins them."""
    return [_WRAP.sub("", text[a:b]) for a, b in statement_spans(text, start, stop)]


def _style_blocks(text: str) -> "list[str] | None":
    """The fast path of :func:`canonical_step` as :func:`canonical_pieces`; None if the file does not
    have the expected structure."""
    m = re.search(r"\nDATA;\n", text)
    end = text.rfind("ENDSEC;")
    if m is None or end < m.end():
        return [text]
    first = _MDGPR.search(text, m.end() - 1, end)
    if first is None:
        # no colours: nothing is numbered by address; one entity per line (see below)
        return [text[:m.end()], *_unwrapped(text, m.end(), end), text[end:]]
    cut = first.start() + 1
    try:
        ids, rhs = _statements(text[cut:end])
    except ValueError:
        return None
    lo = ids[0]
    if ids != list(range(lo, lo + len(ids))):
        return None
    heads = [i for i, r in enumerate(rhs) if r.startswith("MECHANICAL_DESIGN_GEOMETRIC_PRESENTATION_REPRESENTATION(")]
    # the last block: the closure of its head inside the region
    last = heads[-1]
    reach, stack = {last}, [last]
    while stack:
        for c in _refs(rhs[stack.pop()]):
            i = c - lo
            if i > last and i < len(ids) and i not in reach:
                reach.add(i)
                stack.append(i)
    stop = max(reach) + 1
    if reach != set(range(last, stop)):
        return None
    bounds = list(zip(heads, heads[1:] + [stop]))
    hi = lo + stop  # block ids: lo .. hi - 1
    owner = [0] * stop
    for k, (a, b) in enumerate(bounds):
        owner[a:b] = [k] * (b - a)
    refs = [_refs(rhs[i]) for i in range(stop)]
    shared = {c - lo for i in range(stop) for c in refs[i] if lo <= c < hi and owner[c - lo] != owner[i]}
    for j in shared:  # shared entities (the colours) must be leaves of the region, and distinct
        if any(lo <= c < hi for c in refs[j]):
            return None
    if len({rhs[j] for j in shared}) != len(shared):
        return None
    blocks = []
    for a, b in bounds:
        own = [i for i in range(a, b) if i not in shared]
        rel = {lo + i: k for k, i in enumerate(own)}

        def mark(t: "re.Match[str]") -> str:
            if not t.group(1):
                return t.group(0)
            c = int(t.group(1))
            return f"@{rel[c]}" if c in rel else (f"${rhs[c - lo]}" if lo <= c < hi else t.group(0))

        blocks.append(([_TOKEN.sub(mark, rhs[i]) for i in own], own))
    for i in range(stop, len(ids)):  # what follows the blocks must not refer into them
        if any(lo <= c < hi for c in _refs(rhs[i])):
            return None
    if _refers_into(text, m.end(), cut, lo, hi):
        return None
    blocks.sort(key=lambda blk: blk[0])
    order = sorted(shared, key=lambda j: rhs[j]) + [i for _key, own in blocks for i in own]
    new_id = {lo + i: lo + k for k, i in enumerate(order)}
    sub = lambda t: f"#{new_id[int(t.group(1))]}" if t.group(1) and int(t.group(1)) in new_id else t.group(0)  # noqa: E731
    out = [f"#{new_id[lo + i]} = {_TOKEN.sub(sub, rhs[i])};\n" for i in order]
    tail = [f"#{ids[i]} = {rhs[i]};\n" for i in range(stop, len(ids))]
    # OCCT wraps long entities at a column that depends on the numbers it wrote before (not on this file):
    # one entity per line, as the blocks are written, so the bytes do not depend on the process either
    return [text[:m.end()], *_unwrapped(text, m.end(), cut), "".join(out), "".join(tail), text[end:]]


def canonical_pieces(text: str) -> list[str]:
    """:func:`canonical_step` of ``text`` as pieces that join to it, the last one holding its last
    ``ENDSEC;``: on the fast path the header, the geometry in spans, the sorted blocks, what follows
    them and the end of the file, so that a caller writing them one by one holds no joined copy."""
    fast = _style_blocks(text)
    return fast if fast is not None else [merkle_canonical(text)]


def canonical_step(text: str) -> str:
    """``text`` (a STEP Part 21 file) with its DATA section in canonical order (see the module docs)."""
    return "".join(canonical_pieces(text))
