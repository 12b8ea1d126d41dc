"""A plain `pip install .`: the wheel holds one top-level package, ``swarm``, and a fresh
virtualenv with only that wheel runs `swarm sim` and a real `swarm up` (robots started by
the forkserver from the installed files).

The wheel is built offline from a copy of the source (--no-build-isolation: the suite's
setuptools). The fresh venv reaches swarm's dependencies (numpy, zenoh, ...) through a
plain path line to the running venv's site-packages, which does not run that venv's .pth
files: the running venv's editable swarm is invisible there, so what imports is the wheel.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from tests.e2e.conftest import Swarm, fresh_venv

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]
SOURCE = ("pyproject.toml", "README.md", "robot", "environment", "orchestrator")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in SOURCE:
        copy = shutil.copytree if (ROOT / name).is_dir() else shutil.copy
        copy(ROOT / name, src / name)
    flags = ["--no-deps", "--no-index", "--no-build-isolation", "-q", "-w", str(tmp), str(src)]
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", *flags], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    (found,) = tmp.glob("*.whl")
    return found


def test_the_wheel_installs_one_top_level_package_holding_every_module(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if ".dist-info/" not in n}
    assert top == {"swarm"}
    assert wheel.name.startswith("swarm_task_selection-")
    shipped = {n for n in names if n.endswith(".py")}
    for folder in ("robot", "environment", "orchestrator"):
        for path in (ROOT / folder).rglob("*.py"):
            assert f"swarm/{path.relative_to(ROOT).as_posix()}" in shipped, path


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory) -> Path:
    """A fresh venv with the wheel installed (no dependencies of its own); its root."""
    root = tmp_path_factory.mktemp("wheel-venv")
    python = fresh_venv(root, sysconfig.get_paths()["purelib"], its_pth_files=False)
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q"]
    done = subprocess.run(
        [*pip, "--no-deps", "--no-index", str(wheel)], capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return root


def test_the_installed_wheel_imports_from_its_own_site_packages(installed):
    code = "import swarm.robot, swarm.environment.hub.node as n, swarm.orchestrator.cli as c; "
    code += "print(swarm.robot.__file__); print(n.__file__); print(c.__file__)"
    done = subprocess.run(
        [installed / "bin" / "python", "-c", code], capture_output=True, text=True, cwd="/"
    )
    assert done.returncode == 0, done.stderr
    for line in done.stdout.split():
        assert Path(line).is_relative_to(installed), line
    bare = "import importlib.util as u; print([m for m in ('robot', 'environment', 'orchestrator') if u.find_spec(m)])"  # fmt: skip
    done = subprocess.run([installed / "bin" / "python", "-c", bare], capture_output=True, text=True, cwd="/")  # fmt: skip
    assert done.stdout.strip() == "[]", "the install put a bare top-level package in place"


def test_the_installed_swarm_command_runs_sim_and_up(installed, tmp_path):
    s = Swarm(tmp_path)
    s.command = [str(installed / "bin" / "swarm")]
    try:
        done = s.run("sim", "--robots", "5", "--runs", "3", "--loads", "20,10", "--json")
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout)["runs"] == 3
        summary = s.up_json("--robots", "4", "--lockstep", "--loads", "12,8", "--seed", "2")
        assert summary["cleared"] and summary["alive"] == 4
    finally:
        s.kill_all()
