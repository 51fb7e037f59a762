"""Builders shared by the tests (scenes, runs, motions, bytes). Test modules import from
here, never from one another."""
