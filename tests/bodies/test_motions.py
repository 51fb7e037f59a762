"""Intent motions: determinism, distinctness, plausibility, npz I/O, AMASS import, keypoint speed."""


import numpy as np
import pytest

from rangebench.bodies import INTENTS, coco_keypoints_3d, generate_motion, load_motion, save_motion
from rangebench.bodies.keypoints import joints_3d
from rangebench.bodies.motions import mirror_motion
from rangebench.bodies.skeleton import J, forward_kinematics, skeleton
from rangebench.errors import RangebenchError
from rangebench.types import INTENTS as TYPES_INTENTS
from rangebench.types import Motion


@pytest.fixture(scope="module")
def motions():
    return {(it, s): generate_motion(it, s) for it in INTENTS for s in range(4)}


def test_intents_are_the_ten_of_the_paper():
    assert INTENTS == TYPES_INTENTS and len(INTENTS) == 10


def test_deterministic_and_seed_dependent(motions):
    a = generate_motion("come to me", 0)
    assert np.array_equal(a.body_pose, motions[("come to me", 0)].body_pose)
    assert np.array_equal(a.transl, motions[("come to me", 0)].transl)
    assert not np.allclose(a.body_pose, motions[("come to me", 1)].body_pose)
    assert a.n_frames == 120 and a.fps == 30.0 and a.intent == "come to me"


def _rel(m):
    k = coco_keypoints_3d(m)
    return k - k[:, 11:13].mean(1, keepdims=True)


def test_intents_are_distinct(motions):
    """Pairwise RMS distance of hip-centred keypoint trajectories between intents is
    well above zero, and a 1-NN on simple 2D (front view) trajectory features finds the
    right intent for most samples (separable, with real within-class variation)."""
    rel = {k: _rel(m) for k, m in motions.items()}
    for i, a in enumerate(INTENTS):
        for b in INTENTS[i + 1:]:
            d = np.sqrt(((rel[(a, 0)] - rel[(b, 0)]) ** 2).sum(-1).mean())
            assert d > 0.05, (a, b, d)
    X, y = [], []
    for (it, _), r in rel.items():
        xz = r[..., [0, 2]]
        X.append(np.concatenate([xz.mean(0).ravel(), xz.std(0).ravel(), 10 * np.abs(np.diff(xz, axis=0)).mean(0).ravel()]))
        y.append(it)
    X, y = np.array(X), np.array(y)
    D = np.linalg.norm(X[:, None] - X[None], axis=-1)
    np.fill_diagonal(D, np.inf)
    acc = float((y[D.argmin(1)] == y).mean())
    assert 0.7 <= acc, acc
    # within-class variation is real: samples of one intent differ
    assert np.sqrt(((rel[("dancing", 0)] - rel[("dancing", 1)]) ** 2).sum(-1).mean()) > 0.02


def test_physically_plausible(motions):
    for (it, s), m in motions.items():
        assert m.n_frames >= 105
        skel = skeleton(m.betas)
        j = forward_kinematics(m.global_orient, m.body_pose, m.transl, skel)
        ankle_h = skel.joints_m[J["left_ankle"], 1] - skel.floor_y_m
        lowest_ankle = (j[:, [J["left_ankle"], J["right_ankle"]], 1] - skel.floor_y_m).min(1)
        # a foot on the floor in every frame (ankle at its standing height), unless jumping
        if it not in ("enthusiastic", "surprise"):  # jumps / the startle's hop back
            assert np.all(lowest_ankle < ankle_h + 0.03), (it, s, lowest_ankle.max())
        assert np.all(lowest_ankle > ankle_h - 0.06), (it, s, lowest_ankle.min())
        # hinge joints within range: elbows/knees bend about one axis by 0..150 deg
        for name in ("left_elbow", "right_elbow", "left_knee", "right_knee"):
            ang = np.degrees(np.linalg.norm(m.body_pose[:, J[name] - 1], axis=-1))
            assert ang.max() <= 150.5, (it, s, name, ang.max())
        # smooth: no joint jumps more than 25 cm between frames (surprise is fast, not teleporting)
        assert np.abs(np.diff(j, axis=0)).max() < 0.25, (it, s)  # < 7.5 m/s at 30 fps


def test_keypoints_frame_and_height():
    m = generate_motion("laughing", 3)
    k = coco_keypoints_3d(m, body_height_m=1.80)
    assert k.shape == (m.n_frames, 17, 3)
    # character frame: z up, facing +y: the nose is in front of the ears, the left side at -x
    assert np.all(k[:, 0, 1] > k[:, 3:5, 1].mean(1))
    assert np.all(k[:, 5, 0] < k[:, 6, 0])  # left shoulder at -x (facing +y, x = right)
    rest = Motion(np.zeros((1, 3)), np.zeros((1, 21, 3)), np.zeros((1, 3)), np.zeros(10), 30.0)
    kr = coco_keypoints_3d(rest, body_height_m=1.75)
    assert 0.04 < kr[0, 15, 2] < 0.12  # ankles just above the floor
    assert 1.55 < kr[0, 0, 2] < 1.70  # nose
    assert abs(kr[0, 5, 0] + kr[0, 6, 0]) < 0.03  # shoulders symmetric about x = 0


def test_mirror_swaps_handedness():
    m = generate_motion("happy to see you", 2)
    k, km = coco_keypoints_3d(m), coco_keypoints_3d(mirror_motion(m))
    # the waving wrist of one becomes the other wrist of the mirror, x negated
    assert np.allclose(km[:, 9, 2], k[:, 10, 2], atol=0.05)
    assert np.allclose(km[:, 9, 0], -k[:, 10, 0], atol=0.05)


def test_npz_round_trip(tmp_path):
    m = generate_motion("surprise", 5, n_frames=110, fps=25.0)
    p = save_motion(tmp_path / "a.npz", m)
    m2 = load_motion(p)
    for f in ("global_orient", "body_pose", "transl", "betas"):
        assert np.array_equal(getattr(m, f), getattr(m2, f))
    assert (m2.fps, m2.intent, m2.name, m2.n_frames) == (25.0, "surprise", m.name, 110)


def test_amass_import(tmp_path):
    """An AMASS-style clip (z-up world, offset trans, 165-dim SMPL-X poses, 120 fps)."""
    m = generate_motion("go away", 1)
    C = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # y-up -> z-up (AMASS world)
    from rangebench.bodies.skeleton import matrix_to_rotvec, rotvec_to_matrix
    go = matrix_to_rotvec(C @ rotvec_to_matrix(m.global_orient))
    j0 = skeleton(m.betas).joints_m[0]
    trans = (m.transl + j0) @ C.T - j0 + np.array([3.0, -2.0, 0.8])
    poses = np.zeros((m.n_frames, 165))
    poses[:, :3], poses[:, 3:66] = go, m.body_pose.reshape(-1, 63)
    np.savez(tmp_path / "amass.npz", poses=poses, trans=trans, mocap_framerate=np.array(120.0),
             betas=np.concatenate([m.betas, np.zeros(6)]), gender="neutral")
    a = load_motion(tmp_path / "amass.npz", intent="go away")
    assert a.fps == 120.0 and a.intent == "go away" and a.n_frames == m.n_frames
    # same body motion in the character frame, up to the start position
    k, ka = joints_3d(m), joints_3d(a)
    k -= k[:1, :1] * np.array([1, 1, 0])
    ka -= ka[:1, :1] * np.array([1, 1, 0])
    assert np.abs(k - ka).max() < 0.01
    # SMPL-X (Kimodo-style) parameter names, body_pose flattened to (T, 63)
    np.savez(tmp_path / "k.npz", global_orient=m.global_orient, body_pose=m.body_pose.reshape(-1, 63),
             transl=m.transl, betas=m.betas, fps=30)
    kk = load_motion(tmp_path / "k.npz")
    assert np.abs(joints_3d(kk) - joints_3d(m)).max() < 0.01
    # Kimodo's native output: local rotation matrices of the 22 SMPL-X joints + pelvis positions
    R = rotvec_to_matrix(np.concatenate([m.global_orient[:, None], m.body_pose], axis=1))
    root = forward_kinematics(m.global_orient, m.body_pose, m.transl, skeleton(None))[:, 0] + [0.5, 0.0, -1.0]
    np.savez(tmp_path / "kn.npz", local_rot_mats=R[None], root_positions=root[None], foot_contacts=np.zeros((m.n_frames, 4)))
    kn = load_motion(tmp_path / "kn.npz", intent="go away")
    kn = Motion(kn.global_orient, kn.body_pose, kn.transl, m.betas, kn.fps, kn.intent)
    k0, k1 = joints_3d(m), joints_3d(kn)
    k0 -= k0[:1, :1] * np.array([1, 1, 0])
    k1 -= k1[:1, :1] * np.array([1, 1, 0])
    assert kn.fps == 30.0 and np.abs(k0 - k1).max() < 0.03


def test_bad_motion_files(tmp_path):
    with pytest.raises(RangebenchError, match="not found"):
        load_motion(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(RangebenchError, match="junk.npz: not a readable"):
        load_motion(tmp_path / "junk.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(RangebenchError, match="other.npz: no motion found"):
        load_motion(tmp_path / "other.npz")
    np.savez(tmp_path / "short.npz", poses=np.zeros((10, 30)))
    with pytest.raises(RangebenchError, match="short.npz: poses must be"):
        load_motion(tmp_path / "short.npz")
    with pytest.raises(RangebenchError, match="unknown intent"):
        generate_motion("wave", 0)


def test_cli_motions(tmp_path):
    import json

    from tests.helpers.cli import run_cli

    r = run_cli("avatars", "motions", "--list", "--json")
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["intents"] == list(INTENTS)
    outs = []
    for d in ("a", "b"):
        r = run_cli("avatars", "motions", "--intent", "come to me", "--n", "3", "--seed", "7", "--out", tmp_path / d, "--json")
        assert r.returncode == 0, r.stderr
        outs.append(json.loads(r.stdout)["files"])
    assert len(outs[0]) == 3
    for a, b in zip(*outs):
        assert open(a, "rb").read() == open(b, "rb").read()
    assert load_motion(outs[0][1]).name == generate_motion("come to me", 8).name
    r = run_cli("avatars", "motions", "--intent", "wave", "--out", tmp_path / "c")
    assert r.returncode == 1 and "unknown intent" in r.stderr and "Traceback" not in r.stderr


def test_cli_preview(tmp_path):
    import json

    from rangebench.video import probe
    from tests.helpers.cli import run_cli

    p = save_motion(tmp_path / "m.npz", generate_motion("laughing", 1, n_frames=40))
    r = run_cli("avatars", "preview", p, "--out", tmp_path / "p.mp4", "--body", "mannequin", "--size", "160", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["n_frames"] == 40 and out["intent"] == "laughing" and 60 < out["person_px"] < 150
    info = probe(tmp_path / "p.mp4")
    assert info["n_frames"] == 40 and info["codec"] == "h264" and info["width_px"] == 160
    r = run_cli("avatars", "preview", tmp_path / "none.npz", "--out", tmp_path / "q.mp4")
    assert r.returncode == 1 and "none.npz: motion file not found" in r.stderr


def test_none_motions_walk_or_stand_with_feet_on_the_floor():
    from rangebench.bodies.keypoints import coco_keypoints_3d

    travel = []
    for s in range(12):
        m = generate_motion("none", s)
        assert m.intent == "none" and m.n_frames == 120
        kp = coco_keypoints_3d(m)
        assert abs(kp[:, 15:17, 2].min() - 0.08) < 0.04  # ankles just above the floor
        travel.append(np.linalg.norm(kp[-1, 11:13].mean(0)[:2] - kp[0, 11:13].mean(0)[:2]))
    travel = np.array(travel)
    # some walk (metres in 4 s), most stay put (idling, looking around, shrugging...)
    assert (travel > 1.5).sum() >= 2 and (travel < 0.1).sum() >= 6


def test_variety_is_its_own_stream_and_plain_motions_stay_as_they_were():
    plain = generate_motion("come to me", 0)
    # the value of the plain motion before variety existed (commit 60f637f)
    assert float(np.abs(plain.body_pose).sum()) == pytest.approx(787.1437993304916, rel=1e-9)
    v = generate_motion("come to me", 0, variety=True)
    assert v.intent == "come to me" and v.name.endswith("v") and not np.allclose(v.body_pose, plain.body_pose)
    assert np.allclose(generate_motion("dancing", 4, variety=True).body_pose,
                       generate_motion("dancing", 4, variety=True).body_pose)
