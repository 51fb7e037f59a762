"""Rebuild the real-person cutouts shipped in avatars/cutouts/ from photographs that
installed packages ship, with rangebench's own cutout maker (yolo11n-pose keypoints +
pose-seeded GrabCut), and write their provenance.

    .venv/bin/python scripts/make_real_cutouts.py [--out avatars/cutouts]

Photos looked at (every image file in the environment's site-packages was listed):
ultralytics ``assets/bus.jpg`` (four pedestrians: two whole, two cut by the image
border), ultralytics ``assets/zidane.jpg`` (two men from the waist up), matplotlib
``sample_data/grace_hopper.jpg`` (a portrait); the rest show no people. Only whole,
full-body people are usable: the two middle pedestrians of bus.jpg.

The pose model runs at f32 (``extract_photo_cutout``'s default; OpenVINO's precision
hint), and meta.json records the precision and the CPU (``pose_precision``,
``made_on_cpu``). The shipped two were made before that, at bf16 on an AMX Xeon (their
``made_with_note``); made again here the crop moves by up to 3 px.
"""

from __future__ import annotations

import argparse
import hashlib
import importlib.metadata
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# Each person: the photo, a point on them (photo pixels) that picks their detection, the
# height assumed (not measured: a typical adult man), and the keypoints a person checked
# by eye where the model was unsure or wrong ([x, y, conf] in photo pixels; None = not
# visible, left unlabelled). A keypoint not listed was checked and kept as the model gave it.
PEOPLE = {
    "real_bus_pedestrian_coat": {
        "package": "ultralytics", "file": "ultralytics/assets/bus.jpg", "person_at_px": (145, 650),
        "height_m": 1.78, "view_elevation_deg": 0.0,
        "what": "man in a beige fleece coat and jeans, arms crossed, walking; second from the left in bus.jpg",
        "keypoint_fixes": {"left_ear": None},
        "keypoint_notes": "left_ear (model conf 0.24): hidden by the turned head and hair, left unlabelled; "
                          "both wrists are tucked in the crossed arms, the model's positions (conf > 0.9) are "
                          "where the hands are under the sleeves, kept; the other 14 checked and kept",
    },
    "real_bus_pedestrian_black_coat": {
        "package": "ultralytics", "file": "ultralytics/assets/bus.jpg", "person_at_px": (285, 640),
        "height_m": 1.78, "view_elevation_deg": 0.0,
        "what": "man in a black coat, red shirt and jeans, walking; third from the left in bus.jpg",
        "keypoint_fixes": {},
        "keypoint_notes": "left_ear (model conf 0.49): visible behind the sunglasses' arm, kept; all 17 checked "
                          "and kept as the model gave them",
    },
}
LICENCES = {"ultralytics": "AGPL-3.0-only (the licence of the ultralytics package, which ships the photo as "
                           "package data; the package names no separate photo licence or photographer)"}
EXCLUDED = {
    "ultralytics/assets/bus.jpg": "the leftmost pedestrian (only an arm and a leg inside the photo) and the "
                                  "rightmost one (face, back and arm cut by the right border) are not whole",
    "ultralytics/assets/zidane.jpg": "two men seen from the waist up: no legs or feet",
    "matplotlib/mpl-data/sample_data/grace_hopper.jpg": "a head-and-shoulders portrait",
}


def packaged_file(package: str, file: str) -> Path:
    """Path of ``file`` (relative to site-packages) installed by ``package``."""
    dist = importlib.metadata.distribution(package)
    return Path(dist.locate_file(file))


def provenance(package: str, file: str) -> dict:
    path = packaged_file(package, file)
    return {"package": package, "version": importlib.metadata.version(package), "file": file,
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest(), "licence": LICENCES[package]}


def main(argv=None) -> int:
    from rangebench.bodies.cutout import extract_photo_cutout

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "avatars" / "cutouts")
    ap.add_argument("--only", nargs="*", help="names from PEOPLE")
    a = ap.parse_args(argv)
    for name, p in PEOPLE.items():
        if a.only and name not in a.only:
            continue
        prov = dict(provenance(p["package"], p["file"]), person=p["what"], height="assumed, not measured",
                    keypoints_checked_by_eye=p["keypoint_notes"])
        src = (f"real photograph: {p['what']}; from {p['file']} in the {p['package']} {prov['version']} package; "
               f"static (one frame), eye-level view")
        r = extract_photo_cutout(packaged_file(p["package"], p["file"]), a.out / name, person_at_px=p["person_at_px"],
                                 height_m=p["height_m"], source=src, real=True,
                                 view_elevation_deg=p["view_elevation_deg"], provenance=prov,
                                 keypoint_fixes=p["keypoint_fixes"])
        print(f"{name}: {r['size'][0]}x{r['size'][1]} px, mask {r['mask_method']}")
    return 0


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    raise SystemExit(main())
