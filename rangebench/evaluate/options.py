"""``EvalOptions``: everything ``rangebench eval`` (and ``api.eval_run``) can be told."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rangebench.binning import parse_bins
from rangebench.detect.adaptive import AdaptiveConfig
from rangebench.detect.backend import DetectorConfig
from rangebench.detect.tiling import TileConfig
from rangebench.errors import RangebenchError, field_error, file_error
from rangebench.evaluate.matching import IOU_MATCH
from rangebench.protocols.catalog import names as protocol_names
from rangebench.schedule import Workers


@dataclass(frozen=True)
class EvalOptions:
    """Everything ``rangebench eval`` can be told. ``detector`` / ``tiles``: the detector
    and the uniform tile grid (None: their defaults, ``detector_config`` /
    ``tile_config``); ``tiling``: adaptive layouts (None: the uniform grid)."""

    run: Path
    bins: str = "10m"
    detector: DetectorConfig | None = None
    tiles: TileConfig | None = None
    tiling: AdaptiveConfig | None = None
    stride: int = 1
    protocol: str | None = None  # None: the run's manifest says
    intent_model: str | None = None
    intent: bool = True
    rerun: bool = True
    iou_min: float = IOU_MATCH
    seed: int = 0
    n_boot: int = 1000
    reuse_detections: bool = True
    progress: bool = True
    workers: Workers | None = None  # sweep frame ranges in parallel (None: serially)
    # a COCO results file (an earlier eval's detections.json of this run, e.g. a frozen
    # golden one) evaluated instead of a sweep: no detector runs; metrics.json and
    # eval_manifest.json name it and its sha256 under detections_source
    detections_file: Path | None = None

    def __post_init__(self):
        if int(self.stride) < 1:
            raise field_error("stride", f"expected an integer >= 1, got {self.stride}")
        if self.detections_file is not None and not Path(self.detections_file).is_file():
            raise file_error(self.detections_file, "detections file not found")
        if self.protocol is not None and self.protocol not in protocol_names():
            raise RangebenchError(f"protocol: expected one of {', '.join(protocol_names())}, got {self.protocol!r}")

    @property
    def detector_config(self) -> DetectorConfig:
        """``detector``, or the default ``DetectorConfig``."""
        return self.detector or DetectorConfig()

    @property
    def tile_config(self) -> TileConfig:
        """``tiles``, or the default ``TileConfig``."""
        return self.tiles or TileConfig()

    @property
    def bin_edges(self) -> np.ndarray:
        """The distance-bin edges of ``bins`` (metres; one line naming ``bins`` if bad)."""
        return parse_bins(self.bins)

    def frames(self, n_frames: int) -> list[int]:
        """The evaluated frames of a run of ``n_frames``: every ``stride``-th from 0."""
        return list(range(0, int(n_frames), int(self.stride)))
