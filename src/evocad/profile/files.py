"""Locating and loading profile files (bundled by name, or by path to a ``.toml`` file)."""

from __future__ import annotations

import os
import sys
from functools import lru_cache
from pathlib import Path

from ..errors import ProfileError
from .core import Profile

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["DEFAULT_PROFILE", "profile_dirs", "bundled_profiles", "load_profile", "check_toml_path"]

DEFAULT_PROFILE = "connex-hydrogel"


def profile_dirs() -> list[Path]:
    """Folders searched for bundled profiles: the wheel's copy, then the source checkout's."""
    pkg = Path(__file__).resolve().parent.parent  # src/evocad (or site-packages/evocad)
    dirs = [pkg / "_profiles", pkg.parents[1] / "primitives"]
    extra = os.environ.get("EVOCAD_PROFILE_PATH")
    if extra:
        dirs = [Path(p) for p in extra.split(os.pathsep) if p] + dirs
    return [d for d in dirs if d.is_dir()]


def bundled_profiles() -> list[str]:
    """Names of the profiles that :func:`load_profile` finds by name."""
    names: set[str] = set()
    for d in profile_dirs():
        names.update(p.stem for p in d.glob("*.toml"))
    return sorted(names)


def check_toml_path(path: Path, what: str, error: type = ProfileError) -> Path:
    """Refuse, without reading it, a ``path`` that is not an existing ``.toml`` file."""
    if path.suffix.lower() != ".toml":
        raise error(f"{what} files are TOML and end in '.toml'; refusing to read {os.fspath(path)!r}")
    if not path.is_file():
        raise error(f"{what} file not found: {os.fspath(path)}")
    return path


def _resolve(name_or_path: str | os.PathLike[str] | None) -> Path:
    if name_or_path is None:
        name_or_path = DEFAULT_PROFILE
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ProfileError(f"load_profile takes a bundled profile name or a .toml path, got {type(name_or_path).__name__}")
    text = os.fspath(name_or_path)
    p = Path(text)
    looks_like_path = (
        isinstance(name_or_path, os.PathLike) or os.sep in text or "/" in text or text.endswith(".toml")
    )
    if looks_like_path:
        return check_toml_path(p, "profile")
    for d in profile_dirs():
        cand = d / f"{text}.toml"
        if cand.is_file():
            return cand
    known = ", ".join(bundled_profiles()) or "(none found)"
    raise ProfileError(f"unknown profile {text!r}; bundled profiles: {known}; or give a path to a .toml file")


def load_profile(name_or_path: "str | os.PathLike[str] | Profile | None" = None) -> Profile:
    """Load and validate a profile by bundled name (default ``connex-hydrogel``) or by file path.

    Raises :class:`~evocad.errors.ProfileError` naming the key and the valid range on any bad value; a
    path that is not a ``.toml`` file is refused without being read, and no error quotes the file's text.
    """
    if isinstance(name_or_path, Profile):
        return name_or_path
    path = _resolve(name_or_path)
    return _load_cached(str(path.resolve()), path.stat().st_mtime_ns)


@lru_cache(maxsize=32)
def _load_cached(path: str, _mtime: int) -> Profile:
    try:
        raw = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message gives the position only ("... (at line 3, column 7)"), never the text
        raise ProfileError(f"not valid TOML: {exc}", source=path) from None
    except UnicodeDecodeError:
        raise ProfileError("cannot read profile: not UTF-8 text", source=path) from None
    except OSError as exc:
        raise ProfileError(f"cannot read profile: {exc.strerror or type(exc).__name__}", source=path) from None
    return Profile.from_dict(raw, source=path)
