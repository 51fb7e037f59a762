"""The Python API (``docs/api.md``): ``place_run``, ``eval_run`` and ``open_run``, the same
library functions the ``rangebench place`` / ``eval`` commands call, with config
dataclasses in and typed results out.

::

    from rangebench import EvalOptions, PlaceConfig, eval_run, place_run

    run = place_run(PlaceConfig(scene="park", body="mannequin", size=(384, 216)), "runs/api")
    report = eval_run(EvalOptions(run=run.path))
    print(report.ranges["avatar"].d50_m)

``import rangebench`` changes no process state; ``place_run`` and ``eval_run`` apply the
offline / headless settings (``rangebench.env.configure``) when called. The library
prints nothing: pass a ``progress.Reporter`` to see progress.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Mapping

from rangebench import progress

if TYPE_CHECKING:
    from rangebench.evaluate.options import EvalOptions
    from rangebench.place.config import PlaceConfig
    from rangebench.runfolder.read import RunFolder

__all__ = ["EvalReport", "PlaceResult", "Run", "SeriesRange", "eval_run", "open_run", "place_run"]


@dataclass(frozen=True)
class PlaceResult:
    """A placed run: its folder, protocol and counts; ``summary`` is the whole document
    ``rangebench place --json`` prints (per-bin counts, timings, ...)."""

    path: Path
    protocol: str
    n_sequences: int
    n_frames: int
    n_annotations: int
    summary: Mapping[str, Any] = field(repr=False)


@dataclass(frozen=True)
class SeriesRange:
    """One series' fitted ranges (``avatar``, ``real cutout``, ...): the range where the
    detection rate falls to 0.5 (``d50_m``) and 0.9 (``d90_m``) with 95% intervals over
    the characters; a value is None where the data cannot place it (``d50_note`` says why)."""

    series: str
    n_characters: int
    detection_rate: float | None
    d50_m: float | None
    d50_ci_m: tuple[float | None, float | None]
    d90_m: float | None
    d90_ci_m: tuple[float | None, float | None]
    d50_note: str | None = None

    @classmethod
    def from_doc(cls, series: str, doc: Mapping[str, Any]) -> "SeriesRange":
        return cls(series=series, n_characters=int(doc.get("n_characters", 0)),
                   detection_rate=doc.get("detection_rate"), d50_m=doc.get("d50_m"),
                   d50_ci_m=tuple(doc.get("d50_ci_m") or (None, None)), d90_m=doc.get("d90_m"),
                   d90_ci_m=tuple(doc.get("d90_ci_m") or (None, None)), d50_note=doc.get("d50_note"))


@dataclass(frozen=True)
class EvalReport:
    """An evaluation of a run: counts, per-series ``ranges``, the distance-bin rows
    (``bins``: one mapping per series and bin, as in ``metrics.json``) and ``doc``, the
    whole ``metrics.json`` / ``rangebench eval --json`` document."""

    path: Path
    protocol: str
    n_frames_evaluated: int
    n_detections: int
    n_characters: int
    ranges: Mapping[str, SeriesRange]
    bins: tuple[Mapping[str, Any], ...] = field(repr=False)
    doc: Mapping[str, Any] = field(repr=False)

    @classmethod
    def from_doc(cls, path: Path, doc: Mapping[str, Any]) -> "EvalReport":
        series = (doc.get("summary") or {}).get("series") or {}
        return cls(path=Path(path), protocol=doc["protocol"], n_frames_evaluated=int(doc["n_frames_evaluated"]),
                   n_detections=int(doc["n_detections"]), n_characters=int(doc["n_characters"]),
                   ranges={s: SeriesRange.from_doc(s, v) for s, v in series.items()},
                   bins=tuple(doc.get("bins") or ()), doc=doc)


@dataclass(frozen=True)
class Run:
    """A run folder opened for reading: ``folder`` (``runfolder.RunFolder``: camera,
    poses, clips, ground truth, placements) and ``report``, its last evaluation (None
    before ``eval_run``)."""

    path: Path
    folder: "RunFolder" = field(repr=False)
    report: EvalReport | None = field(default=None, repr=False)


@contextmanager
def _call(reporter: progress.Reporter | None) -> Iterator[None]:
    """The process settings an API call needs, and ``reporter`` installed for its duration."""
    from rangebench.env import configure

    configure()
    prev = progress.configure(reporter) if reporter is not None else None
    try:
        yield
    finally:
        if reporter is not None:
            progress.configure(prev)


def place_run(config: "PlaceConfig", out: str | Path | None = None, *,
          reporter: progress.Reporter | None = None) -> PlaceResult:
    """Place characters on ``config.scene``'s footage by its protocol into the run folder
    ``out`` (None: ``runs/<scene>_seed<S>[_WxH]``), like ``rangebench place``. A finished
    folder of the same config is returned as it is; an interrupted one resumes."""
    from rangebench import protocols
    from rangebench.place.run import run_place

    with _call(reporter):
        summary = run_place(config, out, show_progress=reporter is not None, protocol=protocols.for_scene)
    return PlaceResult(path=Path(summary["run"]), protocol=summary.get("protocol", ""),
                       n_sequences=int(summary["n_sequences"]), n_frames=int(summary["n_frames"]),
                       n_annotations=int(summary["n_annotations"]), summary=summary)


def eval_run(options: "EvalOptions", *, reporter: progress.Reporter | None = None) -> EvalReport:
    """Sweep the detector over ``options.run``, track, match and bin by distance, writing
    ``metrics.json``, ``figure.png`` (and ``run.rrd`` unless ``rerun=False``) there, like
    ``rangebench eval``."""
    from dataclasses import replace

    from rangebench import protocols
    from rangebench.evaluate.pipeline import run_eval

    with _call(reporter):
        doc = run_eval(replace(options, progress=reporter is not None), protocols.get)
    return EvalReport.from_doc(Path(options.run), doc)


def open_run(path: str | Path) -> Run:
    """Open a run folder for reading (one ``RangebenchError`` line naming a missing or
    broken file)."""
    from rangebench.runfolder import METRICS_JSON, load_run, read_json

    folder = load_run(Path(path))
    metrics = folder.path / METRICS_JSON
    report = EvalReport.from_doc(folder.path, read_json(metrics, "metrics", dict)) if metrics.exists() else None
    return Run(path=folder.path, folder=folder, report=report)
