"""Scenes: the drone clip characters are placed into, with its camera, per-frame poses
and ground map. Procedural scenes (``park``, ``resort``) render their own 4K footage
(cached under ``footage/<name>/<key>/``); user scenes point at a real clip with its
telemetry.

The API used by ``place`` and ``rangebench scenes`` (eval and replay read the run folder
instead, ``rangebench.runfolder``)::

    load_scene_config(name_or_path) -> SceneConfig     # pydantic; one-line RangebenchError on a bad field
    list_scenes() -> list[dict]                        # name, path, kind, rendered, folder
    open_scene(name_or_path, *, size=None, frames=None, render=True, progress=True) -> SceneFootage

    SceneFootage:
        name, folder, clip_path, tlog_path, camera, fps, n_frames, sequence_length, n_sequences,
        geo_ref, poses (one CameraPose per frame, read back from clip.tlog),
        ground_classes {id: name}, allowed_classes, sun_direction_world (3,) (light travel direction)
        surface_points(frame, uv_px) -> (points (n, 3), class ids (n,))  # -1 / NaN: sky, canopy, wall
        allowed_mask(frame, downscale=8) -> (H//d, W//d) bool
        ground_class_at_world(xy_m) -> (n,) class ids
        occluder_meshes() -> list[MeshItem]          # [] for user footage
        occluder_depth(frame, viewport) -> (h, w) float32, inf where no object
        depth_map(frame, downscale=8) -> (H//d, W//d) float32 depth of the first surface (ground/object)
        frames(start=0, stop=None, stride=1)         # iterator of (index, rgb)
        color_stats() -> dict                        # mean/std per channel, noise and blur used
        sequences() -> [(frame_start, frame_stop)]

Pixel convention: ``uv_px`` are continuous pixel coordinates; pixel index (i, j)
covers [i, i+1) x [j, j+1) and its centre is (i + 0.5, j + 0.5) (pyrender's convention;
with cx = W/2 the principal point is the image centre). ``allowed_mask`` cell (r, c) is
sampled at ((c + 0.5) d, (r + 0.5) d).
"""

from rangebench.scenes.catalog import list_scenes, open_scene
from rangebench.scenes.config import SceneConfig, load_scene_config
from rangebench.scenes.footage import ProceduralFootage, SceneFootage, footage_root
from rangebench.scenes.world import GROUND_CLASSES

__all__ = ["GROUND_CLASSES", "ProceduralFootage", "SceneConfig", "SceneFootage", "footage_root", "list_scenes",
           "load_scene_config", "open_scene"]
