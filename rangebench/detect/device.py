"""Which device the pose model runs on: ``cpu``, ``cuda`` (one GPU per worker) or
``cuda:N``; checked against the machine before any work starts.

Only the torch backend runs on a GPU here: OpenVINO and ONNX Runtime models stay on
the CPU (``resolve_device`` says so in one line and runs them there)."""

from __future__ import annotations

import re

from rangebench.errors import RangebenchError

_DEVICE = re.compile(r"^(cpu|cuda|cuda:\d+)$")


def parse_device(text: str) -> str:
    """``cpu`` | ``cuda`` | ``cuda:N`` (case and spaces ignored), else one error line."""
    d = str(text).strip().lower()
    if not _DEVICE.match(d):
        raise RangebenchError(f"--device: expected cpu, cuda or cuda:N, got {text!r}")
    return d


def cuda_device_count() -> int:
    """CUDA devices torch sees in this process (0 without CUDA)."""
    import torch

    return int(torch.cuda.device_count()) if torch.cuda.is_available() else 0


def check_cuda_here(device: str, n_gpus: int) -> None:
    """Fail with one line when ``device`` (cuda or cuda:N) names no GPU of this machine."""
    if device == "cpu":
        return
    if n_gpus < 1:
        raise RangebenchError(f"--device {device}: no CUDA device on this machine "
                              "(torch.cuda.is_available() is False)")
    if device != "cuda" and int(device.split(":")[1]) >= n_gpus:
        raise RangebenchError(f"--device {device}: this machine has {n_gpus} CUDA device(s) (cuda:0-{n_gpus - 1})")


def resolve_device(device: str, backend: str, *, on_ray: bool = False) -> tuple[str, str | None]:
    """(the device the detector gets, a one-line note or None) for ``--device`` and
    ``--backend``. A GPU request on the OpenVINO or ONNX backend runs on the CPU (the
    note says so). On Ray the cluster's GPUs count, not this machine's (checked by the
    scheduler), and each task sees only its own GPU, so ``cuda:N`` is refused there."""
    device = parse_device(device)
    if device == "cpu":
        return device, None
    if backend != "torch":
        return "cpu", (f"--device {device}: the {backend} backend runs on the CPU here; the detector stays on "
                       "the CPU (--backend torch runs it on the GPU)")
    if on_ray:
        if device != "cuda":
            raise RangebenchError(f"--device {device} with --ray: Ray gives each task its own GPU; pass --device cuda")
        return device, None
    check_cuda_here(device, cuda_device_count())
    return device, None
