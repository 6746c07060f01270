"""Pictures of a simulated activation (:class:`~evocad.simulation.trajectory.Trajectory`).

* :func:`render_final` - a PNG of the final simulated state over the target, coloured by the distance of
  every measured point to its target point;
* :func:`render_gif` - an animated GIF of the activation, from the printed (flat) part to the final state;
* :func:`animate_in_viewer` - the same fold played in the VS Code OCP CAD Viewer (ocp-vscode's Animation
  API), with the keyframes from the pure function :func:`viewer_tracks`.

The structure is drawn as a skeleton from the trajectory's body poses: bars as tubes of the profile's bar
diameter along their rigid length, nodes and elbows as spheres of the node diameter with arms out to their
joint anchors, every joint as a tube between its two anchor points, and fold joints as dark grey disks
(like their stoppers; stretch primitives purple) in the middle of that span.  The final picture shows the
structure mapped onto the target by ``traj.registration`` (the film fits every frame, see
:func:`frame_registrations`).  The colour of every piece is the distance (mm) of the nearby measured
points (grid nodes, curve vertices) to their target points, interpolated along the skeleton.

The PNG and the GIF are rendered off-screen with pyvista (the ``render`` extra:
``pip install 'evocad[render]'``) and written atomically; any
failure is an :class:`~evocad.errors.ExportError` and leaves no file behind.

Modules: :mod:`.frames` (frame selection, final metrics, per-frame registration), :mod:`.skeleton` (the
drawn structure, pure geometry), :mod:`.scene` (per-trajectory constants), :mod:`.drawing` (pyvista),
:mod:`.writers` (PNG / GIF files), :mod:`.animation` (OCP CAD Viewer).
"""

from __future__ import annotations

from .animation import ViewerTracks, add_tracks, animate_in_viewer, assembly_placements, viewer_tracks
from .drawing import DISTANCE_TITLE
from .frames import final_metrics, frame_registrations, sample_frames
from .skeleton import Skeleton
from .writers import render_final, render_gif

__all__ = [
    "Skeleton",
    "render_final",
    "render_gif",
    "animate_in_viewer",
    "viewer_tracks",
    "assembly_placements",
    "add_tracks",
    "ViewerTracks",
    "final_metrics",
    "sample_frames",
    "frame_registrations",
    "DISTANCE_TITLE",
]
