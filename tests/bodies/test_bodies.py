"""Body backends and character rendering: crop == full render, keypoints in the
silhouette, visibility flags, posed geometry."""

import numpy as np
import pytest

from rangebench import camera
from rangebench.bodies import coco_keypoints_3d, generate_motion, get_body
from rangebench.bodies.motions import _Pose
from rangebench.bodies.rendering import character_to_world, depth_range, render_character
from rangebench.bodies.skeleton import matrix_to_rotvec, skeleton
from rangebench.errors import RangebenchError
from rangebench.render import Light, Renderer, mesh_from_arrays
from rangebench.types import COCO_KEYPOINTS, Motion

K = {n: i for i, n in enumerate(COCO_KEYPOINTS)}


@pytest.fixture(scope="module")
def renderer():
    with Renderer() as r:
        yield r


@pytest.fixture(scope="module")
def drone():
    """A 960x540 camera 12 m up, 40 deg down, looking north at a person ~30 m away."""
    cam = camera.intrinsics(960, 540, hfov_deg=60)
    pose = camera.camera_pose([0.0, -28.0, 12.0], pitch_rad=np.radians(-22))
    return cam, pose


@pytest.fixture(scope="module", params=["mannequin", "anny"])
def posed(request):
    opts = {"auto_lod": False} if request.param == "anny" else {}
    return get_body(request.param, **opts).pose(generate_motion("happy to see you", 3), height_m=1.75)


def _alpha_of_full_render(renderer, mesh_seq, t, anchor, yaw, cam, pose):
    vw = character_to_world(mesh_seq.vertices(t), anchor, yaw)
    return renderer.render([], cam, pose, light=Light(),
                           prepared=[mesh_from_arrays(vw, mesh_seq.faces, mesh_seq.vertex_colors)]).rgba[..., 3] > 0


def test_anny_auto_lod(renderer):
    """Small characters are drawn with the coarse mesh, large ones with the fine mesh;
    both show the same person (silhouettes agree) and share one set of keypoints."""
    ps = get_body("anny").pose(generate_motion("dancing", 1), height_m=1.75)
    assert ps.coarse is not None and len(ps.coarse.faces) < len(ps.faces) / 2
    assert np.array_equal(ps.coarse.keypoints_3d(10), ps.keypoints_3d(10))
    pose = camera.camera_pose([0.0, -30.0, 10.0], pitch_rad=np.radians(-18))
    for hfov, want in ((50.0, "coarse"), (12.0, "fine")):
        cam = camera.intrinsics(960, 540, hfov_deg=hfov)
        crop = render_character(renderer, ps, 10, [0, 0, 0], 1.0, cam, pose, Light())[0]
        x0, y0, w, h = crop.viewport
        a = crop.rgba[..., 3] > 0
        fine = _alpha_of_full_render(renderer, ps, 10, [0, 0, 0], 1.0, cam, pose)[y0:y0 + h, x0:x0 + w]
        coarse = _alpha_of_full_render(renderer, ps.coarse, 10, [0, 0, 0], 1.0, cam, pose)[y0:y0 + h, x0:x0 + w]
        iou = lambda p, q: (p & q).sum() / (p | q).sum()  # noqa: E731
        drawn, other = (coarse, fine) if want == "coarse" else (fine, coarse)
        assert (h < 100) == (want == "coarse"), h
        assert iou(a, drawn) >= 0.99 and iou(a, other) > 0.75, (want, iou(a, drawn), iou(a, other))


def _still(body_pose: np.ndarray) -> Motion:
    return Motion(np.zeros((1, 3)), body_pose[None], np.zeros((1, 3)), np.zeros(10), 30.0)


def test_posed_geometry(posed):
    for t in (0, 60, 119):
        v = posed.vertices(t)
        assert v.shape == (len(posed.vertex_colors), 3)
        assert abs(v[:, 2].min()) < 0.02  # feet on the floor
    assert posed.faces.max() < len(posed.vertex_colors)
    assert posed.height_m == pytest.approx(1.75)
    # standing height: the head reaches ~1.75 m at rest
    rest = get_body(posed.name.split(":")[0]).pose(_still(np.zeros((21, 3))), height_m=1.75)
    assert 1.70 < rest.vertices(0)[:, 2].max() < 1.80
    # clothing: at least 4 distinct colours (skin, shirt, trousers, shoes/hair)
    assert len(np.unique(posed.vertex_colors[:, :3] // 32, axis=0)) >= 4


@pytest.mark.parametrize("hfov_deg", [60.0, 25.0])  # the person ~55 px and ~140 px tall
def test_crop_render_matches_full_render(posed, renderer, drone, hfov_deg):
    _, pose = drone
    cam = camera.intrinsics(960, 540, hfov_deg=hfov_deg)
    for t in (10, 40, 100):
        out = render_character(renderer, posed, t, [1.0, 2.0, 0.0], 2.5, cam, pose, Light())
        assert out is not None
        crop, kp, vis, kw = out
        x0, y0, w, h = crop.viewport
        assert 25 < h < 200 and w < 200  # a small viewport, not the frame
        vw = character_to_world(posed.vertices(t), [1.0, 2.0, 0.0], 2.5)
        near, far = depth_range(camera.project(cam, pose, vw).depth_m)  # the clip planes render_character used
        full = renderer.render([], cam, pose, light=Light(), znear_m=near, zfar_m=far,
                               prepared=[mesh_from_arrays(vw, posed.faces, posed.vertex_colors)])
        ref = full.rgba[y0:y0 + h, x0:x0 + w]
        # nothing of the character lies outside the crop
        assert full.rgba[..., 3].astype(bool).sum() == ref[..., 3].astype(bool).sum()
        a, b = crop.rgba[..., 3] > 0, ref[..., 3] > 0
        iou = (a & b).sum() / (a | b).sum()
        close = (np.abs(crop.rgba.astype(int) - ref.astype(int)) <= 2).all(-1).mean()
        assert iou >= 0.99, (t, iou)
        assert close >= 0.999, (t, close)
        d_ok = np.isfinite(crop.depth_m) & np.isfinite(full.depth_m[y0:y0 + h, x0:x0 + w])
        assert np.allclose(crop.depth_m[d_ok], full.depth_m[y0:y0 + h, x0:x0 + w][d_ok], atol=0.01)


def test_keypoints_inside_silhouette(posed, renderer, drone):
    cam, pose = drone
    for t in (0, 50, 100):
        crop, kp, vis, kw = render_character(renderer, posed, t, [0.0, 0.0, 0.0], np.pi, cam, pose, Light())
        x0, y0, w, h = crop.viewport
        alpha = crop.rgba[..., 3] > 0
        import cv2
        grown = cv2.dilate(alpha.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
        assert (vis > 0).all()  # fully in the image
        for k in range(17):
            u, v = int(kp[k, 0]) - x0, int(kp[k, 1]) - y0
            assert grown[v, u], (posed.name, t, COCO_KEYPOINTS[k])
        # the box of the keypoints sits inside the rendered box
        assert kp[:, 1].min() >= y0 and kp[:, 1].max() <= y0 + h


def test_visibility_flags_known_occlusion(renderer):
    """Standing with the right hand behind the back, seen at eye height from the front,
    from behind and from the right side."""
    skel = skeleton(None)
    P = _Pose(np.zeros(1), skel)
    P.arm("R", np.array([[-0.10, -0.40, -0.18]]), pole=(0.6, -0.3, -0.6))  # hand behind the back
    P.relaxed_arm("L", np.random.default_rng(0), amp=0.0)
    still = _still(matrix_to_rotvec(P.L)[0, 1:])
    cam = camera.intrinsics(480, 480, hfov_deg=30)
    pose = camera.camera_pose([0.0, -6.0, 1.2], pitch_rad=0.0)  # looking north
    for body in ("mannequin", "anny"):
        ps = get_body(body).pose(still, height_m=1.75)
        # yaw pi: the character faces south, towards the camera
        _, _, front, _ = render_character(renderer, ps, 0, [0, 0, 0], np.pi, cam, pose)
        _, _, back, _ = render_character(renderer, ps, 0, [0, 0, 0], 0.0, cam, pose)
        # yaw -pi/2: facing east
        _, _, side, _ = render_character(renderer, ps, 0, [0, 0, 0], -np.pi / 2, cam, pose)
        assert front[K["nose"]] == 2 and back[K["nose"]] == 1, body
        assert front[K["right_wrist"]] == 1 and back[K["right_wrist"]] == 2, body
        assert front[K["left_shoulder"]] == 2 and front[K["left_knee"]] == 2 and back[K["left_knee"]] == 2, body
        # facing east: the camera sees the character's right side; the left knee and
        # shoulder are behind the right leg and the chest
        assert side[K["right_knee"]] == 2 and side[K["left_knee"]] == 1, body
        assert side[K["right_shoulder"]] == 2 and side[K["left_shoulder"]] == 1, body


def test_outside_image(renderer, drone):
    cam, pose = drone
    ps = get_body("mannequin").pose(generate_motion("dancing", 0), height_m=1.75)
    assert render_character(renderer, ps, 0, [0.0, -40.0, 0.0], 0.0, cam, pose) is None  # behind the camera
    assert render_character(renderer, ps, 0, [200.0, 0.0, 0.0], 0.0, cam, pose) is None  # far to the side
    # straddling the left image edge: keypoints beyond it are flagged 0, the viewport is clipped
    u_edge = camera.pixel_to_ground(cam, pose, [[0.0, 400.0]]).point_m[0]
    crop, kp, vis, _ = render_character(renderer, ps, 0, u_edge, 0.0, cam, pose)
    assert crop.viewport[0] == 0
    assert ((kp[:, 0] < 0) == (vis == 0)).all() and (vis == 0).any() and (vis > 0).any()


def test_fk_and_mannequin_keypoints_agree():
    m = generate_motion("we have a deal", 2)
    ps = get_body("mannequin").pose(m)
    fk = coco_keypoints_3d(m)
    assert np.allclose(ps.keypoints_3d(30), fk[30])


def test_anny_follows_the_motion():
    """Retargeted anny keypoints track the SMPL-X keypoints (different body proportions:
    within ~20 cm) and the raised waving wrist is above the head."""
    m = generate_motion("happy to see you", 0)
    ps = get_body("anny").pose(m, height_m=1.75)
    fk = coco_keypoints_3d(m, body_height_m=1.75)
    for t in (20, 60, 100):
        kp = ps.keypoints_3d(t)
        assert np.linalg.norm(kp - fk[t], axis=1).max() < 0.2
        wrist = kp[K["right_wrist"]] if fk[t, K["right_wrist"], 2] > fk[t, K["left_wrist"], 2] else kp[K["left_wrist"]]
        assert wrist[2] > kp[K["nose"], 2]


def test_body_errors(tmp_path, monkeypatch):
    with pytest.raises(RangebenchError, match="unknown body"):
        get_body("robot")
    monkeypatch.delenv("RANGEBENCH_SMPLX_DIR", raising=False)
    with pytest.raises(RangebenchError, match="smpl-x.is.tue.mpg.de"):
        get_body("smplx")
    with pytest.raises(RangebenchError, match="SMPLX_NEUTRAL.npz not found"):
        get_body("smplx", model_dir=tmp_path)
    with pytest.raises(RangebenchError, match="anny_missing.npz: anny body asset missing"):
        get_body("anny", asset=tmp_path / "anny_missing.npz")
