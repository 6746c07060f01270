"""A content-addressed, cross-run cache of prototype B-reps and their meshes on disk.

Building the distinct primitives of a large grid (boolean cuts and fuses) costs seconds; reading the same
solids back from OCCT's binary B-rep format (``BinTools``) costs milliseconds.  :func:`cached_prototype`
returns a primitive's prototype :class:`~evocad.model.Part` from this cache, building it (and storing it)
on a miss; :func:`load_mesh` / :func:`store_mesh` do the same for tessellations
(:func:`evocad.export.mesh.mesh_solid` uses them).

Where: ``$EVOCAD_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/evocad``, else ``~/.cache/evocad``.
``EVOCAD_CACHE=0`` switches the disk cache off (prototypes are still shared within the process).

Keys: SHA-256 of the cache format, the evocad and OCP versions, the primitive kind, its parameter key
(``Primitive._key()``: parameters already rounded to 1e-9 mm / 1e-9 deg, far below the printer's voxel)
and the content of the profile (every field except the file it was read from).  A change to any of these
is a different entry; nothing is ever invalidated in place.

Safety: an entry is written to a unique temporary file in the same directory and moved into place with
:func:`os.replace`, so concurrent writers of one key (two builds at once) each leave a complete entry and
readers never see a partial one.  Every entry ends with a SHA-256 of its contents; an entry that fails
the check, or cannot be parsed, is treated as a miss, rebuilt and overwritten - never an error.  A cache
folder that cannot be written (read-only, full disk) only costs the speed-up.

Sharing: solids that are one object in a freshly built prototype stay one object when read back, and
equal solids (byte-identical B-rep) of different prototypes are one object in the process, so exporters
still write each distinct solid once.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import secrets
import struct
import threading
import weakref
from pathlib import Path
from typing import Any, Hashable

import numpy as np

from .model import Body, Part, identity, location_from_matrix, location_matrix

__all__ = ["cache_dir", "cached_prototype", "solid_digest", "load_mesh", "store_mesh", "clear_memory",
           "CACHE_FORMAT", "CacheStats", "stats"]

#: bump when the entry layout or what a key covers changes
CACHE_FORMAT = 1
_MAGIC = b"EVOCADPC"
_MESH_MAGIC = b"EVOCADMS"
_DIGEST = 32  # bytes of SHA-256 at the end of an entry

_LOCK = threading.RLock()
_PARTS: dict[str, Part] = {}  # key -> Part, this process
_SOLIDS: dict[str, Any] = {}  # B-rep content digest -> the one build123d Solid of this process
_DIGESTS: dict[int, tuple[Any, str]] = {}  # id(solid) -> (weak ref, digest)
_PROFILE_DIGESTS: dict[int, tuple[Any, str]] = {}


@dataclasses.dataclass
class CacheStats:
    """Counters of this process (for benchmarks and tests): prototypes and meshes read, built, rejected."""

    hits: int = 0
    misses: int = 0
    corrupt: int = 0
    write_errors: int = 0
    mesh_hits: int = 0
    mesh_misses: int = 0


stats = CacheStats()


def cache_dir() -> "Path | None":
    """The cache folder, or None when ``EVOCAD_CACHE=0`` (disk cache off)."""
    if os.environ.get("EVOCAD_CACHE", "1").strip().lower() in ("0", "false", "no", "off"):
        return None
    env = os.environ.get("EVOCAD_CACHE_DIR", "").strip()
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME", "").strip()
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "evocad"


def clear_memory() -> None:
    """Forget the prototypes and solids shared in this process (the disk cache stays)."""
    with _LOCK:
        _PARTS.clear()
        _SOLIDS.clear()
        _DIGESTS.clear()


# --------------------------------------------------------------------------------------------------
# keys
# --------------------------------------------------------------------------------------------------


def _versions() -> str:
    from . import __version__
    import OCP

    return f"format {CACHE_FORMAT}; evocad {__version__}; OCP {getattr(OCP, '__version__', '?')}"


def profile_digest(profile: Any) -> str:
    """SHA-256 of a profile's content (every field but ``source``, the path it was read from)."""
    with _LOCK:
        hit = _PROFILE_DIGESTS.get(id(profile))
        if hit is not None and hit[0] is profile:
            return hit[1]
    text = repr(dataclasses.replace(profile, source=None)) if dataclasses.is_dataclass(profile) else repr(profile)
    d = hashlib.sha256(text.encode("utf-8")).hexdigest()
    with _LOCK:
        _PROFILE_DIGESTS[id(profile)] = (profile, d)  # profiles are few and long-lived: a strong ref is fine
    return d


def prototype_key(prim: Any) -> str:
    """The cache key of a primitive's prototype (hex SHA-256; see the module docs)."""
    text = f"{_versions()}; {prim.kind}; {prim._key()!r}; {type(prim).__module__}.{type(prim).__qualname__}; " \
           f"profile {profile_digest(prim.profile)}"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------------------------------
# B-rep bytes and solid identity
# --------------------------------------------------------------------------------------------------


def _brep_bytes(shape: Any) -> bytes:
    from OCP.BinTools import BinTools, BinTools_FormatVersion

    bio = io.BytesIO()
    BinTools.Write_s(shape, bio, False, False, BinTools_FormatVersion.BinTools_FormatVersion_CURRENT)
    return bio.getvalue()


def _brep_shape(data: bytes) -> Any:
    from OCP.BinTools import BinTools
    from OCP.TopoDS import TopoDS_Shape

    shape = TopoDS_Shape()
    BinTools.Read_s(shape, io.BytesIO(data))
    if shape.IsNull():
        raise ValueError("empty B-rep")
    return shape


def _remember(solid: Any, digest: str) -> Any:
    """The process's one solid with this content: ``solid`` unless an equal one is already known."""
    with _LOCK:
        known = _SOLIDS.setdefault(digest, solid)
        try:
            _DIGESTS[id(known)] = (weakref.ref(known), digest)
        except TypeError:  # pragma: no cover - build123d shapes are weak-referenceable
            pass
    return known


def solid_digest(solid: Any) -> "str | None":
    """Content digest of a solid that came through this cache (None for any other solid)."""
    with _LOCK:
        hit = _DIGESTS.get(id(solid))
    if hit is None or hit[0]() is not solid:
        return None
    return hit[1]


# --------------------------------------------------------------------------------------------------
# entries: magic, header length, JSON header, blobs, SHA-256
# --------------------------------------------------------------------------------------------------


def _pack(magic: bytes, header: dict, blobs: list[bytes]) -> bytes:
    head = json.dumps({**header, "blobs": [len(b) for b in blobs]}, sort_keys=True).encode("utf-8")
    body = magic + struct.pack("<I", len(head)) + head + b"".join(blobs)
    return body + hashlib.sha256(body).digest()


def _unpack(magic: bytes, data: bytes) -> tuple[dict, list[bytes]]:
    """Header and blobs of an entry; raises ValueError for anything but an intact entry."""
    if len(data) < len(magic) + 4 + _DIGEST or not data.startswith(magic):
        raise ValueError("not a cache entry")
    body, check = data[:-_DIGEST], data[-_DIGEST:]
    if hashlib.sha256(body).digest() != check:
        raise ValueError("checksum mismatch")
    (n,) = struct.unpack_from("<I", body, len(magic))
    start = len(magic) + 4
    header = json.loads(body[start:start + n].decode("utf-8"))
    pos = start + n
    blobs = []
    for size in header["blobs"]:
        blobs.append(body[pos:pos + size])
        pos += size
    if pos != len(body):
        raise ValueError("length mismatch")
    return header, blobs


def _entry_path(kind: str, key: str) -> "Path | None":
    root = cache_dir()
    return None if root is None else root / kind / key[:2] / f"{key}.bin"


def _read(path: "Path | None") -> "bytes | None":
    if path is None:
        return None
    try:
        return path.read_bytes()
    except OSError:
        return None


def _write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a unique temporary file and :func:`os.replace` (never partial)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            with open(tmp, "wb") as f:
                f.write(data)
            os.replace(tmp, path)
        finally:
            if tmp.exists():
                tmp.unlink()
    except OSError:
        stats.write_errors += 1  # an unwritable cache costs only the speed-up


# --------------------------------------------------------------------------------------------------
# prototypes
# --------------------------------------------------------------------------------------------------


def _encode_part(part: Part) -> tuple[bytes, list[str]]:
    """An entry for ``part`` and the content digest of each distinct solid (first-use order)."""
    blobs: list[bytes] = []
    index: dict[int, int] = {}
    bodies = []
    for b in part.bodies:
        k = index.get(id(b.solid))
        if k is None:
            k = index[id(b.solid)] = len(blobs)
            blobs.append(_brep_bytes(b.solid.wrapped))
        bodies.append({"name": b.name, "material": b.material, "solid": k,
                       "location": location_matrix(b.location)[:3].tolist()})
    header = {"name": part.name, "meta": dict(part.meta), "bodies": bodies}
    return _pack(_MAGIC, header, blobs), [hashlib.sha256(b).hexdigest() for b in blobs]


def _shared(part: Part, digests: list[str]) -> Part:
    """``part`` with each solid replaced by the process's one solid of that content."""
    index: dict[int, int] = {}
    for b in part.bodies:
        index.setdefault(id(b.solid), len(index))
    solids = {sid: _remember(next(b.solid for b in part.bodies if id(b.solid) == sid), digests[k])
              for sid, k in index.items()}
    if all(solids[id(b.solid)] is b.solid for b in part.bodies):
        return part
    bodies = tuple(Body(b.name, b.material, solids[id(b.solid)], b.location) for b in part.bodies)
    return Part(part.name, bodies, part.key, part.meta)


def _decode_part(data: bytes, key: Hashable) -> Part:
    from ._build123d import Shape

    header, blobs = _unpack(_MAGIC, data)
    solids = []
    for blob in blobs:
        digest = hashlib.sha256(blob).hexdigest()
        with _LOCK:
            known = _SOLIDS.get(digest)
        if known is None:
            known = _remember(Shape.cast(_brep_shape(blob)), digest)
        solids.append(known)
    bodies = []
    for b in header["bodies"]:
        m = np.eye(4)
        m[:3] = np.asarray(b["location"], dtype=float)
        loc = identity() if np.array_equal(m, np.eye(4)) else location_from_matrix(m)
        bodies.append(Body(str(b["name"]), str(b["material"]), solids[int(b["solid"])], loc))
    if not bodies:
        raise ValueError("an entry without bodies")
    return Part(str(header["name"]), tuple(bodies), key, header.get("meta", {}))


def cached_prototype(prim: Any) -> Part:
    """``prim.prototype()``, read from the disk cache when an intact entry exists, else built and stored.

    ``prim`` is a :class:`~evocad.primitives.Primitive`.  The part returned has the same bodies (names,
    materials, locations) and exactly the same solids as a fresh build; within a process the same key
    always gives the same :class:`~evocad.model.Part` object.
    """
    key = prototype_key(prim)
    with _LOCK:
        hit = _PARTS.get(key)
    if hit is not None:
        return hit
    path = _entry_path("brep", key)
    data = _read(path)
    part = None
    if data is not None:
        try:
            part = _decode_part(data, (prim.kind, id(prim.profile), prim._key()))
            stats.hits += 1
        except Exception:  # corrupt, truncated or foreign: rebuild and overwrite
            stats.corrupt += 1
            part = None
    if part is None:
        stats.misses += 1
        fresh = prim.prototype()
        data, digests = _encode_part(fresh)
        part = _shared(fresh, digests)
        if path is not None:
            _write_atomic(path, data)
    with _LOCK:
        return _PARTS.setdefault(key, part)


# --------------------------------------------------------------------------------------------------
# meshes
# --------------------------------------------------------------------------------------------------


def _mesh_key(digest: str, tolerance: float, angular_tolerance: float, weld: float) -> str:
    text = f"{_versions()}; mesh of {digest}; deflection {tolerance!r} mm; angle {angular_tolerance!r} rad; " \
           f"weld {weld!r} mm"
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def load_mesh(solid: Any, tolerance: float, angular_tolerance: float, weld: float) \
        -> "tuple[np.ndarray, np.ndarray] | None":
    """The cached (vertices float64 (n, 3) mm, triangles int64 (m, 3)) of a cached solid, or None."""
    digest = solid_digest(solid)
    if digest is None:
        return None
    data = _read(_entry_path("mesh", _mesh_key(digest, tolerance, angular_tolerance, weld)))
    if data is None:
        stats.mesh_misses += 1
        return None
    try:
        header, (vb, tb) = _unpack(_MESH_MAGIC, data)
        v = np.frombuffer(vb, dtype="<f8").reshape(int(header["vertices"]), 3)
        t = np.frombuffer(tb, dtype="<i8").reshape(int(header["triangles"]), 3)
        if len(t) and (t.min() < 0 or t.max() >= len(v)):
            raise ValueError("triangle index out of range")
    except Exception:
        stats.corrupt += 1
        return None
    stats.mesh_hits += 1
    return v, t


def store_mesh(solid: Any, tolerance: float, angular_tolerance: float, weld: float,
               vertices: np.ndarray, triangles: np.ndarray) -> None:
    """Store a cached solid's mesh (no-op for solids that did not come through this cache)."""
    digest = solid_digest(solid)
    path = None if digest is None else _entry_path("mesh", _mesh_key(digest, tolerance, angular_tolerance, weld))
    if path is None:
        return
    v = np.ascontiguousarray(vertices, dtype="<f8")
    t = np.ascontiguousarray(triangles, dtype="<i8")
    _write_atomic(path, _pack(_MESH_MAGIC, {"vertices": len(v), "triangles": len(t)}, [v.tobytes(), t.tobytes()]))
