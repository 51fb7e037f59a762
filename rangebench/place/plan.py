"""Placement planning: sequences, intents, and ground anchors stratified over distance.

Everything here is decided before any pixel is drawn, from the scene geometry alone, with
one seeded generator, so the plan (and therefore the run) is the same for the same seed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from rangebench import camera
from rangebench.errors import RangebenchError, field_error
from rangebench.place.config import bin_index, bin_labels
from rangebench.protocols.base import SequenceSpan
from rangebench.types import INTENTS, Placement

__all__ = ["SequenceSpan", "facing_camera_yaw", "plan_sequence", "sequence_spans"]

log = logging.getLogger(__name__)

# A standing character, for visibility and overlap checks before it is posed.
PLAN_HEIGHT_M = 1.8
MIN_SEPARATION_M = 1.5
EDGE_MARGIN_PX = 2.0


def sequence_spans(n_frames: int, sequence_length: int, n_sequences: int | None = None) -> list[SequenceSpan]:
    """Non-overlapping sequences of ``sequence_length`` frames from the start of the clip."""
    available = n_frames // sequence_length
    if available < 1:
        raise RangebenchError(f"the clip has {n_frames} frames, fewer than one sequence of {sequence_length}")
    n = available if n_sequences is None else n_sequences
    if n > available:
        raise field_error("sequences", f"the clip holds {available} sequences of {sequence_length} frames, "
                              f"{n} were asked for")
    return [SequenceSpan(s, s * sequence_length, (s + 1) * sequence_length) for s in range(n)]


def check_frames(frames: list[int], n_stride: int = 6) -> list[int]:
    """Frames used for visibility checks: every few frames plus the last."""
    sel = list(frames[::n_stride])
    if sel[-1] != frames[-1]:
        sel.append(frames[-1])
    return sel


@dataclass(frozen=True)
class Candidates:
    """Candidate anchors of one sequence: ``points_m`` (n, 3), ``distance_m`` (n,) mean
    slant range over the sequence, ``boxes_px`` (n, k, 4) estimated standing boxes at the
    k check frames."""

    points_m: np.ndarray
    distance_m: np.ndarray
    boxes_px: np.ndarray


def candidate_anchors(scene, span: SequenceSpan, rng: np.random.Generator, n_samples: int = 3000,
                      downscale: int = 8) -> Candidates:
    """Sample ground points on placement-allowed ground that a standing person occupies
    in full view for the whole sequence."""
    f0 = span.frame_start
    cam = scene.camera
    mask = np.asarray(scene.allowed_mask(f0, downscale=downscale), bool)
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        return Candidates(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 0, 4)))
    pick = np.sort(rng.choice(len(xs), size=min(n_samples, len(xs)), replace=False))
    # cell centres: where the scene checked the class and that nothing stands there
    uv = np.stack([(xs[pick] + 0.5) * downscale, (ys[pick] + 0.5) * downscale], 1)
    pts, cls = scene.surface_points(f0, uv)
    pts = np.asarray(pts, float)
    allowed = set(int(c) for c in _allowed_ids(scene))
    ok = np.isfinite(pts).all(axis=1) & np.isin(np.asarray(cls), list(allowed))
    pts = pts[ok]
    frames = check_frames(list(span.frames))
    boxes = np.zeros((len(pts), len(frames), 4))
    dist = np.zeros((len(pts), len(frames)))
    keep = np.ones(len(pts), bool)
    head = pts + np.array([0.0, 0.0, PLAN_HEIGHT_M])
    for k, f in enumerate(frames):
        pose = scene.poses[f]
        pf, ph = camera.project(cam, pose, pts), camera.project(cam, pose, head)
        inside = (pf.in_front & ph.in_front
                  & _within(pf.uv_px, cam, EDGE_MARGIN_PX) & _within(ph.uv_px, cam, EDGE_MARGIN_PX))
        keep &= inside
        h = np.linalg.norm(pf.uv_px - ph.uv_px, axis=1)
        half_w = 0.35 * h + 1.0
        boxes[:, k] = np.stack([pf.uv_px[:, 0] - half_w, ph.uv_px[:, 1], pf.uv_px[:, 0] + half_w, pf.uv_px[:, 1]], 1)
        dist[:, k] = camera.slant_range_m(pose, pts)
    return Candidates(pts[keep], dist[keep].mean(axis=1), boxes[keep])


def _allowed_ids(scene):
    ids = getattr(scene, "allowed_ids", None)
    if ids is not None:
        return ids
    allowed = scene.allowed_classes
    names = getattr(scene, "ground_classes", None)
    if names is not None and allowed and isinstance(next(iter(allowed)), str):
        names = list(names)
        return [names.index(a) for a in allowed if a in names]
    return allowed


def _within(uv, cam, margin):
    return ((uv[:, 0] >= margin) & (uv[:, 0] <= cam.width_px - margin)
            & (uv[:, 1] >= margin) & (uv[:, 1] <= cam.height_px - margin))


def _overlaps(box_a: np.ndarray, boxes_b: np.ndarray, pad_px: float = 2.0) -> np.ndarray:
    """Whether box set A (k, 4) overlaps any of B (m, k, 4) at any of the k frames -> (m,)."""
    if len(boxes_b) == 0:
        return np.zeros(0, bool)
    a = box_a[None]
    sep = ((boxes_b[..., 0] >= a[..., 2] + pad_px) | (a[..., 0] >= boxes_b[..., 2] + pad_px)
           | (boxes_b[..., 1] >= a[..., 3] + pad_px) | (a[..., 1] >= boxes_b[..., 3] + pad_px))
    return ~sep.all(axis=1)


class IntentDealer:
    """Hands out intents in shuffled rounds of all ten, so intents stay balanced over a run."""

    def __init__(self, rng: np.random.Generator, intents=INTENTS):
        self._rng, self._intents, self._queue = rng, tuple(intents), []

    def next(self) -> str:
        if not self._queue:
            self._queue = [self._intents[i] for i in self._rng.permutation(len(self._intents))]
        return self._queue.pop()


@dataclass
class PlanState:
    """Counts carried across sequences so bins and intents balance over the whole run."""

    bin_counts: np.ndarray
    next_character_id: int = 0
    next_cutout: int = 0


def plan_sequence(scene, span: SequenceSpan, n_characters: int, n_cutouts: int, cutouts: list[dict],
                  dealer: IntentDealer, state: PlanState, rng: np.random.Generator,
                  edges=None) -> list[Placement]:
    """Placements of one sequence: anchors in the least-filled distance bins first,
    no two characters closer than ``MIN_SEPARATION_M`` or overlapping in the image.

    ``cutouts``: ``[{"name", "intent", "height_m", "series", "static",
    "source_view_elevation_deg"}]`` of the available cutouts (``run.available_cutouts``).
    """
    cand = candidate_anchors(scene, span, rng)
    if len(cand.points_m) == 0:
        raise RangebenchError(f"scene {scene.name!r}: no placement-allowed ground ({', '.join(map(str, scene.allowed_classes))}) "
                              f"is in view for all of sequence {span.index} (frames {span.frame_start}-{span.frame_stop - 1})")
    bins = bin_index(cand.distance_m, edges)
    free = bins >= 0
    chosen: list[int] = []
    n_cut = n_cutouts if cutouts else 0
    if n_cutouts and not cutouts:
        log.warning("no cutouts available: placing avatars only")
    kinds = ["cutout"] * n_cut + ["avatar"] * (n_characters - n_cut)
    placements = []
    mid = scene.poses[(span.frame_start + span.frame_stop - 1) // 2]
    for kind in kinds:
        avail = np.unique(bins[free])
        if len(avail) == 0:
            log.warning("sequence %d: room for only %d of %d characters", span.index, len(placements), n_characters)
            break
        least = avail[state.bin_counts[avail] == state.bin_counts[avail].min()]
        b = int(rng.choice(least))
        pool = np.flatnonzero(free & (bins == b))
        i = int(rng.choice(pool))
        chosen.append(i)
        state.bin_counts[b] += 1
        # reserve: nothing else within the separation radius or overlapping in any frame
        near = np.linalg.norm(cand.points_m[:, :2] - cand.points_m[i, :2], axis=1) < MIN_SEPARATION_M
        free &= ~near & ~_overlaps(cand.boxes_px[i], cand.boxes_px)
        anchor = cand.points_m[i]
        yaw = facing_camera_yaw(anchor, mid.position_m) + float(rng.uniform(-np.pi / 4, np.pi / 4))
        cid = state.next_character_id
        state.next_character_id += 1
        if kind == "cutout":
            c = cutouts[state.next_cutout % len(cutouts)]
            state.next_cutout += 1
            placements.append(Placement(cid, "cutout", c["name"], c["intent"], tuple(anchor), yaw, span.index,
                                        span.frame_start, span.frame_stop, float(c.get("height_m", 1.75)),
                                        c.get("series", "cutout"), bool(c.get("static", False)),
                                        c.get("source_view_elevation_deg")))
        else:
            intent = dealer.next()
            height = float(rng.uniform(1.6, 1.9))
            placements.append(Placement(cid, "avatar", f"{intent}#{cid}", intent, tuple(anchor), yaw, span.index,
                                        span.frame_start, span.frame_stop, height))
    return placements


def facing_camera_yaw(anchor_m, camera_m) -> float:
    """Yaw (about +z, counter-clockwise) that turns a character facing +y towards the camera."""
    dx, dy = camera_m[0] - anchor_m[0], camera_m[1] - anchor_m[1]
    return float(np.arctan2(-dx, dy))


def per_bin_counts(placements: list[Placement], distances_m: dict[int, float], edges=None) -> dict:
    """``{bin label: {"avatar": n, "cutout": n, "total": n}}`` from mean distances."""
    labels = bin_labels(edges)
    out = {lab: {"avatar": 0, "cutout": 0, "total": 0} for lab in labels}
    for p in placements:
        d = distances_m.get(p.character_id)
        if d is None or not np.isfinite(d):
            continue
        lab = labels[int(bin_index([d], edges)[0])]
        out[lab][p.source] += 1
        out[lab]["total"] += 1
    return out
