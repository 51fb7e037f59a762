"""A folder of motion files as a library of labelled motions (``place --motions DIR``).

Files: ``*.npz`` (rangebench, AMASS, SMPL-X, Kimodo; see ``motions.load_motion``) and
``*.bvh`` / ``*.bvh.gz`` (imported with ``bvh.import_bvh``). The intent of each file
comes from, in order: the sidecar ``intents.json`` in the folder (``{"file name":
"intent", ...}``; names with or without extension), the label stored in the npz, or
the file name (``come_to_me_003.npz``, ``dancing-salsa.bvh``: the longest intent name
the stem starts with, spaces written as ``_`` or ``-``). A file whose intent cannot be
told is an error naming it. A ``joint_map.json`` in the folder (as ``avatars import
--joint-map``: ``{"left_elbow": "<BVH joint>", ...}``) names the joints of every BVH in it
that the name-token mapping does not find.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rangebench.errors import RangebenchError, file_error
from rangebench.types import CLASSES, Motion

SIDECAR = "intents.json"
JOINT_MAP = "joint_map.json"
_SUFFIXES = (".npz", ".bvh", ".bvh.gz")


def _stem(path: Path) -> str:
    n = path.name
    for s in (".bvh.gz", ".npz", ".bvh"):
        if n.lower().endswith(s):
            return n[: -len(s)]
    return path.stem


def intent_from_name(stem: str) -> str | None:
    """The intent a file name starts with (``we_have_a_deal_2`` -> "we have a deal"), or None."""
    s = stem.lower().replace("-", " ").replace("_", " ")
    hits = [c for c in CLASSES if s == c or s.startswith(c + " ") or (s.startswith(c) and not s[len(c):][:1].isalpha())]
    return max(hits, key=len) if hits else None


@dataclass(frozen=True)
class MotionLibrary:
    """Labelled motions: ``by_intent[intent]`` is a list of (file name, Motion)."""

    folder: str
    by_intent: dict[str, list[tuple[str, Motion]]]

    @property
    def intents(self) -> tuple[str, ...]:
        return tuple(c for c in CLASSES if self.by_intent.get(c))

    def pick(self, intent: str, k: int) -> tuple[str, Motion]:
        """The k-th motion of ``intent`` (cycling)."""
        items = self.by_intent.get(intent) or []
        if not items:
            raise RangebenchError(f"{self.folder}: no motion labelled {intent!r}")
        return items[k % len(items)]


def _sidecar(folder: Path) -> dict[str, str]:
    p = folder / SIDECAR
    if not p.is_file():
        return {}
    try:
        d = json.loads(p.read_text())
    except (OSError, ValueError) as e:
        raise file_error(p, f"not valid JSON ({e})") from None
    if not isinstance(d, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in d.items()):
        raise file_error(p, 'expected an object {"file name": "intent", ...}')
    for k, v in d.items():
        if v not in CLASSES:
            raise file_error(p, f"{k}: unknown intent {v!r}; expected one of {', '.join(CLASSES)}")
    return d


def load_library(folder: str | Path, fps: float = 30.0) -> MotionLibrary:
    """Every motion file in ``folder`` with its intent (see the module docstring)."""
    from rangebench.bodies.bvh import import_bvh, read_joint_map
    from rangebench.bodies.motions import load_motion

    folder = Path(folder)
    if not folder.is_dir():
        raise file_error(folder, "motion folder not found")
    side = _sidecar(folder)
    joint_map = read_joint_map(folder / JOINT_MAP) if (folder / JOINT_MAP).is_file() else None
    files = sorted(p for p in folder.iterdir() if p.is_file() and p.name.lower().endswith(_SUFFIXES))
    if not files:
        raise file_error(folder, "no motion files (*.npz, *.bvh, *.bvh.gz)")
    by: dict[str, list[tuple[str, Motion]]] = {}
    for p in files:
        label = side.get(p.name) or side.get(_stem(p))
        if p.name.lower().endswith(".npz"):
            m = load_motion(p, intent=label)
        else:
            m, _ = import_bvh(p, intent=label, fps=fps, joint_map=joint_map)
        label = label or m.intent or intent_from_name(_stem(p))
        if label is None:
            raise file_error(p, f"no intent: name it in {folder / SIDECAR} or start the file name with one of "
                                f"{', '.join(CLASSES)}")
        if m.intent != label:
            m = Motion(m.global_orient, m.body_pose, m.transl, m.betas, m.fps, label, m.name)
        by.setdefault(label, []).append((p.name, m))
    return MotionLibrary(str(folder), by)


def fit_frames(motion: Motion, n_frames: int, fps: float, start_s: float = 0.0) -> Motion:
    """``n_frames`` frames at ``fps`` from ``start_s`` into the motion, resampled by
    nearest frame, looping a clip shorter than that."""
    t = start_s + np.arange(n_frames) / float(fps)
    idx = np.rint(t * motion.fps).astype(int) % motion.n_frames
    return Motion(motion.global_orient[idx], motion.body_pose[idx], motion.transl[idx], motion.betas, fps,
                  motion.intent, motion.name)
