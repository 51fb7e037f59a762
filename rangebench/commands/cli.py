"""The ``rangebench`` command line (the entry point). Commands live beside it in ``rangebench/commands/``."""

from __future__ import annotations

import importlib
import logging
import sys

import typer

from rangebench.errors import RangebenchError

app = typer.Typer(
    name="rangebench",
    help="Out to what distance can a drone's pose detector still find a person, recover "
         "their keypoints and read their intent? Simulate it on drone footage and measure it.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# Order is the order of `rangebench --help`.
COMMAND_MODULES = ("place", "eval", "compare", "study", "view", "replay", "scenes", "avatars", "intent", "telemetry",
                   "geometry", "detector_curve", "export")

for _name in COMMAND_MODULES:
    importlib.import_module(f"rangebench.commands.{_name if _name != 'eval' else 'eval_'}").register(app)


@app.callback()
def _root(verbose: bool = typer.Option(False, "--verbose", "-v", help="Debug logging."),
          trust_model_code: bool = typer.Option(False, "--trust-model-code",
                                                help="Let user model files (.pt pose or segmentation models) run "
                                                     "code when they load; only for files you trust.")):
    logging.basicConfig(level=logging.DEBUG if verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    if trust_model_code:
        import os

        from rangebench.detect.weights import TRUST_ENV

        os.environ[TRUST_ENV] = "1"
    configure_output()


def configure_output() -> None:
    """Progress and messages of the library go to stderr: rich bars on a terminal, plain
    lines (every ~10 s or 5 %) when stderr is a log file or a pipe."""
    from rangebench import progress
    from rangebench.commands._common import err_console

    progress.configure(progress.ConsoleReporter(err_console))


def _click_exceptions():
    """The click exception classes typer raises (typer >= 0.2x carries its own click)."""
    try:
        from typer._click import exceptions
    except ImportError:
        from click import exceptions
    return exceptions


def main(argv: list[str] | None = None) -> None:
    """Entry point: bad input ends in one line on stderr, exit code 1 (a bad value in a
    file or option the library checks) or 2 (an option the command line itself refuses)."""
    from rangebench.env import configure

    configure()  # offline / headless settings for this process (never at import)
    ex = _click_exceptions()
    try:
        rv = app(args=argv, standalone_mode=False)
    except RangebenchError as e:
        from rangebench.commands.flags import cli_message

        sys.stderr.write(f"error: {cli_message(e)}\n")
        sys.exit(1)
    except ex.NoArgsIsHelpError as e:
        e.show()
        sys.exit(e.exit_code)
    except ex.UsageError as e:  # was click's five-line box; the README promises one line
        hint = f" (see {e.ctx.command_path} --help)" if e.ctx is not None else ""
        sys.stderr.write(f"error: {' '.join(e.format_message().split())}{hint}\n")
        sys.exit(e.exit_code)
    except ex.ClickException as e:
        sys.stderr.write(f"error: {' '.join(e.format_message().split())}\n")
        sys.exit(e.exit_code)
    except typer.Abort:
        sys.stderr.write("Aborted!\n")
        sys.exit(1)
    if isinstance(rv, int) and rv:
        sys.exit(rv)


if __name__ == "__main__":
    main()
