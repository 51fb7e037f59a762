"""Study protocols as plugins: how a run is planned and composited (``rangebench place``)
and how its detections become per-character rows (``rangebench eval``).

The contract (the ``Protocol`` base class, its options and the data it exchanges with
place and eval) is ``rangebench.protocols.base`` and the names are
``rangebench.protocols.catalog``; both are at the bottom of the layers and import no
stage. This module is the registry: it loads a plugin (a module that defines a
``Protocol`` subclass and imports the stage helpers it needs) by name, only the one
asked for, so it sits above the stages, with the plugins. The stages never import it:
their caller (the CLI, the Python API, a study) hands ``place`` and ``eval`` the
protocol, or the lookup that finds it. Names come from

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
from rangebench.protocols.catalog import (
    BUILTIN,
    DEFAULT,
    ENTRY_POINT_GROUP,
    names,
    plugin_targets,
    register,
    registered,
    unregister,
)

__all__ = ["BUILTIN", "DEFAULT", "ENTRY_POINT_GROUP", "Protocol", "for_scene", "get", "names",
           "plugin_targets", "register", "unregister"]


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
    return registered(name) or register(proto)


def get(name: str) -> Protocol:
    """The protocol called ``name`` (its plugin imported on first use); one clear error
    naming the known ones otherwise."""
    known = registered(name)
    if known is not None:
        return known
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

