"""evocad's physics core: frames and rotations, the joint transform of every primitive kind, forward
kinematics over a joint tree, and the layout's calibrated ideal joints.

One implementation of each relation, vectorized over joints; primitives, layout, chain, simulator and
renderers call it.  It imports only :mod:`evocad.profile`, :mod:`evocad.errors`, numpy and scipy.
Units: millimetres and degrees.
"""

from __future__ import annotations

from .calibration import ideal_gap, ideal_offset
from .frames import (fold_and_plane, hinge_rotation, homogeneous, pose4, rodrigues, rot_axis, rx, rx4, ry_neg, rz,
                     rz4, tx4)
from .joints import (JointSet, arc_offsets, effective_plane, fold_at, fold_end_transform, fold_length,
                     fold_segment_transforms, fold_transform, fold_vertex_distance, joint_transform,
                     stretch_transform)
from .tree import TreePlan, joint_steps, tree_plan, walk

__all__ = [
    "tx4", "rx4", "rz4", "pose4", "rx", "rz", "ry_neg", "rot_axis", "rodrigues", "hinge_rotation", "fold_and_plane",
    "homogeneous",
    "JointSet", "arc_offsets", "effective_plane", "fold_at", "fold_end_transform", "fold_length",
    "fold_segment_transforms", "fold_transform", "fold_vertex_distance", "joint_transform", "stretch_transform",
    "TreePlan", "tree_plan", "joint_steps", "walk",
    "ideal_gap", "ideal_offset",
]
