"""When the simulators take their frames: times in water (minutes) and the activation fraction at each."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..errors import ParameterError

__all__ = ["default_times", "activation_schedule"]


def default_times(profile: Any, frames: int = 25, final_fraction: float = 0.999) -> np.ndarray:
    """``frames`` times (min) from immersion to the profile's ``final_fraction`` activation."""
    t_end = profile.kinetics.time_at(final_fraction)
    return np.linspace(0.0, t_end, frames)


def activation_schedule(profile: Any, times: "Sequence[float] | None", frames: int,
                        final_fraction: float) -> tuple[np.ndarray, np.ndarray]:
    """The frames' times (min) and activation fractions (0..1) from the profile's kinetics.

    With ``times`` None: ``frames`` (an integer >= 2) times up to ``final_fraction`` (0 < f < 1)
    activation, the last frame fully activated (fraction 1).  Otherwise ``times`` themselves (finite,
    >= 0, strictly increasing).  Raises :class:`~evocad.errors.ParameterError` naming the bad argument.
    """
    if times is None:
        if isinstance(frames, bool) or not isinstance(frames, int) or frames < 2:
            raise ParameterError("frames", frames, "must be an integer >= 2")
        if not 0.0 < final_fraction < 1.0:
            raise ParameterError("final_fraction", final_fraction, "must satisfy 0 < final_fraction < 1")
        ts = default_times(profile, frames, final_fraction)
        fr = np.asarray(profile.kinetics.fraction(ts), float)
        fr[-1] = 1.0
        return ts, fr
    ts = np.asarray(times, float)
    if ts.ndim != 1 or ts.size < 1 or not np.all(np.isfinite(ts)) or np.any(ts < 0) or np.any(np.diff(ts) <= 0):
        raise ParameterError("times", list(np.ravel(ts)), "must be finite, >= 0 and strictly increasing (minutes)")
    return ts, np.asarray(profile.kinetics.fraction(ts), float)
