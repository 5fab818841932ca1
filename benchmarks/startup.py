"""Start-up figures of the ``mgmpc`` command line (issue 12, deliverable 7).

For each command: wall and CPU (user + system) time of the whole process (medians of
``--repeat`` runs, interleaved; CPU time is less disturbed by a loaded machine), and the time
spent importing (the sum of the top-level cumulative times of ``python -X importtime``,
which itself adds a little). ``run`` is timed with ``--steps 1``, so it is mostly start-up.

Usage::

    .venv/bin/python benchmarks/startup.py --repeat 5
"""

from __future__ import annotations

import argparse
import re
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
COMMANDS = {
    "mgmpc --help": ["--help"],
    "mgmpc run --help": ["run", "--help"],
    "mgmpc plugins": ["plugins"],
    "mgmpc run examples/robot.toml --steps 1": ["run", str(ROOT / "examples/robot.toml"),
                                                "--steps", "1"],
}
_LINE = re.compile(r"import time:\s+(\d+) \|\s+(\d+) \| (\s*)(\S+)")


# Another source tree (e.g. an export of main, for before/after in one process) is imported in
# place of this one by pointing the editable install's finder at it before mgmpc is imported.
_RUN = """import sys
tree = sys.argv.pop(1)
if tree:
    import glob, importlib, os
    finder = glob.glob(os.path.join(sys.prefix, 'lib', 'python*', 'site-packages',
                                    '__editable___mgmpc_*_finder.py'))[0]
    f = importlib.import_module(os.path.basename(finder)[:-3])
    f.MAPPING.update({k: os.path.join(tree, os.path.basename(v)) for k, v in f.MAPPING.items()})
from mgmpc.cli import main
sys.argv[0] = 'mgmpc'
sys.exit(main())
"""


def _cmd(args: list[str], importtime: bool, tree: str) -> list[str]:
    flags = ["-X", "importtime"] if importtime else []
    return [sys.executable, *flags, "-c", _RUN, tree, *args]


def import_seconds(stderr: str) -> float:
    """Sum of the cumulative times of the top-level imports in ``-X importtime`` output."""
    total = 0
    for line in stderr.splitlines():
        m = _LINE.match(line)
        if m and m.group(3) == "":
            total += int(m.group(2))
    return total / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--tree", action="append", default=[],
                    help="Source tree to time (repeat for before/after, interleaved); default: "
                         "the editable install's.")
    args = ap.parse_args()
    trees = args.tree or [""]
    keys = [(t, c) for c in COMMANDS for t in trees]
    wall: dict[tuple[str, str], list[float]] = {k: [] for k in keys}
    cpu: dict[tuple[str, str], list[float]] = {k: [] for k in keys}
    imp: dict[tuple[str, str], list[float]] = {k: [] for k in keys}
    for _ in range(args.repeat):  # interleaved: each round runs every command on every tree
        for key in keys:
            tree, name = key
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(_cmd(COMMANDS[name], False, tree), cwd=ROOT, capture_output=True,
                           check=False)
            wall[key].append(time.perf_counter() - t0)
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu[key].append(r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime)
            p = subprocess.run(_cmd(COMMANDS[name], True, tree), cwd=ROOT, capture_output=True,
                               text=True, check=False)
            imp[key].append(import_seconds(p.stderr))
    print(f"{'command':42s} {'tree':16s} {'wall':>6s} {'cpu':>6s} {'imports':>7s}  "
          f"(s, medians of {args.repeat})")
    for key in keys:
        tree, name = key
        print(f"{name:42s} {Path(tree).name or 'installed':16s} "
              f"{statistics.median(wall[key]):6.3f} {statistics.median(cpu[key]):6.3f} "
              f"{statistics.median(imp[key]):7.3f}")


if __name__ == "__main__":
    main()
