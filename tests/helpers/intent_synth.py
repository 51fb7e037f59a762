"""Tiny synthetic 3-D skeletons for the intent tests: two clearly different gestures.

Class 0 ("wave"): the right arm raised, the wrist swinging side to side over the head.
Class 1 ("pump"): both arms pumping up and down in front of the chest.
Seeded variation in tempo, amplitude, phase and body size.
"""

from __future__ import annotations

import numpy as np

# COCO-17 rest skeleton, character frame (x right, y forward, z up), metres
REST = np.array([
    [0.0, 0.08, 1.62], [0.03, 0.07, 1.65], [-0.03, 0.07, 1.65], [0.07, 0.0, 1.63], [-0.07, 0.0, 1.63],
    [0.19, 0.0, 1.42], [-0.19, 0.0, 1.42], [0.22, 0.0, 1.12], [-0.22, 0.0, 1.12], [0.24, 0.0, 0.85],
    [-0.24, 0.0, 0.85], [0.1, 0.0, 0.95], [-0.1, 0.0, 0.95], [0.1, 0.0, 0.5], [-0.1, 0.0, 0.5],
    [0.1, 0.0, 0.07], [-0.1, 0.0, 0.07],
])


def synth_source(intent: str, motion_seed: int, n_frames: int) -> np.ndarray:
    """(n_frames, 17, 3) keypoints of the synthetic gesture for ``intent`` (the class is
    the intent's index parity: even -> wave, odd -> pump)."""
    from rangebench.types import INTENTS

    rng = np.random.default_rng(motion_seed)
    cls = INTENTS.index(intent) % 2
    t = np.arange(n_frames) / 30.0
    f = rng.uniform(0.8, 1.4)
    ph = rng.uniform(0, 2 * np.pi)
    amp = rng.uniform(0.7, 1.2)
    kp = np.repeat(REST[None] * rng.uniform(0.9, 1.1), n_frames, axis=0)
    s = np.sin(2 * np.pi * f * t + ph)
    if cls == 0:  # right arm up (COCO right = index 6/8/10, at -x)
        kp[:, 8] = [-0.3, 0.0, 1.7]
        kp[:, 10, 0] = -0.3 + 0.25 * amp * s
        kp[:, 10, 2] = 1.95
    else:  # both forearms pumping up and down in front
        for e, w in ((7, 9), (8, 10)):
            kp[:, e, 1] = 0.2
            kp[:, w, 1] = 0.35
            kp[:, w, 2] = 1.15 + 0.25 * amp * s
    kp += rng.normal(0, 0.005, kp.shape)
    return kp
