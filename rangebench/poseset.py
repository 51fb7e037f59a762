"""The training-dataset formats ``rangebench export`` writes (``docs/export.md``): the
ultralytics pose layout (``images/<split>/*.jpg``, ``labels/<split>/*.txt``, ``data.yaml``)
and COCO keypoint JSON (``annotations/<split>.json``). The one owner of both: their
writers, their readers (for tests and for the trainer's checks) and the COCO left/right
flip map. At the bottom layer, beside ``runfolder``, so that ``export`` writes it and
``detect.train`` reads it.

A yolo-pose label line is ``0 cx cy w h`` then 17 times ``x y v``, every coordinate
normalised by the image width or height; ``v`` is COCO's visibility (2 visible, 1 in the
image but occluded, 0 not labelled: then ``x y`` are 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rangebench.errors import file_error
from rangebench.types import COCO_KEYPOINTS, COCO_SKELETON

KPT_SHAPE = (17, 3)
# COCO keypoint order: nose, then left/right pairs (eyes, ears, shoulders, elbows, wrists,
# hips, knees, ankles). A horizontal flip swaps each left joint with its right one.
FLIP_IDX = (0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15)
FORMATS = ("yolo-pose", "coco")
DATA_YAML = "data.yaml"
RECORD = "export.json"


@dataclass(frozen=True)
class Instance:
    """One labelled person of an exported image, in that image's pixels: ``xyxy_px`` (4,)
    box edges, ``kpt_xyv`` (17, 3) keypoints with COCO visibility (0 rows are 0, 0, 0)."""

    xyxy_px: np.ndarray
    kpt_xyv: np.ndarray

    def __post_init__(self):
        if np.shape(self.xyxy_px) != (4,) or np.shape(self.kpt_xyv) != KPT_SHAPE:
            raise ValueError(f"an instance needs a (4,) box and (17, 3) keypoints, got {np.shape(self.xyxy_px)} "
                             f"and {np.shape(self.kpt_xyv)}")


def flip_instance(inst: Instance, width_px: float) -> Instance:
    """The instance of the horizontally mirrored image: x -> width - x, and every left
    keypoint takes its right twin's place (``FLIP_IDX``), as ultralytics' flip augmentation does."""
    x0, y0, x1, y1 = inst.xyxy_px
    k = inst.kpt_xyv[list(FLIP_IDX)].copy()
    on = k[:, 2] > 0
    k[on, 0] = width_px - k[on, 0]
    return Instance(np.array([width_px - x1, y0, width_px - x0, y1]), k)


def yolo_label_line(inst: Instance, width_px: int, height_px: int) -> str:
    """One yolo-pose label line (class 0, normalised box centre/size and keypoints)."""
    x0, y0, x1, y1 = inst.xyxy_px
    vals = [(x0 + x1) / 2 / width_px, (y0 + y1) / 2 / height_px, (x1 - x0) / width_px, (y1 - y0) / height_px]
    parts = ["0"] + [f"{v:.6f}" for v in vals]
    for x, y, v in inst.kpt_xyv:
        if v > 0:
            parts += [f"{x / width_px:.6f}", f"{y / height_px:.6f}", str(int(v))]
        else:
            parts += ["0", "0", "0"]
    return " ".join(parts)


def yolo_label_text(instances: list[Instance], width_px: int, height_px: int) -> str:
    """A label file's text (empty for a negative image: ultralytics reads it as background)."""
    return "".join(yolo_label_line(i, width_px, height_px) + "\n" for i in instances)


def read_yolo_labels(path: Path, width_px: int, height_px: int) -> list[Instance]:
    """The instances of a yolo-pose label file, in pixels of a ``width_px`` x ``height_px`` image."""
    out = []
    for n, line in enumerate(Path(path).read_text().splitlines(), 1):
        vals = line.split()
        if not vals:
            continue
        if len(vals) != 5 + 17 * 3:
            raise file_error(path, f"line {n}: expected 56 values (class, box, 17 x y v), got {len(vals)}")
        try:
            v = np.array(vals[1:], float)
        except ValueError:
            raise file_error(path, f"line {n}: not numbers") from None
        cx, cy, w, h = v[:4] * [width_px, height_px, width_px, height_px]
        k = v[4:].reshape(17, 3) * [width_px, height_px, 1]
        out.append(Instance(np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]), k))
    return out


def data_yaml_text(root: Path, has_val: bool) -> str:
    """``data.yaml`` for ultralytics' pose trainer: one class, ``kpt_shape`` and ``flip_idx``.
    Without a validation split ``val`` names the training images (said in ``export.json``)."""
    val = "images/val" if has_val else "images/train"
    return (f"# written by rangebench export (docs/export.md)\npath: {Path(root).resolve()}\n"
            f"train: images/train\nval: {val}\nkpt_shape: [{KPT_SHAPE[0]}, {KPT_SHAPE[1]}]\n"
            f"flip_idx: [{', '.join(map(str, FLIP_IDX))}]\nnames:\n  0: person\n")


def read_data_yaml(path: Path) -> dict:
    """A pose ``data.yaml``, checked for what a COCO-17 pose model needs (one line naming the field)."""
    import yaml

    path = Path(path)
    if not path.is_file():
        raise file_error(path, "dataset file not found (make one with `rangebench export RUN --out DIR`)")
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise file_error(path, f"not YAML ({' '.join(str(e).split())[:120]})") from None
    if not isinstance(doc, dict):
        raise file_error(path, "expected a mapping with train, val, kpt_shape, flip_idx, names")
    if list(doc.get("kpt_shape") or []) != list(KPT_SHAPE):
        raise file_error(path, f"kpt_shape: expected [17, 3] (COCO keypoints), got {doc.get('kpt_shape')!r}")
    if list(doc.get("flip_idx") or []) != list(FLIP_IDX):
        raise file_error(path, f"flip_idx: expected the COCO left/right map {list(FLIP_IDX)}, got "
                               f"{doc.get('flip_idx')!r}")
    for k in ("train", "val"):
        v = doc.get(k)
        if not (isinstance(v, str) or (isinstance(v, list) and v and all(isinstance(x, str) for x in v))):
            raise file_error(path, f"{k}: expected a folder of images or a list of folders, got {v!r}")
    return doc


def image_folders(doc: dict, path: Path, split: str = "train") -> list[Path]:
    """The image folders of a split of a checked ``data.yaml`` (``path`` is the file), as ultralytics resolves them."""
    root = Path(doc.get("path") or Path(path).parent)
    v = doc[split]
    return [root / f for f in ([v] if isinstance(v, str) else v)]


def coco_category() -> dict:
    return {"id": 1, "name": "person", "supercategory": "person", "keypoints": list(COCO_KEYPOINTS),
            "skeleton": [list(e) for e in COCO_SKELETON]}


def coco_document(images: list[dict], instances: list[list[Instance]]) -> dict:
    """A COCO keypoint document: ``images`` rows (``id``, ``file_name``, ``width``,
    ``height``) and, per image, its instances (box as [x, y, w, h], area = w * h)."""
    anns = []
    for img, insts in zip(images, instances):
        for inst in insts:
            x0, y0, x1, y1 = (float(v) for v in inst.xyxy_px)
            k = [round(float(v), 3) for v in inst.kpt_xyv.ravel()]
            anns.append({"id": len(anns) + 1, "image_id": img["id"], "category_id": 1,
                         "bbox": [round(x0, 3), round(y0, 3), round(x1 - x0, 3), round(y1 - y0, 3)],
                         "area": round((x1 - x0) * (y1 - y0), 3), "iscrowd": 0, "keypoints": k,
                         "num_keypoints": int((inst.kpt_xyv[:, 2] > 0).sum())})
    return {"info": {"description": "rangebench export"}, "licenses": [], "images": images,
            "annotations": anns, "categories": [coco_category()]}


def label_path(root: Path, split: str, stem: str) -> Path:
    return Path(root) / "labels" / split / f"{stem}.txt"


def image_path(root: Path, split: str, stem: str) -> Path:
    return Path(root) / "images" / split / f"{stem}.jpg"


def coco_path(root: Path, split: str) -> Path:
    return Path(root) / "annotations" / f"{split}.json"
