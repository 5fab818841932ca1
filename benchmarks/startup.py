"""Start-up figures of the ``mgmpc`` command line (issue 12, deliverable 7).

For each command, medians of ``--repeat`` interleaved runs (every command on every tree in each
round) of:

* ``wall``, ``cpu``: wall and CPU (user + system) time of the whole process (CPU time is less
  disturbed than wall time by a loaded machine);
* ``imp cpu``: CPU time of a fresh interpreter that only imports, in the same order, every module
  the command had loaded when it ended: its imports without its work;
* ``importtime``: the sum of the top-level cumulative times of ``python -X importtime`` (wall
  time, and the flag itself adds a little).

``run`` is timed with ``--steps 1``, so the rest of its time is loading the file (sets, the
consistency computation) and one solve.

Usage::

    .venv/bin/python benchmarks/startup.py --repeat 5
    .venv/bin/python benchmarks/startup.py --repeat 5 --tree /tmp/main-export --tree .
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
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
_TREE = """import sys
tree = sys.argv.pop(1)
if tree:
    import glob, importlib, os
    finder = glob.glob(os.path.join(sys.prefix, 'lib', 'python*', 'site-packages',
                                    '__editable___mgmpc_*_finder.py'))[0]
    f = importlib.import_module(os.path.basename(finder)[:-3])
    f.MAPPING.update({k: os.path.join(tree, os.path.basename(v)) for k, v in f.MAPPING.items()})
"""
_RUN = _TREE + """
import json, os
from mgmpc.cli import main
sys.argv[0] = 'mgmpc'
try:
    main()
finally:
    if os.environ.get('STARTUP_MODULES'):
        with open(os.environ['STARTUP_MODULES'], 'w') as fh:
            json.dump(list(sys.modules), fh)
"""
_IMPORT = _TREE + """
import importlib, json
for name in json.load(open(sys.argv[1])):
    try:
        importlib.import_module(name)
    except Exception:
        pass
"""


def _python(code: str, tree: str, args: list[str], importtime: bool = False) -> list[str]:
    return [sys.executable, *(["-X", "importtime"] if importtime else []), "-c", code, tree, *args]


def _timed(cmd: list[str], **env: str) -> tuple[float, float, subprocess.CompletedProcess[str]]:
    """Wall and CPU seconds of one child process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, check=False,
                       env={**os.environ, **env})
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, r1.ru_utime + r1.ru_stime - r0.ru_utime - r0.ru_stime, p


def import_seconds(stderr: str) -> float:
    """Sum of the cumulative times of the top-level imports in ``-X importtime`` output."""
    return sum(int(m.group(2)) for m in map(_LINE.match, stderr.splitlines())
               if m and m.group(3) == "") / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--tree", action="append", default=[],
                    help="Source tree to time (repeat for before/after, interleaved); default: "
                         "the editable install's.")
    args = ap.parse_args()
    trees = [str(Path(t).resolve()) for t in args.tree] or [""]
    keys = [(t, c) for c in COMMANDS for t in trees]
    figs: dict[tuple[str, str], dict[str, list[float]]] = {
        k: {"wall": [], "cpu": [], "imp cpu": [], "importtime": []} for k in keys}
    with tempfile.TemporaryDirectory() as tmp:
        mods = {}
        for k, (tree, name) in enumerate(keys):  # what each command loads
            mods[(tree, name)] = f"{tmp}/modules-{k}.json"
            _timed(_python(_RUN, tree, COMMANDS[name]), STARTUP_MODULES=mods[(tree, name)])
        for _ in range(args.repeat):
            for key in keys:
                tree, name = key
                f = figs[key]
                wall, cpu, _ = _timed(_python(_RUN, tree, COMMANDS[name]))
                f["wall"].append(wall)
                f["cpu"].append(cpu)
                f["imp cpu"].append(_timed(_python(_IMPORT, tree, [mods[key]]))[1])
                p = _timed(_python(_RUN, tree, COMMANDS[name], importtime=True))[2]
                f["importtime"].append(import_seconds(p.stderr))
    cols = list(figs[keys[0]])
    print(f"{'command':42s} {'tree':12s} " + " ".join(f"{c:>10s}" for c in cols)
          + f"   (s, medians of {args.repeat})")
    for key in keys:
        tree, name = key
        print(f"{name:42s} {Path(tree).name or 'installed':12s} "
              + " ".join(f"{statistics.median(figs[key][c]):10.3f}" for c in cols))


if __name__ == "__main__":
    main()
