"""The wheel holds every package folder of the customer's layout, under the mgmpc names."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _package_dirs(folder: str, prefix: str) -> set[str]:
    base = ROOT / folder
    return {
        "/".join([prefix, *p.parent.relative_to(base).parts])
        for p in base.rglob("__init__.py")
        if ".venv" not in p.parts
    }


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(out), str(ROOT)],
        capture_output=True, text=True, timeout=300,
    )
    assert r.returncode == 0, r.stderr
    (whl,) = out.glob("mgmpc-*.whl")
    return whl


@pytest.mark.slow
def test_wheel_contains_every_package_folder(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    folders = {n.rsplit("/", 1)[0] for n in names if n.endswith("__init__.py")}
    expected = (_package_dirs("framework", "mgmpc") | _package_dirs("plugins", "mgmpc/plugins")
                | _package_dirs("proofs", "mgmpc/proofs") | _package_dirs("examples", "mgmpc/examples"))
    assert {"mgmpc", "mgmpc/plugins", "mgmpc/proofs", "mgmpc/plugins/robot"} <= expected
    assert expected <= folders, expected - folders
    # modules, not only packages
    assert "mgmpc/transcription.py" in names and "mgmpc/plugins/robot/models.py" in names
    # the example problem files ship as package data (plugin kind 'example')
    tomls = {p.relative_to(ROOT / "examples").as_posix() for p in (ROOT / "examples").rglob("*.toml")}
    assert tomls and {f"mgmpc/examples/{t}" for t in tomls} <= set(names)
    assert not any(n.startswith(("framework/", "plugins/", "proofs/", "tests/", "examples/"))
                   for n in names)


@pytest.mark.slow
def test_wheel_declares_entry_points_and_console_script(wheel: Path) -> None:
    zf = zipfile.ZipFile(wheel)
    ep = next(n for n in zf.namelist() if n.endswith("entry_points.txt"))
    text = zf.read(ep).decode()
    assert "[mgmpc.plugins]" in text and "model.robot-detailed" in text
    assert "[console_scripts]" in text and "mgmpc = mgmpc.cli:main" in text


def test_installed_imports() -> None:
    import mgmpc
    import mgmpc.plugins
    import mgmpc.proofs

    assert Path(mgmpc.__file__).parent.name == "framework"
    assert Path(mgmpc.plugins.__file__).parent.name == "plugins"
    assert Path(mgmpc.proofs.__file__).parent.name == "proofs"
