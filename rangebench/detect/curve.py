"""The detector curve: detection probability (and visible keypoints) vs person pixel
height at 1x, its logistic fit, and the reliable band the adaptive tile layout reads.

Owner of the ``detector_curve.json`` format. Curves are keyed by the model's weights
hash; the curve of the default ``yolo11n-pose.pt`` ships as package data
(``rangebench/data/detector_curves/``), curves measured by ``rangebench detector-curve``
are stored in ``<cache>/detector_curves/``. Pure numpy + JSON; no model here.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from rangebench import runio
from rangebench.env import cache_dir
from rangebench.errors import RangebenchError, file_error

FORMAT = "rangebench.detector_curve/1"
RELIABLE_P = 0.9


@dataclass(frozen=True)
class ReliableBand:
    """Person pixel heights the detector handles at 1x: ``lo_px`` is where the fitted
    detection probability reaches ``p_reliable`` (the layout lifts people to it),
    ``cut_px`` where it is 0.5 (below it a row is not worth sweeping), ``hi_px`` the
    largest measured height at which the measured rate was still >= ``p_reliable``."""

    lo_px: float
    cut_px: float
    hi_px: float
    p_reliable: float = RELIABLE_P

    def __post_init__(self):
        if not 0 < self.cut_px <= self.lo_px <= self.hi_px:
            raise ValueError(f"reliable band needs 0 < cut_px <= lo_px <= hi_px, got {self.cut_px}, "
                             f"{self.lo_px}, {self.hi_px}")


def fit_logistic(height_px: np.ndarray, detected: np.ndarray) -> tuple[float, float]:
    """Maximum-likelihood fit of p(h) = 1 / (1 + exp(-k (ln h - ln h50))) to samples
    (height_px (n,), detected (n,) bool). Returns (h50_px, k). Grid search then a
    refinement, so it never diverges on separable data (k is capped at 40)."""
    h = np.asarray(height_px, float)
    y = np.asarray(detected, float)
    if len(h) < 2 or y.min() == y.max():
        raise ValueError("a logistic fit needs detected and missed samples")
    x = np.log(h)

    def nll(m, k):
        z = np.clip(k * (x - m), -30, 30)
        return float(np.sum(np.logaddexp(0, -z) * y + np.logaddexp(0, z) * (1 - y)))

    best = (math.inf, 0.0, 1.0)
    ms = np.linspace(x.min(), x.max(), 81)
    ks = np.geomspace(0.5, 40, 41)
    for m in ms:
        for k in ks:
            v = nll(m, k)
            if v < best[0]:
                best = (v, m, k)
    _, m, k = best
    dm, dk = (ms[1] - ms[0]), 1.2
    for _ in range(3):  # local refinement around the grid optimum
        for m2 in np.linspace(m - dm, m + dm, 21):
            for k2 in np.clip(np.geomspace(k / dk, k * dk, 21), 0.5, 40):
                v = nll(m2, k2)
                if v < best[0]:
                    best = (v, m2, k2)
        _, m, k = best
        dm, dk = dm / 10, dk ** 0.1
    return float(math.exp(m)), float(k)


def logistic_height(h50_px: float, k: float, p: float) -> float:
    """Height (px) where the fitted probability equals ``p``."""
    return float(h50_px * math.exp(math.log(p / (1 - p)) / k))


def curve_document(samples: list[dict], *, model: str, model_sha256: str, backend: str, imgsz: int,
                   bin_edges_px: np.ndarray, how: str) -> dict:
    """The curve JSON from per-sample rows ``{"height_px", "detected", "n_keypoints"}``:
    per height bin the detection rate and mean keypoints > 0.5 (of detected samples),
    the logistic fit and the reliable band."""
    h = np.array([s["height_px"] for s in samples], float)
    det = np.array([bool(s["detected"]) for s in samples])
    kp = np.array([float(s["n_keypoints"]) for s in samples])
    if len(h) < 2 or det.all() or not det.any():
        raise RangebenchError(f"detector curve: {int(det.sum())} of {len(h)} rendered avatars detected; a fit needs "
                              "both hits and misses (widen --min-px/--max-px or render more samples)")
    h50, k = fit_logistic(h, det)
    bins = []
    for lo, hi in zip(bin_edges_px[:-1], bin_edges_px[1:]):
        m = (h >= lo) & (h < hi)
        if not m.any():
            continue
        bins.append({"lo_px": float(lo), "hi_px": float(hi), "mean_height_px": float(h[m].mean()), "n": int(m.sum()),
                     "detection_rate": float(det[m].mean()),
                     "mean_keypoints_gt_0.5": float(kp[m & det].mean()) if (m & det).any() else None})
    lo_px = logistic_height(h50, k, RELIABLE_P)
    ok = [b for b in bins if b["detection_rate"] >= RELIABLE_P]
    hi_px = max([b["hi_px"] for b in ok], default=float(h.max()))
    band = ReliableBand(lo_px=min(lo_px, hi_px), cut_px=min(h50, lo_px, hi_px), hi_px=hi_px)
    return {"format": FORMAT, "model": model, "model_sha256": model_sha256, "backend": backend, "imgsz": int(imgsz),
            "scale": 1.0, "how": how, "n_samples": len(samples), "bins": bins,
            "fit": {"kind": "logistic in ln(height_px)", "h50_px": round(h50, 3), "k": round(k, 4)},
            "reliable_band": asdict(band), "samples": samples}


def kind_curves(samples: list[dict], bin_edges_px: np.ndarray) -> dict:
    """Per sample ``kind`` ("avatar", "real cutout", ...): ``n_samples``, the per-bin
    detection rate and keypoints, and the logistic ``fit`` (None with a ``note`` when the
    kind's samples are all hits or all misses)."""
    out = {}
    for kind in sorted({s.get("kind", "avatar") for s in samples}):
        rows = [s for s in samples if s.get("kind", "avatar") == kind]
        h = np.array([s["height_px"] for s in rows], float)
        det = np.array([bool(s["detected"]) for s in rows])
        kp = np.array([float(s["n_keypoints"]) for s in rows])
        bins = []
        for lo, hi in zip(bin_edges_px[:-1], bin_edges_px[1:]):
            m = (h >= lo) & (h < hi)
            if m.any():
                bins.append({"lo_px": float(lo), "hi_px": float(hi), "mean_height_px": float(h[m].mean()),
                             "n": int(m.sum()), "detection_rate": float(det[m].mean()),
                             "mean_keypoints_gt_0.5": float(kp[m & det].mean()) if (m & det).any() else None})
        entry = {"n_samples": len(rows), "bins": bins, "fit": None}
        try:
            h50, k = fit_logistic(h, det)
            entry["fit"] = {"kind": "logistic in ln(height_px)", "h50_px": round(h50, 3), "k": round(k, 4),
                            "h90_px": round(logistic_height(h50, k, RELIABLE_P), 3)}
        except ValueError:
            entry["note"] = f"{int(det.sum())} of {len(rows)} detected: no fit"
        out[kind] = entry
    return out


def band_from_document(doc: dict, where: str | Path) -> ReliableBand:
    """The ``ReliableBand`` of a curve document; one clear error naming ``where``."""
    try:
        if doc.get("format") != FORMAT:
            raise ValueError(f"format: expected {FORMAT!r}, got {doc.get('format')!r}")
        b = doc["reliable_band"]
        return ReliableBand(float(b["lo_px"]), float(b["cut_px"]), float(b["hi_px"]), float(b.get("p_reliable", 0.9)))
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise file_error(where, f"not a detector curve ({e})") from None


def model_sha256(weights: Path) -> str:
    """The key of a model's curve: sha256 of its weights file, or of the files of an
    exported model folder in name order."""
    import hashlib

    weights = Path(weights)
    if weights.is_file():
        return runio.file_sha256(weights)
    h = hashlib.sha256()
    for p in sorted(weights.glob("*")):
        if p.is_file():
            h.update(p.read_bytes())
    return h.hexdigest()


def shipped_curve_dir() -> Path:
    return Path(str(resources.files("rangebench") / "data" / "detector_curves"))


def curve_path(model_sha256: str) -> Path:
    """Where ``rangebench detector-curve`` stores a model's curve."""
    return cache_dir() / "detector_curves" / f"{model_sha256[:16]}.json"


def write_curve(doc: dict, path: Path | None = None) -> Path:
    path = path or curve_path(doc["model_sha256"])
    path.parent.mkdir(parents=True, exist_ok=True)
    runio.write_json_atomic(path, doc)
    return path


def find_curve(model_sha256: str) -> tuple[dict, Path]:
    """The curve of a model: a measured one in the cache first, else the shipped one.
    A model with neither is one error saying how to measure it."""
    for p in (curve_path(model_sha256), shipped_curve_dir() / f"{model_sha256[:16]}.json"):
        if p.is_file():
            try:
                return json.loads(p.read_text()), p
            except (json.JSONDecodeError, UnicodeDecodeError) as e:
                raise file_error(p, f"detector curve is not valid JSON ({e})") from None
    raise RangebenchError(f"no detector curve for model sha256 {model_sha256[:16]}: --tiling adaptive needs one; "
                          "measure it with: rangebench detector-curve --model MODEL")
