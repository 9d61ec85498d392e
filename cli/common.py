"""What both command-line programs share: one-line errors, exit codes, progress bars."""
from __future__ import annotations

import sys
from importlib import metadata

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from ndiv_data.errors import Interrupted, NdivError
from ndiv_data.io.atomic import DISK_FULL
from ndiv_data.io.signals import interrupts_as_exception

INTERRUPTED = "interrupted; no file was left half-written"

console = Console(stderr=True)


def new_app(help_text: str, prog: str) -> typer.Typer:
    """A typer app with the conventions users reach for first: -h as --help on every command, --version,
    and shell completion (--install-completion / --show-completion)."""
    app = typer.Typer(help=help_text, no_args_is_help=True, add_completion=True, pretty_exceptions_enable=False,
                      rich_markup_mode=None, context_settings={"help_option_names": ["-h", "--help"]})

    def show_version(value: bool) -> None:
        if value:
            print(f"{prog} {version()}")
            raise typer.Exit()

    @app.callback()
    def options(_version: bool = typer.Option(False, "--version", is_eager=True, callback=show_version,
                                              help="Print the version and exit.")) -> None:
        pass

    return app


def version() -> str:
    """The installed distribution's version (the package's own when run from a source tree)."""
    try:
        return metadata.version("ndiv")
    except metadata.PackageNotFoundError:
        from ndiv_data import __version__

        return __version__


def run(app: typer.Typer, prog: str, argv=None) -> int:
    """Run a typer app; bad input ends in one `error:` line and a non-zero exit, never a traceback.

    Ctrl-C and SIGTERM end in one `error: interrupted` line and exit 130 (io/signals.py).
    """
    try:
        with interrupts_as_exception():
            # without standalone mode, click returns the code of a typer.Exit instead of raising it
            code = app(args=argv, prog_name=prog, standalone_mode=False)
    except typer.Exit as exc:
        return exc.exit_code
    except (Interrupted, KeyboardInterrupt, typer.Abort):
        print(f"{prog}: error: {INTERRUPTED}", file=sys.stderr)
        return 130
    except NdivError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 1
    except OSError as exc:
        hint = " (free some space; complete files from before are unchanged)" if exc.errno in DISK_FULL else ""
        print(f"{prog}: error: {exc.strerror or exc}: {exc.filename or ''}".rstrip(": ") + hint, file=sys.stderr)
        return 1
    except (OverflowError, MemoryError) as exc:  # a number too large for the arrays it sizes
        print(f"{prog}: error: a value is too large ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})",
              file=sys.stderr)
        return 1
    except Exception as exc:
        # Usage errors come from click or from the copy of click that newer typer vendors: match by shape.
        if not (hasattr(exc, "format_message") and hasattr(exc, "exit_code")):
            raise
        if type(exc).__name__ == "NoArgsIsHelpError":
            print(exc.format_message(), file=sys.stderr)
            return 2
        print(f"{prog}: error: {exc.format_message()}", file=sys.stderr)
        return exc.exit_code or 2
    return code if isinstance(code, int) else 0


def progress_bar() -> Progress:
    return Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                    console=console, transient=False)
