"""A tiny real run folder for eval tests: a rendered mannequin-x person in a short
H.264 clip seen from a drone camera, with literal ground truth (docs/run-folder.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rangebench.camera import camera_pose, intrinsics, project, slant_range_m
from rangebench.types import COCO_KEYPOINTS, COCO_SKELETON

W, H, FPS = 640, 384, 30.0
ALT_M = 4.0
PITCH_RAD = -0.45

# mannequin joint -> COCO keypoint (face points from the head joint)
_COCO_FROM_JOINT = {"left_shoulder": "L_Shoulder", "right_shoulder": "R_Shoulder", "left_elbow": "L_Elbow",
                    "right_elbow": "R_Elbow", "left_wrist": "L_Wrist", "right_wrist": "R_Wrist",
                    "left_hip": "L_Hip", "right_hip": "R_Hip", "left_knee": "L_Knee", "right_knee": "R_Knee",
                    "left_ankle": "L_Ankle", "right_ankle": "R_Ankle"}
# SMPL-X body (x left, y up, z forward) -> world ENU, facing south (towards a camera that looks north)
_R_WORLD_FROM_BODY = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])


def person_mesh(anchor_xy_m):
    """Vertices (n, 3) world, faces, vertex colours and COCO keypoints (17, 3) world of a
    standing mannequin (arms down) with its feet at ``anchor_xy_m`` on z = 0."""
    import mannequin as mx

    m = mx.Mannequin("wooden")
    pose = m.rest_pose()
    bp = np.array(pose["body_pose"], float)
    bp[15] = [0, 0, -1.2]  # L_Shoulder (body_pose skips the pelvis): arm down
    bp[16] = [0, 0, 1.2]
    pose["body_pose"] = bp
    v = np.asarray(m.vertices(pose), float) @ _R_WORLD_FROM_BODY.T
    J = np.asarray(m.joint_transforms(pose), float)[:, :3, 3] @ _R_WORLD_FROM_BODY.T
    shift = np.array([anchor_xy_m[0], anchor_xy_m[1], -v[:, 2].min()])
    v, J = v + shift, J + shift
    names = list(m.joint_names)
    head = J[names.index("Head")]
    kp = np.zeros((17, 3))
    for i, n in enumerate(COCO_KEYPOINTS):
        if n in _COCO_FROM_JOINT:
            kp[i] = J[names.index(_COCO_FROM_JOINT[n])]
        else:  # face: in front of the head (the person faces -y)
            dx = {"nose": 0, "left_eye": 0.03, "right_eye": -0.03, "left_ear": 0.07, "right_ear": -0.07}[n]
            kp[i] = head + [dx, -0.1 if "ear" not in n else 0.0, 0.05]
    # shirt / trousers / skin colours by height so the body reads as a person
    z = v[:, 2] / v[:, 2].max()
    col = np.where(z[:, None] > 0.85, [224, 172, 140], np.where(z[:, None] > 0.5, [40, 90, 200], [50, 50, 60]))
    return v, np.asarray(m.faces, np.int64), np.c_[col, np.full(len(v), 255)].astype(np.uint8), kp


def build_run(run_dir: Path, n_frames: int = 6, near_xy=(0.0, 7.0), far_xy=(1.5, 25.0), protocol: str = "park",
              sequence_length: int = 120, move_m: float = 0.02) -> dict:
    """Write a run folder with two characters (near: big, far: tiny; ``far_xy=None``: only
    the near one, as in a resort clip). Returns facts the tests check against
    (distances, pixel heights, GT boxes and keypoints per character)."""
    from rangebench.render import MeshItem, Renderer
    from rangebench.video import VideoWriter

    run_dir.mkdir(parents=True, exist_ok=True)
    cam = intrinsics(W, H, hfov_deg=60.0)
    poses = [camera_pose([move_m * i, 0.0, ALT_M], pitch_rad=PITCH_RAD) for i in range(n_frames)]
    chars = [(1, "avatar", near_xy)] + ([(2, "cutout", far_xy)] if far_xy is not None else [])
    meshes = {cid: person_mesh(xy) for cid, _, xy in chars}
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:H, 0:W]
    ground = np.stack([90 + 20 * np.sin(xx / 17.0), 120 + 15 * np.cos(yy / 11.0), np.full_like(xx, 70.0)], -1)
    renders = {}
    images, anns, facts = [], [], {"distance_m": {}, "pixel_height": {}, "box": {}, "kpts": {}}
    with Renderer() as r, VideoWriter(run_dir / "composite.mp4", FPS, W, H, crf=18) as vw:
        for f, pose in enumerate(poses):
            frame = ground + rng.normal(0, 3, ground.shape)
            for cid, source, xy in chars:
                v, faces, col, kp = meshes[cid]
                if move_m or f == 0:  # a still camera sees the same render every frame
                    renders[cid] = r.render([MeshItem(v, faces, vertex_colors=col)], cam, pose)
                res = renders[cid]
                a = res.rgba[..., 3:4] / 255.0
                frame = frame * (1 - a) + res.rgba[..., :3] * a
                ys, xs = np.nonzero(res.rgba[..., 3] > 0)
                box = [float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)]
                pr = project(cam, pose, kp)
                kpv = np.c_[pr.uv_px, np.where(pr.in_image, 2, 0)]
                foot = np.array([[xy[0], xy[1], 0.0]])
                foot_px = project(cam, pose, foot).uv_px[0]
                d = float(slant_range_m(pose, foot)[0])
                facts["distance_m"][cid] = d
                facts["pixel_height"][cid] = box[3] - box[1]
                facts["box"][(f, cid)] = box
                facts["kpts"][(f, cid)] = kpv
                anns.append({"id": len(anns) + 1, "image_id": f, "category_id": 1,
                             "bbox": [box[0], box[1], box[2] - box[0], box[3] - box[1]],
                             "area": float(a.sum()), "iscrowd": 0, "keypoints": kpv.ravel().tolist(),
                             "num_keypoints": int((kpv[:, 2] > 0).sum()), "character_id": cid,
                             "sequence": f // sequence_length,
                             "source": source, "intent": "go away", "distance_m": d,
                             "ground_range_m": float(np.hypot(*(np.array(xy) - pose.position_m[:2]))),
                             "altitude_m": ALT_M, "pixel_height": box[3] - box[1], "fits_in_tile": True,
                             "occluded_fraction": 0.0, "foot_px": foot_px.tolist()})
            vw.write(np.clip(frame, 0, 255).astype(np.uint8))
            images.append({"id": f, "file_name": f"composite.mp4#{f}", "width": W, "height": H, "frame": f,
                           "sequence": f // sequence_length})
    gt = {"info": {}, "licenses": [], "images": images, "annotations": anns,
          "categories": [{"id": 1, "name": "person", "keypoints": list(COCO_KEYPOINTS),
                          "skeleton": [list(e) for e in COCO_SKELETON]}]}
    (run_dir / "ground_truth.json").write_text(json.dumps(gt))
    (run_dir / "camera.json").write_text(json.dumps(dict(cam.to_dict(), geo_ref={"lat_deg": 47.0, "lon_deg": 8.0,
                                                                                  "ground_alt_m": 0.0})))
    np.savez(run_dir / "poses.npz", R_world_from_cam=np.stack([p.R_world_from_cam for p in poses]),
             position_m=np.stack([p.position_m for p in poses]), t_s=np.arange(n_frames) / FPS)
    (run_dir / "placements.json").write_text(json.dumps({"placements": [
        {"character_id": cid, "source": s, "asset": "mannequin", "intent": "go away",
         "anchor_world_m": [xy[0], xy[1], 0.0], "yaw_rad": 0.0, "sequence": 0, "frame_start": 0,
         "frame_stop": n_frames} for cid, s, xy in chars], "per_bin": {}}))
    seqs = [{"index": i, "frame_start": a, "frame_stop": min(a + sequence_length, n_frames)}
            for i, a in enumerate(range(0, n_frames, sequence_length))]
    (run_dir / "manifest.json").write_text(json.dumps({
        "protocol": protocol, "scene": "test", "scene_folder": "", "seed": 0, "size": [W, H], "fps": FPS,
        "n_frames": n_frames, "sequence_length": sequence_length, "sequences": seqs}))
    return facts


if __name__ == "__main__":
    import sys

    print(build_run(Path(sys.argv[1])))
