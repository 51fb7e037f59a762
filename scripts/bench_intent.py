#!/usr/bin/env python
"""Inference latency of the dual-task intent models on this CPU: ms per window at
batch 1 and batch 64 (forward pass of classification + 30-frame forecast, fp32,
untrained weights of the default sizes; latency does not depend on the weights).

    .venv/bin/python scripts/bench_intent.py [--threads 1] [--repeats 50] [--json]

The paper's Orin Nano numbers at batch 1: CNN-LSTM 2.1 ms, Transformer 5.1 ms,
LSTM 0.9 ms, MLP 1.5 ms.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402


def bench(name: str, batch: int, repeats: int) -> dict:
    import torch

    from rangebench.intent.models import build_model, n_parameters

    torch.manual_seed(0)
    model = build_model(name).eval()
    x = torch.randn(batch, 60, 17, 2)
    m = torch.ones(batch, 60, 17)
    times = []
    with torch.inference_mode():
        for _ in range(5):  # warm-up (allocator, kernels)
            model(x, m)
        for _ in range(repeats):
            t0 = time.perf_counter()
            model(x, m)
            times.append(time.perf_counter() - t0)
    t = np.array(times) * 1000
    return {"model": name, "batch": batch, "params": n_parameters(model), "ms_per_call_median": float(np.median(t)),
            "ms_per_window": float(np.median(t) / batch), "ms_per_call_p90": float(np.percentile(t, 90))}


def main() -> None:
    import torch

    from rangebench.intent.models import MODEL_NAMES

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument("--models", default=",".join(MODEL_NAMES))
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    rows = [bench(n, b, args.repeats if b == 1 else max(args.repeats // 5, 5))
            for n in args.models.split(",") for b in (1, 64)]
    out = {"cpu": platform.processor() or platform.machine(), "threads": args.threads,
           "torch": torch.__version__, "rows": rows}
    if args.json:
        print(json.dumps(out))
        return
    print(f"torch {torch.__version__}, {args.threads} thread(s), {out['cpu']}")
    print(f"{'model':12s} {'params':>9s} {'batch 1 ms':>11s} {'batch 64 ms/window':>19s}")
    for n in args.models.split(","):
        b1 = next(r for r in rows if r["model"] == n and r["batch"] == 1)
        b64 = next(r for r in rows if r["model"] == n and r["batch"] == 64)
        print(f"{n:12s} {b1['params']:9d} {b1['ms_per_window']:11.2f} {b64['ms_per_window']:19.3f}")


if __name__ == "__main__":
    from rangebench.env import configure

    configure()  # offline / headless settings (import rangebench sets none)
    main()
