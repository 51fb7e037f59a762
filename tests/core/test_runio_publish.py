"""runio.publish: a finished cache entry is renamed into place; when another process put
one there first, that one is kept and the loser's copy is left for its caller to delete."""

import pytest

from rangebench import runio


def test_publish_moves_a_folder_into_place(tmp_path):
    src = tmp_path / "tmp"
    src.mkdir()
    (src / "model.xml").write_text("mine")
    runio.publish(src, tmp_path / "final")
    assert (tmp_path / "final" / "model.xml").read_text() == "mine" and not src.exists()


def test_publish_keeps_the_entry_another_process_made_first(tmp_path):
    theirs = tmp_path / "final"
    theirs.mkdir()
    (theirs / "model.xml").write_text("theirs")
    src = tmp_path / "tmp"
    src.mkdir()
    (src / "model.xml").write_text("mine")
    runio.publish(src, theirs)  # a non-empty folder cannot be renamed over
    assert (theirs / "model.xml").read_text() == "theirs" and (src / "model.xml").exists()


def test_publish_of_a_missing_source_is_an_error(tmp_path):
    with pytest.raises(OSError):
        runio.publish(tmp_path / "nothing", tmp_path / "final")
