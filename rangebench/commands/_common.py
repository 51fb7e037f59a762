"""Helpers shared by the CLI commands: one-JSON-object output, errors, the stderr console."""

from __future__ import annotations

import sys
from typing import Any, Callable

import typer
from rich.console import Console

from rangebench.errors import RangebenchError
from rangebench.runio import to_json

# Human-readable output and progress go to stderr so that ``--json`` leaves stdout
# holding exactly one JSON object.
err_console = Console(stderr=True)
out_console = Console()

JSON_OPTION = typer.Option(False, "--json", help="Print exactly one JSON object on stdout.")


def emit(result: dict[str, Any], as_json: bool, text: Callable[[dict[str, Any]], None] | None = None) -> None:
    """Print a command's result: one JSON object with ``--json``, else readable text."""
    if as_json:
        sys.stdout.write(to_json(result, indent=None) + "\n")
        sys.stdout.flush()
    elif text is not None:
        text(result)
    else:
        out_console.print_json(to_json(result))


def not_built(command: str, issue: int) -> None:
    """A command that is not built yet says so in one line and exits 2."""
    err_console.print(f"rangebench {command}: not built yet (tracked in issue #{issue})", highlight=False)
    raise typer.Exit(2)


def parse_size(text: str, what: str = "--size") -> tuple[int, int]:
    """``"3840x2160"`` -> (3840, 2160)."""
    from rangebench.camera import frame_size_problem

    try:
        w, h = (int(v) for v in text.lower().split("x"))
        if w <= 0 or h <= 0:
            raise ValueError
    except ValueError:
        raise RangebenchError(f"{what}: expected WIDTHxHEIGHT such as 3840x2160, got {text!r}") from None
    if (problem := frame_size_problem(w, h)) is not None:
        raise RangebenchError(f"{what}: {problem}")
    return w, h


def parse_pair(text: str, flag: str, expected: str) -> tuple[float, float]:
    """``"40,80"`` -> (40.0, 80.0); otherwise one line naming ``flag`` and what it expects
    (e.g. ``"LO,HI metres such as 40,80"``)."""
    try:
        lo, hi = (float(v) for v in text.split(","))
    except ValueError:
        raise RangebenchError(f"{flag}: expected {expected}, got {text!r}") from None
    return lo, hi
