"""The third-party path: a separate distribution (tests/fixtures/mgmpc_zone) installed by pip.

The fixture is copied to a temporary folder, installed with ``pip install --no-deps --target``,
and a fresh interpreter with that folder on ``PYTHONPATH`` must find its plugins through the
entry points only: the model with its distribution and version, and its example problem file by
name, which then runs to its target.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from mgmpc.registry import AUTOLOAD_ENV

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "mgmpc_zone"

PROBE = r"""
import json, numpy as np
from mgmpc.registry import Registry
from mgmpc.build import load
reg = Registry()
info = reg.info("model", "zone-2r2c")
ex = reg.info("example", "zone")
built = load("zone")
model = built.problem.stages[0].model
res = built.simulate()
print(json.dumps({"dist": info.distribution, "version": info.version, "ex_dist": ex.distribution,
                  "linear": bool(model.is_linear), "method": model.parameters["discretisation"]["method"],
                  "A00": float(model.A[0, 0]), "target": res.steps_to_target(),
                  "failure": res.failure is not None, "final": float(res.states[0, -1])}))
"""


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    src = tmp_path_factory.mktemp("src") / "mgmpc_zone"
    shutil.copytree(FIXTURE, src)  # pip builds in the source folder: keep the checkout clean
    target = tmp_path_factory.mktemp("site")
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-build-isolation",
                        "--no-index", "-q", "--target", str(target), str(src)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (target / "mgmpc_zone" / "zone.toml").is_file()  # package data installed
    return target


def _probe(site: Path, **env_extra: str) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if k != AUTOLOAD_ENV}
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env.update(env_extra)
    return subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=300,
                          env=env, cwd=site)


@pytest.mark.slow
def test_installed_distribution_is_found_through_its_entry_points(site: Path) -> None:
    r = _probe(site)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert (out["dist"], out["version"], out["ex_dist"]) == ("mgmpc-zone", "0.2.0", "mgmpc-zone")
    assert out["linear"] and out["method"] == "rk4"  # an affine ODE under RK4 is a LinearModel
    assert 0.5 < out["A00"] < 1.0
    assert not out["failure"] and out["target"] is not None
    assert abs(out["final"] - 21.0) < 0.1


@pytest.mark.slow
def test_autoload_switch_hides_the_third_party_distribution(site: Path) -> None:
    r = _probe(site, **{AUTOLOAD_ENV: "1"})
    assert r.returncode != 0
    assert "zone-2r2c" in r.stderr and "UnknownPluginError" in r.stderr
