"""Field-by-field comparison of a produced JSON document with its golden copy.

The tolerance of a field follows from its name (the nearest dict key on its JSON path),
not from a list of today's fields, so fields added later are covered by the same rules:

- strings, booleans, nulls, integers (ids, counts, categories): exact;
- pixels (``*_px``, ``bbox``, ``pixel_height``; COCO ``keypoints`` x, y): +-0.05 px;
  ``area``: +-0.1 * sqrt(area) px^2 (what +-0.05 px on each side of a square moves);
- distances (``*_m``): +-1e-3 m; a D50-like range (``drop_below_range_m``, ``d50_m``,
  ``d90_m``, ...): within the golden interval (its ``*_ci_m`` sibling) +- 1e-3 m;
- rates (``rate``, ``accuracy``/``acc``, ``coverage``, ``precision``, ``recall``,
  ``fraction``, ``*_per_frame``): +-1/n, n the count beside it (``n_frames``,
  ``n_detections``, ``n_intent``, ...); +-0.02 when no count is beside it;
- means of counted keypoints (``visible_keypoints``): +-1 keypoint / n frames;
- scores (``score``, ``conf``, ``oks``, ``ap``, ``c10``, ``p``): +-0.02;
- angles: ``*_deg`` +-0.01 deg, ``*_rad`` +-1e-4 rad; times ``*_s`` +-1e-6 s;
- interval lists (``*_ci``, ``*_ci_m``): each bound by the rule of the field it bounds
  (a D50 interval's bounds as distances);
- any other number: +-1e-3 * max(1, |golden|) (an unclassified field: generous, since
  it may be a fitted parameter that an optimiser moves by more than rounding).

A key the golden document lacks fails with a request to re-record; a key the produced
document lacks fails too. Lists must have the golden length.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

RECORD = ".venv/bin/python scripts/record_goldens.py"
PX_TOL, M_TOL, SCORE_TOL, DEG_TOL, RAD_TOL, S_TOL = 0.05, 1e-3, 0.02, 0.01, 1e-4, 1e-6
RATE_FALLBACK_TOL, UNCLASSIFIED_REL = 0.02, 1e-3
RANGE_RE = re.compile(r"^(drop_below_range|d\d+)_m$")
RATE_TOKENS = {"rate", "accuracy", "acc", "coverage", "precision", "recall", "fraction"}
SCORE_TOKENS = {"score", "conf", "oks", "ap", "ap50", "ap75", "c10", "p"}
# the counts a rate is a fraction of, in the order they are looked for beside it
RATE_COUNTS = {"precision": ("n_detections",), "accuracy": ("n_intent", "n_answered"),
               "acc": ("n_intent", "n_answered"), "coverage": ("n_intent", "n_answered"), "per_frame": ("n_frames",)}
DEFAULT_COUNTS = ("n_frames",)


@dataclass(frozen=True)
class Mismatch:
    path: str
    golden: object
    got: object
    tolerance: str

    def __str__(self) -> str:
        return f"{self.path}: golden {_short(self.golden)}, got {_short(self.got)} ({self.tolerance})"


def _short(v) -> str:
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


def compare(golden, got, path: str = "$") -> list[Mismatch]:
    """Every field of ``got`` that differs from ``golden`` beyond its tolerance."""
    out: list[Mismatch] = []
    _walk(golden, got, path, None, None, out)
    return out


def report(mismatches: list[Mismatch], what: str, limit: int = 20, hint: bool = True) -> str:
    """The first ``limit`` mismatches, one a line, under a heading naming ``what`` (and,
    with ``hint``, the command that re-records)."""
    lines = [f"{what}: {len(mismatches)} field(s) differ from the golden document beyond their tolerance"]
    lines += [f"  {m}" for m in mismatches[:limit]]
    if len(mismatches) > limit:
        lines.append(f"  ... and {len(mismatches) - limit} more")
    if hint:
        lines.append(f"  (if the change is intended, re-record: {RECORD})")
    return "\n".join(lines)


def _walk(g, v, path: str, key: str | None, parent: dict | None, out: list) -> None:
    if isinstance(g, dict) and isinstance(v, dict):
        _walk_dict(g, v, path, out)
    elif isinstance(g, list) and isinstance(v, list):
        _walk_list(g, v, path, key, parent, out)
    elif _is_number(g) and _is_number(v):
        _number(g, v, path, key, parent, out)
    elif not (g == v and type(g) is type(v)):
        out.append(Mismatch(path, g, v, "exact"))


def _walk_dict(g: dict, v: dict, path: str, out: list) -> None:
    for k in g:
        if k not in v:
            out.append(Mismatch(f"{path}.{k}", g[k], "<missing>", "the produced document lacks this field"))
        else:
            _walk(g[k], v[k], f"{path}.{k}", k, g, out)
    for k in v:
        if k not in g:
            out.append(Mismatch(f"{path}.{k}", "<absent>", v[k], f"a new field: re-record with {RECORD}"))


def _walk_list(g: list, v: list, path: str, key: str | None, parent: dict | None, out: list) -> None:
    if len(g) != len(v):
        out.append(Mismatch(f"{path}[len]", len(g), len(v), "exact length"))
        return
    for i, (a, b) in enumerate(zip(g, v)):
        p = f"{path}[{i}]"
        if key == "keypoints" and _is_number(a) and _is_number(b):  # COCO's flattened x, y, v|conf triples
            _keypoint(a, b, p, i % 3, out)
        elif key is not None and _is_interval(key) and _is_number(a) and _is_number(b):
            _number(a, b, p, _bounded_field(key), parent, out, bound=True)
        else:
            _walk(a, b, p, key, parent, out)


def _is_number(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_interval(key: str) -> bool:
    return key.endswith("_ci") or key.endswith("_ci_m")


def _bounded_field(key: str) -> str:
    """``detection_rate_ci`` -> ``detection_rate``, ``d50_ci_m`` -> ``d50_m``."""
    return key[:-3] if key.endswith("_ci") else key[:-5] + "_m"


def _keypoint(g, v, path: str, slot: int, out: list) -> None:
    if slot < 2:
        tol, text = PX_TOL, f"+-{PX_TOL} px"
    elif isinstance(g, int) and isinstance(v, int):
        tol, text = 0.0, "exact (visibility flag)"
    else:
        tol, text = SCORE_TOL, f"+-{SCORE_TOL} (keypoint confidence)"
    if not abs(float(g) - float(v)) <= tol:
        out.append(Mismatch(path, g, v, text))


def _number(g, v, path: str, key: str | None, parent: dict | None, out: list, bound: bool = False) -> None:
    if isinstance(g, int) and isinstance(v, int) and not _float_field(key):
        if g != v:
            out.append(Mismatch(path, g, v, "exact (an integer: id, count or category)"))
        return
    ok, text = rule(key or "", float(g), float(v), parent or {}, bound)
    if not ok:
        out.append(Mismatch(path, g, v, text))


def _float_field(key: str | None) -> bool:
    """Fields whose integer values are measurements (a box corner at a whole pixel)."""
    if not key:
        return False
    return key.endswith(("_px", "_m")) or key in ("bbox", "pixel_height", "area")


def _tokens(key: str) -> set[str]:
    return set(key.lower().split("_"))


def rule(key: str, g: float, v: float, parent: dict, bound: bool = False) -> tuple[bool, str]:
    """(within tolerance, the tolerance in words) of a number named ``key``."""
    if math.isnan(g) or math.isnan(v):
        return math.isnan(g) and math.isnan(v), "exact (NaN)"
    if RANGE_RE.match(key) and not bound:
        return _within_interval(key, g, v, parent)
    for test, tol_of in _RULES:
        if test(key):
            tol, text = tol_of(key, g, parent)
            return abs(g - v) <= tol, text
    tol = UNCLASSIFIED_REL * max(1.0, abs(g))
    return abs(g - v) <= tol, f"+-{UNCLASSIFIED_REL:g} x max(1, |golden|): unclassified field"


def _within_interval(key: str, g: float, v: float, parent: dict) -> tuple[bool, str]:
    ci = parent.get(key[:-2] + "_ci_m")
    if isinstance(ci, list) and len(ci) == 2 and all(_is_number(c) for c in ci):
        lo, hi = float(ci[0]) - M_TOL, float(ci[1]) + M_TOL
        return lo <= v <= hi, f"within the golden interval [{ci[0]:.3f}, {ci[1]:.3f}] m +- {M_TOL} m"
    return abs(g - v) <= M_TOL, f"+-{M_TOL} m (no golden interval beside it)"


def _rate_tol(key: str, g: float, parent: dict) -> tuple[float, str]:
    toks = _tokens(key)
    if key.endswith("_per_frame"):
        toks = toks | {"per_frame"}
    order = next((RATE_COUNTS[t] for t in ("precision", "accuracy", "acc", "coverage", "per_frame") if t in toks),
                 DEFAULT_COUNTS)
    for name in order:
        n = parent.get(name)
        if isinstance(n, int) and not isinstance(n, bool) and n > 0:
            return 1.0 / n + 1e-9, f"+-1/{name} = +-1/{n} (a rate)"
    return RATE_FALLBACK_TOL, f"+-{RATE_FALLBACK_TOL} (a rate with no count beside it)"


def _keypoint_mean_tol(key: str, g: float, parent: dict) -> tuple[float, str]:
    for name in ("n_matched", "n_with_keypoints", "n_frames"):
        n = parent.get(name)
        if isinstance(n, int) and not isinstance(n, bool) and n > 0:
            return 1.0 / n + 1e-9, f"+-1 keypoint / {name} = +-1/{n}"
    return 0.1, "+-0.1 keypoint (no count beside it)"


def _is_rate(key: str) -> bool:
    return bool(_tokens(key) & RATE_TOKENS) or key.endswith("_per_frame")


def _is_score(key: str) -> bool:
    return bool(_tokens(key) & SCORE_TOKENS)


def _is_px(key: str) -> bool:
    return key.endswith("_px") or key in ("bbox", "pixel_height", "keypoints")


def _fixed(tol: float, text: str):
    return lambda key, g, parent: (tol, text)


_RULES = [
    (_is_px, _fixed(PX_TOL, f"+-{PX_TOL} px")),
    (lambda k: k == "area", lambda k, g, p: (0.1 * math.sqrt(abs(g)) + 1e-9,
                                             f"+-0.1 x sqrt(area) = +-{0.1 * math.sqrt(abs(g)):.3f} px^2")),
    (lambda k: k.endswith("_m"), _fixed(M_TOL, f"+-{M_TOL} m")),
    (lambda k: k.endswith("_deg"), _fixed(DEG_TOL, f"+-{DEG_TOL} deg")),
    (lambda k: k.endswith("_rad"), _fixed(RAD_TOL, f"+-{RAD_TOL} rad")),
    (lambda k: k.endswith("_s"), _fixed(S_TOL, f"+-{S_TOL} s")),
    (lambda k: "keypoints" in _tokens(k), _keypoint_mean_tol),
    (_is_rate, _rate_tol),
    (_is_score, _fixed(SCORE_TOL, f"+-{SCORE_TOL} (a score)")),
]


# ----------------------------------------------------------------------------- detections

# The detector end to end: the same model at f32 on another CPU moves scores and
# coordinates by far less than these (OpenVINO vs torch, both f32, here: see
# tests/test_golden.py); a detection within SCORE_EDGE of the score threshold may come
# or go, others may not beyond COUNT_SLACK.
DET_IOU_MATCH, DET_IOU_MIN, DET_SCORE_TOL, DET_KPT_PX = 0.5, 0.9, 0.02, 2.0
CONF_THRESHOLD, SCORE_EDGE, COUNT_SLACK = 0.25, 0.03, 2


def _iou_xywh(a, b) -> float:
    ax1, ay1, bx1, by1 = a[0] + a[2], a[1] + a[3], b[0] + b[2], b[1] + b[3]
    iw, ih = max(0.0, min(ax1, bx1) - max(a[0], b[0])), max(0.0, min(ay1, by1) - max(a[1], b[1]))
    inter = iw * ih
    union = a[2] * a[3] + b[2] * b[3] - inter
    return inter / union if union > 0 else 0.0


def _by_frame(rows: list[dict]) -> dict[int, list[dict]]:
    out: dict[int, list[dict]] = {}
    for r in rows:
        out.setdefault(int(r["image_id"]), []).append(r)
    return out


def _greedy_pairs(g: list[dict], v: list[dict]) -> list[tuple[int, int, float]]:
    """Pairs (golden index, produced index, IoU) by descending IoU >= DET_IOU_MATCH."""
    cand = sorted(((_iou_xywh(a["bbox"], b["bbox"]), i, j) for i, a in enumerate(g) for j, b in enumerate(v)),
                  reverse=True)
    used_g, used_v, pairs = set(), set(), []
    for iou, i, j in cand:
        if iou < DET_IOU_MATCH:
            break
        if i not in used_g and j not in used_v:
            used_g.add(i)
            used_v.add(j)
            pairs.append((i, j, iou))
    return pairs


def _pair_problems(f: int, a: dict, b: dict, iou: float) -> list[str]:
    out = []
    if iou < DET_IOU_MIN:
        out.append(f"frame {f}: box {a['bbox']} vs {b['bbox']}: IoU {iou:.3f} < {DET_IOU_MIN}")
    if abs(a["score"] - b["score"]) > DET_SCORE_TOL:
        out.append(f"frame {f}: score golden {a['score']} got {b['score']} (+-{DET_SCORE_TOL})")
    ka, kb = a["keypoints"], b["keypoints"]
    for k in range(17):
        if min(ka[3 * k + 2], kb[3 * k + 2]) > 0.5:  # both sure of the joint: it must be where it was
            d = max(abs(ka[3 * k] - kb[3 * k]), abs(ka[3 * k + 1] - kb[3 * k + 1]))
            if d > DET_KPT_PX:
                out.append(f"frame {f}: keypoint {k} moved {d:.2f} px (+-{DET_KPT_PX} px where both confidences > 0.5)")
        if abs(ka[3 * k + 2] - kb[3 * k + 2]) > DET_SCORE_TOL:
            out.append(f"frame {f}: keypoint {k} confidence golden {ka[3 * k + 2]} got {kb[3 * k + 2]} "
                       f"(+-{DET_SCORE_TOL})")
    return out


def compare_detections(golden: list[dict], got: list[dict]) -> list[str]:
    """Detections (COCO results rows) of one run by two detectors, matched per frame by box
    IoU >= 0.5: matched pairs must overlap at IoU >= 0.9, scores and keypoint
    confidences within 0.02 and sure keypoints within 2 px; unmatched detections with a
    score within 0.03 of the 0.25 threshold are allowed, at most 2 others. Returns the
    problems, one a line (empty: within tolerance)."""
    gf, vf = _by_frame(golden), _by_frame(got)
    problems, loose = [], []
    for f in sorted(set(gf) | set(vf)):
        g, v = gf.get(f, []), vf.get(f, [])
        pairs = _greedy_pairs(g, v)
        for i, j, iou in pairs:
            problems += _pair_problems(f, g[i], v[j], iou)
        paired_g, paired_v = {i for i, _, _ in pairs}, {j for _, j, _ in pairs}
        for side, rows, paired in (("golden", g, paired_g), ("produced", v, paired_v)):
            for k, r in enumerate(rows):
                if k not in paired and r["score"] > CONF_THRESHOLD + SCORE_EDGE:
                    loose.append(f"frame {f}: {side} detection {r['bbox']} score {r['score']} has no match")
    if len(loose) > COUNT_SLACK:
        problems += loose + [f"{len(loose)} unmatched detections away from the threshold (at most {COUNT_SLACK})"]
    return problems
