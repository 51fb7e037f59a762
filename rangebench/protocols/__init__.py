"""Study protocols as plugins: how a run is planned and composited (``rangebench place``)
and how its detections become per-character rows (``rangebench eval``).

A protocol is one module in this package that defines a ``Protocol`` subclass and
registers an instance with ``register``; ``park`` (the paper's placement study) and
``resort`` (one real subject per clip) are the built-in ones. Adding a third is one new
file. The stages call protocols only through this interface: ``place`` asks
``for_scene(scene_config)`` which one a scene follows, ``eval`` asks ``get(name)`` for the
one in the run's manifest. Plugins are found by importing this package's modules at the
first look-up (this module itself imports no stage, so every stage may use it).

The methods, with the types of ``rangebench.place.jobs`` (``PlacePlan``, ``Job``) and
``rangebench.evaluate.pipeline`` (``Tracked``, ``Scored``)::

    applies_to(scene_config) -> bool                     # a scene config that follows this protocol
    scene_frames(place_config, scene_config) -> int|None # frames of footage to render (None: the scene's)
    plan(scene, place_config, cutouts) -> PlacePlan      # jobs (one resumable unit each), drawn from the seed
    manifest_extra(plan, annotations) -> dict            # protocol fields of manifest.json
    check_run(run)                                       # a run folder it cannot evaluate: one clear error
    track(run, dets_by_frame, stride, cached) -> Tracked # tracker over the evaluated frames
    rows(run, tracked, frames, iou_min) -> Scored        # one row per character per sequence
"""

from __future__ import annotations

import importlib
import pkgutil

from rangebench.errors import RangebenchError


class Protocol:
    """Base class of a protocol plugin (see the module docstring for the methods).

    ``default``: the protocol of scenes no other protocol claims (one, ``park``).
    ``stratified_by_distance``: its placements fill every distance bin (place warns about
    bins left empty)."""

    name: str = ""
    default: bool = False
    stratified_by_distance: bool = False

    def applies_to(self, scene_config) -> bool:
        return False

    def scene_frames(self, cfg, scene_config) -> int | None:
        return None

    def plan(self, scene, cfg, cutouts: list[dict]):
        raise NotImplementedError(f"protocol {self.name!r} does not place characters")

    def manifest_extra(self, plan, annotations: list[dict]) -> dict:
        return {}

    def check_run(self, run) -> None:
        return None

    def track(self, run, dets_by_frame: dict, stride: int, cached: bool):
        raise NotImplementedError(f"protocol {self.name!r} does not track")

    def rows(self, run, tracked, frames: list[int], iou_min: float):
        raise NotImplementedError(f"protocol {self.name!r} does not evaluate")


_REGISTRY: dict[str, Protocol] = {}
_discovered = False


def register(protocol: Protocol) -> Protocol:
    """Make ``protocol`` known by its ``name`` (a later registration replaces it)."""
    if not protocol.name:
        raise ValueError("a protocol needs a name")
    _REGISTRY[protocol.name] = protocol
    return protocol


def unregister(name: str) -> None:
    """Forget the protocol ``name`` (a test's own protocol, when the test ends)."""
    _REGISTRY.pop(name, None)


def _discover() -> None:
    global _discovered
    if not _discovered:
        _discovered = True
        for m in pkgutil.iter_modules(__path__):
            importlib.import_module(f"{__name__}.{m.name}")


def names() -> list[str]:
    """The registered protocols' names, sorted."""
    _discover()
    return sorted(_REGISTRY)


def get(name: str) -> Protocol:
    """The protocol called ``name``; one clear error naming the known ones otherwise."""
    _discover()
    if name not in _REGISTRY:
        raise RangebenchError(f"protocol: expected one of {', '.join(sorted(_REGISTRY))}, got {name!r}")
    return _REGISTRY[name]


def for_scene(scene_config) -> Protocol:
    """The protocol a scene follows: the first non-default one that claims its config,
    else the default."""
    _discover()
    claims = [p for p in _REGISTRY.values() if not p.default and scene_config is not None
              and p.applies_to(scene_config)]
    if claims:
        return claims[0]
    return next(p for p in _REGISTRY.values() if p.default)
