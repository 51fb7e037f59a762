"""Library errors name the field that holds a bad value; the CLI names the flag that set it."""

import pytest

from rangebench.commands.flags import cli_message, flag_of
from rangebench.errors import FieldError, RangebenchError, file_error
from tests.helpers.cli import run_cli


def test_library_names_fields_cli_names_flags():
    from rangebench.protocols.resort import ResortOptions

    with pytest.raises(FieldError, match=r"^resort.seconds: expected > 0, got -1") as e:
        ResortOptions(seconds=-1)
    assert e.value.field == "resort.seconds" and cli_message(e.value) == "--seconds: expected > 0, got -1"
    assert flag_of("sequence_length") == "--sequence-length" and flag_of("processes") == "--workers"
    assert cli_message(file_error("runs/x/camera.json", "not found")) == "runs/x/camera.json: not found"
    assert isinstance(FieldError("bins", "bad"), RangebenchError)


def test_cli_prints_the_flag():
    r = run_cli("place", "--intents", "11")
    assert r.returncode == 1 and r.stderr.strip() == "error: --intents: expected 1..10, got 11"
    r = run_cli("place", "--seconds", "0")  # a flag built from the protocol's options dataclass
    assert r.returncode == 1 and r.stderr.strip() == "error: --seconds: expected > 0, got 0.0"
