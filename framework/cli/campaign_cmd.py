"""``mgmpc campaign FILE``: many disturbed closed loops on dask.distributed, Parquet rows, a summary."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from mgmpc.cli import EXIT_INTERRUPTED, app, epilog, progress_bar

if TYPE_CHECKING:
    from rich.table import Table


def campaign_table(s: dict[str, Any], title: str) -> Table:
    """The campaign summary (:func:`mgmpc.campaign.summarise`) as a rich table."""
    from rich.markup import escape
    from rich.table import Table

    t = Table(title=escape(title), show_header=True)
    t.add_column("figure")
    t.add_column("value", justify="right")
    t.add_row("runs (ok / stopped / error rows)", f"{s['runs']} ({s['ok']} / {s['stopped']} / {s['errors']})")
    t.add_row("fraction reaching the target", f"{s['target_fraction']:.1%}")
    t.add_row(f"runs with a violation > {s['violation_tolerance']:g}", str(s["runs_violating"]))
    t.add_row("infeasible / stopped steps", str(s["infeasible_steps"]))
    t.add_row("fallbacks to the shifted candidate", str(s["fallbacks"]))
    for k, v in s["solve_time_quantiles_s"].items():
        t.add_row(f"solve time {k}", f"{v * 1e3:.3f} ms")
    for name, v in s["largest_violation"].items():
        t.add_row(f"largest violation: {escape(name)}", f"{v:.2e}")
    if len(s["by_params"]) > 1:
        for k, b in s["by_params"].items():
            t.add_row(f"target fraction at {escape(k)}", f"{b['target_fraction']:.1%} of {b['runs']}")
    for k, n in s["errors_by_type"].items():
        t.add_row(f"error rows: {escape(k)}", str(n))
    return t


@app.command("campaign", epilog=epilog(
    ["mgmpc campaign robot_tube_first --runs 1000 --disturbance vertices --out out/campaign",
     "mgmpc campaign robot_tube_first --runs 200 --disturbance scaled:1.2 --seed 3",
     "mgmpc campaign robot_tube_first --runs 20 --sweep stages[0].model.params.m=0.4:0.6:3",
     "mgmpc campaign robot_tube_first --runs 1000 --scheduler tcp://10.0.0.5:8786",
     "mgmpc campaign robot_tube_first --runs 1000 --out out/campaign --resume"],
    {0: "every run has a row, none of them an error row", 1: "some rows are error rows (their "
     "messages are in the Parquet files)", 2: "unusable input (file, options, --out holding "
     "another campaign)", 130: "interrupted (Ctrl-C): the finished runs are written, --resume "
     "continues"}))
def campaign(
    file: Path = typer.Argument(..., help="Problem file (.toml / .yaml) or an example's name."),
    runs: int = typer.Option(100, "--runs", min=1, help="Closed loops per sweep point."),
    disturbance: str = typer.Option(
        "uniform", "--disturbance",
        help="uniform (in the file's disturbance set D), vertices (a vertex of D every step) or "
             "scaled:FACTOR (uniform in FACTOR x D)."),
    sweep: list[str] = typer.Option(
        [], "--sweep", help="NAME=a:b:n: n values of a key path of the file, e.g. "
                            "stages[0].model.params.m=0.4:0.6:3 (repeat for a grid)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Campaign seed; run i uses SeedSequence(seed, i)."),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="Address of a running dask scheduler (tcp://HOST:8786); "
                                  "default: a local cluster."),
    workers: int = typer.Option(2, "--workers", min=1, help="Worker processes of the local cluster."),
    out: Path = typer.Option(Path("out/campaign"), "--out", help="Directory for the rows."),
    resume: bool = typer.Option(False, "--resume", help="Continue the campaign in --out: skip "
                                                        "the runs that have a row."),
    backend: str | None = typer.Option(None, "--backend", help="Override the file's back end."),
    steps: int | None = typer.Option(None, "--steps", min=1, help="Override the simulation length."),
    plot: Path | None = typer.Option(None, "--plot", help="Write the violation histogram and "
                                     "the success by swept parameter (PNG) into this folder."),
    tol: float = typer.Option(1e-6, "--tol", min=0.0, help="Violations above this are counted."),
    allow_unsafe_options: bool = typer.Option(
        False, "--allow-unsafe-options",
        help="Pass back-end options outside the allow-list to the solver; only for files you trust."),
) -> None:
    """Run many disturbed closed loops of a problem file as tasks on dask.distributed.

    Each run's row is written to OUT/<file>/run-NNNNNN.parquet as soon as it finishes; see
    docs/campaigns.md for the columns.
    """
    from rich.console import Console
    from rich.markup import escape

    from mgmpc.build import load
    from mgmpc.campaign import (
        CampaignSpec,
        campaign_dir,
        parse_sweep,
        read_rows,
        run_campaign,
        summarise,
    )
    from mgmpc.disturbances import disturbance_from_name
    from mgmpc.outputs import check_output_dir

    console = Console()
    check_output_dir(out, "--out")
    if plot is not None:
        check_output_dir(plot, "--plot")
    sweeps = tuple(parse_sweep(s) for s in sweep)
    built = load(file, allow_unsafe=allow_unsafe_options)  # a bad file is exit 2 before any work
    disturbance_from_name(disturbance, [1.0], seed=0)  # a bad name too
    spec = CampaignSpec(str(file), disturbance, backend, steps, allow_unsafe_options, seed, runs,
                        sweeps)
    d = campaign_dir(out, str(file))
    with progress_bar(console) as prog:
        task = prog.add_task(f"{escape(built.spec.name)}: runs", total=None)
        interrupted = False
        try:
            run_campaign(spec, d, resume=resume, scheduler=scheduler, workers=workers,
                         on_plan=lambda n, done: prog.update(task, total=n, completed=done),
                         on_row=lambda row: prog.advance(task))
        except KeyboardInterrupt:
            interrupted = True
    rows = read_rows(d)
    s = summarise(rows, tol)
    console.print(campaign_table(s, f"{built.spec.name}: campaign ({disturbance})"))
    console.print(f"rows written to {d}", markup=False, highlight=False)
    if plot is not None and rows:
        from mgmpc.campaign_plots import plot_campaign

        files = plot_campaign(rows, plot, built.spec.name, tol)
        console.print(f"figures written: {', '.join(map(str, files))}", markup=False, highlight=False)
    if interrupted:
        typer.secho(f"interrupted: {len(rows)} run(s) written; add --resume to continue",
                    fg="yellow", err=True)
        raise typer.Exit(EXIT_INTERRUPTED)
    if s["errors"]:
        raise typer.Exit(1)
