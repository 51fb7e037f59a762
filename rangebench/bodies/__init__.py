"""Characters: SMPL-X motions of the ten intents, COCO keypoints, body backends
(anny, mannequin-x, smplx), rendering into a camera view, and real-person cutouts.

Public API::

    from rangebench.bodies import generate_motion, coco_keypoints_3d, get_body, render_character, load_cutout

    m = generate_motion("come to me", seed=0, n_frames=120, fps=30.0)  # Motion (SMPL-X params), seeded
    kp = coco_keypoints_3d(m, body_height_m=1.75)   # (T, 17, 3) character frame, ~10 us/frame
    posed = get_body("anny").pose(m, height_m=1.75, palette_seed=7)   # PosedSequence
    posed.vertices(t), posed.keypoints_3d(t), posed.faces, posed.vertex_colors
    res, kpt_px, kpt_vis, kpt_world = render_character(renderer, posed, t, anchor_world_m, yaw_rad,
                                                       cam, pose, light)   # or None if not in view
    cut = load_cutout("avatars/cutouts/rendered_go_away")   # .frames_rgba, .keypoints, .meta

- Character frame: z up, facing +y at yaw 0, feet on z = 0; world = Rz(yaw) @ p + anchor
  (``rendering.character_to_world``). Motions are SMPL-X (y up) parameters.
- ``save_motion`` / ``load_motion``: npz; load also reads AMASS, SMPL-X-parameter and
  Kimodo npz files. ``motions.mirror_motion`` swaps handedness.
- Backends: ``anny`` (default; shipped low-poly asset, no anny build at run time),
  ``mannequin`` (mannequin-x wooden doll, decimated), ``smplx`` (needs the user's
  ``SMPLX_NEUTRAL.npz``: ``model_dir=`` or ``$RANGEBENCH_SMPLX_DIR``).
- Cutouts: ``cutout.extract_cutout`` (a video), ``cutout.extract_photo_cutout`` (a photo: static,
  no intent; CLI ``rangebench avatars cutout`` for both) and
  ``cutout.save_cutout``; the folder format is in ``rangebench/bodies/cutout.py``.

Light to import: the body backends load lazily through ``get_body``.
"""

from __future__ import annotations

from rangebench.bodies.base import Body, Palette, PosedSequence
from rangebench.bodies.keypoints import coco_keypoints_3d
from rangebench.bodies.motions import INTENTS, generate_motion, load_motion, save_motion
from rangebench.errors import RangebenchError

BODIES = ("anny", "mannequin", "smplx")

__all__ = ["INTENTS", "BODIES", "Body", "Palette", "PosedSequence", "generate_motion", "load_motion", "save_motion",
           "coco_keypoints_3d", "get_body", "render_character", "load_cutout"]


def get_body(name: str = "anny", **opts) -> Body:
    """A body backend: ``"anny"`` (default; opts ``lod="high"|"low"``, ``preset``),
    ``"mannequin"`` (opts ``kind="wooden"|"convex"``, ``lod``, ``n_faces``) or
    ``"smplx"`` (opts ``model_dir``; else ``$RANGEBENCH_SMPLX_DIR``)."""
    if name == "anny":
        from rangebench.bodies.anny_body import AnnyBody

        return AnnyBody(**opts)
    if name == "mannequin":
        from rangebench.bodies.mannequin_body import MannequinBody

        return MannequinBody(**opts)
    if name == "smplx":
        from rangebench.bodies.smplx_body import SmplxBody

        return SmplxBody(**opts)
    raise RangebenchError(f"unknown body {name!r}; expected one of: {', '.join(BODIES)}")


def __getattr__(name):  # lazy: rendering pulls in pyrender, cutouts pull in OpenCV
    if name == "render_character":
        from rangebench.bodies.rendering import render_character

        return render_character
    if name == "load_cutout":
        from rangebench.bodies.cutout import load_cutout

        return load_cutout
    raise AttributeError(name)
