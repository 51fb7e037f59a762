import os

import pytest

from rangebench.env import configure

# The offline / headless settings the CLI and the API calls apply, for tests that call
# library functions directly (``import rangebench`` sets nothing).
configure()

# Tests that run a detector mean f32 (OpenVINO's inference precision hint), which every
# x86 CPU runs; "auto" would be bf16 on CPUs with AMX/AVX512-BF16 and f32 elsewhere, so a
# value measured on one would not hold on the other. A test of int8 (or of bf16) asks
# for it explicitly: an explicit precision is never replaced. Set here, at import, so the
# CLI subprocesses inherit it.
os.environ.setdefault("RANGEBENCH_OV_PRECISION", "f32")


@pytest.fixture(autouse=True)
def _isolated_runs(tmp_path, monkeypatch):
    """Every test writes its run folders under its own temporary directory."""
    monkeypatch.setenv("RANGEBENCH_RUNS", str(tmp_path / "runs"))
