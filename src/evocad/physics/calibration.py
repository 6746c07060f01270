"""The layout's ideal (continuous) fold joints from the profile's calibration, through its public API."""

from __future__ import annotations

import numpy as np

from ..profile import Profile

__all__ = ["ideal_gap", "ideal_offset"]


def ideal_gap(profile: Profile, fold_deg: "float | np.ndarray", column: str = "real") -> np.ndarray:
    """Stopper distance (mm, continuous) of the profile's calibration joint that stops at ``fold`` (deg;
    0 for no fold; beyond Table 1 the arc-hinge model continues, see :meth:`Profile.ideal_fold_distance`)."""
    return np.asarray(profile.ideal_fold_distance(np.asarray(fold_deg, float), column), float)  # type: ignore[arg-type]


def ideal_offset(profile: Profile, gap: "float | np.ndarray", column: str = "real") -> np.ndarray:
    """Calibrated bending-line shift (mm) at stopper distances ``gap`` (vectorized
    :meth:`Profile.fold_offset`)."""
    return np.asarray(profile.fold_offset(np.asarray(gap, float), column), float)  # type: ignore[arg-type]
