"""Shared test builders (moved out of the test modules, so no test imports another)."""

from __future__ import annotations

import os


class Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))

