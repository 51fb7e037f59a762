"""Where an avatar's motion comes from: the procedural library, or a folder of motion
files (``PlaceConfig.motions``: ``.npz`` and ``.bvh``; intents as in
``bodies.library``)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from rangebench.types import INTENTS, NONE_INTENT, Motion


@lru_cache(maxsize=4)
def _library(folder: str, fps: float):
    from rangebench.bodies.library import load_library

    return load_library(folder, fps=fps)


def placement_intents(cfg) -> tuple[str, ...]:
    """The intents avatars are dealt: the ten (and ``none`` with ``with_none``), or those
    the motion folder holds."""
    if cfg.motions:
        return _library(cfg.motions, 30.0).intents
    return INTENTS + ((NONE_INTENT,) if cfg.with_none else ())


def dealt_intents(cfg) -> tuple[str, ...]:
    """One round of the Park dealer: ``placement_intents`` with ``none`` repeated so that
    it makes up ``cfg.none_share`` of the round (as near as whole copies allow)."""
    pool = placement_intents(cfg)
    share = cfg.none_share
    if share is None or NONE_INTENT not in pool:
        return pool
    signals = tuple(i for i in pool if i != NONE_INTENT)
    copies = max(1, round(len(signals) * share / (1.0 - share)))
    return signals + (NONE_INTENT,) * copies


def avatar_motion(cfg, intent: str, character_id: int, n_frames: int, fps: float) -> Motion:
    """The motion of one avatar (same config + character id -> same motion). From a
    folder: its files of that intent in turn, starting at a seeded point of the clip."""
    if not cfg.motions:
        from rangebench.bodies import generate_motion

        return generate_motion(intent, seed=cfg.seed * 100003 + character_id, n_frames=n_frames, fps=fps)
    from rangebench.bodies.library import fit_frames

    lib = _library(cfg.motions, float(fps))
    _, m = lib.pick(intent, character_id)
    rng = np.random.default_rng([cfg.seed, character_id, 0x4D4F54])  # "MOT"
    spare_s = max(m.duration_s - n_frames / fps, 0.0)
    return fit_frames(m, n_frames, fps, start_s=float(rng.uniform(0.0, spare_s)))
