"""Process environment that heavy libraries need before they are imported.

ultralytics reaches for the network (fonts, settings, weights) unless it runs offline
with a config dir that already holds ``Arial.ttf``; the Hugging Face hub likewise;
pyrender needs an offscreen GL platform. ``import rangebench`` sets none of this: the
CLI (``commands.cli.main``), the Python API calls (``rangebench.api``) and each worker
of a parallel run call ``configure()`` before they load those libraries, and
``render.py`` asks for its GL platform itself.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

PROJECT_ROOT = Path(__file__).resolve().parent.parent

# The variables ``configure()`` may set (docs/api.md lists them).
CONFIGURED = ("YOLO_OFFLINE", "YOLO_VERBOSE", "YOLO_CONFIG_DIR", "PYOPENGL_PLATFORM", "ANNY_CACHE_DIR",
              "HF_HUB_OFFLINE", "RUST_LOG")


def cache_dir() -> Path:
    """Writable cache folder (exported models, body caches); ``RANGEBENCH_CACHE`` overrides."""
    root = os.environ.get("RANGEBENCH_CACHE")
    path = Path(root) if root else PROJECT_ROOT / ".cache"
    path.mkdir(parents=True, exist_ok=True)
    return path


def _copy_font(font: Path) -> None:
    if font.exists():
        return
    try:
        import matplotlib

        src = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        font.parent.mkdir(parents=True, exist_ok=True)
        tmp = font.with_suffix(".tmp")
        shutil.copyfile(src, tmp)
        os.replace(tmp, font)
    except Exception:  # matplotlib missing: ultralytics only needs the font for plots
        pass


def _ensure_yolo_config_dir() -> Path:
    """ultralytics' config dir with a font where it looks for one (8.4 reads
    ``YOLO_CONFIG_DIR/Ultralytics/Arial.ttf``; older releases the dir itself)."""
    cfg = Path(os.environ.get("YOLO_CONFIG_DIR") or cache_dir() / "ultralytics")
    cfg.mkdir(parents=True, exist_ok=True)
    for font in (cfg / "Arial.ttf", cfg / "Ultralytics" / "Arial.ttf"):
        _copy_font(font)
    return cfg


def use_offscreen_gl() -> None:
    """EGL for pyrender unless the user chose a platform (before pyrender is imported)."""
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def configure() -> None:
    """Set offline / headless defaults without overriding what the user set (idempotent).

    Called explicitly by the CLI, by the API calls and by parallel workers; never at import."""
    os.environ.setdefault("YOLO_OFFLINE", "1")
    os.environ.setdefault("YOLO_VERBOSE", "False")
    os.environ["YOLO_CONFIG_DIR"] = str(_ensure_yolo_config_dir())
    use_offscreen_gl()
    os.environ.setdefault("ANNY_CACHE_DIR", str(cache_dir() / "anny"))
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    # rerun's file writer logs a failed write (a full disk) on stderr itself; the recording
    # module raises it as one clear line instead.
    os.environ.setdefault("RUST_LOG", "re_sdk=off,re_log_encoding=off")
