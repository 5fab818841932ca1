"""``mgmpc run FILE``: closed loop with a progress bar, a summary table, JSON and figures."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from mgmpc.cli import app


def summary_table(summary: dict, title: str) -> Table:
    """The run summary as a rich table."""
    t = Table(title=title, show_header=True)
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_row("MPC steps", str(summary["steps"]))
    stt = summary["steps_to_target"]
    t.add_row("target reached", "yes, at step " + str(stt) if stt is not None else "no")
    t.add_row("closed-loop cost", f"{summary['closed_loop_cost']:.4f}")
    t.add_row("solve time median", f"{summary['solve_time_median_s'] * 1e3:.3f} ms")
    t.add_row("solve time p95", f"{summary['solve_time_p95_s'] * 1e3:.3f} ms")
    t.add_row("solver statuses", ", ".join(f"{k}: {v}" for k, v in summary["statuses"].items()))
    t.add_row("fallbacks to the shifted candidate", str(summary["fallbacks"]))
    if summary.get("failure"):
        t.add_row("stopped", f"infeasible OCP at step {summary['failure']['k']}")
    for stage, v in summary["prediction_violation_per_stage"].items():
        t.add_row(f"largest violation, stage {stage} predictions (its own sets)", f"{v:.2e}")
    for name, v in summary["largest_violation"].items():
        t.add_row(f"largest violation: {name}", f"{v:.2e}")
    return t


@app.command("run")
def run(
    file: Path = typer.Argument(..., help="Problem file (.toml / .yaml)."),
    json_path: Path | None = typer.Option(None, "--json", help="Write the run as JSON here."),
    plot: Path | None = typer.Option(None, "--plot", help="Write PNG figures into this folder."),
    backend: str | None = typer.Option(None, "--backend", help="Override the file's back end."),
    steps: int | None = typer.Option(None, "--steps", min=1, help="Override the simulation length."),
) -> None:
    """Run the closed loop of a problem file."""
    from mgmpc.build import load
    from mgmpc.simulation import simulate

    console = Console()
    built = load(file)
    ctrl = built.controller(backend)
    n = steps if steps is not None else built.spec.simulation.steps
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TimeElapsedColumn(), console=console, transient=True) as prog:
        task = prog.add_task(f"{built.spec.name}: MPC steps", total=n)
        result = simulate(ctrl, built.x0, n, t0=built.spec.simulation.t0, target=built.target,
                          disturbance=built.disturbance(), on_infeasible="stop",
                          on_step=lambda k, r: prog.advance(task))
    summary = result.summary()
    console.print(summary_table(summary, f"{built.spec.name} ({ctrl.backend.name})"))
    if json_path is not None:
        json_path.parent.mkdir(parents=True, exist_ok=True)
        json_path.write_text(json.dumps(result.to_json(), default=_jsonable))
        console.print(f"JSON written to {json_path}")
    if plot is not None:
        from mgmpc.plotting import plot_closed_loop, plot_predictions

        plot.mkdir(parents=True, exist_ok=True)
        f3 = plot_predictions(result, plot / f"{built.spec.name}_predictions.png")
        f4 = plot_closed_loop(result, plot / f"{built.spec.name}_closed_loop.png")
        console.print(f"figures written: {f3}, {f4}")
    if result.failure is not None:
        f = result.failure
        typer.secho(f"the run stopped at step {f['k']} (t = {f['t']:g} s): {f['message']}",
                    fg="red", err=True)
        raise typer.Exit(1)


def _jsonable(o: object) -> object:
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))
