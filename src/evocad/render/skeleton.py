"""The skeleton of a layout (pure geometry): the segments, nodes, joint anchors and joint markers the
pictures draw, each end carried by one body, and the interpolation of the measured errors onto them."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__: list[str] = []


class Skeleton:
    """Segments and markers of a layout, each end given as (body index, point in that body's frame)."""

    def __init__(self, layout: Any):
        bodies = list(layout.bodies)
        index = {b.id: i for i, b in enumerate(bodies)}
        sb: list[tuple[int, int]] = []  # body index of each end
        sp: list[tuple[np.ndarray, np.ndarray]] = []  # local point of each end
        zero = np.zeros(3)

        def seg(i: int, p: np.ndarray, k: int, q: np.ndarray) -> None:
            sb.append((i, k))
            sp.append((np.asarray(p, float), np.asarray(q, float)))

        for i, b in enumerate(bodies):
            if b.kind == "bar" and b.length > 1e-9:
                seg(i, zero, i, np.array([b.length, 0.0, 0.0]))
        mb: list[tuple[int, int]] = []
        mp: list[tuple[np.ndarray, np.ndarray]] = []
        mk: list[str] = []
        ab: list[int] = []
        ap: list[np.ndarray] = []
        for j in layout.joints:
            ia, ib = index[j.a], index[j.b]
            pa = np.asarray(j.anchor_a, float)[:3, 3]
            pb = np.asarray(j.anchor_b, float)[:3, 3]
            for i, p in ((ia, pa), (ib, pb)):  # arms: body centre (or bar axis) out to the anchor
                b = bodies[i]
                if b.kind == "bar":
                    x = min(max(float(p[0]), 0.0), b.length)
                    base = np.array([x, 0.0, 0.0])
                else:
                    base = zero
                if np.linalg.norm(p - base) > 1e-9:
                    seg(i, base, i, p)
            seg(ia, pa, ib, pb)
            ab.extend([ia, ib])
            ap.extend([pa, pb])
            if j.primitive is not None and j.kind in ("fold", "stretch"):
                mb.append((ia, ib))
                mp.append((pa, pb))
                mk.append(j.kind)
        self.seg_body = np.array(sb, int).reshape(-1, 2)
        self.seg_local = np.array(sp, float).reshape(-1, 2, 3)
        self.node_index = np.array([i for i, b in enumerate(bodies) if b.kind in ("node", "elbow")], int)
        self.mark_body = np.array(mb, int).reshape(-1, 2)
        self.mark_local = np.array(mp, float).reshape(-1, 2, 3)
        self.mark_kind = np.array(mk, dtype=object)
        self.anchor_body = np.array(ab, int)
        self.anchor_local = np.array(ap, float).reshape(-1, 3)

    @staticmethod
    def _place(poses: np.ndarray, body: np.ndarray, local: np.ndarray) -> np.ndarray:
        m = poses[body]  # (..., 4, 4)
        return np.einsum("...ij,...j->...i", m[..., :3, :3], local) + m[..., :3, 3]

    def segments(self, poses: np.ndarray) -> np.ndarray:
        """(S, 2, 3) world end points for one frame's poses (B, 4, 4)."""
        return self._place(poses, self.seg_body, self.seg_local)

    def nodes(self, poses: np.ndarray) -> np.ndarray:
        return poses[self.node_index, :3, 3] if len(self.node_index) else np.zeros((0, 3))

    def anchors(self, poses: np.ndarray) -> np.ndarray:
        """(A, 3) joint anchor points (both ends of every joint)."""
        if not len(self.anchor_body):
            return np.zeros((0, 3))
        return self._place(poses, self.anchor_body, self.anchor_local)

    def markers(self, poses: np.ndarray) -> np.ndarray:
        """(M, 2, 3) the two anchor points of every fold / stretch joint."""
        if not len(self.mark_body):
            return np.zeros((0, 2, 3))
        return self._place(poses, self.mark_body, self.mark_local)


class _Interpolator:
    """Inverse-distance weights from the measured points to query points (fixed over the frames)."""

    def __init__(self, points: np.ndarray, queries: np.ndarray, k: int = 3):
        from scipy.spatial import cKDTree

        p = np.asarray(points, float).reshape(-1, 3)
        q = np.asarray(queries, float).reshape(-1, 3)
        if len(p) == 0 or len(q) == 0:
            self.idx = np.zeros((len(q), 1), int)
            self.w = np.zeros((len(q), 1))
            return
        k = max(1, min(k, len(p)))
        d, idx = cKDTree(p).query(q, k=k)
        d = np.asarray(d, float).reshape(len(q), k)
        idx = np.asarray(idx, int).reshape(len(q), k)
        w = 1.0 / (d * d + 1e-9)
        self.idx = idx
        self.w = w / w.sum(axis=1, keepdims=True)

    def __call__(self, values: np.ndarray) -> np.ndarray:
        v = np.asarray(values, float)
        if v.size == 0:
            return np.zeros(len(self.idx))
        return (v[self.idx] * self.w).sum(axis=1)
