"""The validating TOML reader behind :meth:`evocad.profile.Profile.from_dict`.

:class:`Reader` reads typed values out of the raw TOML mapping and raises
:class:`~evocad.errors.ProfileError` naming the dotted key and the valid range.  It remembers every key
it was asked for, so that :meth:`Reader.refuse_unknown` can refuse keys nobody reads (a typo such as
``linear.max_strian`` would otherwise be silently ignored and the default used).
"""

from __future__ import annotations

import difflib
import math
from typing import Any, Mapping

import numpy as np

from ..errors import ParameterError, ProfileError

__all__ = ["Reader", "range_text", "check_param"]


class Reader:
    """Reads typed values out of the raw TOML dict, raising ProfileError with the dotted key."""

    def __init__(self, raw: Mapping[str, Any], source: str | None):
        self.raw = raw
        self.source = source
        self.known: set[str] = set()  # every dotted key asked for (present or not)
        self.missing: str | None = None  # the required key whose absence stopped the read
        self.free: set[str] = set()  # tables read whole, whose contents are not checked key by key

    def err(self, key: str, msg: str) -> ProfileError:
        return ProfileError(msg, key=key, source=self.source)

    def _note(self, key: str) -> None:
        parts = key.split(".")
        for i in range(1, len(parts) + 1):
            self.known.add(".".join(parts[:i]))

    def table(self, key: str) -> Mapping[str, Any]:
        self._note(key)
        node: Any = self.raw
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                raise self.err(key, "missing table")
            node = node[part]
        if not isinstance(node, Mapping):
            raise self.err(key, f"must be a table, got {type(node).__name__}")
        return node

    def free_table(self, key: str) -> Mapping[str, Any]:
        """An optional table read whole (a record such as ``[calibration]``): ``{}`` when absent."""
        node = self.get(key, None)
        if node is None:
            return {}
        if not isinstance(node, Mapping):
            raise self.err(key, f"must be a table, got {type(node).__name__}")
        self.free.add(key)
        return node

    def get(self, key: str, default: Any = ...) -> Any:
        self._note(key)
        node: Any = self.raw
        for part in key.split("."):
            if not isinstance(node, Mapping) or part not in node:
                if default is ...:
                    self.missing = key
                    raise self.err(key, "missing key")
                return default
            node = node[part]
        return node

    def unknown_key_error(self, key: str, known: set[str] | None = None) -> ProfileError:
        """The error for a key nobody reads: names it, the nearest valid key and every valid sibling."""
        known = self.known if known is None else known
        prefix = key.rsplit(".", 1)[0] + "." if "." in key else ""
        siblings = sorted(x[len(prefix):] for x in known if x.startswith(prefix) and "." not in x[len(prefix):])
        where = f"[{prefix[:-1]}]" if prefix else "the top level"
        near = difflib.get_close_matches(key[len(prefix):], siblings, n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        return self.err(key, f"unknown key{hint}; valid keys in {where}: {', '.join(siblings)}")

    def unknown_keys(self) -> list[str]:
        """Dotted keys of the file that no reader asked for (so far), in file order."""
        out: list[str] = []

        def walk(node: Mapping[str, Any], prefix: str) -> None:
            for k, v in node.items():
                key = f"{prefix}{k}"
                if key not in self.known:
                    out.append(key)
                elif isinstance(v, Mapping) and key not in self.free:
                    walk(v, key + ".")

        walk(self.raw, "")
        return out

    def refuse_unknown(self) -> None:
        """Raise :class:`ProfileError` on the first key of the file that no reader asked for."""
        unknown = self.unknown_keys()
        if unknown:
            raise self.unknown_key_error(unknown[0])

    def typo_for(self, missing: str) -> str | None:
        """An unknown key beside the ``missing`` one that looks like a misspelling of it, if any."""
        prefix = missing.rsplit(".", 1)[0] + "." if "." in missing else ""
        cands = [k for k in self.unknown_keys() if k.startswith(prefix) and "." not in k[len(prefix):]]
        near = difflib.get_close_matches(missing[len(prefix):], [k[len(prefix):] for k in cands], n=1)
        return prefix + near[0] if near else None

    def number(
        self,
        key: str,
        lo: float | None = None,
        hi: float | None = None,
        *,
        lo_open: bool = True,
        default: Any = ...,
    ) -> float:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(key, f"must be a number, got {v!r}")
        v = float(v)
        rng = range_text(lo, hi, lo_open)
        if not math.isfinite(v):
            raise self.err(key, f"must be finite, got {v}; valid: {rng}")
        if lo is not None and (v <= lo if lo_open else v < lo):
            raise self.err(key, f"{v:g} is out of range; valid: {rng}")
        if hi is not None and v > hi:
            raise self.err(key, f"{v:g} is out of range; valid: {rng}")
        return v

    def integer(self, key: str, lo: int, hi: int, default: Any = ...) -> int:
        v = self.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.err(key, f"must be an integer, got {v!r}")
        if not lo <= v <= hi:
            raise self.err(key, f"{v} is out of range; valid: {lo}..{hi}")
        return v

    def string(self, key: str, choices: tuple[str, ...] | None = None, default: Any = ...) -> str:
        v = self.get(key, default)
        if not isinstance(v, str) or not v.strip():
            raise self.err(key, f"must be a non-empty string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.err(key, f"{v!r} is not one of {', '.join(choices)}")
        return v

    def color(self, key: str) -> str:
        v = self.string(key)
        s = v.lstrip("#")
        if len(s) != 6 or any(c not in "0123456789abcdefABCDEF" for c in s):
            raise self.err(key, f"must be an sRGB hex colour like '#d0312d', got {v!r}")
        return "#" + s.lower()

    def rows(self, key: str, width: int, min_rows: int) -> np.ndarray:
        v = self.get(key)
        if not isinstance(v, list) or len(v) < min_rows:
            raise self.err(key, f"must be a list of at least {min_rows} rows of {width} numbers")
        out = np.empty((len(v), width))
        for i, row in enumerate(v):
            if not isinstance(row, list) or len(row) != width:
                raise self.err(f"{key}[{i}]", f"must be a row of {width} numbers, got {row!r}")
            for j, x in enumerate(row):
                if isinstance(x, bool) or not isinstance(x, (int, float)) or not math.isfinite(x):
                    raise self.err(f"{key}[{i}][{j}]", f"must be a finite number, got {x!r}")
                out[i, j] = float(x)
        return out


def range_text(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if lo is not None and hi is not None:
        return f"{'>' if lo_open else '>='} {lo:g} and <= {hi:g}"
    if lo is not None:
        return f"{'>' if lo_open else '>='} {lo:g}"
    if hi is not None:
        return f"<= {hi:g}"
    return "any finite number"


def check_param(name: str, value: float, lo: float | None = None, hi: float | None = None) -> float:
    """Validate a finite float argument (used by the calibration functions)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(name, value, "must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(name, v, f"must be finite; valid {range_text(lo, hi, True)}")
    if (lo is not None and v <= lo) or (hi is not None and v >= hi):
        lo_t = f"{lo:g} < " if lo is not None else ""
        hi_t = f" < {hi:g}" if hi is not None else ""
        raise ParameterError(name, v, f"valid range is {lo_t}{name}{hi_t}")
    return v
