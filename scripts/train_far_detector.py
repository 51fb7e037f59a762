"""Fine-tune the shipped COCO yolo11n-pose.pt on exported composites (docs/export.md,
"Fine-tuning"): ultralytics' own trainer, offline, bounded for a small CPU, resumable.

    rangebench export runs/park_seed11 runs/park_seed12 --out datasets/far --tile 320 \
        --height-px 12,200 --series avatar --frame-stride 2 --val-fraction 0.5 --split-by run
    nice -n 10 python scripts/train_far_detector.py datasets/far/data.yaml --out models/far \
        --epochs 3 --imgsz 320 [--device cuda]

Writes OUT/far-pose.pt (a checkpoint that loads without running code) and
OUT/training_record.json (data, seeds, options, CPU, time, model sha256). Rerun the
same command after an interruption: it resumes from the last finished epoch.
"""

from __future__ import annotations

import argparse
import json
import sys


def _levels(text: str) -> tuple[int, ...]:
    try:
        return tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated levels such as 0 or 0,1, got {text!r}") from None


def main(argv: list[str] | None = None) -> int:
    import rangebench  # noqa: F401  (offline environment before ultralytics loads)
    from rangebench import progress
    from rangebench.detect.train import TrainConfig, train_pose_model
    from rangebench.errors import RangebenchError

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("data_yaml")
    p.add_argument("--out", required=True)
    p.add_argument("--model", default=None, help="start weights (default: the shipped yolo11n-pose.pt)")
    p.add_argument("--epochs", type=int, default=3)
    p.add_argument("--imgsz", type=int, default=320)
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--device", default="cpu", help="cpu | cuda | cuda:N")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--lr0", type=float, default=0.0002)
    p.add_argument("--max-images", type=int, default=5000)
    p.add_argument("--freeze", type=int, default=0, help="keep the first n modules fixed (10: the backbone)")
    p.add_argument("--head-levels", default=(), type=_levels, help="train only these pose-head levels, e.g. 0 (stride 8: small "
                   "people); every other weight stays the start model's")
    a = p.parse_args(argv)
    progress.configure(progress.PlainReporter())
    try:
        rec = train_pose_model(a.data_yaml, a.out, TrainConfig(
            model=a.model, epochs=a.epochs, imgsz=a.imgsz, batch=a.batch, device=a.device, seed=a.seed,
            workers=a.workers, lr0=a.lr0, max_images=a.max_images, freeze=a.freeze,
            head_levels=a.head_levels))
    except RangebenchError as e:
        sys.stderr.write(f"error: {e}\n")
        return 1
    print(json.dumps({k: rec.get(k) for k in ("model", "model_sha256", "model_mb", "wall_s", "metrics")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
