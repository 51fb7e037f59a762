"""The CLI's names for library fields: the library's errors name the field or parameter
that holds a bad value (``FieldError``); the command line names the flag that set it."""

from __future__ import annotations

from rangebench.errors import FieldError, RangebenchError

# fields whose flag is not "--" + the field with dashes
FLAG_OF_FIELD = {
    "processes": "--workers",
    "height_m": "--height",
    "tile_px": "--tile",
    "overlap_px": "--overlap",
}


def flag_of(field: str) -> str:
    """``sequence_length`` -> ``--sequence-length``; a protocol's option ``resort.seconds``
    -> ``--seconds`` (the flags ``place`` builds from the protocols' options)."""
    field = field.rpartition(".")[2]
    return FLAG_OF_FIELD.get(field, "--" + field.replace("_", "-"))


def cli_message(error: RangebenchError) -> str:
    """The one line the CLI prints for ``error``: a field's problem under its flag."""
    if isinstance(error, FieldError):
        return f"{flag_of(error.field)}: {error.problem}"
    return str(error)
