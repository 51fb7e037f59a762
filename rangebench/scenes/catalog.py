"""The scene catalogue: where a procedural scene's render is cached, rendering it on first
use, opening any scene's footage (``open_scene``) and listing the scenes (``list_scenes``)."""

from __future__ import annotations

import json
import logging
import os
import shutil
from pathlib import Path

from rangebench.errors import RangebenchError
from rangebench.scenes.config import SCENES_DIR, SceneConfig, load_scene_config
from rangebench.scenes.footage import ProceduralFootage, SceneFootage, footage_root
from rangebench.scenes.user import UserFootage

log = logging.getLogger(__name__)

def cache_key(cfg: SceneConfig, size: tuple[int, int] | None, frames: int | None) -> str:
    """The footage folder's name: the config, size, frame count, renderer version and the
    encoder settings (``video.ENCODER_ID``: clip.mp4's bytes depend on them)."""
    from rangebench.scenes.procedural import RENDERER_VERSION
    from rangebench.video import ENCODER_ID

    cam = cfg.camera.model()
    w, h = size or (cam.width_px, cam.height_px)
    n = int(frames or cfg.n_frames or cfg.sequence_length)
    return cfg.digest(size=[w, h], frames=n, renderer=RENDERER_VERSION, encoder=ENCODER_ID)


def scene_folder(cfg: SceneConfig, size=None, frames=None, root: Path | None = None) -> Path:
    return (Path(root) if root else footage_root()) / cfg.name / cache_key(cfg, size, frames)


def is_rendered(folder: Path) -> bool:
    return all((folder / f).exists() for f in ("scene.json", "clip.mp4", "clip.tlog", "camera.json", "world.npz"))


def open_scene(name_or_path, *, size: tuple[int, int] | None = None, frames: int | None = None,
               render: bool = True, progress: bool = True, force: bool = False,
               root: str | Path | None = None, workers=None) -> SceneFootage:
    """Open a scene's footage by name (``scenes/<name>.yaml``), config path, or an
    already loaded ``SceneConfig``.

    Procedural scenes are rendered on first use (``size`` (W, H) and ``frames`` override
    the config) and cached under ``footage/<name>/<key>/`` where ``key`` hashes the
    config, size, frame count and renderer version; ``force`` re-renders. With
    ``render=False`` a missing render is an error. User scenes are checked (clip,
    telemetry coverage, mask size) and opened in place. ``workers`` (a
    ``rangebench.schedule.Workers``) shards a render over processes or a Ray cluster."""
    cfg = name_or_path if isinstance(name_or_path, SceneConfig) else load_scene_config(name_or_path)
    if cfg.kind == "user":
        if size is not None or frames is not None:
            log.info("%s: --size/--frames do not apply to user footage; using the clip as is", cfg.name)
        return UserFootage(cfg)
    folder = scene_folder(cfg, size, frames, Path(root) if root else None)
    if is_rendered(folder) and not force:
        return ProceduralFootage(cfg, folder)
    if not render:
        raise RangebenchError(f"scene {cfg.name}: footage not rendered yet at {folder} "
                              f"(run: rangebench scenes render {cfg.name})")
    from rangebench.scenes.procedural import render_scene

    _remove_dead_partials(folder.parent)
    tmp = folder.with_name(f".{folder.name}.{os.getpid()}.partial")
    shutil.rmtree(tmp, ignore_errors=True)
    units = claim_units(folder, fresh=force)
    try:
        render_scene(cfg, tmp, size=size, n_frames=frames, progress=progress, workers=workers, unit_dir=units)
        if units is not None:  # the render is complete: its kept frame ranges are no longer needed
            shutil.rmtree(units, ignore_errors=True)
        if is_rendered(folder) and not force:
            log.info("%s: another process finished the same render first; using it", folder)
        else:
            if folder.exists():  # --force, or a broken leftover
                old = folder.with_name(f".{folder.name}.{os.getpid()}.old")
                os.replace(folder, old)
                shutil.rmtree(old, ignore_errors=True)
            os.replace(tmp, folder)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if units is not None:
            (units / OWNER).unlink(missing_ok=True)  # a failed render's finished ranges stay for the next one
    return ProceduralFootage(cfg, folder, rendered_now=True)


OWNER = "owner.pid"


def units_folder(folder: Path) -> Path:
    """Where the frame ranges of a render of ``folder`` are kept until it is finished:
    ``.<key>.units`` beside it, named by the footage key (not by the process), so that a
    render killed as a whole resumes with the ranges it had finished."""
    return folder.with_name(f".{folder.name}.units")


def claim_units(folder: Path, fresh: bool = False) -> Path | None:
    """The units folder of ``folder``, owned by this process (``owner.pid``); None while
    another live process renders the same footage (this render then keeps its ranges in
    its own temporary folder: two processes never write the same file). ``fresh``:
    discard what an earlier render left there (``--force``)."""
    units = units_folder(folder)
    units.mkdir(parents=True, exist_ok=True)
    owner = units / OWNER
    for _ in range(2):
        try:
            fd = os.open(owner, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            if _alive(owner):
                return None
            owner.unlink(missing_ok=True)  # its render was killed: take over what it finished
            continue
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()}\n")
        if fresh:
            for p in units.iterdir():
                if p.name != OWNER:
                    shutil.rmtree(p) if p.is_dir() else p.unlink()
        return units
    return None


def _alive(owner: Path) -> bool:
    """Whether the process named in an ``owner.pid`` still runs (an unreadable file counts as alive)."""
    try:
        os.kill(int(owner.read_text().split()[0]), 0)
    except ProcessLookupError:
        return False
    except (ValueError, IndexError, OSError):
        return True
    return True


def _remove_dead_partials(base: Path) -> None:
    """Remove ``.<key>.<pid>.partial`` folders of renders whose process is gone."""
    if not base.is_dir():
        return
    for p in base.glob(".*.partial"):
        try:
            pid = int(p.name.split(".")[-2])
            os.kill(pid, 0)
        except ProcessLookupError:
            shutil.rmtree(p, ignore_errors=True)
        except (ValueError, PermissionError, IndexError):
            pass


def list_scenes(root: str | Path | None = None) -> list[dict]:
    """One dict per ``scenes/*.yaml``: ``name``, ``path``, ``kind``, ``rendered`` (the
    default render is cached, or the user clip exists), ``folder``, ``renders`` (all
    cached renders of this config: size and frames), ``error`` (a broken config)."""
    out = []
    for path in sorted(SCENES_DIR.glob("*.yaml")):
        item = {"name": path.stem, "path": str(path), "kind": None, "rendered": False, "folder": None, "renders": []}
        try:
            cfg = load_scene_config(path)
        except RangebenchError as e:
            item["error"] = str(e)
            out.append(item)
            continue
        item.update(name=cfg.name, kind=cfg.kind, description=cfg.description)
        if cfg.kind == "user":
            item["folder"] = str(cfg.user.clip.parent)
            item["rendered"] = cfg.user.clip.exists()
        else:
            folder = scene_folder(cfg, root=Path(root) if root else None)
            item["folder"] = str(folder)
            item["rendered"] = is_rendered(folder)
            base = folder.parent
            if base.is_dir():
                for sub in sorted(base.iterdir()):
                    if is_rendered(sub):
                        m = json.loads((sub / "scene.json").read_text())
                        if m.get("config") == cfg.model_dump(mode="json"):
                            item["renders"].append({"folder": str(sub), "size": [m["width_px"], m["height_px"]],
                                                    "n_frames": m["n_frames"],
                                                    "frames_per_s": m.get("timings", {}).get("frames_per_s")})
        out.append(item)
    return out
