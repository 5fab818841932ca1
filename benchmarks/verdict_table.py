"""The verdict table of every shipped example: `mgmpc check` per example, method and time per obligation.

Run from a checkout::

    .venv/bin/python benchmarks/verdict_table.py            # every example plugin
    .venv/bin/python benchmarks/verdict_table.py robot robot_paper --json out/verdicts.json

Prints one markdown table per example (obligation, status, method, seconds) and a summary table
(example, wall time, CPU time, exit status, recursive-feasibility method). Each example runs in
its own `mgmpc check` process, as a user would run it. On a shared machine compare the CPU times
(the process's user + system time): the wall times follow the load.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mgmpc.registry import registry


def _check(name: str) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "v.json"
        r0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), time.perf_counter()
        exe = str(Path(sys.executable).with_name("mgmpc"))  # the console script beside python
        proc = subprocess.run([exe, "check", name, "--json", str(out)],
                              capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = r1.ru_utime - r0.ru_utime + r1.ru_stime - r0.ru_stime
        data = json.loads(out.read_text()) if out.exists() else {}
    return {"example": name, "exit": proc.returncode, "wall_s": round(wall, 1),
            "cpu_s": round(cpu, 1), "report": data,
            "stderr": proc.stderr[-400:]}


def _verdicts(rep: dict[str, object]) -> list[dict[str, object]]:
    v = rep.get("verdicts", rep) if isinstance(rep, dict) else rep
    return list(v) if isinstance(v, list) else []


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="example names (default: every example plugin)")
    ap.add_argument("--json", type=Path, help="write every report here")
    args = ap.parse_args()
    names = args.names or sorted(registry.names("example"))
    rows = []
    for n in names:
        r = _check(n)
        rows.append(r)
        print(f"\n### {n}: exit {r['exit']}, {r['wall_s']} s ({r['cpu_s']} s CPU)\n")
        print("| obligation | status | method | s |\n|---|---|---|---|")
        for v in _verdicts(r["report"]):  # type: ignore[arg-type]
            method = str(v.get("method", "")).replace("|", "/")
            print(f"| {v.get('obligation')} | {v.get('status')} | {method} | "
                  f"{float(v.get('seconds', v.get('time_s', 0.0)) or 0.0):.2f} |")
        if not _verdicts(r["report"]):  # type: ignore[arg-type]
            print(f"(no verdicts; stderr: {r['stderr']})")
    print("\n| example | wall s | CPU s | exit | recursive-feasibility |\n|---|---|---|---|---|")
    for r in rows:
        rf = next((v for v in _verdicts(r["report"])  # type: ignore[arg-type]
                   if v.get("obligation") == "recursive-feasibility"), {})
        print(f"| {r['example']} | {r['wall_s']} | {r['cpu_s']} | {r['exit']} | {rf.get('status', '-')}: "
              f"{str(rf.get('method', ''))[:90]} |")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
