"""The on-disk prototype cache (evocad.prototype_cache): cold and warm builds give the same solids,
concurrent writers of one key, corrupt entries rebuilt, the switch and the folder rules."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evocad import prototype_cache as pc
from evocad.primitives import Bar, FoldJoint, RingStretch, clear_cache

SRC = Path(__file__).resolve().parents[1] / "src"


def _facts(part) -> list[tuple]:
    """(name, material, volume, bounding box, face count, location) of every body."""
    from evocad.model import location_matrix

    out = []
    for b in part.bodies:
        bb = b.solid.bounding_box()
        out.append((b.name, b.material, round(b.solid.volume, 9), tuple(np.round([*bb.min, *bb.max], 9)),
                    len(b.solid.faces()), tuple(np.round(location_matrix(b.location), 12).ravel())))
    return out


@pytest.fixture()
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("EVOCAD_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("EVOCAD_CACHE", raising=False)
    pc.clear_memory()
    clear_cache()
    yield tmp_path / "cache"
    pc.clear_memory()


def _entries(root: Path, kind: str = "brep") -> list[Path]:
    return sorted((root / kind).rglob("*.bin")) if (root / kind).exists() else []


def test_cold_and_warm_give_identical_solids(cache):
    prims = [FoldJoint.for_angle(120), RingStretch.for_extension(8), Bar(17.5)]
    cold = [pc.cached_prototype(p) for p in prims]
    assert len(_entries(cache)) == 3
    facts = [_facts(p) for p in cold]
    pc.clear_memory()
    clear_cache()
    before = pc.stats.hits
    warm = [pc.cached_prototype(p) for p in prims]
    assert pc.stats.hits - before == 3
    assert [_facts(p) for p in warm] == facts
    for c, w in zip(cold, warm):
        assert w.name == c.name and dict(w.meta) == dict(c.meta)
        # solids shared inside a prototype stay shared (exporters write each distinct solid once)
        assert len({id(b.solid) for b in w.bodies}) == len({id(b.solid) for b in c.bodies})
    # within the process the same key gives the same Part
    assert pc.cached_prototype(prims[0]) is warm[0]


def test_warm_meshes_match_cold_ones(cache):
    from evocad.export.mesh import clear_mesh_cache, mesh_solid

    part = pc.cached_prototype(RingStretch.for_extension(8))
    cold = [mesh_solid(b.solid, 0.01) for b in part.bodies]
    assert len(_entries(cache, "mesh")) == len({id(b.solid) for b in part.bodies})
    pc.clear_memory()
    clear_cache()
    clear_mesh_cache()
    part = pc.cached_prototype(RingStretch.for_extension(8))
    hits = pc.stats.mesh_hits
    warm = [mesh_solid(b.solid, 0.01) for b in part.bodies]
    assert pc.stats.mesh_hits > hits
    for (v0, t0), (v1, t1) in zip(cold, warm):
        assert np.array_equal(v0, v1) and np.array_equal(t0, t1)


def test_corrupt_entries_are_rebuilt_not_fatal(cache):
    prim = RingStretch.for_extension(8)
    facts = _facts(pc.cached_prototype(prim))
    (entry,) = _entries(cache)
    good = entry.read_bytes()
    for bad in (good[: len(good) // 2], good[:100] + bytes([good[100] ^ 0xFF]) + good[101:], b"", b"garbage"):
        entry.write_bytes(bad)
        pc.clear_memory()
        clear_cache()
        corrupt = pc.stats.corrupt
        assert _facts(pc.cached_prototype(prim)) == facts
        assert pc.stats.corrupt == corrupt + 1
        assert entry.read_bytes() == good  # rewritten intact


_WRITER = """
import sys
from evocad import prototype_cache as pc
from evocad.primitives import RingStretch
part = pc.cached_prototype(RingStretch.for_extension(8))
print(round(sum(b.solid.volume for b in part.bodies), 9), pc.stats.misses, pc.stats.hits)
"""


def test_concurrent_writers_of_one_key(cache):
    env = {**os.environ, "PYTHONPATH": str(SRC), "EVOCAD_CACHE_DIR": str(cache)}
    procs = [subprocess.Popen([sys.executable, "-c", _WRITER], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [e for _, e in outs]
    volumes = {o.split()[0] for o, _ in outs}
    assert len(volumes) == 1
    (entry,) = _entries(cache)  # one complete entry, no temporary left behind
    assert not list(entry.parent.glob(".*.tmp"))
    pc.clear_memory()
    clear_cache()
    corrupt, hits = pc.stats.corrupt, pc.stats.hits
    part = pc.cached_prototype(RingStretch.for_extension(8))
    assert pc.stats.corrupt == corrupt and pc.stats.hits == hits + 1
    assert str(round(sum(b.solid.volume for b in part.bodies), 9)) in volumes


def test_switch_and_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("EVOCAD_CACHE", "0")
    assert pc.cache_dir() is None
    pc.clear_memory()
    part = pc.cached_prototype(Bar(12.0))
    assert part.bodies[0].solid.volume > 0
    monkeypatch.delenv("EVOCAD_CACHE")
    monkeypatch.delenv("EVOCAD_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert pc.cache_dir() == tmp_path / "xdg" / "evocad"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert pc.cache_dir() == Path.home() / ".cache" / "evocad"


def test_key_covers_parameters_and_profile(cache, profile):
    from dataclasses import replace

    a, b = Bar(12.0), Bar(12.5)
    assert pc.prototype_key(a) != pc.prototype_key(b)
    assert pc.prototype_key(a) == pc.prototype_key(Bar(12.0))
    other = replace(profile, bar=replace(profile.bar, node_diameter=profile.bar.node_diameter + 0.5))
    assert pc.prototype_key(Bar(12.0, profile=other)) != pc.prototype_key(Bar(12.0, profile=profile))


def test_unwritable_folder_only_costs_speed(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("EVOCAD_CACHE_DIR", str(blocker / "cache"))
    pc.clear_memory()
    errors = pc.stats.write_errors
    part = pc.cached_prototype(Bar(13.0))
    assert part.bodies[0].solid.volume > 0
    assert pc.stats.write_errors == errors + 1
