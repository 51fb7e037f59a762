"""rangebench: how far can a drone still see a person, find their joints and read their intent?

The Python API (``docs/api.md``)::

    from rangebench import EvalOptions, PlaceConfig, eval_run, open_run, place_run

Importing the package changes no process state (no environment variables, no
``sys.modules`` entries beyond its own): the names below load on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

# name -> the module that defines it (loaded on first access: PEP 562)
_API = {
    "place_run": "rangebench.api", "eval_run": "rangebench.api", "open_run": "rangebench.api",
    "PlaceResult": "rangebench.api", "EvalReport": "rangebench.api", "SeriesRange": "rangebench.api",
    "Run": "rangebench.api",
    "PlaceConfig": "rangebench.place.config", "EvalOptions": "rangebench.evaluate.options",
    "DetectorConfig": "rangebench.detect.backend", "TileConfig": "rangebench.detect.tiling",
    "AdaptiveConfig": "rangebench.detect.adaptive", "RangebenchError": "rangebench.errors",
}

__all__ = ["AdaptiveConfig", "DetectorConfig", "EvalOptions", "EvalReport", "PlaceConfig", "PlaceResult",
           "RangebenchError", "Run", "SeriesRange", "TileConfig", "__version__", "eval_run", "open_run", "place_run"]

if TYPE_CHECKING:
    from rangebench.api import EvalReport, PlaceResult, Run, SeriesRange, eval_run, open_run, place_run
    from rangebench.detect.adaptive import AdaptiveConfig
    from rangebench.detect.backend import DetectorConfig
    from rangebench.detect.tiling import TileConfig
    from rangebench.errors import RangebenchError
    from rangebench.evaluate.options import EvalOptions
    from rangebench.place.config import PlaceConfig


def __getattr__(name: str):
    if name in _API:
        from importlib import import_module

        return getattr(import_module(_API[name]), name)
    raise AttributeError(f"module 'rangebench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_API))
