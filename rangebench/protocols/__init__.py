"""Study protocols as plugins: how a run is planned and composited (``rangebench place``)
and how its detections become per-character rows (``rangebench eval``).

The contract (the ``Protocol`` base class and the data it exchanges with place and eval)
is ``rangebench.protocols.base``; this module is the registry. Both are at the bottom of
the layers and import no stage. A plugin is a module that defines a ``Protocol``
subclass; it is found by name, and only the one asked for is imported:

- entry points of the group ``rangebench.protocols`` (``name = "package.module:Class"``
  in a package's ``[project.entry-points."rangebench.protocols"]``), so another package
  can add a protocol without editing rangebench;
- the built-in table ``BUILTIN`` (``park``, the paper's placement study and the default;
  ``resort``, one real subject per clip), which rangebench's own pyproject declares as
  entry points too (the table serves where the installed metadata is older);
- ``register(instance)`` (a test's own protocol).

``place`` asks ``for_scene(scene_config)`` which one a scene follows (its ``protocol:``
key, else the one plugin that claims it, else the default); ``eval`` asks ``get(name)``
for the one in the run's manifest.
"""

from __future__ import annotations

import importlib

from rangebench.errors import RangebenchError
from rangebench.protocols.base import Protocol

__all__ = ["BUILTIN", "DEFAULT", "ENTRY_POINT_GROUP", "Protocol", "for_scene", "get", "names", "register",
           "unregister"]

ENTRY_POINT_GROUP = "rangebench.protocols"
# name -> "module:Class" of the protocols that ship with rangebench (pyproject declares the same)
BUILTIN = {"park": "rangebench.protocols.park:Park", "resort": "rangebench.protocols.resort:Resort"}
DEFAULT = "park"  # the protocol of a scene no other protocol claims

_REGISTRY: dict[str, Protocol] = {}


def register(protocol: Protocol) -> Protocol:
    """Make ``protocol`` known by its ``name`` (a later registration replaces it)."""
    if not protocol.name:
        raise ValueError("a protocol needs a name")
    _REGISTRY[protocol.name] = protocol
    return protocol


def unregister(name: str) -> None:
    """Forget the protocol ``name`` (a test's own protocol, when the test ends)."""
    _REGISTRY.pop(name, None)


def _entry_points() -> dict[str, str]:
    """name -> "module:attr" of the installed entry points of the group."""
    from importlib.metadata import entry_points

    return {ep.name: ep.value for ep in entry_points(group=ENTRY_POINT_GROUP)}


def plugin_targets() -> dict[str, str]:
    """name -> "module:attr" of every protocol that can be loaded by name (the built-in
    table, then the entry points, which may add or replace one)."""
    return {**BUILTIN, **_entry_points()}


def _load(name: str, target: str) -> Protocol:
    """Import the one plugin module ``target`` names and register its protocol."""
    module, _, attr = target.partition(":")
    try:
        obj = importlib.import_module(module)
        for part in filter(None, attr.split(".")):
            obj = getattr(obj, part)
    except (ImportError, AttributeError) as e:
        raise RangebenchError(f"protocol {name!r}: cannot load {target} ({e})") from None
    proto = obj() if isinstance(obj, type) else obj
    if not isinstance(proto, Protocol):
        raise RangebenchError(f"protocol {name!r}: {target} is not a rangebench Protocol")
    if proto.name != name:
        raise RangebenchError(f"protocol {name!r}: {target} calls itself {proto.name!r}")
    return _REGISTRY.get(name) or register(proto)


def names() -> list[str]:
    """Every protocol's name, sorted (nothing is imported)."""
    return sorted(set(_REGISTRY) | set(plugin_targets()))


def get(name: str) -> Protocol:
    """The protocol called ``name`` (its plugin imported on first use); one clear error
    naming the known ones otherwise."""
    if name in _REGISTRY:
        return _REGISTRY[name]
    targets = plugin_targets()
    if name not in targets:
        raise RangebenchError(f"protocol: expected one of {', '.join(names())}, got {name!r}")
    return _load(name, targets[name])


def for_scene(scene_config) -> Protocol:
    """The protocol a scene follows: its config's ``protocol`` when set, else the one
    non-default protocol that claims it (``applies_to``; two claimants are an error
    naming both), else the default."""
    chosen = getattr(scene_config, "protocol", None)
    if chosen:
        return get(chosen)
    claims = [] if scene_config is None else [
        p for p in (get(n) for n in names()) if not p.default and p.applies_to(scene_config)]
    if len(claims) > 1:
        who = " and ".join(repr(p.name) for p in claims)
        raise RangebenchError(f"{getattr(scene_config, 'name', 'scene')}: protocols {who} both claim this scene; "
                              f"set 'protocol:' in its YAML to one of them")
    return claims[0] if claims else get(DEFAULT)
