"""The result of a simulation: body poses and measured points over time, with metrics."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Trajectory"]


@dataclass
class Trajectory:
    """A simulated activation of a layout.

    ``times`` (F,) minutes in water; ``fractions`` (F,) activation fraction (0 printed .. 1 fully
    activated); ``poses`` (F, B, 4, 4) world pose of every layout body (order of ``layout.bodies``, mm);
    ``positions`` (F, P, 3) the layout's measured points (grid nodes or curve vertices, mm);
    ``joint_angles`` (F, J) angle between the bars at every fold joint (deg, 180 = straight; order of
    ``joint_ids``); ``target`` (P, 3) target points; ``registration`` (4x4) the rigid transform that maps
    the final simulated state onto the target (used by the metrics and the pictures); ``metrics`` the
    JSON summary; ``log`` one convergence record per solved step.
    """

    layout: Any
    times: np.ndarray
    fractions: np.ndarray
    poses: np.ndarray
    positions: np.ndarray
    joint_angles: np.ndarray
    joint_ids: list[str]
    target: np.ndarray
    registration: np.ndarray
    metrics: dict[str, Any] = field(default_factory=dict)
    log: list[dict[str, Any]] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return len(self.times)

    def registered_positions(self, frame: int = -1) -> np.ndarray:
        """Measured points of a frame mapped by the final registration onto the target frame (mm)."""
        p = self.positions[frame]
        return p @ self.registration[:3, :3].T + self.registration[:3, 3]

    def save_npz(self, path: "str | Path") -> None:
        """Write the arrays (``times``, ``fractions``, ``poses``, ``positions``, ``joint_angles``,
        ``target``, ``registration``, ``joint_ids``, ``body_ids``) to ``path``."""
        np.savez_compressed(
            path, times=self.times, fractions=self.fractions, poses=self.poses, positions=self.positions,
            joint_angles=self.joint_angles, target=self.target, registration=self.registration,
            joint_ids=np.array(self.joint_ids), body_ids=np.array([b.id for b in self.layout.bodies]),
        )

    def summary_json(self) -> str:
        return json.dumps(self.metrics, indent=2, allow_nan=False) + "\n"
