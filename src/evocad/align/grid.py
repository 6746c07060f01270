"""The result of a surface alignment (the flat grid itself, :class:`FlatGrid`, is part of the design:
:mod:`evocad.target`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..target import FlatGrid

__all__ = ["FlatGrid", "SurfaceAlignment"]


@dataclass
class SurfaceAlignment:
    """Target positions of the flat grid's nodes on the target surface."""

    grid: FlatGrid
    method: str
    domain: np.ndarray  # (ny+1, nx+1, 2) surface coordinates (x, y) of each node, mm
    points: np.ndarray  # (ny+1, nx+1, 3) target positions, mm
    normals: np.ndarray  # (ny+1, nx+1, 3) unit surface normals
    info: dict[str, Any] = field(default_factory=dict)

    def chords(self) -> np.ndarray:
        """Target chord length of every bar (same order as :meth:`FlatGrid.bars`)."""
        b = self.grid.bars()
        p = self.points
        return np.linalg.norm(p[b[:, 2], b[:, 3]] - p[b[:, 0], b[:, 1]], axis=1)

    def stretch(self) -> np.ndarray:
        """Target chord / flat length of every bar."""
        return self.chords() / self.grid.flat_lengths()

    def shear(self) -> np.ndarray:
        """Deviation from 90 degrees (deg) of the angle between the grid lines at every interior node."""
        p = self.points
        ny, nx = p.shape[0] - 1, p.shape[1] - 1
        out = []
        for j in range(ny + 1):
            for i in range(nx + 1):
                if 0 < i < nx and 0 < j < ny:
                    ex = p[j, i + 1] - p[j, i - 1]
                    ey = p[j + 1, i] - p[j - 1, i]
                    c = np.dot(ex, ey) / np.linalg.norm(ex) / np.linalg.norm(ey)
                    out.append(abs(90.0 - np.degrees(np.arccos(np.clip(c, -1, 1)))))
        return np.array(out)

    def summary(self) -> dict[str, Any]:
        s = self.stretch()
        sh = self.shear()
        return {
            "method": self.method,
            "stretch_min": float(s.min()),
            "stretch_max": float(s.max()),
            "shear_max_deg": float(sh.max()) if sh.size else 0.0,
            **{k: v for k, v in self.info.items() if isinstance(v, (int, float, str, bool))},
        }
