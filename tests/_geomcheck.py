"""Shared geometry assertions for the tests."""

from itertools import combinations

from evocad.geometry import common_volume, is_valid


def assert_bodies_ok(bodies, overlap_tol=1e-6):
    """Every body one valid solid with positive volume; no two bodies overlap (touching is fine)."""
    assert bodies, "no bodies"
    names = [b.name for b in bodies]
    assert len(set(names)) == len(names), f"duplicate body names: {names}"
    shapes = []
    for b in bodies:
        assert b.material in ("rigid", "expanding"), b.material
        s = b.shape
        assert is_valid(s), f"{b.name}: invalid solid"
        assert len(s.solids()) == 1, f"{b.name}: {len(s.solids())} solids"
        assert s.volume > 0, f"{b.name}: volume {s.volume}"
        shapes.append(s)
    for (i, a), (j, c) in combinations(enumerate(shapes), 2):
        v = common_volume(a, c)
        assert v <= overlap_tol, f"{bodies[i].name} ({bodies[i].material}) overlaps {bodies[j].name} ({bodies[j].material}) by {v} mm^3"
