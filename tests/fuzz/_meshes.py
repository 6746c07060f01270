"""Small mesh files for the fuzz corpus: a good height-field patch and the bad variants (written as
plain OBJ/STL text or bytes, so the bad values reach evocad exactly as given)."""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

__all__ = ["patch", "write_obj", "write_binary_stl", "nan_patch", "stacked_sheets", "fin_patch", "huge_stl_header"]


def patch(n: int = 8, size: float = 60.0, amp: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """A gentle bump z = amp exp(-r^2 / ...) over a size x size mm square, n x n quads, faces upward."""
    xs = np.linspace(-size / 2, size / 2, n + 1)
    X, Y = np.meshgrid(xs, xs)
    Z = amp * np.exp(-(X**2 + Y**2) / (size * size / 8))
    v = np.stack([X, Y, Z], -1).reshape(-1, 3)
    ids = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)
    a, b, c, d = ids[:-1, :-1], ids[:-1, 1:], ids[1:, 1:], ids[1:, :-1]
    f = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return v, f


def write_obj(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v.tolist()]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f.tolist()]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_binary_stl(path: Path, v: np.ndarray, f: np.ndarray) -> Path:
    tri = v[f].astype("<f4")
    rec = np.zeros(len(f), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
    rec["v"] = tri
    path.write_bytes(b"evocad fuzz".ljust(80, b" ") + struct.pack("<I", len(f)) + rec.tobytes())
    return path


def nan_patch(value: float = float("nan")) -> tuple[np.ndarray, np.ndarray]:
    v, f = patch()
    v = v.copy()
    v[7, 2] = value
    return v, f


def stacked_sheets(gap: float = 5.0) -> tuple[np.ndarray, np.ndarray]:
    """Two copies of the patch, one ``gap`` mm above the other (both face up)."""
    v, f = patch()
    return np.concatenate([v, v + [0.0, 0.0, gap]]), np.concatenate([f, f + len(v)])


def fin_patch() -> tuple[np.ndarray, np.ndarray]:
    """The patch plus one triangle standing on an interior edge, tilted so it still faces up: the edge
    then has three triangles."""
    v, f = patch()
    a, b = f[10][0], f[10][1]
    tip = (v[a] + v[b]) / 2 + [1.0, 3.0, 4.0]
    return np.concatenate([v, [tip]]), np.concatenate([f, [[a, b, len(v)]]])


def huge_stl_header(path: Path, faces: int) -> Path:
    """A binary STL that declares ``faces`` triangles and holds them (sparse zeros: cheap to write)."""
    with open(path, "wb") as fh:
        fh.write(b"evocad fuzz big".ljust(80, b" ") + struct.pack("<I", faces))
        fh.truncate(84 + 50 * faces)
    return path
