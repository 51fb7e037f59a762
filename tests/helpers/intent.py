"""Shared test builders (moved out of the test modules, so no test imports another)."""

from __future__ import annotations

import json

CLASSES = ["happy to see you", "none"]


def sidecar(path, **kw):
    d = {"classes": CLASSES, "input": "pixels", "window": 60, "forecast": True, "horizon": 30,
         "name": "hands-up", "trained_on": "a hand-written rule (test)"}
    d.update(kw)
    path.with_suffix(".json").write_text(json.dumps(d))

