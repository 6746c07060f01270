"""Output folders that change all at once: validated up front, locked, staged beside, swapped in whole.

Standard library only, so the command line can check an output path before it imports anything heavy.

* :func:`check_output_path` refuses an empty path, a path under a file, a file, and a place where no
  folder can be made (``/proc/x``, a read-only mount) - by really creating the staging folder there.
* :class:`FolderLock` is an advisory ``flock`` per output folder (in a per-user lock folder, so it is
  never part of the output): a second job into the same folder is refused at once with one line.
* :func:`commit` makes the staged set the folder's content with **one** ``rename``: a missing folder is the
  staging folder renamed; an existing one is exchanged with it (``renameat2(RENAME_EXCHANGE)``) after the
  staging folder received hard links of every entry the job does not replace.  A reader, a crash or a
  ``SIGKILL`` sees the old complete set or the new complete set, never a mix.  A folder that holds the
  current working folder, sub-folders or more than :data:`MAX_SWAP_ENTRIES` entries is updated in place
  instead (one ``os.replace`` per file with SIGINT/SIGTERM/SIGHUP blocked: atomic against signals, not
  against ``SIGKILL`` or power loss); docs/reliability.md says so.
* :func:`clean_stale` removes ``.NAME.staging.*`` folders that killed jobs left (run under the lock).
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import fcntl
import hashlib
import os
import shutil
import signal
import tempfile
from pathlib import Path
from typing import Iterable, Iterator

from ..errors import ExportError

__all__ = ["check_output_path", "FolderLock", "new_staging", "commit", "clean_stale", "staging_prefix",
           "MAX_SWAP_ENTRIES", "swappable"]

#: An existing output folder with more entries than this is updated in place, not swapped (a swap
#: hard-links every entry it keeps).
MAX_SWAP_ENTRIES = 2000
_RENAME_EXCHANGE = 2
_AT_FDCWD = -100
_SIGNALS = tuple(s for s in (getattr(signal, n, None) for n in ("SIGINT", "SIGTERM", "SIGHUP")) if s is not None)


def staging_prefix(target: Path) -> str:
    """Name prefix of the staging folders of output folder ``target`` (they sit beside it)."""
    return f".{target.name or 'out'}.staging."


def _anchor(target: Path) -> Path:
    """The nearest existing ancestor of ``target``'s parent: where staging folders go."""
    a = target.parent
    while not a.exists() and a != a.parent:
        a = a.parent
    return a


def check_output_path(raw: "str | os.PathLike[str]", option: str = "-o/--output") -> Path:
    """The absolute output folder for ``raw``, or an :class:`ExportError` saying why it cannot be one.
    Nothing is created (see :func:`new_staging` for the real probe)."""
    text = os.fspath(raw)
    if not text.strip():
        raise ExportError(f"{option} is empty; give the output folder, e.g. -o out")
    if "\x00" in text:
        raise ExportError(f"{option} holds a NUL character")
    target = Path(os.path.abspath(text))
    if any(len(part.encode()) > 255 for part in target.parts):
        raise ExportError(f"{option} {text[:80]}: a folder name is longer than 255 bytes")
    if target.exists() and not target.is_dir():
        raise ExportError(f"output {text} exists and is not a folder")
    a = target
    while not a.exists() and a != a.parent:
        a = a.parent
    if not a.is_dir():
        raise ExportError(f"cannot create output folder {text}: {a} is a file, not a folder")
    return target


def new_staging(target: Path) -> Path:
    """Create a fresh staging folder beside ``target`` (proves that the place is writable)."""
    anchor = _anchor(target)
    try:
        return Path(tempfile.mkdtemp(prefix=staging_prefix(target), dir=anchor))
    except OSError as exc:
        raise ExportError(f"cannot write the output folder {target}: {exc.strerror or exc} ({anchor})") from None


def clean_stale(target: Path) -> list[Path]:
    """Remove staging folders of ``target`` that earlier, killed jobs left behind.  Call it holding
    ``target``'s :class:`FolderLock`: then no live job owns any of them."""
    anchor = _anchor(target)
    prefix = staging_prefix(target)
    gone = []
    try:
        entries = list(os.scandir(anchor))
    except OSError:
        return gone
    for e in entries:
        if e.name.startswith(prefix) and e.is_dir(follow_symlinks=False):
            shutil.rmtree(e.path, ignore_errors=True)
            gone.append(Path(e.path))
    return gone


class FolderLock:
    """An exclusive, non-blocking advisory lock on one output folder (released when the process dies)."""

    def __init__(self, target: Path):
        self.target = Path(os.path.abspath(target))
        key = hashlib.sha256(os.path.realpath(self.target).encode()).hexdigest()[:24]
        self.dir = Path(tempfile.gettempdir()) / f"evocad-locks-{os.getuid() if hasattr(os, 'getuid') else 0}"
        self.path = self.dir / f"{key}.lock"
        self._fd: int | None = None

    def acquire(self) -> "FolderLock":
        self.dir.mkdir(mode=0o700, exist_ok=True)
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                other = os.read(fd, 64).decode(errors="replace").strip() or "?"
                os.close(fd)
                raise ExportError(f"another evocad job (pid {other}) is writing into {self.target}; wait for it "
                                  "to finish or choose another output folder") from None
            # the holder before us may have unlinked the file after we opened it: lock the live one
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "FolderLock":
        return self.acquire()

    def __exit__(self, *_: object) -> None:
        self.release()


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT, SIGTERM and SIGHUP until the block is done (they are delivered right after)."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def swappable(target: Path) -> bool:
    """True when ``target`` can be replaced by a whole-folder swap (see the module docs)."""
    if not target.exists():
        return True
    cwd = os.path.realpath(os.getcwd())
    real = os.path.realpath(target)
    if cwd == real or cwd.startswith(real.rstrip(os.sep) + os.sep):
        return False
    n = 0
    for e in os.scandir(target):
        n += 1
        if n > MAX_SWAP_ENTRIES or (e.is_dir(follow_symlinks=False)):
            return False
    return True


def commit(staging: Path, target: Path, protect: Iterable["str | os.PathLike[str]"] = (),
           record: "list[Path] | None" = None) -> list[Path]:
    """Make the files in ``staging`` the new content of ``target`` (keeping its other entries); returns
    the committed paths, and puts them into ``record`` before any held signal is delivered.  Refuses,
    before changing anything, to replace any ``protect``-ed input file."""
    files = sorted(p for p in staging.iterdir() if p.is_file())
    protected = {os.path.realpath(p) for p in protect}
    for f in files:
        if os.path.realpath(target / f.name) in protected:
            raise ExportError(f"refusing to overwrite input file {target / f.name}; choose another output folder")
    committed = [target / f.name for f in files]
    record = record if record is not None else []
    if not swappable(target):
        target.mkdir(parents=True, exist_ok=True)
        with signals_deferred():
            for f in files:
                os.replace(f, target / f.name)
            record[:] = committed
        return committed
    with signals_deferred():
        if not target.exists():
            target.parent.mkdir(parents=True, exist_ok=True)
            if staging.parent != target.parent:
                moved = Path(tempfile.mkdtemp(prefix=staging_prefix(target), dir=target.parent))
                os.rmdir(moved)
                os.rename(staging, moved)
                staging = moved
            os.chmod(staging, 0o777 & ~_umask())
            os.rename(staging, target)
            record[:] = committed
            return committed
        keep = {f.name for f in files}
        for e in os.scandir(target):
            if e.name not in keep:
                _link(Path(e.path), staging / e.name)
        shutil.copystat(target, staging, follow_symlinks=False)
        _exchange(staging, target)
        record[:] = committed
    shutil.rmtree(staging, ignore_errors=True)  # the old set, now under the staging name
    return committed


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def _link(src: Path, dst: Path) -> None:
    if src.is_symlink():
        os.symlink(os.readlink(src), dst)
        return
    try:
        os.link(src, dst, follow_symlinks=False)
    except OSError:
        shutil.copy2(src, dst, follow_symlinks=False)


_libc = None


def _exchange(a: Path, b: Path) -> None:
    """Swap two folders atomically (Linux ``renameat2``); elsewhere rename the old one aside first."""
    global _libc
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
    fn = getattr(_libc, "renameat2", None)
    if fn is not None:
        if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
            return
        err = ctypes.get_errno()
        if err not in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP):
            raise ExportError(f"cannot swap in the output folder {b}: {os.strerror(err)}")
    # no atomic exchange here: old folder aside, new in (a crash in between leaves the old set complete
    # beside the target, which clean_stale does not delete: it is not named like a staging folder)
    aside = Path(tempfile.mkdtemp(prefix=f".{b.name}.previous.", dir=b.parent))
    os.rmdir(aside)
    os.rename(b, aside)
    os.rename(a, b)
    os.rename(aside, a)
