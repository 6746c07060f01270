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


def unsupported_bodies(assembly, tol: float = 1e-4) -> list[str]:
    """Names of placed bodies that neither touch the bed plane (the lowest z of the part) nor touch,
    through a chain of touching bodies, one that does: what a slicer would have to print in mid-air."""
    from OCP.BRepExtrema import BRepExtrema_DistShapeShape

    placed = [(("/".join(p.path[1:])), p.shape) for p in assembly.placements()]
    boxes = [s.bounding_box() for _, s in placed]
    z0 = min(b.min.Z for b in boxes)
    supported = {i for i, b in enumerate(boxes) if b.min.Z - z0 <= tol}
    todo = list(supported)

    def near(i: int, j: int) -> bool:
        a, b = boxes[i], boxes[j]
        if (a.min.X > b.max.X + tol or b.min.X > a.max.X + tol or a.min.Y > b.max.Y + tol
                or b.min.Y > a.max.Y + tol or a.min.Z > b.max.Z + tol or b.min.Z > a.max.Z + tol):
            return False
        d = BRepExtrema_DistShapeShape(placed[i][1].wrapped, placed[j][1].wrapped)
        return d.IsDone() and d.Value() <= tol

    while todo:
        i = todo.pop()
        for j in range(len(placed)):
            if j not in supported and near(i, j):
                supported.add(j)
                todo.append(j)
    return [placed[i][0] for i in range(len(placed)) if i not in supported]
