"""The ``--workers`` / ``--ray`` options shared by ``scenes render``, ``place`` and ``eval``."""

from __future__ import annotations

import typer

WORKERS_OPTION = typer.Option(1, "--workers", min=1,
                              help="Local worker processes for the units of work (frame ranges, sequences); "
                                   "1 runs serially. Results are identical for any number.")
RAY_OPTION = typer.Option(None, "--ray", metavar="auto|ADDRESS",
                          help="Run the units on a Ray cluster: 'auto' starts a local one, else a cluster address "
                               "(needs the extra: pip install 'rangebench[ray]').")


def workers_from_cli(workers: int, ray: str | None):
    """A ``rangebench.schedule.Workers`` from the two options."""
    from rangebench.schedule import Workers

    return Workers(processes=int(workers), ray=ray)
