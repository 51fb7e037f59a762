"""The names of the study protocols, known without importing any plugin (bottom layer,
next to the contract in ``base``): the built-in table, the ``rangebench.protocols``
entry points of the installed packages, and the protocols ``register``ed in-process
(a test's own). ``rangebench.protocols`` (the registry, above the stages) loads a
plugin by one of these names; a scene config checks its ``protocol:`` key here.
"""

from __future__ import annotations

from rangebench.protocols.base import Protocol

ENTRY_POINT_GROUP = "rangebench.protocols"
# name -> "module:Class" of the protocols that ship with rangebench (pyproject declares the same)
BUILTIN = {"park": "rangebench.protocols.park:Park", "resort": "rangebench.protocols.resort:Resort"}
DEFAULT = "park"  # the protocol of a scene no other protocol claims
# Options every place config document (run.json, manifest.json) and fingerprint has held
# as flat ``<protocol>_<option>`` keys, with these defaults, since before protocols had
# options of their own: kept so that the run folders made then still resume and load.
# The plugin's options dataclass has the same defaults (tests/protocols/test_protocol_registry.py).
# Any other protocol's options are under the document's ``protocol_options`` key.
FLAT_OPTIONS = {"resort": {"intents": 3, "seconds": 8.0}}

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


def registered(name: str) -> Protocol | None:
    """The protocol instance known as ``name`` (registered or loaded before), else None."""
    return _REGISTRY.get(name)


def entry_points() -> dict[str, str]:
    """name -> "module:attr" of the installed entry points of the group."""
    from importlib.metadata import entry_points as installed

    return {ep.name: ep.value for ep in installed(group=ENTRY_POINT_GROUP)}


def plugin_targets() -> dict[str, str]:
    """name -> "module:attr" of every protocol that can be loaded by name (the built-in
    table, then the entry points, which may add or replace one)."""
    return {**BUILTIN, **entry_points()}


def names() -> list[str]:
    """Every protocol's name, sorted (nothing is imported)."""
    return sorted(set(_REGISTRY) | set(plugin_targets()))
