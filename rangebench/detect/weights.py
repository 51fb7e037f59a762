"""Model files that cannot run code: user ``.pt`` checkpoints are checked before
ultralytics loads them.

A ``.pt`` file is a pickle, and ultralytics unpickles it with ``weights_only=False``:
a crafted file runs any code it holds. Here a checkpoint is first copied into the
cache (so the checked bytes are the loaded bytes) and unpickled with torch's
``weights_only=True`` loader, which builds only allow-listed classes: the network
layers of ``ultralytics.nn`` and ``torch.nn``, ``builtins.getattr`` (a pose head keeps
``Detect.forward`` as an attribute; calling anything outside the list stays refused)
and ultralytics' settings namespace. A file that needs anything else is refused in one
line naming what it needs, unless the user passes ``--trust-model-code`` (or sets
``RANGEBENCH_TRUST_MODEL_CODE=1``). Part of the ``detect`` package's ultralytics boundary
(with ``backend.py`` and ``segment.py``).
"""

from __future__ import annotations

import functools
import inspect
import os
import shutil
from pathlib import Path

from rangebench.env import cache_dir
from rangebench.errors import RangebenchError, file_error
from rangebench.runio import file_sha256

TRUST_ENV = "RANGEBENCH_TRUST_MODEL_CODE"


def trust_from_env() -> bool:
    """Whether the user allowed model files to run code for this process."""
    return os.environ.get(TRUST_ENV, "").strip().lower() in ("1", "true", "yes")


@functools.lru_cache(maxsize=1)
def allowed_globals() -> tuple:
    """The classes and functions a checkpoint may name: every ``nn.Module`` class of
    ``ultralytics.nn`` (layers, heads, task models) and of ``torch.nn``, ultralytics'
    ``IterableSimpleNamespace`` (train args) and ``getattr``."""
    import importlib
    import pkgutil

    import torch
    import ultralytics.nn.modules as um
    from ultralytics.utils import IterableSimpleNamespace

    mods = [importlib.import_module(f"ultralytics.nn.modules.{m.name}") for m in pkgutil.iter_modules(um.__path__)]
    mods += [importlib.import_module("ultralytics.nn.tasks")]
    mods += [importlib.import_module(f"torch.nn.modules.{m.name}")
             for m in pkgutil.iter_modules(torch.nn.modules.__path__)]
    out = {getattr, IterableSimpleNamespace}
    for mod in mods:
        for _, obj in inspect.getmembers(mod, inspect.isclass):
            if issubclass(obj, torch.nn.Module) and obj.__module__.startswith(("ultralytics.nn", "torch.nn")):
                out.add(obj)
    return tuple(sorted(out, key=lambda o: f"{o.__module__}.{o.__qualname__}"))


def _needs(path: Path) -> list[str]:
    """Globals the checkpoint names beyond torch's own safe set and ours."""
    import torch

    ours = {f"{o.__module__}.{o.__qualname__}" for o in allowed_globals()} | {"builtins.getattr"}
    try:
        named = torch.serialization.get_unsafe_globals_in_checkpoint(str(path))
    except Exception:  # not a zip checkpoint: perhaps a raw pickle (torch.save's legacy format or pickle.dump)
        named = pickle_globals(path)
    return sorted(g for g in named if g not in ours)


def _scan_pickle(data: bytes, out: set[str]) -> int | None:
    """Add the globals of the pickle at the start of ``data`` to ``out``; its length, or
    None when it is damaged or no pickle."""
    import pickletools

    strings: list[str] = []
    try:
        for op, arg, pos in pickletools.genops(data):
            if op.name == "GLOBAL" and isinstance(arg, str):
                out.add(arg.replace(" ", "."))
            elif op.name == "STACK_GLOBAL" and len(strings) >= 2:
                out.add(f"{strings[-2]}.{strings[-1]}")
            elif isinstance(arg, str) and ("UNICODE" in op.name or op.name.endswith("STRING")):
                strings.append(arg)
            if op.name == "STOP":
                return pos + 1
    except Exception:  # damaged or not a pickle: what was read so far
        return None
    return None


def pickle_globals(path: Path, limit_bytes: int = 1 << 28) -> set[str]:
    """``module.name`` of every global a raw pickle would import, read from its opcodes
    (``pickletools.genops`` runs nothing); empty for anything that is no pickle."""
    try:
        data = Path(path).read_bytes()[:limit_bytes]
    except OSError:
        return set()
    out: set[str] = set()
    offset = 0
    for _ in range(8):  # torch's legacy format is a few pickles one after the other
        end = _scan_pickle(data[offset:], out)
        if end is None:
            break
        offset += end
    return out


def check_no_code(path: Path, what: str = "model", shown_as: Path | None = None) -> None:
    """Unpickle ``path`` with ``weights_only=True`` and the allow-list; one
    ``RangebenchError`` (naming ``shown_as``, the user's file, when ``path`` is a copy)
    when the file needs other code or is no checkpoint at all."""
    try:
        _check(path, what)
    except RangebenchError as e:
        if shown_as is None:
            raise
        raise RangebenchError(str(e).replace(str(path), str(shown_as))) from None


def _check(path: Path, what: str) -> None:
    import pickle
    import warnings

    import torch

    try:
        with torch.serialization.safe_globals(list(allowed_globals())), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # torch's note on pickle protocols: the line below says what matters
            torch.load(str(path), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as e:
        needs = _needs(path)
        if needs or "Unsupported global" in str(e) or "not an allowed global" in str(e):
            shown = ", ".join(needs[:4]) + (f" and {len(needs) - 4} more" if len(needs) > 4 else "")
            raise file_error(path, f"this {what} file needs code to load ({shown or 'a non-allow-listed global'}), "
                                   f"which could run anything; refused. Rerun with --trust-model-code only if you "
                                   f"trust where the file came from") from None
        raise file_error(path, f"not a loadable {what} checkpoint ({_reason(e)})") from None
    except (RuntimeError, EOFError, OSError, ValueError, TypeError) as e:
        raise file_error(path, f"not a loadable {what} checkpoint ({type(e).__name__}: {_reason(e)})") from None


def _reason(e: Exception) -> str:
    """The informative part of torch's (multi-paragraph) load error, on one line."""
    import re

    text = " ".join(str(e).split())
    m = re.search(r"WeightsUnpickler error: (.*?)(?: Check the| To get| \(1\)|$)", text)
    return (m.group(1) if m else text)[:160]


def safe_checkpoint(path: str | Path, *, trust_code: bool = False, what: str = "model") -> Path:
    """The path ultralytics should load for a user ``.pt``: a checked copy in the cache
    (``<cache>/checked/<sha256[:16]>/<name>.pt``), or ``path`` itself with ``trust_code``.
    Other formats (ONNX, OpenVINO) hold no pickle and are returned as they are."""
    path = Path(path)
    if trust_code or trust_from_env() or path.suffix.lower() != ".pt" or not path.is_file():
        return path
    root = cache_dir() / "checked" / file_sha256(path)[:16]
    root.mkdir(parents=True, exist_ok=True)
    copy = root / path.name  # the name kept: ultralytics reads the task from it when the file does not say
    if not copy.exists():
        tmp = root / f".{copy.name}.{os.getpid()}.partial"
        try:
            shutil.copyfile(path, tmp)
            os.replace(tmp, copy)
        finally:
            tmp.unlink(missing_ok=True)
    try:
        check_no_code(copy, what, shown_as=path)
    except RangebenchError:
        copy.unlink(missing_ok=True)
        raise
    return copy
