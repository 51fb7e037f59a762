"""The one error type that reaches the user as a single clear line."""

from __future__ import annotations

from pathlib import Path


class RangebenchError(Exception):
    """Bad input or an unmet precondition. ``str(err)`` is the one line the user sees.

    Name the file and the field when there is one:
    ``RangebenchError("scenes/park.yaml: camera.hfov_deg: expected a number in (0, 180), got 'wide'")``.
    """


class FieldError(RangebenchError):
    """An option with a bad value: ``field`` is its name in the library (a config field or
    parameter, e.g. ``sequence_length``, or a protocol's option ``resort.seconds``),
    ``problem`` what is wrong. The library speaks of fields; the CLI names the flag that
    set it (``rangebench.commands.flags``)."""

    def __init__(self, field: str, problem: str):
        super().__init__(f"{field}: {problem}")
        self.field, self.problem = field, problem


def field_error(field: str, problem: str) -> FieldError:
    """``FieldError``: ``<field>: <problem>``."""
    return FieldError(field, problem)


def file_error(path: str | Path, problem: str) -> RangebenchError:
    """``RangebenchError`` of the form ``<path>: <problem>``."""
    return RangebenchError(f"{path}: {problem}")
