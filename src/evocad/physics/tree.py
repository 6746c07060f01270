"""Forward kinematics over a joint tree: a traversal plan and a level-by-level vectorized walk.

Bodies are numbered ``0..n-1``; joint ``k`` goes from body ``a[k]`` (anchor frame ``A_k``) to body ``b[k]``
(anchor frame ``B_k``) and obeys ``W_b B_k = W_a A_k X_k``.  A plan is a spanning tree of that graph grown
from a root body, taking joints in a preferred order; bodies the root cannot reach are left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = ["TreePlan", "tree_plan", "joint_steps", "walk"]


@dataclass(frozen=True)
class TreePlan:
    """Spanning-tree traversal: entry ``i`` places body ``dst[i]`` from ``src[i]`` through joint
    ``joint[i]``, ``forward[i]`` when the joint runs ``src -> dst``; ``level[i]`` is ``dst``'s depth."""

    root: int
    n_bodies: int
    joint: np.ndarray
    src: np.ndarray
    dst: np.ndarray
    forward: np.ndarray
    level: np.ndarray

    @property
    def placed(self) -> np.ndarray:
        """Indices of the bodies the plan reaches (the root first)."""
        return np.concatenate([[self.root], self.dst]).astype(int)


def tree_plan(a: Sequence[int], b: Sequence[int], root: int, n_bodies: int,
              order: Sequence[int] | None = None) -> TreePlan:
    """The traversal from ``root``: joints in ``order`` (indices; the others follow in index order), each
    used as soon as exactly one of its bodies is placed, sweeping until nothing more can be placed."""
    a = np.asarray(a, int)
    b = np.asarray(b, int)
    seq = list(order or [])
    seen = set(seq)
    seq += [k for k in range(len(a)) if k not in seen]
    depth = {int(root): 0}
    rows: list[tuple[int, int, int, bool, int]] = []
    pending = seq
    while pending:
        rest = []
        for k in pending:
            ja, jb = int(a[k]), int(b[k])
            if ja in depth and jb not in depth:
                depth[jb] = depth[ja] + 1
                rows.append((k, ja, jb, True, depth[jb]))
            elif jb in depth and ja not in depth:
                depth[ja] = depth[jb] + 1
                rows.append((k, jb, ja, False, depth[ja]))
            elif ja not in depth and jb not in depth:
                rest.append(k)
        if len(rest) == len(pending):
            break
        pending = rest
    arr = np.array(rows, dtype=int).reshape(-1, 5)
    return TreePlan(int(root), int(n_bodies), arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3].astype(bool), arr[:, 4])


def joint_steps(anchor_a: np.ndarray, anchor_b: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A_k X_k B_k^-1`` (nj, 4, 4): body a's frame -> body b's frame of every joint."""
    return anchor_a @ x @ np.linalg.inv(anchor_b)


def walk(plan: TreePlan, steps: np.ndarray, root_pose: np.ndarray) -> np.ndarray:
    """Poses (n_bodies, 4, 4) from the root's pose and every joint's step (see :func:`joint_steps`),
    one vectorized product per tree level; bodies the plan does not reach stay the identity."""
    out = np.broadcast_to(np.eye(4), (plan.n_bodies, 4, 4)).copy()
    out[plan.root] = root_pose
    if not plan.joint.size:
        return out
    s = steps[plan.joint]
    back = ~plan.forward
    if np.any(back):
        s = s.copy()
        s[back] = np.linalg.inv(s[back])
    for lv in range(1, int(plan.level.max()) + 1):
        i = np.flatnonzero(plan.level == lv)
        out[plan.dst[i]] = out[plan.src[i]] @ s[i]
    return out
