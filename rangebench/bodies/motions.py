"""The ten intent motions as seeded procedural SMPL-X generators, and motion npz I/O.

Each intent is authored from the paper's definitions (appendix, "The ten communicative
intents") as hand trajectories solved with two-bone arm IK plus spine, head, knee and
root motion. Seeded variation per sample: tempo, amplitude, handedness, repetitions
and phase, idle sway, small global turns, body shape (betas), and a per-intent style
choice. Feet stay on the ground (the root is lowered to keep the lowest foot on the
floor) except in the jumps of "enthusiastic"; elbows and knees stay within their hinge
range.

Authoring frame: SMPL-X (x = subject's left, y up, z forward). Arm targets are given
per side in "outward, up, forward" coordinates relative to the shoulder joint, so one
description serves both arms (the right arm is the mirror image).
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from rangebench.bodies.skeleton import (
    MIRROR_PERM,
    N_JOINTS,
    J,
    forward_kinematics,
    matrix_to_rotvec,
    mirror_rotvec,
    rotvec_to_matrix,
    skeleton,
    sole_heights,
)
from rangebench.errors import RangebenchError, file_error
from rangebench.types import CLASSES, INTENTS, Motion

log = logging.getLogger(__name__)

__all__ = ["INTENTS", "generate_motion", "save_motion", "load_motion", "mirror_motion"]

MOTION_FORMAT = "rangebench-motion-1"
_ELBOW_MAX = np.radians(150.0)


# ----------------------------------------------------------------------------- helpers

def _rx(a):
    return rotvec_to_matrix(np.stack([a, 0 * a, 0 * a], -1))


def _ry(a):
    return rotvec_to_matrix(np.stack([0 * a, a, 0 * a], -1))


def _rz(a):
    return rotvec_to_matrix(np.stack([0 * a, 0 * a, a], -1))


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def _stroke(phase, fast: float):
    """Periodic 0 -> 1 -> 0 profile over one cycle (phase in cycles): rises in the first
    ``fast`` fraction of the cycle (a quick stroke), returns slowly over the rest."""
    u = np.mod(phase, 1.0)
    up = _smoothstep(u / fast)
    down = 1.0 - _smoothstep((u - fast) / (1.0 - fast))
    return np.where(u < fast, up, down)


def _noise(t, rng, freq_hz: float, n: int = 3):
    """Smooth band-limited noise in about [-1, 1] (sum of random-phase sinusoids)."""
    out = np.zeros_like(t)
    for _ in range(n):
        f = freq_hz * rng.uniform(0.5, 1.5)
        out += np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi))
    return out / np.sqrt(n)


def _lerp(a, b, s):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return a + (b - a) * np.asarray(s)[..., None]


class _Pose:
    """Per-frame local joint rotations (T, 22, 3, 3) being authored, plus root motion."""

    def __init__(self, t: np.ndarray, skel):
        self.t = t
        self.T = len(t)
        self.skel = skel
        self.L = np.broadcast_to(np.eye(3), (self.T, N_JOINTS, 3, 3)).copy()
        self.root_offset = np.zeros((self.T, 3))  # extra root translation (jumps, steps), SMPL-X frame
        self.lift = np.zeros(self.T)  # height of the lowest foot above the floor (jumps)
        s, e, w = (skel.joints_m[J[n]] for n in ("left_shoulder", "left_elbow", "left_wrist"))
        self.l_upper = float(np.linalg.norm(e - s))
        self.l_fore = float(np.linalg.norm(w - e))

    def rot(self, joint: str, R: np.ndarray) -> None:
        j = J[joint]
        self.L[:, j] = self.L[:, j] @ R

    def spine(self, flex=0.0, lateral=0.0, twist=0.0) -> None:
        """Trunk flexion (+ forward), lateral bend (+ toward the left), twist (+ to the
        left), radians (T,) or scalars, spread over the three spine joints."""
        f, l, w = (np.broadcast_to(np.asarray(a, float), (self.T,)) / 3 for a in (flex, lateral, twist))
        R = _ry(w) @ _rx(f) @ _rz(-l)
        for j in ("spine1", "spine2", "spine3"):
            self.rot(j, R)

    def head(self, nod=0.0, shake=0.0, tilt=0.0) -> None:
        """Head nod (+ down), shake (+ turn left), tilt (+ ear to the left shoulder), radians."""
        n, s, ti = (np.broadcast_to(np.asarray(a, float), (self.T,)) / 2 for a in (nod, shake, tilt))
        R = _ry(s) @ _rx(n) @ _rz(-ti)
        self.rot("neck", R)
        self.rot("head", R)

    def shrug(self, side: str, a) -> None:
        """Raise a shoulder by rotating its collar (radians, + up)."""
        a = np.broadcast_to(np.asarray(a, float), (self.T,))
        self.rot(f"{'left' if side == 'L' else 'right'}_collar", _rz(a if side == "L" else -a))

    def knees(self, bend) -> None:
        """Bend both knees by ``bend`` radians keeping the feet flat (hip and ankle take
        half each); the root is lowered later so the feet stay on the floor."""
        b = np.clip(np.broadcast_to(np.asarray(bend, float), (self.T,)), 0.0, np.radians(120))
        for side in ("left", "right"):
            self.rot(f"{side}_hip", _rx(-b / 2))
            self.rot(f"{side}_knee", _rx(b))
            self.rot(f"{side}_ankle", _rx(-b / 2))

    def arm(self, side: str, hand, pole=(0.3, -0.6, -0.5)) -> None:
        """Place a wrist at ``hand`` (T, 3) metres relative to the shoulder, in
        side-normalised coordinates (outward, up, forward), by two-bone IK; the elbow
        points towards ``pole`` (3,) or (T, 3)."""
        p = np.broadcast_to(np.asarray(hand, float), (self.T, 3)).copy()
        L1, L2 = self.l_upper, self.l_fore
        d = np.linalg.norm(p, axis=-1)
        d_c = np.clip(d, abs(L1 - L2) + 0.06, L1 + L2 - 1e-3)
        u = p / np.maximum(d, 1e-9)[:, None]
        cos_a = np.clip((L1 ** 2 + d_c ** 2 - L2 ** 2) / (2 * L1 * d_c), -1, 1)
        pole = np.broadcast_to(np.asarray(pole, float), (self.T, 3))
        v = pole - (pole * u).sum(-1, keepdims=True) * u
        v = _unit(v + 1e-6 * np.array([0.0, -1.0, 0.0]))
        elbow = L1 * (cos_a[:, None] * u + np.sqrt(1 - cos_a ** 2)[:, None] * v)
        wrist = u * d_c[:, None]
        a = _unit(elbow)
        f = _unit(wrist - elbow)
        theta = np.arccos(np.clip((a * f).sum(-1), -1, 1))
        theta = np.clip(theta, 0.0, _ELBOW_MAX)
        b = f - (a * f).sum(-1, keepdims=True) * a
        # a straight arm has no bend plane: fall back to the elbow's pole side
        b = _unit(np.where(np.linalg.norm(b, axis=-1, keepdims=True) > 1e-4, b, -v))
        # rest frame of the left arm: arm along +x, forearm bends towards +z
        F = np.stack([a, b, np.cross(a, b)], axis=-1)
        F0 = np.stack([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]], axis=-1)
        R_sh = F @ F0.T
        rv_sh = matrix_to_rotvec(R_sh)
        rv_el = np.stack([0 * theta, -theta, 0 * theta], -1)
        if side == "R":
            rv_sh, rv_el = mirror_rotvec(rv_sh), mirror_rotvec(rv_el)
        name = "left" if side == "L" else "right"
        self.L[:, J[f"{name}_shoulder"]] = self.L[:, J[f"{name}_shoulder"]] @ rotvec_to_matrix(rv_sh)
        self.L[:, J[f"{name}_elbow"]] = self.L[:, J[f"{name}_elbow"]] @ rotvec_to_matrix(rv_el)

    def reset_arm(self, side: str) -> None:
        """Undo what was authored on one arm (shoulder and elbow back to rest)."""
        name = "left" if side == "L" else "right"
        for j in (f"{name}_shoulder", f"{name}_elbow"):
            self.L[:, J[j]] = np.eye(3)

    def relaxed_arm(self, side: str, rng, amp: float = 0.03) -> None:
        """An arm hanging at the side with a little sway."""
        sw = amp * _noise(self.t, rng, 0.4)
        hand = np.stack([np.full(self.T, 0.06), np.full(self.T, -0.47), 0.06 + sw], -1)
        self.arm(side, hand, pole=(0.2, 0.0, -1.0))


class _Var:
    """The seeded per-sample variation shared by all intents."""

    def __init__(self, rng: np.random.Generator):
        self.tempo = rng.uniform(0.8, 1.25)
        self.amp = rng.uniform(0.75, 1.2)
        self.left_handed = rng.random() < 0.3
        self.phase = rng.uniform(0, 1)
        self.style = rng.random()
        self.sway = rng.uniform(0.3, 1.0)
        self.turn_rad = np.radians(rng.uniform(-12, 12))
        self.onset_s = rng.uniform(0.8, 1.8)
        b = rng.normal(0, 1, 10) * np.array([0.9, 0.9, 0.5, 0.5, 0.4, 0.4, 0.3, 0.3, 0.3, 0.3])
        self.betas = np.clip(b, -2.0, 2.0)


# ----------------------------------------------------------------------------- intents
# Each takes (pose, var, rng) and authors the dominant arm as "R" (mirrored for the
# left-handed), all lengths in metres relative to the shoulder.

def _affection(P: _Pose, v: _Var, rng) -> None:
    f = 0.4 * v.tempo
    s = _smoothstep(0.5 - 0.5 * np.cos(2 * np.pi * (f * P.t + v.phase)))  # 0 open .. 1 embrace
    open_ = np.array([0.42, -0.02, 0.32]) * [v.amp, 1, 1]
    for side, dy in (("L", 0.0), ("R", -0.06)):
        hug = np.array([-0.17, -0.14 + dy, 0.30])
        P.arm(side, _lerp(open_, hug, s), pole=(0.6, -0.6, -0.3))
    P.spine(flex=np.radians(4 + 8 * s), lateral=np.radians(3) * np.sin(2 * np.pi * 0.3 * P.t))
    P.head(nod=np.radians(6 * s), tilt=np.radians(10 + 4 * s) * (1 if v.style < 0.5 else -1))


def _come_to_me(P: _Pose, v: _Var, rng) -> None:
    f = 1.0 * v.tempo
    s = _stroke(f * P.t + v.phase, fast=0.35)  # quick pull in, slower reach out
    up = rng.uniform(0.05, 0.3)
    out = np.array([0.30, up, 0.42]) * [v.amp, 1, v.amp]
    near = np.array([0.02, 0.08, 0.20])
    both = v.style < 0.45
    P.arm("R", _lerp(out, near, s), pole=(0.5, -0.8, -0.2))
    if both:
        s2 = _stroke(f * P.t + v.phase + 0.03, fast=0.35)
        P.arm("L", _lerp(out, near, s2), pole=(0.5, -0.8, -0.2))
    else:
        P.relaxed_arm("L", rng)
    P.spine(flex=np.radians(6) * (1 - s) - np.radians(2) * s, twist=np.radians(5) * (0 if both else 1))


def _dancing(P: _Pose, v: _Var, rng) -> None:
    beat = 2.0 * v.tempo  # steps per second
    ph = 2 * np.pi * (beat / 2 * P.t + v.phase)
    if v.style < 0.5:  # alternating arm pumps
        for side, off in (("R", 0.0), ("L", np.pi)):
            s = 0.5 + 0.5 * np.sin(ph + off)
            P.arm(side, _lerp([0.25, -0.22, 0.22], [0.22, 0.45 * v.amp, 0.12], s), pole=(0.8, -0.5, -0.2))
    else:  # disco point: one arm diagonal up, the other down, switching
        s = 0.5 + 0.5 * np.sin(ph)
        P.arm("R", _lerp([0.12, -0.35, 0.15], [0.35, 0.40 * v.amp, 0.15], s), pole=(0.5, -0.7, -0.4))
        P.arm("L", _lerp([0.35, 0.40 * v.amp, 0.15], [0.12, -0.35, 0.15], s), pole=(0.5, -0.7, -0.4))
    P.knees(np.radians(8 + 12 * (0.5 + 0.5 * np.cos(2 * ph))))
    P.rot("pelvis", _ry(np.radians(14) * v.amp * np.sin(ph)) @ _rz(np.radians(4) * np.sin(ph)))
    P.spine(twist=-np.radians(10) * np.sin(ph), lateral=np.radians(8) * np.sin(ph + 0.6))
    P.head(nod=np.radians(6) * np.cos(2 * ph), tilt=np.radians(6) * np.sin(ph))
    # weight shifts side to side; feet stay planted (the pelvis sways over them)
    P.root_offset[:, 0] = 0.02 * v.amp * np.sin(ph)


def _disapproval(P: _Pose, v: _Var, rng) -> None:
    shake_f = 1.8 * v.tempo
    burst = _smoothstep((P.t - 0.6) / 0.3) * (1 - _smoothstep((P.t - 0.6 - 1.6 * v.amp) / 0.3))
    if v.style < 0.6:  # crossed arms
        P.arm("R", np.full((P.T, 3), [-0.20, -0.24, 0.22]), pole=(0.4, -0.5, -0.3))
        P.arm("L", np.full((P.T, 3), [-0.19, -0.17, 0.26]), pole=(0.4, -0.5, -0.3))
    else:  # a halting, warding-off palm held forward with small pushes
        push = 0.05 * np.maximum(0, np.sin(2 * np.pi * 0.8 * v.tempo * P.t))
        P.arm("R", np.stack([np.full(P.T, 0.05), np.full(P.T, 0.02), 0.40 + push], -1), pole=(0.5, -0.8, 0.0))
        P.relaxed_arm("L", rng)
    P.head(shake=np.radians(20 * v.amp) * burst * np.sin(2 * np.pi * shake_f * P.t), nod=np.radians(8))
    P.spine(flex=-np.radians(4), lateral=np.radians(3) * _noise(P.t, rng, 0.3))


def _enthusiastic(P: _Pose, v: _Var, rng) -> None:
    f = 1.7 * v.tempo
    ph = f * P.t + v.phase
    s = _stroke(ph, fast=0.4)
    low, high = np.array([0.20, 0.05, 0.18]), np.array([0.16, 0.58, 0.04]) * [1, v.amp, 1]
    P.arm("R", _lerp(low, high, s), pole=(0.9, -0.4, -0.1))
    s2 = _stroke(ph + (0.5 if v.style < 0.3 else 0.0), fast=0.4)
    P.arm("L", _lerp(low, high, s2), pole=(0.9, -0.4, -0.1))
    jump = v.style > 0.5
    if jump:  # small hops: crouch, take off as the arms go up, land
        P.lift = 0.09 * v.amp * np.maximum(0, np.sin(2 * np.pi * (ph - 0.05))) ** 2
        P.knees(np.radians(25) * np.maximum(0, -np.sin(2 * np.pi * (ph - 0.05))))
    else:
        P.knees(np.radians(20) * (1 - s))
    P.spine(flex=-np.radians(6) * s)
    P.head(nod=-np.radians(10) * s)


def _go_away(P: _Pose, v: _Var, rng) -> None:
    f = 1.8 * v.tempo
    s = _stroke(f * P.t + v.phase, fast=0.3)  # quick outward flick, slow return
    near = np.array([-0.02, -0.18, 0.20])
    if v.style < 0.65:  # one-handed shooing to the side and away
        far = np.array([0.42, -0.30, 0.38]) * [v.amp, 1, v.amp]
        P.arm("R", _lerp(near, far, s), pole=(0.6, -0.5, -0.4))
        P.relaxed_arm("L", rng)
        turn = np.radians(18)
    else:  # two-handed pushing outward
        far = np.array([0.08, -0.05, 0.52]) * [1, 1, v.amp]
        for side in ("R", "L"):
            P.arm(side, _lerp(near + [0.12, 0.05, 0.0], far, s), pole=(0.6, -0.7, -0.2))
        turn = np.radians(6)
    P.spine(flex=-np.radians(5) - np.radians(3) * s, twist=turn)
    P.head(shake=turn * 1.2, nod=-np.radians(4))


def _happy_to_see_you(P: _Pose, v: _Var, rng) -> None:
    f = 2.0 * v.tempo
    w = np.sin(2 * np.pi * (f * P.t + v.phase))
    raise_ = _smoothstep(P.t / 0.6)
    base = np.array([0.20, 0.42, 0.10])
    hand = base + np.stack([0.14 * v.amp * w, -0.03 * np.abs(w), 0 * w], -1)
    rest = np.array([0.08, -0.46, 0.08])
    P.arm("R", rest + (hand - rest) * raise_[:, None], pole=(0.9, -0.45, 0.0))
    if v.style < 0.4:  # both arms raised, waving
        P.arm("L", rest + (base + np.stack([0.14 * v.amp * -w, 0 * w, 0 * w], -1) - rest) * raise_[:, None],
              pole=(0.9, -0.45, 0.0))
    else:
        P.relaxed_arm("L", rng)
    P.knees(np.radians(6) * (0.5 + 0.5 * np.sin(2 * np.pi * f * P.t)))
    P.spine(lateral=-np.radians(4) * w)
    P.head(tilt=np.radians(6) * w, nod=-np.radians(5))


def _laughing(P: _Pose, v: _Var, rng) -> None:
    f = 4.2 * v.tempo
    episodes = 0.5 + 0.5 * np.sin(2 * np.pi * 0.35 * P.t + 2 * np.pi * v.phase)
    pulse = np.abs(np.sin(np.pi * f * P.t)) * episodes
    bend = np.radians(14 + 12 * v.amp) * _smoothstep(episodes * 1.4)
    P.spine(flex=bend + np.radians(6) * pulse, lateral=np.radians(4) * np.sin(2 * np.pi * 0.5 * P.t))
    for side in ("L", "R"):
        P.shrug(side, np.radians(10) * pulse)
    if v.style < 0.5:  # hands on the belly
        P.arm("R", np.full((P.T, 3), [-0.07, -0.38, 0.20]), pole=(0.7, -0.4, -0.5))
        P.arm("L", np.full((P.T, 3), [-0.05, -0.42, 0.19]), pole=(0.7, -0.4, -0.5))
    else:  # one hand slapping the thigh, the other on the belly
        slap = _stroke(1.2 * v.tempo * P.t, fast=0.3)
        P.arm("R", _lerp([0.08, -0.42, 0.22], [0.10, -0.55, 0.28], slap), pole=(0.6, 0.0, -0.8))
        P.arm("L", np.full((P.T, 3), [-0.05, -0.40, 0.19]), pole=(0.7, -0.4, -0.5))
    P.head(nod=-np.radians(15) * episodes + np.radians(6) * pulse)
    P.knees(np.radians(10) * episodes)


def _surprise(P: _Pose, v: _Var, rng) -> None:
    t0 = v.onset_s
    s = _smoothstep((P.t - t0) / 0.2)  # a sharp startle, ~6 frames
    relax = 0.45 * _smoothstep((P.t - t0 - 1.2) / 1.2)
    e = s * (1 - relax)
    rest = np.array([0.06, -0.47, 0.06])
    up = np.array([0.02, 0.12, 0.26]) if v.style < 0.6 else np.array([0.30, 0.35, 0.15]) * [v.amp, v.amp, 1]
    for side, d in (("R", 0.0), ("L", 0.02)):
        P.arm(side, _lerp(rest, up + [0, d, 0], e), pole=(0.5, -0.8, -0.1))
    P.spine(flex=-np.radians(14 * v.amp) * e)
    P.head(nod=-np.radians(12) * e)
    P.knees(np.radians(15) * e)
    # recoil: a short hop back (off the ground while the body jumps back)
    P.root_offset[:, 2] = -0.10 * v.amp * s
    P.lift = 0.04 * v.amp * np.sin(np.pi * np.clip((P.t - t0) / 0.2, 0.0, 1.0))


def _we_have_a_deal(P: _Pose, v: _Var, rng) -> None:
    reach = _smoothstep((P.t - 0.2) / 0.5)
    if v.style < 0.6:  # handshake: reach forward, pump up and down
        pump = np.sin(2 * np.pi * 2.4 * v.tempo * P.t) * _smoothstep((P.t - 0.7) / 0.2)
        shake = np.array([-0.02, -0.30, 0.46]) + np.stack([0 * pump, 0.06 * v.amp * pump, 0 * pump], -1)
        rest = np.array([0.06, -0.47, 0.06])
        P.arm("R", rest + (shake - rest) * reach[:, None], pole=(0.6, -0.8, 0.0))
        P.relaxed_arm("L", rng)
        P.spine(flex=np.radians(7) * reach, twist=-np.radians(6) * reach)
    else:  # sealing: fist struck into the other palm in front of the belly, then a nod
        hit = _stroke(1.3 * v.tempo * P.t + v.phase, fast=0.25)
        P.arm("L", np.full((P.T, 3), [-0.10, -0.28, 0.30]), pole=(0.6, -0.6, -0.3))
        P.arm("R", _lerp([0.05, -0.05, 0.30], [-0.10, -0.24, 0.31], hit), pole=(0.6, -0.6, -0.3))
        P.spine(flex=np.radians(5))
    P.head(nod=np.radians(10) * (0.5 + 0.5 * np.sin(2 * np.pi * 1.4 * v.tempo * P.t)) * reach)


# ----------------------------------------------------------------------------- legs, "none"

def _legs(P: _Pose, ph, flex, knee, abduct=0.0) -> None:
    """Stepping legs: hip flexion ``flex`` (rad, + thigh forward) and knee bend ``knee``
    (rad) in the swing, hip abduction ``abduct`` (side steps); the left leg at phase
    ``ph`` (rad, (T,)), the right half a cycle later."""
    for side, off in (("left", 0.0), ("right", np.pi)):
        q = ph + off
        f = np.broadcast_to(flex, (P.T,)) * np.sin(q)
        k = np.broadcast_to(knee, (P.T,)) * np.maximum(0.0, np.sin(q + np.pi / 2)) ** 2
        a = np.broadcast_to(abduct, (P.T,)) * np.maximum(0.0, np.sin(q))
        P.rot(f"{side}_hip", _rx(-f) @ _rz(a if side == "left" else -a))
        P.rot(f"{side}_knee", _rx(k))
        P.rot(f"{side}_ankle", _rx(-0.3 * k))


def _walk(P: _Pose, v: _Var, rng, speed_mps: float, arms: bool = True) -> None:
    """A walk at ``speed_mps`` (0 = stepping in place), arms counter-swinging."""
    cadence = rng.uniform(0.8, 1.05) * (1.0 if speed_mps > 0.3 else rng.uniform(0.6, 1.0))  # strides per s
    ph = 2 * np.pi * (cadence * P.t + v.phase)
    _legs(P, ph, np.radians(rng.uniform(14, 24)) * min(1.0, 0.4 + speed_mps), np.radians(rng.uniform(30, 50)))
    if arms:
        for side, off in (("L", np.pi), ("R", 0.0)):
            sw = 0.12 * min(1.0, 0.3 + speed_mps) * np.sin(ph + off)
            P.arm(side, np.stack([np.full(P.T, 0.07), np.full(P.T, -0.46), 0.05 + sw], -1), pole=(0.2, 0.0, -1.0))
    P.rot("pelvis", _ry(np.radians(4) * np.sin(ph)))
    heading = rng.uniform(-np.pi, np.pi) if rng.random() < 0.5 else 0.0
    d = np.array([np.sin(heading), 0.0, np.cos(heading)])
    P.root_offset += (speed_mps * P.t)[:, None] * d
    P.L[:, 0] = _ry(np.full(P.T, heading)) @ P.L[:, 0]


def _none(P: _Pose, v: _Var, rng) -> None:
    """Not signalling: walking, standing, idling, looking around, shrugging, stretching,
    a phone, a scratch of the head, hands in pockets or on the hips."""
    style = rng.choice(["walk", "stand", "look", "shrug", "stretch", "phone", "scratch", "pockets", "hips",
                        "shift"], p=[0.2, 0.12, 0.12, 0.1, 0.1, 0.1, 0.07, 0.07, 0.06, 0.06])
    arms_free = style in ("stand", "look", "shift")
    if style == "walk":
        _walk(P, v, rng, rng.uniform(0.5, 1.5), arms=rng.random() < 0.8)
        if rng.random() < 0.2:  # walking while on the phone
            P.arm("R", np.full((P.T, 3), [-0.05, -0.20, 0.30]), pole=(0.5, -0.6, -0.4))
        arms_free = False
    elif style in ("stand", "shift"):
        sh = _noise(P.t, rng, 0.15)
        P.rot("pelvis", _rz(np.radians(3) * sh))
        P.knees(np.radians(4) * (0.5 + 0.5 * sh) * (2 if style == "shift" else 1))
        if style == "shift":
            _legs(P, 2 * np.pi * 0.3 * P.t, np.radians(5), np.radians(15))
    elif style == "look":
        turns = np.radians(rng.uniform(30, 70)) * _noise(P.t, rng, rng.uniform(0.15, 0.4), n=2)
        P.head(shake=turns, nod=np.radians(8) * _noise(P.t, rng, 0.2))
        P.spine(twist=0.35 * turns)
        if rng.random() < 0.3:  # shading the eyes with a hand
            P.arm("R", np.full((P.T, 3), [-0.05, 0.25, 0.18]), pole=(0.6, -0.6, -0.2))
            arms_free = False
    elif style == "shrug":
        f = rng.uniform(0.3, 0.7)
        s = _stroke(f * P.t + v.phase, fast=0.35) * (rng.uniform(0.6, 1.0))
        for side in ("L", "R"):
            P.shrug(side, np.radians(18) * s)
            P.arm(side, _lerp([0.08, -0.46, 0.08], [0.25, -0.22, 0.25], s), pole=(0.3, -0.9, 0.0))
        P.head(tilt=np.radians(10) * s * (1 if v.style < 0.5 else -1))
    elif style == "stretch":
        s = _smoothstep(0.5 - 0.5 * np.cos(2 * np.pi * (rng.uniform(0.15, 0.3) * P.t + v.phase)))
        if v.style < 0.5:  # arms overhead, a lean back or to the side
            for side in ("L", "R"):
                P.arm(side, _lerp([0.08, -0.46, 0.08], [0.08, 0.60, -0.02], s), pole=(0.8, -0.3, -0.4))
            P.spine(flex=-np.radians(8) * s, lateral=np.radians(10) * s * (1 if rng.random() < 0.5 else -1))
        else:  # arms out and back, chest open, or a neck roll
            for side in ("L", "R"):
                P.arm(side, _lerp([0.08, -0.46, 0.08], [0.50, 0.05, -0.20], s), pole=(0.3, -0.9, 0.3))
            P.head(nod=-np.radians(15) * s, tilt=np.radians(10) * np.sin(2 * np.pi * 0.2 * P.t))
    elif style == "phone":
        both = rng.random() < 0.4
        P.arm("R", np.full((P.T, 3), [-0.06, -0.22, 0.30]), pole=(0.5, -0.6, -0.4))
        if both:
            P.arm("L", np.full((P.T, 3), [-0.10, -0.24, 0.29]), pole=(0.5, -0.6, -0.4))
        elif rng.random() < 0.5:  # talking on the phone: hand at the ear
            P.arm("R", np.full((P.T, 3), [-0.12, 0.20, 0.02]), pole=(0.4, -0.8, -0.2))
        P.head(nod=np.radians(25) * (0.8 + 0.2 * _noise(P.t, rng, 0.2)))
    elif style == "scratch":
        s = _smoothstep((P.t - v.onset_s) / 0.5) * (1 - _smoothstep((P.t - v.onset_s - 1.5) / 0.5))
        rest = np.array([0.08, -0.46, 0.08])
        tgt = np.stack([np.full(P.T, -0.10), 0.30 + 0.02 * np.sin(2 * np.pi * 4 * P.t), np.zeros(P.T)], -1)
        P.arm("R", rest + (tgt - rest) * s[:, None], pole=(0.5, -0.6, -0.3))
        P.relaxed_arm("L", rng)
        P.head(tilt=np.radians(6) * s)
        arms_free = False
    elif style == "pockets":
        for side in ("L", "R"):
            P.arm(side, np.full((P.T, 3), [0.10, -0.42, 0.0]), pole=(0.6, 0.0, -0.8))
    elif style == "hips":
        for side in ("L", "R"):
            P.arm(side, np.full((P.T, 3), [0.18, -0.30, -0.02]), pole=(1.0, 0.0, -0.3))
    if style not in ("walk",) and rng.random() < 0.35:
        _walk(P, v, rng, 0.0 if rng.random() < 0.5 else rng.uniform(0.3, 0.9), arms=False)
    if arms_free:
        if rng.random() < 0.3:  # hands clasped behind the back or in front
            z = -0.05 if rng.random() < 0.5 else 0.16
            P.arm("R", np.full((P.T, 3), [-0.12, -0.40, z]), pole=(0.5, 0.0, -0.8))
            P.arm("L", np.full((P.T, 3), [-0.12, -0.41, z]), pole=(0.5, 0.0, -0.8))
        else:
            P.relaxed_arm("L", rng, amp=0.04)
            P.relaxed_arm("R", rng, amp=0.04)
    P.head(shake=np.radians(8) * _noise(P.t, rng, 0.2), nod=np.radians(4) * _noise(P.t, rng, 0.15))


# extra dance styles with real steps (variety=True): salsa-like basic steps with a partner
# hold, side steps with free arms, spins
def _dancing_steps(P: _Pose, v: _Var, rng) -> None:
    """Partner / club dancing: real steps (feet lifted), weight changes, hip motion, and
    the turning of partner dances (a slow continuous rotation and / or spins)."""
    # leg cycles per second (two steps each): club dancing ~1 Hz, salsa footwork ~2 Hz
    beat = rng.uniform(1.6, 4.4) * v.tempo / 2
    ph = 2 * np.pi * (beat * P.t + v.phase)
    kind = rng.choice(["basic", "side", "free"], p=[0.45, 0.3, 0.25])
    knee = np.radians(rng.uniform(35, 70))
    if kind == "side":
        _legs(P, ph, np.radians(8), knee, abduct=np.radians(rng.uniform(8, 18)))
        P.root_offset[:, 0] += 0.2 * v.amp * np.sin(ph)
    else:
        _legs(P, ph, np.radians(rng.uniform(15, 30)), knee)
        P.root_offset[:, 2] += rng.uniform(0.1, 0.3) * v.amp * np.sin(ph)
    arms = rng.choice(["hold", "low", "free"], p=[0.35, 0.3, 0.35])
    if arms == "hold":  # partner frame: one hand up holding the partner's, the other at their back
        P.arm("L", _lerp([0.25, 0.00, 0.30], [0.22, 0.15, 0.28], 0.5 + 0.5 * np.sin(ph)), pole=(0.6, -0.8, -0.2))
        P.arm("R", _lerp([-0.05, -0.10, 0.32], [0.0, -0.05, 0.35], 0.5 + 0.5 * np.sin(ph)), pole=(0.7, -0.5, -0.3))
    elif arms == "low":  # open position: both hands held low in front, led by small pushes and pulls
        lead = 0.04 * _noise(P.t, rng, rng.uniform(0.5, 1.5)) + 0.03 * np.sin(ph)
        for side, dy in (("L", 0.0), ("R", rng.uniform(-0.05, 0.05))):
            hand = np.stack([np.full(P.T, rng.uniform(0.08, 0.2)), np.full(P.T, rng.uniform(-0.42, -0.28) + dy),
                             rng.uniform(0.22, 0.34) + lead], -1)
            P.arm(side, hand, pole=(0.4, -0.5, -0.8))
    else:
        lo, hi = [0.28, -0.30, 0.18], [0.30, rng.uniform(0.0, 0.45) * v.amp, 0.25]
        for side, off in (("R", 0.0), ("L", np.pi * rng.uniform(0.5, 1.0))):
            P.arm(side, _lerp(lo, hi, 0.5 + 0.5 * np.sin(ph + off)), pole=(0.8, -0.5, -0.2))
    P.rot("pelvis", _ry(np.radians(14) * v.amp * np.sin(ph)) @ _rz(np.radians(7) * np.sin(2 * ph)))
    P.spine(twist=-np.radians(14) * np.sin(ph), lateral=np.radians(7) * np.sin(ph + 0.6))
    P.head(nod=np.radians(5) * np.cos(2 * ph), shake=np.radians(12) * np.sin(ph))
    # turning: a slow rotation, spins, or both
    yaw = np.zeros(P.T)
    if rng.random() < 0.6:
        yaw += rng.uniform(0.5, 2.0) * (1 if rng.random() < 0.5 else -1) * P.t
    for _ in range(int(rng.integers(0, 4))):
        t0 = rng.uniform(-0.5, max(P.t[-1], 0.5))
        dur = rng.uniform(0.6, 1.2)
        turns = rng.choice([0.5, 1.0, 1.0, 2.0]) * (1 if rng.random() < 0.5 else -1)
        yaw += 2 * np.pi * turns * _smoothstep((P.t - t0) / dur)
        if arms != "free" and rng.random() < 0.5:  # the turn led by a raised hand over the head
            up = _smoothstep((P.t - t0 + 0.3) / 0.3) * (1 - _smoothstep((P.t - t0 - dur) / 0.3))
            P.reset_arm("L")
            P.arm("L", _lerp([0.2, -0.3, 0.3], [0.05, 0.55, 0.1], up), pole=(0.6, -0.6, -0.4))
    P.L[:, 0] = _ry(yaw) @ P.L[:, 0]


def _variety(P: _Pose, v: _Var, intent: str, rng) -> None:
    """Training-time variety on top of an intent (``variety=True``): stepping or walking
    while signalling, one-handed versions of two-handed gestures, more idle motion."""
    if intent in ("none", "dancing"):
        return
    u = rng.random()
    if u < 0.15:
        _walk(P, v, rng, rng.uniform(0.3, 1.1), arms=False)
    elif u < 0.3:
        _walk(P, v, rng, 0.0, arms=False)
    if intent in ("come to me", "go away", "happy to see you", "enthusiastic", "surprise", "laughing",
                  "disapproval") and rng.random() < 0.25:
        P.reset_arm("L")  # the other arm does not join in
        P.relaxed_arm("L", rng)


_GENERATORS = {
    "affection": _affection, "come to me": _come_to_me, "dancing": _dancing,
    "disapproval": _disapproval, "enthusiastic": _enthusiastic, "go away": _go_away,
    "happy to see you": _happy_to_see_you, "laughing": _laughing, "surprise": _surprise,
    "we have a deal": _we_have_a_deal, "none": _none,
}
assert tuple(_GENERATORS) == CLASSES


# ----------------------------------------------------------------------------- public

def mirror_motion(m: Motion) -> Motion:
    """The left-right mirror image of a motion (a left-handed version of a right-handed one)."""
    perm = MIRROR_PERM[1:] - 1
    return Motion(mirror_rotvec(m.global_orient), mirror_rotvec(m.body_pose[:, perm]),
                  m.transl * np.array([-1.0, 1.0, 1.0]), m.betas, m.fps, m.intent, m.name)


def ground_motion(global_orient, body_pose, transl, betas, lift=None) -> np.ndarray:
    """Root translation (T, 3) that puts the lowest foot on the floor in every frame
    (plus ``lift`` (T,) metres of jump height), keeping the horizontal part of ``transl``."""
    skel = skeleton(betas)
    tr = np.array(transl, float, copy=True)
    tr[:, 1] = 0.0
    joints = forward_kinematics(global_orient, body_pose, tr, skel)
    tr[:, 1] = -sole_heights(joints, skel) + (0.0 if lift is None else lift)
    return tr


def generate_motion(intent: str, seed: int, *, n_frames: int = 120, fps: float = 30.0,
                    variety: bool = False) -> Motion:
    """A seeded procedural SMPL-X motion of one of the ten intents or ``none``.

    The same (intent, seed, n_frames, fps, variety) gives the same motion. ``n_frames``
    >= 1; the intents are authored for clips of 105+ frames at 30 fps (default 4 s).
    ``variety`` (training and held-out sets) adds, from a stream of its own so that the
    plain motions stay as they are: wider tempo and amplitude, a time warp, more idle
    sway, walking or stepping while signalling, one-handed versions, and stepping /
    partner-hold / spinning dance styles.
    """
    if intent not in _GENERATORS:
        raise RangebenchError(f"unknown intent {intent!r}; expected one of: {', '.join(CLASSES)}")
    if n_frames < 1 or not fps > 0:
        raise RangebenchError(f"n_frames must be >= 1 and fps > 0, got {n_frames}, {fps}")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, CLASSES.index(intent)])
    var = _Var(rng)
    t = np.arange(n_frames) / float(fps)
    skel = skeleton(var.betas)
    rng_v = np.random.default_rng([int(seed) & 0xFFFFFFFF, CLASSES.index(intent), 0x56415259])  # "VARY"
    t_gen = t
    if variety:
        var.tempo *= rng_v.uniform(0.75, 1.3)
        var.amp *= rng_v.uniform(0.8, 1.2)
        var.sway *= rng_v.uniform(1.0, 2.0)
        # uneven timing: a slow time warp (never running backwards)
        f_w = rng_v.uniform(0.1, 0.4)
        t_gen = t + rng_v.uniform(0.0, 0.6) / (2 * np.pi * f_w) * np.sin(2 * np.pi * f_w * t + rng_v.uniform(0, 6.3))
    P = _Pose(t_gen, skel)
    if variety and intent == "dancing" and rng_v.random() < 0.65:
        _dancing_steps(P, var, rng_v)
    else:
        _GENERATORS[intent](P, var, rng)
    if variety:
        _variety(P, var, intent, rng_v)
    # idle sway on the trunk (not the pelvis, which would drag the feet)
    P.spine(lateral=np.radians(2.0) * var.sway * _noise(t, rng, 0.25),
            flex=np.radians(1.5) * var.sway * _noise(t, rng, 0.2))
    yaw = var.turn_rad * _smoothstep(t / max(t[-1], 1e-9)) + np.radians(3) * _noise(t, rng, 0.15)
    P.L[:, 0] = _ry(yaw) @ P.L[:, 0]
    rv = matrix_to_rotvec(P.L)  # (T, 22, 3)
    go, bp = rv[:, 0], rv[:, 1:]
    tr = P.root_offset.copy()
    tr[:, 0] += 0.006 * var.sway * _noise(t, rng, 0.2)
    tr = ground_motion(go, bp, tr, var.betas, P.lift)
    name = f"{intent.replace(' ', '_')}_s{seed}{'v' if variety else ''}"
    m = Motion(go, bp, tr, var.betas, fps, intent, name)
    return mirror_motion(m) if var.left_handed else m


def save_motion(path: str | Path, motion: Motion) -> Path:
    """Write a motion as ``.npz`` (atomically: never a half-written file under the name)."""
    from rangebench.runio import atomic_path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, format=MOTION_FORMAT, global_orient=motion.global_orient, body_pose=motion.body_pose,
                     transl=motion.transl, betas=motion.betas, fps=motion.fps,
                     intent="" if motion.intent is None else motion.intent, name=motion.name)
    return path


def is_motion_file(path: str | Path) -> bool:
    """True when ``path`` is a motion ``.npz`` that rangebench wrote (its ``format`` field)."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return "format" in z.files and _scalar_str(z["format"]) == MOTION_FORMAT
    except Exception:  # not a zip, a pickle, a plain .npy: not ours
        return False


def _get(d, *names):
    for n in names:
        if n in d:
            return np.asarray(d[n])
    return None


def _scalar_str(a) -> str:
    return "" if a is None else str(a.item() if np.ndim(a) == 0 else a.reshape(-1)[0])


def load_motion(path: str | Path, intent: str | None = None) -> Motion:
    """Read a motion npz: rangebench's own files, AMASS (``poses`` (T, 156|165), ``trans``,
    ``mocap_framerate`` | ``mocap_frame_rate``, ``betas``; SMPL-X AMASS ``root_orient`` /
    ``pose_body`` / ``trans``, which is also what Kimodo's SMPL-X export writes), SMPL-X
    parameter layouts (``global_orient``, ``body_pose`` (T, 21, 3) | (T, 63), ``transl``)
    and Kimodo's native SMPL-X output (``local_rot_mats`` (T, 22, 3, 3), ``root_positions``
    (T, 3), 30 fps unless ``fps`` is stored).

    Foreign motions are normalised: z-up data are turned y-up, the body starts over the
    origin, and the clip is lifted so its lowest foot touches the floor. ``intent``
    overrides (or supplies) the label. Bad file -> ``RangebenchError`` naming it.
    """
    path = Path(path)
    if not path.exists():
        raise file_error(path, "motion file not found")
    try:
        with np.load(path, allow_pickle=False) as z:
            d = {k: z[k] for k in z.files}
    except Exception as e:  # zipfile / pickle / value errors all mean "not a motion npz"
        raise file_error(path, f"not a readable .npz motion file ({e.__class__.__name__}: {e})") from None
    own = _scalar_str(d.get("format")) == MOTION_FORMAT
    fps = _get(d, "fps", "mocap_framerate", "mocap_frame_rate", "frame_rate")
    if "poses" in d:
        poses = np.asarray(d["poses"], float)
        if poses.ndim != 2 or poses.shape[1] < 66:
            raise file_error(path, f"poses must be (T, 156 or 165), got {poses.shape}")
        go, bp = poses[:, :3], poses[:, 3:66]
        tr = _get(d, "trans", "transl")
    elif "local_rot_mats" in d:  # Kimodo's native output (SMPL-X 22-joint skeleton)
        R = np.asarray(d["local_rot_mats"], float)
        if R.ndim == 5:
            R = R[0]  # a batch of samples: the first
        if R.ndim != 4 or R.shape[1] < 22 or R.shape[2:] != (3, 3):
            raise file_error(path, f"local_rot_mats must be (T, 22, 3, 3) (Kimodo SMPL-X), got {R.shape}")
        go, bp = matrix_to_rotvec(R[:, 0]), matrix_to_rotvec(R[:, 1:22])
        root = _get(d, "root_positions")
        if root is None and "posed_joints" in d:
            root = np.asarray(d["posed_joints"])[..., 0, :]
        root = None if root is None else np.asarray(root, float).reshape(-1, 3)
        betas0 = _get(d, "betas")
        # Kimodo gives the pelvis position; SMPL-X's transl is the pelvis offset from rest
        tr = None if root is None else root - skeleton(None if betas0 is None else betas0).joints_m[0]
    else:
        go = _get(d, "global_orient", "root_orient")
        bp = _get(d, "body_pose", "pose_body")
        tr = _get(d, "transl", "trans")
        if go is None or bp is None:
            raise file_error(path, "no motion found: expected 'poses' (AMASS) or 'global_orient' + 'body_pose' "
                                   f"(SMPL-X), found keys {sorted(d)}")
    go = np.asarray(go, float).reshape(-1, 3)
    T = go.shape[0]
    try:
        bp = np.asarray(bp, float).reshape(T, 21, 3)
    except ValueError:
        raise file_error(path, f"body_pose must hold 21 joints x 3 per frame for {T} frames, "
                               f"got {np.asarray(bp).shape}") from None
    tr = np.zeros((T, 3)) if tr is None else np.asarray(tr, float).reshape(-1, 3)
    if tr.shape[0] != T:
        raise file_error(path, f"translation has {tr.shape[0]} frames, poses have {T}")
    betas = _get(d, "betas")
    betas = np.zeros(10) if betas is None else np.asarray(betas, float).reshape(-1)[:10]
    if fps is None:
        if not own:
            log.warning("%s: no frame rate stored, assuming 30 fps", path)
        fps = np.array(30.0)
    label = intent if intent is not None else (_scalar_str(d.get("intent")) or None)
    name = _scalar_str(d.get("name")) or path.stem
    try:
        if not own:
            go, tr = _normalise_foreign(go, bp, tr, betas)
        return Motion(go, bp, tr, betas, float(np.asarray(fps).reshape(-1)[0]), label, name)
    except ValueError as e:
        raise file_error(path, str(e)) from None


def _normalise_foreign(go, bp, tr, betas):
    """Turn z-up data y-up, start over the origin, put the lowest foot of the clip on the floor."""
    skel = skeleton(betas)
    j = forward_kinematics(go[:1], bp[:1], tr[:1], skel)[0]
    up = j[J["neck"]] - j[J["pelvis"]]
    if up[2] > abs(up[1]):  # z-up world (AMASS): rotate -90 deg about x
        C = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
        go = matrix_to_rotvec(C @ rotvec_to_matrix(go))
        tr = (tr + skel.joints_m[0]) @ C.T - skel.joints_m[0]
    tr = tr.copy()
    tr[:, [0, 2]] -= tr[0, [0, 2]]
    j = forward_kinematics(go, bp, tr, skel)
    tr[:, 1] -= sole_heights(j, skel).min()
    return go, tr
