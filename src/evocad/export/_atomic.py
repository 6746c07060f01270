"""Atomic file output for the exporters.

Every exporter writes into a temporary file in the destination's own directory and moves it into place
with :func:`os.replace` only once the whole file has been written.  On any failure the temporary file is
removed, nothing new appears at the destination, and a previous file there is left untouched.  Failures
are reported as :class:`~evocad.errors.ExportError` naming the destination and the cause.
"""

from __future__ import annotations

import os
import secrets
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator, Sequence

from ..errors import EvocadError, ExportError

__all__ = ["check_destination", "atomic_outputs", "atomic_output"]


def check_destination(path: "str | os.PathLike[str]") -> Path:
    """Validate an output path: its directory must exist and it must not name a directory.

    The exporters never create directories (the CLI does); a missing one is an
    :class:`~evocad.errors.ExportError` naming it.
    """
    try:
        p = Path(os.fspath(path))
    except TypeError as exc:
        raise ExportError(f"cannot export: {path!r} is not a file path ({exc})") from None
    if not p.name:
        raise ExportError(f"cannot write {str(p)!r}: the path names no file")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        what = "is not a directory" if parent.exists() else "does not exist"
        raise ExportError(f"cannot write {p}: directory {parent} {what}")
    if p.is_dir():
        raise ExportError(f"cannot write {p}: it is a directory")
    return p


def _temp_path(dest: Path) -> Path:
    """Create (exclusively) an empty temporary file next to ``dest`` and return its path."""
    for _ in range(100):
        tmp = dest.with_name(f".{dest.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666)  # honours the umask
        except FileExistsError:
            continue
        except OSError as exc:
            raise ExportError(f"cannot write {dest}: {exc.strerror or exc}") from None
        os.close(fd)
        return tmp
    raise ExportError(f"cannot write {dest}: no free temporary file name in {dest.parent}")  # pragma: no cover


def _remove(p: Path) -> None:
    try:
        p.unlink()
    except FileNotFoundError:
        pass
    except OSError:  # pragma: no cover - best effort clean-up
        pass


@contextmanager
def atomic_outputs(paths: "Sequence[str | os.PathLike[str]]") -> Iterator[list[Path]]:
    """Yield temporary paths for several destinations; move them all into place on success.

    The block writes each temporary file completely.  When it returns, every temporary file must exist
    and be non-empty; they are then renamed over their destinations.  If the block raises, or a file is
    missing, all temporary files are removed and an :class:`ExportError` naming the destination is raised
    (an :class:`~evocad.errors.EvocadError` raised inside passes through unchanged; interrupts such as
    ``KeyboardInterrupt`` are re-raised after the clean-up).
    """
    dests = [check_destination(p) for p in paths]
    if len({os.path.abspath(d) for d in dests}) != len(dests):
        raise ExportError(f"cannot write {', '.join(map(str, dests))}: two outputs share one path")
    temps: list[Path] = []
    try:
        for d in dests:
            temps.append(_temp_path(d))
        yield list(temps)
        for d, t in zip(dests, temps):
            try:
                size = t.stat().st_size
            except OSError:
                size = -1
            if size <= 0:
                raise ExportError(f"cannot write {d}: the writer produced no data")
        for d, t in zip(dests, temps):
            try:
                os.replace(t, d)
            except OSError as exc:
                raise ExportError(f"cannot write {d}: {exc.strerror or exc}") from None
    except EvocadError:
        for t in temps:
            _remove(t)
        raise
    except Exception as exc:
        for t in temps:
            _remove(t)
        target = dests[0] if len(dests) == 1 else ", ".join(map(str, dests))
        raise ExportError(f"cannot write {target}: {type(exc).__name__}: {exc}") from exc
    except BaseException:
        for t in temps:
            _remove(t)
        raise


@contextmanager
def atomic_output(path: "str | os.PathLike[str]") -> Iterator[Path]:
    """Single-file form of :func:`atomic_outputs`: yields the temporary path to write."""
    with atomic_outputs([path]) as temps:
        yield temps[0]
