"""Placement options (one dataclass the CLI maps its options onto) and distance bins."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, fields
from typing import Any, Mapping

import numpy as np

from rangebench.bodies import BODIES
from rangebench.errors import field_error
from rangebench.protocols.catalog import FLAT_OPTIONS
from rangebench.protocols.catalog import names as protocol_names

CUTOUT_SOURCES = ("real", "rendered", "any")

def default_bin_edges() -> np.ndarray:
    """The evaluation's default bins (``--bins 10m``: 10 m to 100 m, then 100-120,
    120-150, 150-200 and an open tail). Placement stratifies over the same edges so every
    bin the evaluation reports receives characters."""
    from rangebench.binning import parse_bins

    return parse_bins("10m")


def placement_edges(range_m: tuple[float, float] | None = None) -> np.ndarray:
    """The bins placement stratifies over: the default ones, or those clipped to
    ``range_m`` ([lo, hi) m, its ends added as edges) when a study aims a sequence."""
    e = default_bin_edges()
    if range_m is None:
        return e
    lo, hi = range_m
    return np.unique(np.r_[lo, e[(e > lo) & (e < hi)], hi])


def bin_labels(edges=None) -> list[str]:
    """``["0-10", ..., "150-200", "200+"]``."""
    from rangebench.binning import bin_label

    e = default_bin_edges() if edges is None else np.asarray(edges, float)
    return [bin_label(a, b) for a, b in zip(e[:-1], e[1:])]


def bin_index(distance_m, edges=None) -> np.ndarray:
    """Bin of each distance (n,) -> (n,) int (-1 outside the edges)."""
    from rangebench.binning import assign_bins

    return assign_bins(distance_m, default_bin_edges() if edges is None else np.asarray(edges, float))


def _checked_range(range_m) -> tuple[float, float]:
    lo, hi = (float(v) for v in range_m)
    if not (0 <= lo < hi):
        raise field_error("range_m", f"expected 0 <= lo < hi metres, got {lo:g},{hi:g}")
    return (lo, hi)


def _checked_protocol_options(opts) -> dict[str, dict[str, Any]]:
    """``protocol_options`` as plain dicts by protocol name; a name no protocol has is one
    error naming the known ones."""
    if not isinstance(opts, Mapping) or not all(isinstance(o, Mapping) for o in opts.values()):
        raise field_error("protocol_options", f"expected {{protocol: {{option: value}}}}, got {opts!r}")
    known = protocol_names()
    for name in opts:
        if name not in known:
            raise field_error("protocol_options", f"no protocol {name!r} (known: {', '.join(known)})")
    return {str(p): dict(o) for p, o in opts.items()}


def _check_choice(field: str, value, allowed) -> None:
    if value not in allowed:
        raise field_error(field, f"expected one of {', '.join(allowed)}, got {value!r}")


@dataclass(frozen=True)
class PlaceConfig:
    """Everything that determines a placement run. Same config + same seed = same run.

    ``size`` None renders the scene at its configured size; ``sequences`` None uses the
    scene's number of sequences. ``protocol_options``: each protocol's own options by
    its name (``{"resort": {"intents": 10, "seconds": 30}}``), read by the protocol the
    scene follows (``Protocol.options``); the others are kept, and change the fingerprint.
    """

    scene: str = "park"
    seed: int = 0
    sequences: int | None = None
    characters: int = 10
    cutouts: int = 2
    # which cutouts of avatars/cutouts/ are placed: real people (photos, clips), rendered ones, or any
    cutout_source: str = "real"
    body: str = "anny"
    size: tuple[int, int] | None = None
    sequence_length: int | None = None
    crf: int = 20
    preset: str = "veryfast"
    # a folder of motion files (.npz / .bvh) for the avatars instead of the procedural library
    motions: str | None = None
    # deal "none" (not signalling: walking, idling, ...) to avatars as an eleventh intent
    with_none: bool = False
    # Park: the share of avatars dealt ``none`` (implies with_none; default 1 in 11, one per round)
    none_share: float | None = None
    # Park: place characters only at slant ranges in [lo, hi) m (an adaptive study aims its next sequence)
    range_m: tuple[float, float] | None = None
    protocol_options: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)

    def __post_init__(self):
        if self.characters < 1:
            raise field_error("characters", f"expected at least 1, got {self.characters}")
        if not 0 <= self.cutouts <= self.characters:
            raise field_error("cutouts", f"expected 0..{self.characters} (at most characters), got {self.cutouts}")
        if self.sequences is not None and self.sequences < 1:
            raise field_error("sequences", f"expected at least 1, got {self.sequences}")
        _check_choice("cutout_source", self.cutout_source, CUTOUT_SOURCES)
        _check_choice("body", self.body, BODIES)
        if self.sequence_length is not None and self.sequence_length < 2:
            raise field_error("sequence_length", f"expected at least 2 frames, got {self.sequence_length}")
        self._check_none_share()
        object.__setattr__(self, "protocol_options", _checked_protocol_options(self.protocol_options))
        if self.range_m is not None:
            object.__setattr__(self, "range_m", _checked_range(self.range_m))
        if self.size is not None:
            w, h = self.size
            if w < 64 or h < 64 or w % 2 or h % 2:
                raise field_error("size", f"expected even width and height of at least 64 px, got {w}x{h}")
            object.__setattr__(self, "size", (int(w), int(h)))

    def _check_none_share(self) -> None:
        if self.none_share is None:
            return
        if not 0 < self.none_share < 1:
            raise field_error("none_share", f"expected a share between 0 and 1 (e.g. 0.5), got {self.none_share}")
        object.__setattr__(self, "with_none", True)

    def to_dict(self) -> dict:
        """The config document (``run.json``, ``manifest.json``): the fields, the
        protocols' options of ``FLAT_OPTIONS`` as flat ``<protocol>_<option>`` keys (as
        before protocols had options), any others under ``protocol_options``."""
        d = asdict(self)
        d["size"] = list(self.size) if self.size else None
        d["range_m"] = list(self.range_m) if self.range_m else None
        rest = {p: dict(o) for p, o in d.pop("protocol_options").items()}
        for proto, defaults in FLAT_OPTIONS.items():
            given = rest.pop(proto, {})
            d.update({f"{proto}_{k}": given.pop(k, v) for k, v in defaults.items()})
            if given:
                rest[proto] = given
        d["protocol_options"] = {p: o for p, o in rest.items() if o}
        for k, off in (("motions", None), ("with_none", False), ("range_m", None),
                       ("none_share", None), ("protocol_options", {})):
            if d[k] == off:
                del d[k]  # runs without these options keep their fingerprint
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> "PlaceConfig":
        """The config of a document ``to_dict`` wrote (a run folder's, of this release or
        an earlier one)."""
        d = dict(d)
        opts = {p: dict(o) for p, o in (d.pop("protocol_options", None) or {}).items()}
        for proto, defaults in FLAT_OPTIONS.items():
            flat = {k: d.pop(f"{proto}_{k}") for k in defaults if f"{proto}_{k}" in d}
            flat = {k: v for k, v in flat.items() if v != defaults[k]}  # a default is no option given
            if flat:
                opts[proto] = {**flat, **opts.get(proto, {})}
        for k in ("size", "range_m"):
            if d.get(k) is not None:
                d[k] = tuple(d[k])
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise field_error(unknown[0], "not a place option")
        return cls(**d, protocol_options=opts)

    def fingerprint(self) -> str:
        """Hash of the options that change the output (resume refuses a different one)."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]

    def default_run_name(self, scene_name: str) -> str:
        size = f"_{self.size[0]}x{self.size[1]}" if self.size else ""
        return f"{scene_name}_seed{self.seed}{size}"
