"""``mgmpc bench FILE --baseline FILE2``: multi-granularity vs baseline, interleaved, per back end."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer

from mgmpc.cli import app, epilog, progress_bar
from mgmpc.errors import ConfigError

if TYPE_CHECKING:
    from rich.table import Table


def _ms(x: float) -> str:
    return f"{x * 1e3:.3f}"


def bench_table(results: list[dict[str, Any]], title: str) -> Table:
    """One row per back end and controller, plus the ratio row."""
    from rich.table import Table

    t = Table(title=title, show_header=True, caption="times in ms; ovh = (wall - solver) / wall")
    for col, just in [("back end", "left"), ("controller", "left"), ("vars", "right"),
                      ("rows", "right"), ("wall med", "right"), ("wall p95", "right"),
                      ("solver med", "right"), ("ovh", "right"), ("iter", "right"),
                      ("ok", "right")]:
        t.add_column(col, justify=just)  # type: ignore[arg-type]
    for r in results:
        rows = [(r[k], label) for k, label in (("multi_granularity", "MG"),
                                                ("baseline", "baseline"))]
        ref = r.get("reference")
        if ref is not None:
            rows += [(ref["multi_granularity"], "MG reference"),
                     (ref["baseline"], "baseline reference")]
        for s, label in rows:
            t.add_row(r["backend"], label, str(s["variables"]), str(s["constraints"]),
                      _ms(s["wall_median_s"]), _ms(s["wall_p95_s"]), _ms(s["solver_median_s"]),
                      f"{s['overhead_fraction']:.0%}", f"{s['iterations_median']:g}",
                      f"{s['success_fraction']:.0%}")
        ratios = [(r["ratios"], "MG/baseline")]
        if ref is not None:
            ratios += [(r["reference_ratios"]["multi_granularity"], "MG/reference"),
                       (r["reference_ratios"]["baseline"], "baseline/reference")]
        for k, (q, label) in enumerate(ratios):
            t.add_row(r["backend"], f"[bold]{label}", f"{q['variables']:.2f}",
                      f"{q['constraints']:.2f}", f"[bold]{q['wall_median_s']:.2f}",
                      f"{q['wall_p95_s']:.2f}", f"{q['solver_median_s']:.2f}", "",
                      f"{q['iterations_median']:.2f}", "", end_section=k == len(ratios) - 1)
    return t


def _parse_sweep(text: str | None) -> list[int] | None:
    if text is None:
        return None
    key, _, values = text.partition("=")
    try:
        kfs = [int(v) for v in values.split(",") if v.strip()]
    except ValueError:
        kfs = []
    if key.strip() != "kf" or not kfs:
        raise ConfigError(f"--sweep {text!r}: expected kf=N1,N2,... with whole numbers, "
                          f"e.g. --sweep kf=20,50,100,200.")
    return kfs


@app.command("bench", epilog=epilog(
    ["mgmpc bench examples/robot.toml --baseline examples/robot_full.toml",
     "mgmpc bench robot --baseline robot_full --backend qp:daqp --backend casadi --json out/b.json"],
    {0: "benchmark done", 2: "unusable input"}))
def bench_command(
    file: Path = typer.Argument(..., help="Multi-granularity problem file."),
    baseline: Path = typer.Option(..., "--baseline", help="Baseline problem file (full MPC)."),
    backend: list[str] = typer.Option(  # noqa: B008
        ["casadi", "qp"], "--backend",
        help="Back end, NAME or NAME:SOLVER (e.g. qp:osqp); repeat the option for several."),
    repeats: int = typer.Option(3, "--repeats", min=1, help="Closed loops per controller."),
    steps: int | None = typer.Option(None, "--steps", help="Override the closed-loop length."),
    json_path: Path | None = typer.Option(None, "--json", help="Write the results as JSON here."),
    sweep: str | None = typer.Option(None, "--sweep",
                                     help="Total horizons, e.g. kf=20,50,100,200."),
    reference: Path | None = typer.Option(
        None, "--reference",
        help="Python file defining reference(built) -> controller (e.g. a hand-written MPC of "
             "the same OCP), run interleaved; ratios framework / reference."),
) -> None:
    """Benchmark FILE against --baseline in one process, interleaved step by step."""
    from rich.console import Console

    from mgmpc.bench import bench
    from mgmpc.build import load
    from mgmpc.outputs import check_output_file, write_json

    console = Console(width=max(Console().width, 110))
    kfs = _parse_sweep(sweep)
    if json_path is not None:  # before any work
        check_output_file(json_path, "--json")
    n = steps or load(file).spec.simulation.steps
    total = n * repeats * len(backend) * (1 + len(kfs or []))
    with progress_bar(console) as prog:
        task = prog.add_task("bench: MPC step pairs", total=total)
        out = bench(file, baseline, backends=backend, repeats=repeats, steps=steps, sweep=kfs,
                    on_step=lambda k: prog.advance(task, k), reference=reference)
    console.print(bench_table(out["results"], f"{file.name} vs {baseline.name} "
                                              f"({repeats} x {out['steps']} steps)"))
    for row in out.get("sweep", []):
        console.print(bench_table(row["results"], f"sweep: kf = {row['kf']}"))
    if json_path is not None:
        write_json(json_path, out, indent=2)
        console.print(f"JSON written to {json_path}", markup=False, highlight=False)
