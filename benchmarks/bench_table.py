"""The bench table of every shipped example: `mgmpc bench` of MG against its full baseline, per back end.

Run from a checkout::

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_table.py
    .venv/bin/python benchmarks/bench_table.py vehicle quadrotor --backends casadi sqp:daqp:rti \\
        --repeats 3 --json out/bench_table.json

The pairs are the files ``examples/NAME.toml`` that have a baseline ``examples/NAME_full.toml``.
Each (pair, back end) runs in its own `mgmpc bench` process, as a user would run it; a back end
that refuses the problem (exit status 2) is a row with the refusal's reason. Prints one markdown
table (MG and full wall medians, MG/full, the solver's own medians, iterations) and writes every
bench report (or refusal) to ``--json``. The times are medians over ``repeats x steps`` steps,
interleaved MG / full in one process; on a shared machine read the ratios, not the absolute times.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
BACKENDS = ("casadi", "qp:osqp", "qp:daqp", "cvxpy", "sqp:daqp:rti")


def pairs(names: list[str]) -> list[tuple[str, Path, Path]]:
    """``(name, MG file, baseline file)`` for every example with a ``_full`` baseline (or ``names``)."""
    found = sorted(p.stem[: -len("_full")] for p in EXAMPLES.glob("*_full.toml")
                   if (EXAMPLES / f"{p.stem[: -len('_full')]}.toml").is_file())
    chosen = names or found
    missing = [n for n in chosen if n not in found]
    if missing:
        raise SystemExit(f"bench_table: no pair examples/NAME.toml + examples/NAME_full.toml for "
                         f"{missing}; the pairs are {found}.")
    return [(n, EXAMPLES / f"{n}.toml", EXAMPLES / f"{n}_full.toml") for n in chosen]


def bench_one(mg: Path, full: Path, backend: str, repeats: int,
              steps: int | None = None) -> dict[str, Any]:
    """One `mgmpc bench` process; its JSON report, or the refusal (stderr's ``error:`` line)."""
    exe = str(Path(sys.executable).with_name("mgmpc"))  # the console script beside python
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "b.json"
        t0 = time.perf_counter()
        proc = subprocess.run([exe, "bench", str(mg), "--baseline", str(full), "--backend", backend,
                               "--repeats", str(repeats), "--json", str(out)]
                              + ([] if steps is None else ["--steps", str(steps)]),
                              capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        report = json.loads(out.read_text()) if out.exists() and proc.returncode == 0 else None
    lines = [ln.strip() for ln in proc.stderr.splitlines() if ln.strip()]
    reason = next((ln for ln in reversed(lines) if ln.startswith("error:")), lines[-1] if lines else "")
    return {"backend": backend, "exit": proc.returncode, "process_s": round(wall, 1),
            "report": report, "refusal": None if report else reason.removeprefix("error: ")}


def _row(name: str, r: dict[str, Any]) -> str:
    if r["report"] is None:
        return f"| {name} | {r['backend']} | skipped (exit {r['exit']}): {r['refusal']} |||||||"
    res = r["report"]["results"][0]
    m, f, q = res["multi_granularity"], res["baseline"], res["ratios"]
    ok = min(m["success_fraction"], f["success_fraction"])
    return (f"| {name} | {r['backend']} | {1e3 * m['wall_median_s']:.2f} | "
            f"{1e3 * f['wall_median_s']:.2f} | **{q['wall_median_s']:.2f}** | "
            f"{1e3 * m['solver_median_s']:.2f} / {1e3 * f['solver_median_s']:.2f} | "
            f"{q['solver_median_s']:.2f} | {m['iterations_median']:g} / {f['iterations_median']:g} | "
            f"{m['variables']} / {f['variables']} | {ok:.2f} |")


HEADER = ("| example | back end | MG ms | full ms | MG/full wall | solver ms MG / full | "
          "MG/full solver | iterations MG / full | variables MG / full | success |\n"
          "|---|---|---|---|---|---|---|---|---|---|")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="pairs by MG name (default: every NAME with NAME_full)")
    ap.add_argument("--backends", nargs="*", default=list(BACKENDS))
    ap.add_argument("--repeats", type=int, default=3, help="closed loops per controller")
    ap.add_argument("--steps", type=int, help="closed-loop length (default: each MG file's)")
    ap.add_argument("--json", type=Path, help="write every report here")
    ap.add_argument("--markdown", type=Path, help="write the table here too")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    lines = [HEADER]
    print(HEADER, flush=True)
    for name, mg, full in pairs(args.names):
        for backend in args.backends:
            r = bench_one(mg, full, backend, args.repeats, args.steps)
            rows.append({"example": name, **r})
            lines.append(_row(name, r))
            print(lines[-1], flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1, default=str))
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
