"""Canonical entity order for STEP files, so that the same model always gives the same bytes.

OCCT's writer numbers some entities (the presentation styles of the colours) in an order that depends on
memory addresses, which changes from run to run.  :func:`canonical_step` renumbers the DATA section
deterministically: every entity gets a content hash that includes the hashes of the entities it refers
to (a Merkle hash, independent of numbering); the entities are then written depth first (children
before parents, in argument order) starting from the entities nothing refers to, taken in their original
order where that order is already determined by content, else by hash.  The result references exactly
the same graph, so any reader sees the same model.
"""

from __future__ import annotations

import hashlib
import re

__all__ = ["canonical_step"]

_TOKEN = re.compile(r"'(?:[^']|'')*'|#(\d+)")
_HEAD = re.compile(r"\s*#(\d+)\s*=\s*", re.S)


def _split_entities(data: str) -> list[str]:
    """The statements of a DATA section (each ending before its ';'), quotes respected."""
    out, start, i, n = [], 0, 0, len(data)
    while i < n:
        c = data[i]
        if c == "'":
            j = data.find("'", i + 1)
            while j != -1 and j + 1 < n and data[j + 1] == "'":
                j = data.find("'", j + 2)
            i = n if j == -1 else j + 1
            continue
        if c == ";":
            out.append(data[start:i])
            start = i + 1
        i += 1
    if data[start:].strip():
        raise ValueError("unterminated entity in the DATA section")
    return out


def canonical_step(text: str) -> str:
    """``text`` (a STEP Part 21 file) with its DATA section renumbered canonically (see module docs)."""
    m = re.search(r"\nDATA;\n", text)
    end = text.rfind("ENDSEC;")
    if m is None or end < m.end():
        return text
    body = text[m.end():end]
    ids: list[int] = []
    rhs: dict[int, str] = {}
    refs: dict[int, list[int]] = {}
    for stmt in _split_entities(body):
        h = _HEAD.match(stmt)
        if h is None:
            if stmt.strip():
                raise ValueError(f"unexpected statement in the DATA section: {stmt.strip()[:60]!r}")
            continue
        k = int(h.group(1))
        r = re.sub(r"\n\s*", "", stmt[h.end():]).strip()
        ids.append(k)
        rhs[k] = r
        refs[k] = [int(t.group(1)) for t in _TOKEN.finditer(r) if t.group(1)]

    digest: dict[int, str] = {}

    def dig(k: int) -> str:
        stack = [k]
        active = {k}
        while stack:
            e = stack[-1]
            if e in digest:
                stack.pop()
                active.discard(e)
                continue
            todo = [c for c in refs[e] if c not in digest and c in rhs and c not in active]  # no cycles
            active.update(todo)
            if todo:
                stack.extend(todo)
                continue
            s = _TOKEN.sub(lambda t: "#" + digest[int(t.group(1))] if t.group(1) and int(t.group(1)) in digest
                           else t.group(0), rhs[e])
            digest[e] = hashlib.sha1(s.encode("utf-8")).hexdigest()[:16]
            stack.pop()
            active.discard(e)
        return digest[k]

    for k in ids:
        dig(k)
    referenced = {c for k in ids for c in refs[k]}
    roots = sorted((k for k in ids if k not in referenced), key=lambda k: (rhs[k].split("(", 1)[0], digest[k]))
    order: dict[int, int] = {}

    def visit(root: int) -> None:
        stack = [(root, False)]
        while stack:
            e, done = stack.pop()
            if e in order:
                continue
            if done:
                order[e] = len(order) + 1
                continue
            stack.append((e, True))
            for c in reversed(refs[e]):
                if c not in order and c in rhs:
                    stack.append((c, False))

    for r in roots:
        visit(r)
    lines = []
    for old in sorted(order, key=order.get):
        r = _TOKEN.sub(lambda t: f"#{order[int(t.group(1))]}" if t.group(1) else t.group(0), rhs[old])
        lines.append(f"#{order[old]} = {r};\n")
    return text[:m.end()] + "".join(lines) + text[end:]
