"""The ``mgmpc`` command line: ``run``, ``plugins``, ``check``, ``bench``.

Each command lives in its own module and registers itself on :data:`app`. Exit status: 0 success,
1 a failed verdict or run, 2 unusable input (any :class:`~mgmpc.errors.MgmpcError` before work),
130 interrupted (Ctrl-C; ``run`` and ``check`` first write what was done, marked interrupted).
"""

from __future__ import annotations

import sys
from typing import TYPE_CHECKING

import typer

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

app = typer.Typer(
    name="mgmpc", no_args_is_help=True, add_completion=False, rich_markup_mode="markdown",
    help="Multi-granularity robust MPC: run problem files, check the recursive-feasibility "
         "assumptions, benchmark back ends.",
)


def epilog(examples: list[str], exits: dict[int, str]) -> str:
    """The ``--help`` epilog of a command: examples, then its exit statuses (markdown).

    Parameters
    ----------
    examples : list of str
        Command lines.
    exits : dict
        Exit status -> meaning.

    Returns
    -------
    str
        Markdown for typer's ``epilog``.
    """
    ex = "\n\n".join(f"`{e}`" for e in examples)
    codes = "\n\n".join(f"**{k}** {v}" for k, v in exits.items())
    return f"**Examples**\n\n{ex}\n\n**Exit status**\n\n{codes}"


def progress_bar(console: Console) -> Progress:
    """The commands' transient progress bar: bold description, bar, done/total, elapsed time.

    rich's progress module is imported here, when a command runs, not when ``mgmpc`` starts.

    Parameters
    ----------
    console : rich.console.Console
        Where to draw.

    Returns
    -------
    rich.progress.Progress
        To be used as a context manager.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    return Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=console, transient=True)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"mgmpc {version('mgmpc')}")
        raise typer.Exit()


@app.callback()
def _root(
    show_version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                      help="Print the version and exit."),
) -> None:
    """Multi-granularity robust MPC: run problem files, check the recursive-feasibility
    assumptions, benchmark back ends."""

#: Exit status after Ctrl-C (128 + SIGINT, the shell's convention; typer maps a
#: KeyboardInterrupt that no command handled to it too).
EXIT_INTERRUPTED = 130


def _register_commands() -> None:
    """Import every ``*_cmd`` module of this package; each registers its command on ``app``."""
    import importlib
    import pkgutil

    for mod in sorted(pkgutil.iter_modules(__path__), key=lambda m: m.name):
        if mod.name.endswith("_cmd"):
            importlib.import_module(f"{__name__}.{mod.name}")


_register_commands()


def main() -> None:
    """Console-script entry point."""
    from mgmpc.errors import MgmpcError

    try:
        app()
    except MgmpcError as exc:  # readable message, exit status 2
        typer.secho(f"error: {exc}", fg="red", err=True)
        sys.exit(2)
