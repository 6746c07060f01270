"""The exceptions evocad raises.

Every error a user can cause derives from :class:`EvocadError`, so scripts and the CLI can tell a bad
input from a bug.  Parameter errors name the parameter, the value given and what would be valid.
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "EvocadError",
    "ProfileError",
    "ParameterError",
    "ResolutionError",
    "CalibrationRangeError",
    "StretchLimitError",
    "RingCannotOpenError",
    "GeometryError",
    "ExportError",
    "DesignError",
    "InfeasibleDesignError",
]


class EvocadError(Exception):
    """Base class of every error evocad raises on purpose."""


class _LocatedError(EvocadError):
    """An error in a data file: the message starts with the file (``source``) and the key."""

    key_format = "{key}: "

    def __init__(self, message: str, *, key: str | None = None, source: str | None = None):
        where = f"{source}: " if source else ""
        if key:
            where += self.key_format.format(key=key)
        super().__init__(where + message)
        self.key = key
        self.source = source


class ProfileError(_LocatedError):
    """A material/printer profile is unknown, unreadable or holds an invalid value."""


class ParameterError(EvocadError, ValueError):
    """A parameter is outside what can be built; the message names it and the valid range."""

    def __init__(self, parameter: str, value: Any, valid: str, hint: str | None = None):
        msg = f"{parameter}={_fmt(value)} is invalid: {valid}"
        if hint:
            msg += f" ({hint})"
        super().__init__(msg)
        self.parameter = parameter
        self.value = value
        self.valid = valid
        self.hint = hint


class ResolutionError(ParameterError):
    """A feature would be smaller than the printer can make."""


class CalibrationRangeError(ParameterError):
    """A fold was asked outside the profile's calibration table without ``extrapolate=True``."""


class StretchLimitError(ParameterError):
    """A linear stretch beyond the profile's strain limit; the ring primitive can do more."""


class RingCannotOpenError(ParameterError):
    """No printable bilayer can swell a ring of this radius open (Timoshenko)."""


class GeometryError(EvocadError):
    """The geometry kernel produced an invalid solid or an operation failed."""


class ExportError(EvocadError):
    """An export could not be written; no partial file is left behind."""


class DesignError(_LocatedError):
    """A design file (or dict) is malformed; the message names the key."""

    key_format = "[{key}] "


class InfeasibleDesignError(EvocadError):
    """Strict mode: the target cannot be made; ``.issues`` lists the offending elements."""

    def __init__(self, issues: list[Any]):
        self.issues = list(issues)
        head = "; ".join(str(i) for i in self.issues[:5])
        more = f" (+{len(self.issues) - 5} more)" if len(self.issues) > 5 else ""
        super().__init__(f"{len(self.issues)} infeasible element(s): {head}{more}")


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return repr(value)
