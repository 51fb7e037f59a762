"""The vector paths of a plain AVX2 x86 CPU, for scripts/test.sh's second pass (issue 21).

    .venv/bin/python scripts/cpu_emulation.py --npy-disable   # NPY_DISABLE_CPU_FEATURES's value
    .venv/bin/python scripts/cpu_emulation.py --report        # what is in effect in this process
    .venv/bin/python scripts/cpu_emulation.py --has-avx2      # exit 1 on a CPU without AVX2

NumPy names its SIMD dispatch targets (``numpy.show_runtime()``: "found"); the AVX-512
ones found on this machine (``X86_V4``, ``AVX512_ICL``, ``AVX512_SPR``, or on older
NumPy ``AVX512F``, ``AVX512_SKX``, ...) are what a plain AVX2 CPU lacks. On an AVX2
machine the list is empty, and NumPy takes an empty value as "disable nothing" (it
refuses names it does not dispatch on, and baseline ones, so only found targets are
listed).
"""

from __future__ import annotations

import argparse
import os


def avx512_targets() -> list[str]:
    """NumPy's dispatch targets that need AVX-512 and that this CPU has."""
    try:
        from numpy._core import _multiarray_umath as mu
    except ImportError:  # NumPy 1.x
        from numpy.core import _multiarray_umath as mu
    found = mu.__cpu_features__
    return [t for t in mu.__cpu_dispatch__ if found.get(t) and ("AVX512" in t or t == "X86_V4")]


def has_avx2() -> bool:
    """Whether this CPU runs AVX2 (the emulated paths need it): /proc/cpuinfo's flags, else
    NumPy's own detection."""
    try:
        with open("/proc/cpuinfo") as f:
            return any(line.startswith("flags") and " avx2" in line for line in f)
    except OSError:
        try:
            from numpy._core import _multiarray_umath as mu
        except ImportError:
            from numpy.core import _multiarray_umath as mu
        return bool(mu.__cpu_features__.get("AVX2"))


def report() -> str:
    """One line: torch's CPU capability, NumPy's found dispatch targets, the environment."""
    import numpy as np
    import torch

    try:
        from numpy._core import _multiarray_umath as mu
    except ImportError:
        from numpy.core import _multiarray_umath as mu
    found = [t for t in mu.__cpu_dispatch__ if mu.__cpu_features__.get(t)]
    env = {k: os.environ.get(k, "") for k in ("ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA", "NPY_DISABLE_CPU_FEATURES",
                                              "OPENBLAS_CORETYPE", "MKL_ENABLE_INSTRUCTIONS", "LP_NATIVE_VECTOR_WIDTH",
                                              "RANGEBENCH_OV_PRECISION")}
    return (f"torch CPU capability {torch.backends.cpu.get_cpu_capability()}; numpy {np.__version__} dispatch "
            f"targets in use {found or 'none'}; " + ", ".join(f"{k}={v!r}" for k, v in env.items()))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--npy-disable", action="store_true", help="print NPY_DISABLE_CPU_FEATURES's value")
    ap.add_argument("--report", action="store_true", help="print what is in effect in this process")
    ap.add_argument("--has-avx2", action="store_true", help="exit 0 when this CPU runs AVX2, 1 otherwise")
    a = ap.parse_args(argv)
    if a.has_avx2:
        return 0 if has_avx2() else 1
    if a.npy_disable:
        print(" ".join(avx512_targets()))
    if a.report:
        print(report())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
