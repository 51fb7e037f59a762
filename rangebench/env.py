"""Process environment that must be in place before heavy libraries are imported.

ultralytics reaches for the network (fonts, settings, weights) unless it runs offline
with a config dir that already holds ``Arial.ttf``; pyrender needs an offscreen GL
platform. Both are set here, once, when ``rangebench`` is imported.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent


def cache_dir() -> Path:
    """Writable cache folder (exported models, body caches); ``RANGEBENCH_CACHE`` overrides."""
    root = os.environ.get("RANGEBENCH_CACHE")
    path = Path(root) if root else PROJECT_ROOT / ".cache"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _ensure_yolo_config_dir() -> Path:
    cfg = Path(os.environ.get("YOLO_CONFIG_DIR") or cache_dir() / "ultralytics")
    cfg.mkdir(parents=True, exist_ok=True)
    font = cfg / "Arial.ttf"
    if not font.exists():
        try:
            import matplotlib

            src = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
            tmp = font.with_suffix(".tmp")
            shutil.copyfile(src, tmp)
            os.replace(tmp, font)
        except Exception:  # matplotlib missing: ultralytics only needs the font for plots
            pass
    return cfg


def _block_triton() -> None:
    # torch imports triton lazily (torch._dynamo, pulled in by torchvision.ops). triton's
    # bundled LLVM segfaults when Mesa's llvmpipe (pyrender/EGL) is already loaded in the
    # process. rangebench runs torch on the CPU only, where triton is unused: make it
    # unimportable so torch takes its "no triton" path. RANGEBENCH_ALLOW_TRITON=1 opts out.
    import sys

    if os.environ.get("RANGEBENCH_ALLOW_TRITON") != "1" and "triton" not in sys.modules:
        sys.modules["triton"] = None  # type: ignore[assignment]


def configure() -> None:
    """Set offline / headless defaults without overriding what the user set."""
    _block_triton()
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_VERBOSE", "False")
    os.environ["YOLO_CONFIG_DIR"] = str(_ensure_yolo_config_dir())
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    os.environ.setdefault("ANNY_CACHE_DIR", str(cache_dir() / "anny"))
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    # rerun's file writer logs a failed write (a full disk) on stderr itself; the recording
    # module raises it as one clear line instead.
    os.environ.setdefault("RUST_LOG", "re_sdk=off,re_log_encoding=off")
