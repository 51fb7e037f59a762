"""The eval report: the distance bins with their fits, OKS AP, the unmatched detections,
the view-elevation split and the run's description, built once (``build_report``) from
the scored rows as one frozen ``Report``, which the run-folder writers and the figures
only read. Its ``doc`` is ``metrics.json`` / ``eval --json`` less ``outputs``,
``timings`` (what writing it took) and ``rows`` (``docs/run-folder.md``)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from rangebench.detect.run_sweep import Detections, plain
from rangebench.evaluate.coco import oks_ap
from rangebench.evaluate.metrics import (
    annotation_series,
    bin_table,
    elevation_split,
    intent_coverage_line,
    match_frames,
    range_text,
    signalling_lines,
)
from rangebench.protocols.base import CharacterRow, FrameMatch, Scored, Tracked
from rangebench.runfolder import RunFolder
from rangebench.types import PoseDetections

if TYPE_CHECKING:
    from rangebench.evaluate.options import EvalOptions


@dataclass(frozen=True)
class Report:
    """One evaluation, as the outputs show it: ``doc`` (the metrics.json fields, in
    order, less ``outputs``/``timings``/``rows``), the per-character ``rows``, and for the
    recording the evaluated ``frames``, their stored detections ``dets``, the GT
    ``matches`` and the adaptive ``tiler`` (None: the uniform grid)."""

    doc: dict[str, Any]
    rows: list[CharacterRow]
    frames: list[int]
    dets: dict[int, PoseDetections]
    matches: dict[int, FrameMatch]
    tiler: Any = None

    @property
    def table(self) -> list[dict]:
        """The distance-bin rows (``metrics.csv``), one per series and bin."""
        return self.doc["bins"]

    @property
    def summary(self) -> dict:
        return self.doc["summary"]

    def metrics_doc(self, outputs: list[str], timings: dict[str, float]) -> dict:
        """What ``metrics.json`` holds besides ``rows``, and ``eval --json`` prints."""
        return {**self.doc, "outputs": outputs, "timings": timings}

    @property
    def title(self) -> str:
        d = self.doc
        precision = "" if d["precision"] == "auto" else ", " + d["precision"]
        tiles = (f"tiles {d['tile_px']}px @ {d['imgsz']}" if self.tiler is None else
                 f"adaptive tiles ({self.tiler.cfg.goal} goal) @ {d['imgsz']}")
        return f"{Path(d['run']).name}: {d['protocol']}, {Path(d['model']).name} ({d['backend']}{precision}), {tiles}"

    @property
    def subtitle(self) -> str:
        return "" if self.doc["stride"] == 1 else self.doc["stride_note"]

    @property
    def intent_caption(self) -> str | None:
        """The figure's line over the intent panel: the classifier, then how many characters
        its abstain rule answered and the accuracy on those (``metrics.intent_coverage_line``)."""
        ic = self.doc.get("intent_classifier")
        if not ic:
            return None
        cover = intent_coverage_line(self.summary["series"], ic.get("abstain"))
        return ic["caption"] if cover is None else f"{ic['caption']}; {cover}"

    @property
    def intent_footnote(self) -> str | None:
        return static_footnote(self.rows)

    @property
    def summary_text(self) -> str:
        """The recording's markdown summary: the run, what ran, each series' D50 / D90 and,
        where the intent classifier read signallers or non-signallers, the two rescue rates."""
        d = plain(self.doc)
        lines = [f"# rangebench eval: {Path(d['run']).name}", "",
                 f"protocol **{d['protocol']}**, model `{Path(d['model']).name}` ({d['backend']}, "
                 f"conf {d['conf']:g}), tiles {d['tile_px']}/{d['overlap_px']} px at imgsz {d['imgsz']}, "
                 f"stride {d['stride']} ({d['stride_note']})", ""]
        for s, v in d["summary"]["series"].items():
            lines.append(f"- {s}: {range_text(v, 'd50', short=True)}; {range_text(v, 'd90', short=True)}")
        rescue = signalling_lines(d["summary"]["series"])
        if rescue:
            lines += ["", rescue[0]] + [f"- {ln.strip()}" for ln in rescue[1:]]
        return "\n".join(lines)


def build_report(run: RunFolder, protocol: str, opts: "EvalOptions", detections: Detections, tracked: Tracked,
                 results: list[dict], scored: Scored, intent: tuple[str, dict | None]) -> Report:
    """The report of ``protocol``'s scored rows of ``run``: ``tracked`` holds the stored detections
    (``results``: their COCO rows) and the tracker, ``intent`` the intent stage's (note,
    classifier description)."""
    det_cfg, tile_cfg, frames = opts.detector_config, opts.tile_config, opts.frames(run.n_frames)
    edges = opts.bin_edges
    table, summary = bin_table(scored.rows, edges, np.random.default_rng(opts.seed), opts.n_boot,
                               ap_function(run, frames, results, scored.matches))
    by_elevation = elevation_split(scored.rows, edges, np.random.default_rng([opts.seed, 1]), opts.n_boot)
    unmatched = unmatched_summary(run, tracked.dets, scored.matches, frames, edges, opts)
    add_unmatched_columns(table, unmatched)
    stride, source = int(opts.stride), detections.source
    doc = {
        "run": str(run.path), "protocol": protocol, "stride": stride,
        "stride_note": stride_note(stride),
        "model": detections.key.get("model"), "backend": det_cfg.backend, "imgsz": det_cfg.imgsz,
        "conf": det_cfg.conf, "nms_iou": det_cfg.iou,
        "precision": det_cfg.precision, "precision_note": precision_note(det_cfg),
        "tile_px": tile_cfg.tile_px, "overlap_px": tile_cfg.overlap_px, "full_frame": tile_cfg.full_frame,
        "iou_min": opts.iou_min, "bins_spec": opts.bins, "bin_edges_m": [float(e) for e in edges],
        "n_frames_evaluated": len(frames), "n_detections": len(results), "n_characters": len(scored.rows),
        "detections_cached": detections.cached, "tracker": tracked.tracker, "intent": intent[0],
        "bins": table, "summary": summary, "detections_source": source,
    }
    if source["kind"] == "file":
        doc.update(file_provenance(source))
    doc.update({"by_view_elevation": by_elevation, "intent_classifier": intent[1],
                "tiling": ({"mode": "given detections"} if source["kind"] == "file"
                           else tiling_summary(detections.tiler, frames)),
                "unmatched": unmatched})
    return Report(doc=doc, rows=scored.rows, frames=frames, dets=tracked.dets, matches=scored.matches,
                  tiler=detections.tiler)


# ----------------------------------------------------------------------------- its parts

def unmatched_summary(run: RunFolder, dets: dict[int, PoseDetections], matches: dict[int, FrameMatch],
                      frames: list[int], edges: np.ndarray, opts: "EvalOptions") -> dict | None:
    """Unmatched detections per frame and precision per bin and overall
    (``evaluate.unmatched``); None without ground truth. Its own seeded generator, so
    the other intervals do not change with it."""
    from rangebench.evaluate.unmatched import ground_range_fn, matched_detections, unmatched_table

    if run.gt is None:
        return None
    if not matches:  # resort: matching is only needed here
        matches = match_frames(run.gt, dets, frames, opts.iou_min)
    rng = np.random.default_rng([int(opts.seed), 11])
    return unmatched_table(dets, matched_detections(matches), frames, edges, ground_range_fn(run.camera, run.poses),
                           rng, opts.n_boot, opts.iou_min)


def add_unmatched_columns(table: list[dict], unmatched: dict | None) -> None:
    """Copy each bin's unmatched detections per frame and precision (all series together:
    an unmatched detection has no series) onto that bin's rows as ``bin_*`` columns."""
    by_bin = {b["bin"]: b for b in (unmatched or {}).get("bins", [])}
    for e in table:
        b = by_bin.get(e["bin"], {})
        e["bin_unmatched_per_frame"] = b.get("unmatched_per_frame", math.nan)
        e["bin_precision"] = b.get("precision", math.nan)


def ap_function(run: RunFolder, frames: list[int], results: list[dict], matches: dict[int, FrameMatch]):
    """``ap_fn(lo, hi, series)`` for ``bin_table``: OKS AP of the evaluated frames'
    annotations whose own distance is in the bin (and source is the series).
    Detections matched (IoU) to a person outside the bin are left out of that bin's AP."""
    if run.gt is None:
        return None
    fset = set(frames)
    anns = [a for a in run.gt.annotations if int(a["image_id"]) in fset]
    images = [im for im in run.gt.images if int(im["id"]) in fset]
    dist = np.array([float(a.get("distance_m", math.nan)) for a in anns])
    res = [r for r in results if int(r["image_id"]) in fset]
    owners = _result_owners(run, res, matches)

    def ap_fn(lo, hi, series):
        keep = [a["id"] for a, d in zip(anns, dist)
                if lo <= d < hi and (series == "real" or annotation_series(a) == series)]
        return oks_ap(images, anns, res, keep, owners if matches else None)

    return ap_fn


def _result_owners(run: RunFolder, res: list[dict], matches: dict[int, FrameMatch]) -> list[int | None]:
    """The GT annotation id each COCO result row is matched to (None: unmatched)."""
    owner_of: dict[tuple[int, int], int] = {}
    for f, m in matches.items():
        for ai, j in zip(m.ann_idx, m.det_idx):
            if j >= 0:
                owner_of[(f, int(j))] = int(run.gt.annotations[ai]["id"])
    # results are in frame order, detections in index order within a frame
    owners, seen = [], {}
    for r in res:
        f = int(r["image_id"])
        j = seen.get(f, 0)
        seen[f] = j + 1
        owners.append(owner_of.get((f, j)))
    return owners


def precision_note(det_cfg) -> str:
    """What ``--precision`` ran: OpenVINO's choice, strict f32, or the INT8 recipe."""
    if det_cfg.precision == "int8":
        from rangebench.detect.int8 import CALIB_FRAMES, CALIB_SAMPLES

        return (f"int8 (NNCF post-training quantisation on {CALIB_SAMPLES} tiles/full-frame inputs "
                f"from {CALIB_FRAMES} frames of this run's video)")
    if det_cfg.backend != "openvino":
        return "f32"
    if det_cfg.precision == "f32":
        return "f32"
    return "auto (OpenVINO's choice: bf16 on CPUs with AMX/AVX512-BF16, else f32)"


def stride_note(stride: int) -> str:
    """``"every frame evaluated"``, ``"every 2nd frame evaluated"``, ``"every 11th ..."``."""
    if stride == 1:
        return "every frame evaluated"
    suffix = "th" if 10 <= stride % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(stride % 10, "th")
    return f"every {stride}{suffix} frame evaluated"


def file_provenance(source: dict) -> dict:
    """What metrics.json says ran when no detector ran: the detections' file."""
    name = Path(source["file"]).name
    return {"model": f"{name} (given detections)", "backend": "given", "precision": "given",
            "precision_note": f"no detector ran: detections read from {name} (sha256 {source['sha256'][:16]})"}


def tiling_summary(tiler, frames: list[int]) -> dict:
    """``{"mode": "uniform"}``, or the adaptive tiler's summary (goal, band, layouts of
    the evaluated frames: tiles per frame, fallbacks, the first frame's bands and
    skipped rows). Every evaluated frame is counted: the layouts this process did not
    compute (cached detections, units swept before a resume or by other workers) are
    recomputed (deterministic; the tiler computes each frame once)."""
    if tiler is None:
        return {"mode": "uniform"}
    for f in frames:
        tiler.layout(f)
    return dict(tiler.summary(), mode="adaptive")


def static_footnote(rows: list[CharacterRow]) -> str | None:
    """Why a series has no intent: ``"real cutouts are static photos ..."``, None if none is static."""
    static = {r["source"] for r in rows if r.get("static")}
    if not static:
        return None
    return f"{' and '.join(sorted(static))}s are static photos (no motion): not scored for intent"
