"""``mgmpc check FILE``: one verdict per assumption of the paper, counterexamples below the table.

Exit status (:func:`exit_code`): 0 only when every applicable obligation holds and none is
unchecked or an error (``--allow-unchecked`` lets unchecked ones pass); 1 when one is violated;
2 for unusable input (an :class:`~mgmpc.errors.MgmpcError` such as a bad file, an unknown
obligation name, or an error verdict caused by one, e.g. an unbounded set); 3 for an internal
error (an error verdict from any other exception); 4 when some obligation is unchecked and
``--allow-unchecked`` is not given.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from mgmpc.cli import EXIT_INTERRUPTED, app, epilog, progress_bar

if TYPE_CHECKING:
    from rich.progress import TaskID
    from rich.table import Table

_STYLE = {"holds": "[green]holds[/green]", "violated": "[bold red]VIOLATED[/bold red]",
          "not-applicable": "[dim]not applicable[/dim]", "unchecked": "[yellow]UNCHECKED[/yellow]",
          "error": "[bold magenta]ERROR[/bold magenta]"}
_WORDS = {"holds": "hold", "violated": "violated", "not-applicable": "not applicable",
          "unchecked": "unchecked", "error": "error"}


def _result(v: Any) -> str:
    """The result cell: the status, with the reason of a not-applicable or unchecked verdict."""
    from rich.markup import escape

    cell = _STYLE[v.status]
    if v.status in ("not-applicable", "unchecked") and v.reason:
        cell += f" [dim]({escape(v.reason)})[/dim]"
    elif v.status == "error" and v.error_kind:
        cell += f" [dim]({v.error_kind})[/dim]"
    return cell


def verdict_table(verdicts: list, title: str) -> Table:
    """The verdicts as a rich table (obligation, paper, method, result, time)."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=title, show_header=True)
    t.add_column("obligation", no_wrap=True)
    t.add_column("paper", no_wrap=True)
    t.add_column("method", min_width=30)
    t.add_column("result")
    t.add_column("time", justify="right")
    for v in verdicts:
        t.add_row(v.obligation, v.reference, escape(v.method), _result(v), f"{v.time_s:.2f} s")
    return t


def summary_line(verdicts: list) -> str:
    """One count per status, e.g. ``7 obligations: 5 hold, 1 not applicable, 1 unchecked``.

    Parameters
    ----------
    verdicts : list of Verdict
        The verdicts of one check.

    Returns
    -------
    str
        The number of obligations, then every status that occurs with its count, in the order
        holds, violated, not applicable, unchecked, error.
    """
    from mgmpc.proofs.verdict import STATUSES

    counts = Counter(v.status for v in verdicts)
    parts = [f"{counts[s]} {_WORDS[s]}" for s in STATUSES if counts[s]]
    n = len(verdicts)
    return f"{n} obligation{'' if n == 1 else 's'}: " + ", ".join(parts)


def exit_code(verdicts: list, allow_unchecked: bool = False) -> int:
    """The exit status of ``mgmpc check`` for these verdicts.

    Parameters
    ----------
    verdicts : list of Verdict
        The verdicts of one check.
    allow_unchecked : bool
        Let unchecked obligations pass (``--allow-unchecked``).

    Returns
    -------
    int
        3 when an error verdict comes from an internal error; else 2 when one comes from unusable
        input; else 1 when an obligation is violated; else 4 when one is unchecked and
        ``allow_unchecked`` is false; else 0.
    """
    st = {v.status for v in verdicts}
    kinds = {v.error_kind for v in verdicts if v.status == "error"}
    if "internal" in kinds:
        return 3
    if kinds:
        return 2
    if "violated" in st:
        return 1
    if "unchecked" in st and not allow_unchecked:
        return 4
    return 0


def _write_json(path: Path, file: Path, examples: int, seed: int, verdicts: list, *,
                interrupted: bool) -> None:
    """The verdicts as strict JSON, written atomically (see docs/cli.md)."""
    from mgmpc.outputs import write_json

    write_json(path, {"file": str(file), "examples": examples, "seed": seed,
                      "interrupted": interrupted, "verdicts": [v.to_dict() for v in verdicts]},
               indent=2)


@app.command("check", epilog=epilog(
    ["mgmpc check robot", "mgmpc check examples/robot.toml --json out/check.json",
     "mgmpc check my_problem.toml --only model-consistency --examples 200 --backend qp",
     "mgmpc check my_problem.toml --workers 4   # obligations as tasks on a LocalCluster"],
    {0: "every applicable obligation holds", 1: "an obligation is violated (counterexample "
     "printed)", 2: "unusable input", 3: "internal error in the checker", 4: "some obligation is "
     "unchecked (pass --allow-unchecked to accept)", 130: "interrupted (Ctrl-C)"}))
def check(
    file: Path = typer.Argument(..., help="Problem file (.toml / .yaml)."),
    only: list[str] | None = typer.Option(
        None, "--only", help="Run only this obligation (repeatable), e.g. --only "
        "model-consistency."),
    examples: int = typer.Option(40, "--examples", help="Sampled examples per sampled obligation."),
    seed: int = typer.Option(0, "--seed", help="Seed of the sampled obligations."),
    json_path: Path | None = typer.Option(None, "--json", help="Write the verdicts as JSON here."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Print every verdict's message."),
    backend: str | None = typer.Option(
        None, "--backend", help="Check on another back end, NAME or NAME:SOLVER (e.g. qp:daqp); "
        "default: the file's."),
    allow_unchecked: bool = typer.Option(
        False, "--allow-unchecked", help="Exit 0 even when some obligations are unchecked (no "
        "method for them here); violated and error verdicts still fail."),
    allow_unsafe_options: bool = typer.Option(
        False, "--allow-unsafe-options",
        help="Pass back-end options outside the allow-list (files, code loading) to the solver; "
             "only for problem files you trust."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Run the obligations as tasks on this dask scheduler "
        "(tcp://host:8786); same verdicts as a local run for the same seed."),
    workers: int | None = typer.Option(
        None, "--workers", min=1, help="Run the obligations on a LocalCluster of this many "
        "worker processes."),
) -> None:
    """Check the assumptions of the recursive-feasibility proof (Prop. 3.2) for a problem file.

    Ctrl-C stops the check: the verdicts known so far are written to --json (marked
    "interrupted": true) and the exit status is 130.
    """
    from rich.console import Console
    from rich.markup import escape

    from mgmpc.build import load
    from mgmpc.errors import MgmpcError
    from mgmpc.outputs import check_output_file
    from mgmpc.proofs.runner import check_problem
    from mgmpc.simulation import deferred_interrupt

    console = Console()
    if not console.is_terminal:  # pipes and CI logs: wide enough for the table
        console = Console(width=160)
    if json_path is not None:  # before any work
        check_output_file(json_path, "--json")
    built = load(file, allow_unsafe=allow_unsafe_options)
    if backend is not None:
        built = built.with_backend(backend)
    finished: list = []
    try:
        with deferred_interrupt() as requested, progress_bar(console) as prog:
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

            try:
                if scheduler is None and workers is None:
                    verdicts = check_problem(built, only=only, examples=examples, seed=seed,
                                             progress=progress, on_verdict=on_verdict)
                else:
                    from mgmpc.proofs.distributed import check_file_distributed

                    task = prog.add_task(f"{escape(built.spec.name)}: obligations on the cluster",
                                         total=len(only) if only else None)

                    def arrived(v: object) -> None:
                        prog.advance(task)
                        on_verdict(v)

                    verdicts = check_file_distributed(
                        built.source, only=only, examples=examples, seed=seed, backend=backend,
                        allow_unsafe=allow_unsafe_options, scheduler=scheduler,
                        workers=workers or 2, on_verdict=arrived)
            except MgmpcError:  # unusable input: the CLI's handler prints it, exit 2
                raise
            except Exception as exc:  # outside every obligation (their own errors are verdicts)
                import traceback

                traceback.print_exc()
                typer.secho(f"internal error: {type(exc).__name__}: {exc} (while preparing the "
                            f"check of {file}; no obligation was checked). Report it with the "
                            "traceback above.", fg="red", err=True)
                raise typer.Exit(3) from exc
    except KeyboardInterrupt:
        if json_path is not None:
            _write_json(json_path, file, examples, seed, finished, interrupted=True)
        typer.secho(f"interrupted after {len(finished)} verdict(s)"
                    + (f"; they are in {json_path}" if json_path is not None else ""),
                    fg="yellow", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    console.print(verdict_table(verdicts, f"mgmpc check {file}"))
    for v in verdicts:
        if v.status in ("violated", "error"):
            head = "violated" if v.status == "violated" else f"error ({v.error_kind})"
            console.print(f"\n[bold red]{v.obligation}[/bold red] ({v.reference}) {head}:")
            console.print(v.message, highlight=False, markup=False)
            console.print("counterexample:", json.dumps(v.to_dict()["counterexample"], indent=2),
                          highlight=False, markup=False)
        elif v.status == "unchecked" or verbose:
            console.print(f"\n[bold]{v.obligation}[/bold] ({v.reference}) {v.status}:")
            console.print(v.message, highlight=False, markup=False)
    if json_path is not None:
        _write_json(json_path, file, examples, seed, verdicts, interrupted=False)
        console.print(f"JSON written to {json_path}", markup=False, highlight=False)
    code = exit_code(verdicts, allow_unchecked)
    console.print(summary_line(verdicts) + f" (exit {code}"
                  + (", unchecked allowed" if allow_unchecked else "") + ")",
                  highlight=False, markup=False)
    if code:
        raise typer.Exit(code)
