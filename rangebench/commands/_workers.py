"""The ``--workers`` / ``--ray`` options shared by ``scenes render``, ``place`` and ``eval``."""

from __future__ import annotations

import typer

WORKERS_OPTION = typer.Option(1, "--workers", min=1,
                              help="Local worker processes for the units of work (frame ranges, sequences); "
                                   "1 runs serially. Results are identical for any number.")
RAY_OPTION = typer.Option(None, "--ray", metavar="auto|ADDRESS",
                          help="Run the units on a Ray cluster: 'auto' starts a local one, else a cluster address "
                               "(needs the extra: pip install 'rangebench[ray]').")


DEVICE_OPTION = typer.Option("cpu", "--device", metavar="cpu|cuda|cuda:N",
                             help="Where the pose model runs (torch backend; OpenVINO and ONNX stay on the CPU). "
                                  "cuda with --workers N: worker k on cuda:<k mod GPUs>; on --ray: one GPU per task.")


def workers_from_cli(workers: int, ray: str | None, device: str = "cpu"):
    """A ``rangebench.schedule.Workers`` from the options (``device``: the detector's,
    already resolved; a cuda one asks Ray for one GPU per unit)."""
    from rangebench.schedule import Workers, check_ray_address

    w = Workers(processes=int(workers), ray=ray, gpus_per_unit=int(device.startswith("cuda")))
    check_ray_address(w.ray)  # before any work: Ray would retry an address where nothing listens for minutes
    return w


def detector_device(device: str, backend: str, model: str | None, ray: str | None) -> str:
    """The detector's device for ``--device``: checked against this machine (or left to
    the Ray cluster) before any work starts; a GPU request on a CPU-only backend says so
    in one line and runs on the CPU."""
    from pathlib import Path

    from rangebench import progress
    from rangebench.detect.backend import model_format, resolve_model
    from rangebench.detect.device import resolve_device

    fmt = backend if model is None or Path(model).suffix.lower() == ".pt" else model_format(resolve_model(model))
    used, note = resolve_device(device, fmt, on_ray=ray is not None)
    if note:
        progress.message(note)
    return used
