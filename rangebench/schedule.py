"""Units of work run in this process, on local worker processes or on a Ray cluster:
the one module that schedules, and the only one that imports ray.

A ``Unit`` is a module-level function and its arguments (both picklable) that writes
its own output atomically and returns a small picklable value. ``run_units`` runs a
list of them and returns their results **in unit order**, whatever order they finish
in, so a caller that merges results in that order gets the same output for any number
of workers. A unit that fails (an exception, or its worker process killed or lost) is
run once more; a second failure ends the run with a ``UnitFailed`` naming the unit and
the cause, after the units that finished have been handed to ``on_done``.

This module imports nothing heavy at top level: spawned workers set their thread
counts before numpy, OpenCV or torch are imported by the unit's function.
"""

from __future__ import annotations

import os
import socket
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from rangebench.errors import RangebenchError, field_error

THREADS_ENV = "RANGEBENCH_THREADS"
WORKER_INDEX_ENV = "RANGEBENCH_WORKER_INDEX"
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")


class UnitFailed(RangebenchError):
    """A unit of work failed on its retry too."""


@dataclass(frozen=True)
class Unit:
    """One unit of work: ``fn(*args)`` in a worker. ``key`` names it in progress lines and
    errors (``"frames 120-239"``); ``n_frames`` is its size, for frames/s."""

    key: str
    fn: Callable[..., Any]
    args: tuple = ()
    n_frames: int = 0


@dataclass(frozen=True)
class UnitResult:
    """What a finished unit returned and where and how long it ran (``seconds`` of the
    successful attempt, wall clock on its worker)."""

    key: str
    value: Any
    seconds: float
    attempts: int
    worker: str
    n_frames: int = 0

    def timing(self) -> dict:
        """The manifest's per-unit timing row."""
        fps = self.n_frames / self.seconds if self.n_frames and self.seconds > 0 else None
        return {"unit": self.key, "seconds": round(self.seconds, 3), "frames": self.n_frames,
                "frames_per_s": None if fps is None else round(fps, 3), "attempts": self.attempts,
                "worker": self.worker}


@dataclass(frozen=True)
class Workers:
    """Where units run: ``processes`` local worker processes (1: serially in this
    process) or, with ``ray`` set, a Ray cluster (``"auto"`` starts a local one of
    ``processes`` CPUs, otherwise a cluster address such as ``"ray://head:10001"``).
    ``threads`` per worker (None: the machine's cores divided among the workers).
    ``gpus_per_unit``: 1 when each unit runs a model on a GPU: Ray then gives every task
    one GPU of the cluster (``num_gpus=1``); local workers pick theirs with
    ``device_for_worker``."""

    processes: int = 1
    ray: str | None = None
    threads: int | None = None
    retries: int = 1
    gpus_per_unit: int = 0

    def __post_init__(self):
        if int(self.processes) < 1:
            raise field_error("processes", f"must be >= 1, got {self.processes}")
        if self.ray is not None and not str(self.ray).strip():
            raise field_error("ray", "expected 'auto' or a cluster address, got an empty string")
        if self.threads is not None and int(self.threads) < 1:
            raise RangebenchError(f"threads per worker must be >= 1, got {self.threads}")
        if self.gpus_per_unit not in (0, 1):
            raise field_error("gpus_per_unit", f"expected 0 or 1, got {self.gpus_per_unit}")

    @property
    def kind(self) -> str:
        """``serial``, ``processes`` or ``ray``."""
        if self.ray is not None:
            return "ray"
        return "processes" if self.processes > 1 else "serial"

    @property
    def parallel(self) -> bool:
        return self.kind != "serial"

    def threads_per_worker(self) -> int:
        if self.threads:
            return int(self.threads)
        return max(1, (os.cpu_count() or 1) // max(1, int(self.processes)))

    def label(self) -> str:
        """For progress lines: ``2 processes``, ``Ray (auto)``, ``serial``."""
        if self.ray is not None:
            return f"Ray ({self.ray})"
        return f"{self.processes} processes" if self.processes > 1 else "serial"

    def describe(self) -> dict:
        """For manifests: how the run was scheduled (on Ray the cluster decides how many
        tasks run at once: ``workers`` is its CPU count for ``auto``, else null)."""
        gpu = {"gpus_per_unit": 1} if self.gpus_per_unit else {}
        if self.ray is None:
            return {"kind": self.kind, "workers": int(self.processes), "threads_per_worker": self.threads_per_worker(),
                    **gpu}
        n = (int(self.processes) if self.processes > 1 else os.cpu_count()) if self.ray == "auto" else None
        return {"kind": "ray", "workers": n, "threads_per_worker": int(self.threads or 1), "ray": self.ray, **gpu}


SERIAL = Workers()


@dataclass(frozen=True)
class UnitFiles:
    """The folder of a resumable job's unit files (render ranges, place segments, sweep
    frame ranges): each unit writes its own files there atomically, and a unit is
    finished when all of its files exist, so a killed job resumes with the others.
    ``running``: where ``run_units`` writes each attempt's pid marker; ``key_file``: the
    record of what the unit files are made from."""

    folder: Path
    running_name: str = "running"
    key_file: str = "key.json"

    @property
    def running(self) -> Path:
        return self.folder / self.running_name

    def open(self, key: dict | None = None) -> "UnitFiles":
        """Create the folder and record ``key`` (what the unit files are made from) in
        ``key_file`` when given."""
        self.folder.mkdir(parents=True, exist_ok=True)
        if key is not None:
            from rangebench.runio import write_json_atomic

            write_json_atomic(self.folder / self.key_file, key)
        return self

    def path(self, name: str) -> Path:
        return self.folder / name

    def finished(self, *names: str | Path) -> bool:
        """Whether every one of a unit's files (names in the folder, or paths) exists."""
        return self.folder.is_dir() and all((self.folder / n).exists() for n in names)

    def todo(self, units: Sequence[Any], files_of: Callable[[Any], Sequence[str | Path]]) -> list:
        """The ``units`` (``Unit`` s, place ``Job`` s, ...) not finished, in order
        (``files_of(unit)``: its files)."""
        return [u for u in units if not self.finished(*files_of(u))]

    def clear(self) -> None:
        """Remove the folder once the job's output holds the units."""
        import shutil

        shutil.rmtree(self.folder, ignore_errors=True)


def worker_threads() -> int | None:
    """Threads this worker may use (set by the scheduler in workers; None outside one)."""
    v = os.environ.get(THREADS_ENV)
    return int(v) if v else None


def worker_index() -> int:
    """This worker's slot among the local worker processes (0, 1, ...; a replacement for
    a dead worker takes its slot); 0 in this process and in a Ray task, which sees only
    the GPU Ray gave it (``CUDA_VISIBLE_DEVICES``)."""
    return int(os.environ.get(WORKER_INDEX_ENV) or 0)


def device_for_worker(device: str, index: int, n_gpus: int) -> str:
    """The torch device of worker ``index`` on a machine with ``n_gpus`` visible GPUs:
    ``cpu`` stays ``cpu``; ``cuda`` is one GPU per worker, round robin
    (``cuda:<index mod n_gpus>``); ``cuda:N`` pins every worker to GPU N."""
    if device == "cpu":
        return "cpu"
    if n_gpus < 1:
        raise RangebenchError(f"--device {device}: no CUDA device visible to worker {index}")
    if device == "cuda":
        return f"cuda:{int(index) % int(n_gpus)}"
    n = int(device.removeprefix("cuda:"))
    if n >= n_gpus:
        raise RangebenchError(f"--device {device}: worker {index} sees {n_gpus} CUDA device(s) (cuda:0-{n_gpus - 1})")
    return device


def _set_threads(n: int) -> None:
    os.environ[THREADS_ENV] = str(n)
    for var in _THREAD_VARS:
        os.environ[var] = str(n)
    import sys

    if "cv2" in sys.modules:
        sys.modules["cv2"].setNumThreads(n)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(n)


def _cause(e: BaseException) -> str:
    text = str(e).strip().splitlines()
    line = text[0] if text else ""
    return line if isinstance(e, RangebenchError) else f"{type(e).__name__}: {line}".rstrip(": ")


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def _mark_running(running_dir: str | None, key: str, attempt: int) -> None:
    """A marker ``<running_dir>/<key>.<attempt>.pid`` (pid and host) for operators and tests."""
    if running_dir is None:
        return
    d = Path(running_dir)
    d.mkdir(parents=True, exist_ok=True)
    tmp = d / f".{_safe(key)}.{attempt}.{os.getpid()}.tmp"
    tmp.write_text(f"{os.getpid()} {socket.gethostname()}\n")
    os.replace(tmp, d / f"{_safe(key)}.{attempt}.pid")


def _safe(key: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in key)


def running_marker(running_dir: str | Path, key: str, attempt: int = 1) -> Path:
    """Where the worker running attempt ``attempt`` of unit ``key`` writes its pid."""
    return Path(running_dir) / f"{_safe(key)}.{attempt}.pid"


def _attempt(fn, args, key: str, attempt: int, running_dir: str | None, threads: int) -> tuple:
    """Run one attempt of a unit in a worker: ("ok", value, seconds, worker) or ("err", cause, seconds, worker)."""
    from rangebench.env import configure

    configure()  # a spawned or Ray worker starts with none of the offline / headless settings
    _set_threads(threads)
    _mark_running(running_dir, key, attempt)
    t0 = time.perf_counter()
    try:
        value = fn(*args)
        return "ok", value, time.perf_counter() - t0, _worker_name()
    except Exception as e:  # reported to the scheduler, which retries once
        return "err", _cause(e), time.perf_counter() - t0, _worker_name()


class _Book:
    """Attempts and results of the units of one run, shared by the backends."""

    def __init__(self, units: Sequence[Unit], retries: int, on_done):
        self.units = list(units)
        self.retries = int(retries)
        self.on_done = on_done
        self.results: list[UnitResult | None] = [None] * len(self.units)
        self.attempts = [0] * len(self.units)
        self.pending = deque(range(len(self.units)))
        self.first_failure: UnitFailed | None = None

    def next_attempt(self, i: int) -> int:
        self.attempts[i] += 1
        return self.attempts[i]

    def finished(self, i: int, value, seconds: float, worker: str) -> None:
        u = self.units[i]
        r = UnitResult(u.key, value, float(seconds), self.attempts[i], worker, u.n_frames)
        self.results[i] = r
        if self.on_done is not None:
            self.on_done(r)

    def failed(self, i: int, cause: str) -> None:
        """Queue a retry, or record the unit as failed for good."""
        if self.attempts[i] <= self.retries:
            self.pending.appendleft(i)
        elif self.first_failure is None:
            self.first_failure = UnitFailed(f"unit {self.units[i].key} failed {self.attempts[i]} times; "
                                            f"last cause: {cause}")

    @property
    def done(self) -> bool:
        return all(r is not None for r in self.results)


def run_units(units: Sequence[Unit], workers: Workers = SERIAL, *, on_done: Callable[[UnitResult], None] | None = None,
              running_dir: str | Path | None = None) -> list[UnitResult]:
    """Run ``units`` on ``workers``; returns their results in unit order.

    ``on_done(result)`` is called in this process as each unit finishes (in finishing
    order). ``running_dir``: each attempt writes a pid marker there when it starts (see
    ``running_marker``). Raises ``UnitFailed`` when a unit fails twice, after the units
    already running have finished (and were passed to ``on_done``); no new one starts."""
    book = _Book(units, workers.retries, on_done)
    rd = None if running_dir is None else str(running_dir)
    if not book.units:
        return []
    if workers.kind == "serial":
        _run_serial(book, rd)
    elif workers.kind == "processes":
        _run_processes(book, workers, rd)
    else:
        _run_ray(book, workers, rd)
    if book.first_failure is not None:
        raise book.first_failure
    return list(book.results)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- serial


def _run_serial(book: _Book, running_dir: str | None) -> None:
    while book.pending and book.first_failure is None:
        i = book.pending.popleft()
        u = book.units[i]
        attempt = book.next_attempt(i)
        _mark_running(running_dir, u.key, attempt)
        t0 = time.perf_counter()
        try:
            value = u.fn(*u.args)
        except Exception as e:
            book.failed(i, _cause(e))
            continue
        book.finished(i, value, time.perf_counter() - t0, _worker_name())


# ----------------------------------------------------------------------------- local processes


def _process_main(conn, threads: int, index: int) -> None:
    """A spawned worker in slot ``index``: run attempts sent by the scheduler until told to stop (None)."""
    os.environ[WORKER_INDEX_ENV] = str(index)
    _set_threads(threads)
    while True:
        try:
            msg = conn.recv()
        except EOFError:
            return
        if msg is None:
            return
        fn, args, key, attempt, running_dir = msg
        conn.send(_attempt(fn, args, key, attempt, running_dir, threads))


class _Proc:
    def __init__(self, ctx, threads: int, index: int):
        self.conn, child = ctx.Pipe()
        self.index = index
        self.proc = ctx.Process(target=_process_main, args=(child, threads, index), daemon=True)
        self.proc.start()
        child.close()
        self.unit: int | None = None

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except (OSError, BrokenPipeError):
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout=5)
        self.conn.close()


def _run_processes(book: _Book, workers: Workers, running_dir: str | None) -> None:
    import multiprocessing as mp
    from multiprocessing.connection import wait

    # spawn, not fork: the parent may hold an EGL context, OpenVINO or torch threads
    ctx = mp.get_context("spawn")
    threads = workers.threads_per_worker()
    n = min(int(workers.processes), len(book.units))
    pool = [_Proc(ctx, threads, k) for k in range(n)]
    try:
        while not book.done:
            for w in pool:
                if w.unit is None and book.pending and book.first_failure is None:
                    i = book.pending.popleft()
                    u = book.units[i]
                    w.unit = i
                    w.conn.send((u.fn, u.args, u.key, book.next_attempt(i), running_dir))
            busy = [w for w in pool if w.unit is not None]
            if not busy:
                break
            ready = set(wait([w.conn for w in busy] + [w.proc.sentinel for w in busy], timeout=1.0))
            for k, w in enumerate(pool):
                if w.unit is None:
                    continue
                i = w.unit
                if w.conn in ready or w.conn.poll():
                    try:
                        status, value, seconds, name = w.conn.recv()
                    except (EOFError, OSError):
                        status = None
                    if status == "ok":
                        w.unit = None
                        book.finished(i, value, seconds, name)
                        continue
                    if status == "err":
                        w.unit = None
                        book.failed(i, value)
                        continue
                if w.proc.sentinel in ready or not w.proc.is_alive():
                    w.proc.join(timeout=5)
                    cause = f"worker process {w.proc.pid} died (exit code {w.proc.exitcode})"
                    w.conn.close()
                    pool[k] = _Proc(ctx, threads, w.index)
                    book.failed(i, cause)
    finally:
        for w in pool:
            if w.unit is not None:
                w.proc.kill()
            w.stop()


# ----------------------------------------------------------------------------- Ray


def ray_available() -> bool:
    """Whether the optional Ray extra is installed (``pip install rangebench[ray]``)."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


RAY_CONNECT_TIMEOUT_S = 30.0  # Ray itself retries an unreachable address for minutes


def check_ray_address(address: str | None, timeout_s: float = RAY_CONNECT_TIMEOUT_S) -> None:
    """One line (``FieldError`` on ``ray``) when nothing answers at a cluster address
    (``HOST:PORT`` or ``ray://HOST:PORT``) within ``timeout_s``; 'auto' and addresses
    without a port are left to Ray."""
    if address is None or address == "auto":
        return
    hostport = address.split("://", 1)[-1].split("/", 1)[0]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit() or not host:
        return
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s):
            pass
    except socket.timeout:
        raise field_error("ray", f"{address}: no Ray cluster answered within {timeout_s:g} s") from None
    except (OSError, ValueError, OverflowError) as e:
        why = e.strerror if isinstance(e, OSError) and e.strerror else str(e)
        raise field_error("ray", f"{address}: could not reach a Ray cluster ({why.lower()})") from None


def _ray_init(workers: Workers):
    """Connect to (or start, for "auto") a Ray cluster; returns (ray, started_here)."""
    try:
        import ray
    except ImportError:
        raise field_error("ray", "needs the Ray extra: pip install 'rangebench[ray]'") from None
    if ray.is_initialized():
        return ray, False
    check_ray_address(workers.ray)
    kw = dict(include_dashboard=False, log_to_driver=False, logging_level="ERROR")
    try:
        if workers.ray == "auto":
            ray.init(num_cpus=int(workers.processes) if workers.processes > 1 else (os.cpu_count() or 1),
                     object_store_memory=200 * 1024 * 1024, **kw)
        else:
            ray.init(address=workers.ray, **kw)
    except Exception as e:  # connection errors come in many types
        raise field_error("ray", f"{workers.ray}: could not start or reach a Ray cluster ({_cause(e)})") from None
    return ray, True


def _ray_gpus(ray, workers: Workers) -> int:
    """GPUs per task: 1 when the units want one (the cluster must have some), else 0."""
    if not workers.gpus_per_unit:
        return 0
    if ray.cluster_resources().get("GPU", 0) < 1:
        raise field_error("ray", f"{workers.ray}: --device cuda, but the Ray cluster has no GPUs "
                                 "(ray.cluster_resources() lists none)")
    return 1


def _run_ray(book: _Book, workers: Workers, running_dir: str | None) -> None:
    ray, started = _ray_init(workers)
    try:
        gpus = _ray_gpus(ray, workers)
    except RangebenchError:
        if started:
            ray.shutdown()
        raise
    remote = ray.remote(num_cpus=1, num_gpus=gpus, max_retries=0)(_attempt)
    threads = workers.threads if workers.threads else 1
    inflight: dict = {}
    try:
        while not book.done:
            while book.pending and book.first_failure is None:
                i = book.pending.popleft()
                u = book.units[i]
                ref = remote.remote(u.fn, u.args, u.key, book.next_attempt(i), running_dir, threads)
                inflight[ref] = i
            if not inflight:
                break
            ready, _ = ray.wait(list(inflight), num_returns=1, timeout=1.0)
            for ref in ready:
                i = inflight.pop(ref)
                try:
                    status, value, seconds, name = ray.get(ref)
                except ray.exceptions.RayError as e:  # worker crashed or node lost
                    book.failed(i, f"Ray worker lost ({type(e).__name__})")
                    continue
                if status == "ok":
                    book.finished(i, value, seconds, name)
                else:
                    book.failed(i, value)
    finally:
        for ref in inflight:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
