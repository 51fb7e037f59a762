"""Writing a finished placement into its run folder (formats: ``rangebench.runfolder``)."""

from __future__ import annotations

import logging
import time
from dataclasses import asdict
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from rangebench import runfolder as rf
from rangebench import runio
from rangebench.place import groundtruth as gtmod
from rangebench.place.config import PlaceConfig, bin_labels
from rangebench.place.plan import per_bin_counts
from rangebench.types import STATIC_NOTE, Placement

log = logging.getLogger(__name__)


def finish_run(folder: Path, cfg: PlaceConfig, scene, protocol: str, frame_to_scene: list[int], images: list,
               anns: list, placements: list[Placement], sequences: list[dict], timings: dict,
               extra: dict | None = None, videos: list | None = None, warn_empty_bins: bool = False) -> dict:
    """Write ground_truth.json, placements.json, camera.json, poses.npz, config.yaml,
    place.rrd and manifest.json (last: its presence marks the run complete).
    ``frame_to_scene[g]``: the scene frame under global frame ``g``; ``warn_empty_bins``:
    log the distance bins no character landed in (protocols that fill every bin)."""
    t0 = time.perf_counter()
    doc = gtmod.coco_document(images, anns, {"description": f"rangebench place {scene.name} seed {cfg.seed}",
                                             "scene": scene.name, "seed": cfg.seed, "protocol": protocol})
    rf.write_ground_truth(folder, doc)
    dists: dict[int, list[float]] = {}
    for a in anns:
        dists.setdefault(int(a["character_id"]), []).append(float(a["distance_m"]))
    mean_d = {k: float(np.mean(v)) for k, v in dists.items()}
    per_bin = per_bin_counts(placements, mean_d)
    pl = []
    for p in placements:
        d = asdict(p)
        d[p.source if p.source == "cutout" else "motion"] = p.asset
        d["mean_distance_m"] = mean_d.get(p.character_id)
        if p.static:
            d["intent_note"] = STATIC_NOTE
        pl.append(d)
    rf.write_placements(folder, {"placements": pl, "per_bin": per_bin, "bin_labels": bin_labels()})
    cam = scene.camera
    rf.write_camera(folder / rf.CAMERA, cam, scene.geo_ref)
    poses = [scene.poses[i] for i in frame_to_scene]
    rf.write_poses(folder / rf.POSES, poses, np.asarray(frame_to_scene, float) / float(scene.fps))
    scfg = getattr(scene, "config", None)
    src = None
    if scfg is not None:
        from rangebench.scenes.config import config_source

        src = config_source(scfg)
    rf.write_config(folder, {"protocol": protocol, "scene": scene.name, "scene_config": str(src or cfg.scene),
                             **cfg.to_dict()})
    counts = {"avatar": sum(p.source == "avatar" for p in placements),
              "cutout": sum(p.source == "cutout" for p in placements)}
    series_counts = {s: sum(p.series == s for p in placements) for s in dict.fromkeys(p.series for p in placements)}
    rrd = None
    try:
        from rangebench.viz.placement import write_place_recording

        rrd = write_place_recording(folder / "place.rrd", cam, poses, float(scene.fps), placements, doc,
                                    videos or [])
    except ImportError:
        log.warning("rerun recording skipped: rangebench.viz.placement is not available")
    timings["finalize_s"] = round(time.perf_counter() - t0, 3)
    n = len(frame_to_scene)
    manifest = {"format_version": rf.MANIFEST_FORMAT,
                "protocol": protocol, "scene": scene.name, "scene_folder": str(scene.folder), "seed": cfg.seed,
                "config_fingerprint": cfg.fingerprint(), "git_revision": runio.git_revision(),
                "versions": runio.versions(), "size": [cam.width_px, cam.height_px], "fps": scene.fps,
                "n_frames": n, "sequence_length": cfg.sequence_length or scene.sequence_length,
                "sequences": sequences, "counts": counts, "series_counts": series_counts, "timings": timings,
                **({"telemetry": scene.telemetry_record} if getattr(scene, "telemetry_record", None) else {}),
                **(extra or {}),
                "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    empty = [lab for lab, c in per_bin.items() if c["total"] == 0]
    if empty and warn_empty_bins:
        log.warning("distance bins without characters: %s", ", ".join(empty))
    summary = {"run": str(folder), "protocol": protocol, "scene": scene.name, "seed": cfg.seed, "n_frames": n,
               "n_sequences": len(sequences), "n_annotations": len(anns), "counts": counts,
               "series_counts": series_counts, "per_bin": per_bin,
               "empty_bins": empty, "recording": str(rrd) if rrd else None, "timings": timings}
    if extra and extra.get("clips"):
        summary["clips"] = extra["clips"]
    manifest["summary"] = summary
    rf.write_manifest(folder, manifest)
    return summary
