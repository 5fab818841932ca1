"""``mgmpc check FILE``: one verdict per assumption of the paper, counterexamples below the table.

Exit status: 0 when every obligation holds (not-applicable counts as holding), 1 when one is
violated, 2 for unusable input (an :class:`~mgmpc.errors.MgmpcError` such as a bad file or an
unknown obligation name).
"""

from __future__ import annotations

import json
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Table

from mgmpc.cli import EXIT_INTERRUPTED, app
from mgmpc.outputs import check_output_file, write_json

_STYLE = {"holds": "[green]holds[/green]", "violated": "[bold red]VIOLATED[/bold red]",
          "not-applicable": "[dim]not applicable[/dim]"}


def verdict_table(verdicts: list, title: str) -> Table:
    """The verdicts as a rich table (obligation, paper, method, result, time)."""
    t = Table(title=title, show_header=True)
    t.add_column("obligation", no_wrap=True)
    t.add_column("paper", no_wrap=True)
    t.add_column("method", min_width=30)
    t.add_column("result")
    t.add_column("time", justify="right")
    for v in verdicts:
        t.add_row(v.obligation, v.reference, v.method, _STYLE[v.status], f"{v.time_s:.2f} s")
    return t


def _write_json(path: Path, file: Path, examples: int, seed: int, verdicts: list, *,
                interrupted: bool) -> None:
    """The verdicts as strict JSON, written atomically (see docs/cli.md)."""
    write_json(path, {"file": str(file), "examples": examples, "seed": seed,
                      "interrupted": interrupted, "verdicts": [v.to_dict() for v in verdicts]},
               indent=2)


@app.command("check")
def check(
    file: Path = typer.Argument(..., help="Problem file (.toml / .yaml)."),
    only: list[str] | None = typer.Option(
        None, "--only", help="Run only this obligation (repeatable), e.g. --only "
        "model-consistency."),
    examples: int = typer.Option(40, "--examples", help="Sampled examples per sampled obligation."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sampled obligations."),
    json_path: Path | None = typer.Option(None, "--json", help="Write the verdicts as JSON here."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Print every verdict's message."),
    allow_unsafe_options: bool = typer.Option(
        False, "--allow-unsafe-options",
        help="Pass back-end options outside the allow-list (files, code loading) to the solver; "
             "only for problem files you trust."),
) -> None:
    """Check the assumptions of the recursive-feasibility proof (Prop. 3.2) for a problem file.

    Ctrl-C stops the check: the verdicts known so far are written to --json (marked
    "interrupted": true) and the exit status is 130.
    """
    from mgmpc.build import load
    from mgmpc.proofs.runner import check_problem
    from mgmpc.simulation import deferred_interrupt

    console = Console()
    if not console.is_terminal:  # pipes and CI logs: wide enough for the table
        console = Console(width=160)
    if json_path is not None:  # before any work
        check_output_file(json_path, "--json")
    built = load(file, allow_unsafe=allow_unsafe_options)
    finished: list = []
    try:
        with deferred_interrupt() as requested, Progress(
                TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                TimeElapsedColumn(), console=console, transient=True) as prog:
            tasks: dict[str, TaskID] = {}

            def progress(name: str, done: int, total: int) -> None:
                if requested():  # Ctrl-C: stop at the next sampled example
                    raise KeyboardInterrupt
                if name not in tasks:
                    tasks[name] = prog.add_task(f"{escape(built.spec.name)}: {name}", total=total)
                prog.update(tasks[name], completed=done, total=total)

            def on_verdict(v: object) -> None:
                finished.append(v)
                if requested():
                    raise KeyboardInterrupt

            verdicts = check_problem(built, only=only, examples=examples, seed=seed,
                                     progress=progress, on_verdict=on_verdict)
    except KeyboardInterrupt:
        if json_path is not None:
            _write_json(json_path, file, examples, seed, finished, interrupted=True)
        typer.secho(f"interrupted after {len(finished)} verdict(s)"
                    + (f"; they are in {json_path}" if json_path is not None else ""),
                    fg="yellow", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    console.print(verdict_table(verdicts, f"mgmpc check {file}"))
    for v in verdicts:
        if v.status == "violated":
            console.print(f"\n[bold red]{v.obligation}[/bold red] ({v.reference}) violated:")
            console.print(v.message, highlight=False, markup=False)
            console.print("counterexample:", json.dumps(v.to_dict()["counterexample"], indent=2),
                          highlight=False, markup=False)
        elif verbose:
            console.print(f"\n[bold]{v.obligation}[/bold] ({v.reference}) {v.status}:")
            console.print(v.message, highlight=False, markup=False)
    if json_path is not None:
        _write_json(json_path, file, examples, seed, verdicts, interrupted=False)
        console.print(f"JSON written to {json_path}", markup=False, highlight=False)
    n_bad = sum(1 for v in verdicts if v.status == "violated")
    console.print(f"{len(verdicts) - n_bad} of {len(verdicts)} obligations hold"
                  + (f", {n_bad} violated" if n_bad else ""))
    if n_bad:
        raise typer.Exit(1)
