"""COCO keypoint AP (OKS) through faster-coco-eval, restricted to a subset of the ground
truth (one distance bin and source series)."""

from __future__ import annotations

import copy
import logging
from typing import Iterable, Sequence

from rangebench.types import COCO_KEYPOINTS, COCO_SKELETON

log = logging.getLogger(__name__)

CATEGORY = {"id": 1, "name": "person", "supercategory": "person", "keypoints": list(COCO_KEYPOINTS),
            "skeleton": [list(e) for e in COCO_SKELETON]}


def oks_ap(images: list[dict], annotations: list[dict], results: list[dict],
           keep_ann_ids: Iterable[int] | None = None, result_owner: Sequence[int | None] | None = None) -> dict | None:
    """COCO keypoint AP of ``results`` (COCO results list) against ``annotations``.

    ``keep_ann_ids``: the annotations being scored (e.g. one distance bin). Images
    without any of them are left out. A correct detection of a person who is not
    scored here must be neither a hit nor a false positive: with ``result_owner``
    (per result, the id of the annotation it was matched to, or None) such results and
    the other annotations are dropped (fast: a bin usually holds one person per frame);
    without it the other annotations become crowd (ignore) regions. Returns ``{"ap",
    "ap50", "ap75", "n_gt", "n_images"}`` or None when no kept annotation has a
    labelled keypoint.
    """
    from faster_coco_eval import COCO, COCOeval_faster

    keep = None if keep_ann_ids is None else set(int(i) for i in keep_ann_ids)
    kept = [a for a in annotations if (keep is None or int(a["id"]) in keep) and a.get("num_keypoints", 0) > 0]
    if not kept:
        return None
    img_ids = sorted({int(a["image_id"]) for a in kept})
    img_set = set(img_ids)
    anns = []
    for a in annotations:
        scored = keep is None or int(a["id"]) in keep
        if int(a["image_id"]) not in img_set or (result_owner is not None and not scored):
            continue
        b = copy.copy(a)
        b["category_id"] = 1
        b.setdefault("area", float(b["bbox"][2] * b["bbox"][3]))
        b["iscrowd"] = 0 if scored else 1
        anns.append(b)
    gt = COCO(print_function=log.debug)
    gt.dataset = {"images": [im for im in images if int(im["id"]) in img_set], "annotations": anns,
                  "categories": [CATEGORY]}
    gt.createIndex()
    if result_owner is not None and keep is not None:
        dets = [r for r, o in zip(results, result_owner)
                if int(r["image_id"]) in img_set and (o is None or int(o) in keep)]
    else:
        dets = [r for r in results if int(r["image_id"]) in img_set]
    if not dets:
        return {"ap": 0.0, "ap50": 0.0, "ap75": 0.0, "n_gt": len(kept), "n_images": len(img_ids)}
    dt = gt.loadRes([dict(r, category_id=1) for r in dets])
    ev = COCOeval_faster(gt, dt, iouType="keypoints", print_function=log.debug)
    ev.params.imgIds = img_ids
    ev.evaluate()
    ev.accumulate()
    ev.summarize()
    s = ev.stats
    clip = lambda v: max(float(v), 0.0)  # -1 means "no GT" for an area range; we already know there is GT
    return {"ap": clip(s[0]), "ap50": clip(s[1]), "ap75": clip(s[2]), "n_gt": len(kept), "n_images": len(img_ids)}
