"""Reading PrusaSlicer G-code back for tests: tool changes and the extents of each tool's extrusions."""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

_SKIP_TYPES = ("Wipe tower", "Skirt/Brim", "Skirt", "Brim")
_WORD = re.compile(r"([XYZE])(-?\d*\.?\d+)")


@dataclass
class ToolExtents:
    """Extrusion moves of one tool: count and the box (mm) the extruded paths cover, widths included."""

    moves: int = 0
    lo: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    hi: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))


def tool_changes(text: str) -> dict[str, int]:
    """How often each tool is selected (``T0``, ``T1`` lines)."""
    out: dict[str, int] = {}
    for m in re.finditer(r"^(T\d+)\b", text, flags=re.M):
        out[m.group(1)] = out.get(m.group(1), 0) + 1
    return out


def extrusion_extents(text: str) -> dict[int, ToolExtents]:
    """Per tool, the extents of the part's extrusions (wipe tower, skirt and brim left out).

    Assumes relative extrusion (``M83``).  Each move that extrudes (E > 0 with X or Y) adds its start
    and end points, grown by half the current ``;WIDTH:`` in x and y; z is the layer top.
    """
    tool, width, kind = 0, 0.45, ""
    pos = np.zeros(3)
    res: dict[int, ToolExtents] = {}
    for line in text.splitlines():
        if line.startswith(";TYPE:"):
            kind = line[6:].strip()
            continue
        if line.startswith(";WIDTH:"):
            width = float(line[7:])
            continue
        if line[:1] == "T" and line[1:2].isdigit():
            tool = int(line[1:].split()[0])
            continue
        if not (line.startswith("G1 ") or line.startswith("G0 ")):
            continue
        words = dict((k, float(v)) for k, v in _WORD.findall(line.split(";", 1)[0]))
        new = pos.copy()
        for i, k in enumerate("XYZ"):
            if k in words:
                new[i] = words[k]
        if words.get("E", 0.0) > 0 and ("X" in words or "Y" in words) and kind not in _SKIP_TYPES:
            ext = res.setdefault(tool, ToolExtents())
            ext.moves += 1
            grow = np.array([width / 2, width / 2, 0.0])
            for p in (pos, new):
                ext.lo = np.minimum(ext.lo, p - grow)
                ext.hi = np.maximum(ext.hi, p + grow)
        pos = new
    return res
