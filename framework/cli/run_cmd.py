"""``mgmpc run FILE``: closed loop with a progress bar, a summary table, JSON and figures."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import typer

from mgmpc.cli import EXIT_INTERRUPTED, app, epilog, progress_bar

if TYPE_CHECKING:
    from rich.table import Table


def summary_table(summary: dict, title: str) -> Table:
    """The run summary as a rich table (names from the file are shown literally, not as markup)."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape(title), show_header=True)
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_row("MPC steps", str(summary["steps"]))
    stt = summary["steps_to_target"]
    t.add_row("target reached", "yes, at step " + str(stt) if stt is not None else "no")
    t.add_row("closed-loop cost", f"{summary['closed_loop_cost']:.4f}")
    t.add_row("solve time median", f"{summary['solve_time_median_s'] * 1e3:.3f} ms")
    t.add_row("solve time p95", f"{summary['solve_time_p95_s'] * 1e3:.3f} ms")
    t.add_row("solver statuses", ", ".join(f"{k}: {v}" for k, v in summary["statuses"].items()))
    t.add_row("applied", ", ".join(f"{k}: {v}" for k, v in summary["outcomes"].items()) or "-")
    t.add_row("solver answers rejected (status or verification)", str(summary["rejected_answers"]))
    t.add_row("fallbacks to the shifted candidate", str(summary["fallbacks"]))
    if summary.get("failure"):
        t.add_row("stopped", f"infeasible OCP at step {summary['failure']['k']}")
    for stage, v in summary["prediction_violation_per_stage"].items():
        t.add_row(f"largest violation, stage {stage} predictions (its own sets)", f"{v:.2e}")
    for name, v in summary["largest_violation"].items():
        t.add_row(f"largest violation: {escape(name)}", f"{v:.2e}")
    return t


@app.command("run", epilog=epilog(
    ["mgmpc run robot", "mgmpc run examples/robot.toml --json out/robot.json --plot out/",
     "mgmpc run my_problem.yaml --backend qp:daqp --steps 100"],
    {0: "the run finished", 1: "a step had no input the controller stands behind (infeasible, "
     "failed solvers, input outside U): the steps done are kept", 2: "unusable input (file, "
     "options, initial state)", 130: "interrupted (Ctrl-C): the steps done are written"}))
def run(
    file: Path = typer.Argument(..., help="Problem file (.toml / .yaml)."),
    json_path: Path | None = typer.Option(None, "--json", help="Write the run as JSON here."),
    plot: Path | None = typer.Option(None, "--plot", help="Write PNG figures into this folder."),
    backend: str | None = typer.Option(None, "--backend", help="Override the file's back end."),
    steps: int | None = typer.Option(None, "--steps", min=1, help="Override the simulation length."),
    allow_unsafe_options: bool = typer.Option(
        False, "--allow-unsafe-options",
        help="Pass back-end options outside the allow-list (files, code loading) to the solver; "
             "only for problem files you trust."),
) -> None:
    """Run the closed loop of a problem file.

    Ctrl-C stops the loop: the summary and the JSON of the steps done so far are written (marked
    "interrupted": true) and the exit status is 130.
    """
    from rich.console import Console
    from rich.markup import escape

    from mgmpc.build import load
    from mgmpc.errors import ControlStepError, InitialStateError
    from mgmpc.outputs import check_output_dir, check_output_file, write_json
    from mgmpc.simulation import simulate

    console = Console()
    # output locations first: a bad one is an error before any work
    if json_path is not None:
        check_output_file(json_path, "--json")
    if plot is not None:
        check_output_dir(plot, "--plot")
    built = load(file, allow_unsafe=allow_unsafe_options)
    ctrl = built.controller(backend)
    n = steps if steps is not None else built.spec.simulation.steps
    with progress_bar(console) as prog:
        task = prog.add_task(f"{escape(built.spec.name)}: MPC steps", total=n)
        try:
            result = simulate(ctrl, built.x0, n, t0=built.spec.simulation.t0,
                              target=built.target, disturbance=built.disturbance(),
                              on_infeasible="stop", on_interrupt="stop",
                              on_step=lambda k, r: prog.advance(task))
        except ControlStepError as exc:
            if isinstance(exc, InitialStateError):
                raise  # unusable input: exit 2
            prog.stop()
            typer.secho(f"the run stopped at its first step ({type(exc).__name__}): {exc}",
                        fg="red", err=True)
            raise typer.Exit(1) from None
    summary = result.summary()
    if json_path is not None:  # first: a second Ctrl-C during the figures loses nothing
        write_json(json_path, result.to_json())
    console.print(summary_table(summary, f"{built.spec.name} ({ctrl.backend.name})"))
    if json_path is not None:
        console.print(f"JSON written to {json_path}", markup=False, highlight=False)
    if result.interrupted:
        typer.secho(f"interrupted after {len(result.steps)} of {n} steps"
                    + (f"; the partial run is in {json_path}" if json_path is not None else ""),
                    fg="yellow", err=True)
        raise typer.Exit(EXIT_INTERRUPTED)
    if plot is not None and result.steps:
        from mgmpc.plotting import figure_paths, plot_closed_loop, plot_predictions

        p3, p4 = figure_paths(plot, built.spec.name)
        f3 = plot_predictions(result, p3)
        f4 = plot_closed_loop(result, p4)
        console.print(f"figures written: {f3}, {f4}", markup=False, highlight=False)
    if result.failure is not None:
        f = result.failure
        typer.secho(f"the run stopped at step {f['k']} (t = {f['t']:g} s): {f['message']}",
                    fg="red", err=True)
        raise typer.Exit(1)
