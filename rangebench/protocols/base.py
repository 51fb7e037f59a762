"""The protocol contract (bottom layer: it imports no stage, so every stage and every
plugin may use it): the ``Protocol`` base class and the plain data a protocol hands to
place (``PlacePlan`` of ``Job``s over ``SequenceSpan``s) and to eval (``Tracked``
detections, ``Scored`` rows of ``CharacterRow``s with their ``FrameMatch``es).

A plugin's place options are a frozen dataclass (``options_type``: each field an option
with its default and a ``metadata={"help": ...}``, each a ``place`` flag ``--<field>``);
``PlaceConfig.protocol_options[name]`` holds the values given and ``options(cfg)`` reads
them over the defaults.

The methods a plugin overrides::

    applies_to(scene_config) -> bool                     # a scene config that follows this protocol
    scene_frames(place_config, scene_config) -> int|None # frames of footage to render (None: the scene's)
    plan(scene, place_config, cutouts) -> PlacePlan      # jobs (one resumable unit each), drawn from the seed
    manifest_extra(plan, annotations) -> dict            # protocol fields of manifest.json
    check_run(run)                                       # a run folder it cannot evaluate: one clear error
    track(run, dets_by_frame, stride, cached) -> Tracked # tracker over the evaluated frames
    rows(run, tracked, frames, iou_min) -> Scored        # one row per character per sequence
    frame_scorer(run, iou_min) -> (frame, dets) -> [SubjectScore]  # replay: the subjects of each frame
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Callable, Mapping, TypedDict

import numpy as np

from rangebench.errors import field_error
from rangebench.types import Placement, PoseDetections

# ----------------------------------------------------------------------------- place


@dataclass(frozen=True)
class SequenceSpan:
    """Scene frames ``[frame_start, frame_stop)`` of sequence ``index``."""

    index: int
    frame_start: int
    frame_stop: int  # exclusive

    @property
    def frames(self) -> range:
        return range(self.frame_start, self.frame_stop)


@dataclass(frozen=True)
class Job:
    """One resumable unit of a placement run (plain data: a worker process can run it):
    the scene frames ``span`` composited with ``placements`` into the segment ``name``,
    which ends up in the run's video ``video``. ``frame_offset`` maps scene frames to the
    run's global frame index; a global frame's sequence is ``span.index``, or with
    ``sequence_length`` ``first_sequence + (frame - frame_offset) // sequence_length``
    (a clip of several sequences); ``paths`` per-character anchor paths (n, 3);
    ``label`` names the job in progress lines, ``kind`` + ``index`` as a unit of work."""

    index: int
    name: str
    label: str
    span: SequenceSpan
    placements: list[Placement]
    video: str = "composite.mp4"
    frame_offset: int = 0
    first_sequence: int = 0
    sequence_length: int | None = None
    paths: dict | None = None
    kind: str = "sequence"

    def sequence_of(self, frame: int) -> int:
        """The sequence of global frame ``frame``."""
        if self.sequence_length is None:
            return self.span.index
        return self.first_sequence + (frame - self.frame_offset) // self.sequence_length

    @property
    def n_frames(self) -> int:
        return self.span.frame_stop - self.span.frame_start


@dataclass
class PlacePlan:
    """A protocol's plan of a run: its ``jobs`` in order, the placements ``placements.json``
    lists, the ``sequences`` of the manifest, the scene frame under each global frame
    (``frame_to_scene``) and anything else the protocol keeps for its manifest fields.
    ``remux``: the segments of a video are remuxed into it (park); False: each job is a
    whole clip whose segment is renamed into its video (resort)."""

    jobs: list[Job]
    placements: list[Placement]
    sequences: list[dict]
    frame_to_scene: list[int]
    details: dict = field(default_factory=dict)
    remux: bool = True


# ----------------------------------------------------------------------------- eval


@dataclass
class FrameMatch:
    """Matching result of one frame: for each GT annotation of the frame (in
    ``GroundTruthSet.by_frame`` order) the detection index (-1 none), IoU and OKS."""

    ann_idx: np.ndarray  # (n_gt,) indices into GroundTruthSet.annotations
    det_idx: np.ndarray  # (n_gt,)
    iou: np.ndarray  # (n_gt,)
    oks: np.ndarray  # (n_gt,) NaN where unmatched


class CharacterRow(TypedDict, total=False):
    """One character in one sequence, a row of ``metrics.json`` (``docs/run-folder.md``).
    A protocol fills at least the first group; eval fills ``fits_in_tile_fraction`` and
    the intent fields; NaN where a value does not apply."""

    sequence: int
    character_id: int
    source: str  # the series: avatar, real cutout, ...
    intent: str | None
    n_frames: int
    n_matched: int
    detection_rate: float
    visible_keypoints: float
    n_frames_kpts8: int
    oks: float
    distance_m: float
    distance_min_m: float
    distance_max_m: float
    ground_range_m: float
    pixel_height: float
    first_frame: int
    last_frame: int
    static: bool
    view_elevation_deg: float
    source_view_elevation_deg: float | None
    cluster_id: str
    distance_source: str | None
    geometry_distance_m: float
    gt_distance_m: float
    fits_in_tile_fraction: float
    intent_pred: str | None
    intent_abstained: bool
    intent_pred_all_windows: str | None
    c10: float
    n_intent_windows: int
    n_intent_windows_answered: int


@dataclass
class Tracked:
    """A protocol's tracking of the evaluated frames: the detections with track ids,
    ``tracker`` (None: keep the one the cached detections were stored with) and its
    per-frame ``track`` (frame -> detection index of the followed person; protocols
    that follow one person)."""

    dets: dict[int, PoseDetections]
    tracker: str | None
    track: dict[int, int | None] | None = None


@dataclass
class Scored:
    """A protocol's per-character rows (one per character per sequence, ``metrics.json``),
    with what the rest of eval needs: ``per_char[(sequence, character_id)]`` = (frames,
    detection index per frame, -1 none) for intent, the GT ``matches`` per frame (for OKS
    AP and the recording; {} without matching) and ``tracks_doc`` (``tracks.json``)."""

    rows: list[CharacterRow]
    per_char: dict[tuple[int, int], tuple[list[int], list]]
    matches: dict[int, FrameMatch] = field(default_factory=dict)
    tracks_doc: dict = field(default_factory=dict)


@dataclass(frozen=True)
class SubjectScore:
    """One subject a protocol scores in one frame, for ``replay`` (frame by frame, as the
    telemetry arrives): ``det_idx`` the detection that finds it (-1: missed), ``foot_px``
    the pixel whose ground point gives its live distance (None: no distance, not binned),
    ``recorded_distance_m`` its distance in the run (NaN: unknown)."""

    sequence: int
    character_id: int
    intent: str | None
    det_idx: int
    foot_px: tuple[float, float] | None
    recorded_distance_m: float = math.nan


FrameScorer = Callable[[int, PoseDetections], list[SubjectScore]]


# ----------------------------------------------------------------------------- the plugin


class Protocol:
    """Base class of a protocol plugin (see the module docstring for the methods).

    ``default``: the protocol of scenes no other protocol claims (one, ``park``).
    ``stratified_by_distance``: its placements fill every distance bin (place warns about
    bins left empty)."""

    name: str = ""
    default: bool = False
    stratified_by_distance: bool = False
    options_type: type | None = None  # a frozen dataclass of the protocol's place options (None: it has none)

    def options(self, cfg) -> Any:
        """This protocol's options of the ``PlaceConfig`` ``cfg`` (an ``options_type``
        instance; None when the protocol has none)."""
        given = (getattr(cfg, "protocol_options", None) or {}).get(self.name, {})
        if self.options_type is None:
            if given:
                raise field_error(f"{self.name}.{next(iter(given))}", f"protocol {self.name!r} takes no options")
            return None
        return options_of(self.options_type, given, self.name)

    def applies_to(self, scene_config) -> bool:
        return False

    def scene_frames(self, cfg, scene_config) -> int | None:
        return None

    def plan(self, scene, cfg, cutouts: list[dict]) -> PlacePlan:
        raise NotImplementedError(f"protocol {self.name!r} does not place characters")

    def manifest_extra(self, plan: PlacePlan, annotations: list[dict]) -> dict:
        return {}

    def check_run(self, run) -> None:
        return None

    def track(self, run, dets_by_frame: dict, stride: int, cached: bool) -> Tracked:
        raise NotImplementedError(f"protocol {self.name!r} does not track")

    def rows(self, run, tracked: Tracked, frames: list[int], iou_min: float) -> Scored:
        raise NotImplementedError(f"protocol {self.name!r} does not evaluate")

    def frame_scorer(self, run, iou_min: float) -> FrameScorer:
        """For ``replay``: a function of (frame, its detections) -> the frame's
        ``SubjectScore``s, called in frame order (it may keep state, e.g. a track)."""
        raise NotImplementedError(f"protocol {self.name!r} does not replay")


def options_of(options_type: type, given: Mapping[str, Any], owner: str) -> Any:
    """``options_type(**given)``; an option it does not have is one error naming it
    (``<owner>.<option>``) and the ones it has."""
    known = [f.name for f in fields(options_type)]
    unknown = sorted(set(given) - set(known))
    if unknown:
        raise field_error(f"{owner}.{unknown[0]}", f"not an option of protocol {owner!r} (its options: "
                                                   f"{', '.join(known) or 'none'})")
    return options_type(**given)
