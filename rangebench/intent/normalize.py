"""The one keypoint normalisation used by intent training and evaluation.

Version ``NORM_VERSION`` = 1. Input: COCO-17 keypoints of one person over a window,
``kpt_xy`` (..., T, 17, 2) in pixels and ``conf`` (..., T, 17). Steps:

1. **Valid keypoints.** A keypoint is valid when ``conf >= CONF_THRESHOLD`` (0.5, the
   value of the paper's visible-keypoint cut ``types.KPT_CONF_VISIBLE``, which counts
   ``conf > 0.5``; ``>=`` here is part of normalisation version 1, the shipped model's input) and both coordinates are
   finite. A frame where the detector missed the person has conf 0 for every keypoint.
2. **Centre (one per frame).** The hip centre of each frame is the mean of its valid
   hips (left/right hip, COCO 11 and 12; one hip when only one is valid). Frames
   without a valid hip take the hip centre linearly interpolated from the nearest
   frames that have one (held constant past the ends); a window without any valid
   hip uses the mean of all its valid keypoints. Per-frame centring removes the image
   drift of a moving drone, which otherwise dominates the input (measured: held-out
   accuracy 0.61 -> 0.44 with 2 m/s drift and one centre per window); it also removes
   the body's own translation (hops), which the limbs' motion more than makes up for.
3. **Scale (one per window): the torso diagonal.** Per frame, with the torso length
   = distance between the mean of the valid shoulders (5, 6) and the mean of the valid
   hips, and the shoulder width = distance between the two shoulders, the body size is
   sqrt(torso^2 + shoulder_width^2). The window scale is its median over the frames
   where all of it exists. Fallbacks: 1.25 x the median torso length; then 0.35 x the
   median per-frame vertical extent of the valid keypoints; then 1. Why not torso or
   box height alone: seen from a drone the torso foreshortens with the gimbal pitch
   (x0.5 at 60 deg down) while the shoulder width does not, and the box grows when the
   arms go up, which is the signal, not the scale. The diagonal varies ~1.5x over
   views where the torso alone varies 2x and more.
   Normalised coordinates are clipped to +-``CLIP`` (10) so a degenerate window cannot
   blow up the model's input.
4. **Features** = (xy - centre) / scale, with invalid keypoints set to 0, and
   **mask** = 1.0 for valid keypoints, 0.0 otherwise.

The transform is a similarity (translate + isotropic scale) whose parameters come from
the points themselves, so normalising already-normalised features (with the mask as
conf) gives the same result as normalising the pixels: the autoregressive rollout
re-normalises each window it builds from the model's own forecast this way.

``fill_gaps`` is the gap handling applied to a detected track before windows are cut
(training data goes through it too): frames where the person was not detected get
conf 0; runs of at most ``MAX_GAP_FRAMES`` (5) invalid frames of a keypoint that is
valid on both sides are linearly interpolated; everything else stays masked.
"""

from __future__ import annotations

import warnings

import numpy as np

from rangebench.types import KPT_CONF_VISIBLE

NORM_VERSION = 1
CONF_THRESHOLD = KPT_CONF_VISIBLE
MAX_GAP_FRAMES = 5
SIZE_FROM_TORSO = 1.25
SIZE_FROM_HEIGHT = 0.35
CLIP = 10.0

_HIPS = (11, 12)
_SHOULDERS = (5, 6)


def _check(kpt_xy, conf) -> tuple[np.ndarray, np.ndarray]:
    xy = np.asarray(kpt_xy, dtype=np.float64)
    c = np.asarray(conf, dtype=np.float64)
    if xy.ndim < 3 or xy.shape[-2:] != (17, 2):
        raise ValueError(f"kpt_xy must be (..., T, 17, 2), got {xy.shape}")
    if c.shape != xy.shape[:-1]:
        raise ValueError(f"conf must be {xy.shape[:-1]} to match kpt_xy {xy.shape}, got {c.shape}")
    return xy, c


def valid_mask(kpt_xy, conf) -> np.ndarray:
    """Boolean (..., T, 17): conf >= CONF_THRESHOLD and finite coordinates."""
    xy, c = _check(kpt_xy, conf)
    return (c >= CONF_THRESHOLD) & np.isfinite(xy).all(axis=-1)


def _mean_of(xy: np.ndarray, valid: np.ndarray, joints: tuple[int, ...]) -> np.ndarray:
    """Mean of the valid joints among ``joints`` per frame: (..., T, 2), NaN where none."""
    v = valid[..., list(joints)].astype(np.float64)
    p = np.where(valid[..., list(joints), None], xy[..., list(joints), :], 0.0)
    n = v.sum(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where((n > 0)[..., None], p.sum(axis=-2) / n[..., None], np.nan)


def _fill_nan_along_time(v: np.ndarray) -> np.ndarray:
    """Linear interpolation of NaN rows of (..., T, 2) along T, constant past the ends."""
    ok = np.isfinite(v).all(axis=-1)  # (..., T)
    T = v.shape[-2]
    t = np.arange(T)
    prev = np.maximum.accumulate(np.where(ok, t, -1), axis=-1)
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(ok, t, T), axis=-1), axis=-1), axis=-1)
    pi = np.where(prev >= 0, prev, nxt).clip(0, T - 1)
    ni = np.where(nxt < T, nxt, prev).clip(0, T - 1)
    vp = np.take_along_axis(v, pi[..., None], axis=-2)
    vn = np.take_along_axis(v, ni[..., None], axis=-2)
    w = np.where(ni > pi, (t - pi) / np.maximum(ni - pi, 1), 0.0)[..., None]
    return np.where(ok[..., None], v, vp * (1 - w) + vn * w)


def normalization_transform(kpt_xy, conf) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame centre (..., T, 2) px and window scale (...,) px of ``normalize_keypoints``."""
    xy, c = _check(kpt_xy, conf)
    valid = (c >= CONF_THRESHOLD) & np.isfinite(xy).all(axis=-1)
    xy0 = np.where(valid[..., None], xy, 0.0)
    hip = _mean_of(xy0, valid, _HIPS)  # (..., T, 2)
    sho = _mean_of(xy0, valid, _SHOULDERS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows handled below
        centre = _fill_nan_along_time(hip)  # (..., T, 2), NaN only where no hip at all
        n_valid = valid.sum(axis=(-1, -2))
        all_mean = xy0.sum(axis=(-2, -3)) / np.maximum(n_valid, 1)[..., None]
        centre = np.where(np.isfinite(centre), centre, all_mean[..., None, :])
        torso = np.linalg.norm(sho - hip, axis=-1)  # (..., T), NaN where either is missing
        both = valid[..., 5] & valid[..., 6]
        width = np.where(both, np.linalg.norm(xy0[..., 5, :] - xy0[..., 6, :], axis=-1), np.nan)
        scale = np.nanmedian(np.sqrt(torso ** 2 + width ** 2), axis=-1)
        by_torso = SIZE_FROM_TORSO * np.nanmedian(torso, axis=-1)
        y = np.where(valid, xy[..., 1], np.nan)
        extent = np.nanmax(y, axis=-1) - np.nanmin(y, axis=-1)  # (..., T)
        by_height = SIZE_FROM_HEIGHT * np.nanmedian(extent, axis=-1)
    for fallback in (by_torso, by_height, 1.0):
        scale = np.where(np.isfinite(scale) & (scale > 1e-6), scale, fallback)
    return centre, scale


def normalize_keypoints(kpt_xy, conf) -> tuple[np.ndarray, np.ndarray]:
    """Normalise keypoint windows (see the module docstring).

    ``kpt_xy`` (..., T, 17, 2) px, ``conf`` (..., T, 17) -> ``features`` (..., T, 17, 2)
    float32 (hip-centred, in torso lengths, 0 where masked) and ``mask`` (..., T, 17)
    float32 (1 valid, 0 missing).
    """
    xy, c = _check(kpt_xy, conf)
    valid = (c >= CONF_THRESHOLD) & np.isfinite(xy).all(axis=-1)
    centre, scale = normalization_transform(xy, c)
    with np.errstate(invalid="ignore"):
        f = (xy - centre[..., :, None, :]) / scale[..., None, None, None]
    f = np.where(valid[..., None], np.clip(f, -CLIP, CLIP), 0.0)
    return f.astype(np.float32), valid.astype(np.float32)


def fill_gaps(kpt_xy, conf, present=None, max_gap: int = MAX_GAP_FRAMES) -> tuple[np.ndarray, np.ndarray]:
    """Track gap handling before windowing.

    ``kpt_xy`` (..., T, 17, 2), ``conf`` (..., T, 17), ``present`` (..., T) bool (frames
    where the person was detected; None = all). Returns new (xy, conf): frames not
    present get conf 0 and NaN xy; each keypoint's runs of <= ``max_gap`` invalid frames
    with a valid frame on both sides are linearly interpolated (conf = the smaller of
    the two neighbours' conf); longer runs and leading/trailing runs stay masked.
    """
    xy, c = _check(kpt_xy, conf)
    xy, c = xy.copy(), c.copy()
    if present is not None:
        p = np.asarray(present, dtype=bool)
        if p.shape != c.shape[:-1]:
            raise ValueError(f"present must be {c.shape[:-1]}, got {p.shape}")
        c[~p] = 0.0
        xy[~p] = np.nan
    valid = (c >= CONF_THRESHOLD) & np.isfinite(xy).all(axis=-1)
    T = c.shape[-2]
    t = np.arange(T).reshape((T, 1))
    # previous / next valid frame of every (t, joint), -1 / T when there is none
    prev = np.maximum.accumulate(np.where(valid, t, -1), axis=-2)
    nxt = np.flip(np.minimum.accumulate(np.flip(np.where(valid, t, T), axis=-2), axis=-2), axis=-2)
    gap = nxt - prev - 1
    fill = ~valid & (prev >= 0) & (nxt < T) & (gap <= max_gap)
    if fill.any():
        pi, ni = np.clip(prev, 0, T - 1), np.clip(nxt, 0, T - 1)
        xp = np.take_along_axis(xy, pi[..., None], axis=-3)
        xn = np.take_along_axis(xy, ni[..., None], axis=-3)
        w = ((t - prev) / np.maximum(nxt - prev, 1))[..., None]
        interp = xp * (1 - w) + xn * w
        cp, cn = np.take_along_axis(c, pi, axis=-2), np.take_along_axis(c, ni, axis=-2)
        xy = np.where(fill[..., None], interp, xy)
        c = np.where(fill, np.minimum(cp, cn), c)
    return xy, c
