"""Running another checkout of swarm (a benchmark's baseline) beside this one.

Since the one import namespace, the folders ``robot/``, ``environment/`` and
``orchestrator/`` import as ``swarm.robot``, ... only when installed; a checkout that is
not installed gets a small namespace directory of symlinks (``<tmp>/swarm/robot`` ->
``<root>/robot``, ...) put first on PYTHONPATH, ahead of the editable install's finder.
A checkout from before the namespace imports its folders by their bare names from its
root. Standard library only.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import os
import shutil
import subprocess
import sys
import tempfile

FOLDERS = ("robot", "environment", "orchestrator")


def namespaced(root: str) -> bool:
    """Whether the checkout at ``root`` imports as ``swarm.*`` (its pyproject maps it)."""
    try:
        with open(os.path.join(root, "pyproject.toml")) as f:
            return '"swarm.robot" = "robot"' in f.read()
    except OSError:
        return False


@functools.cache
def pythonpath(root: str) -> str:
    """PYTHONPATH under which a fresh interpreter imports the checkout at ``root``."""
    root = os.path.abspath(root)
    if not namespaced(root):
        return root
    shim = tempfile.mkdtemp(prefix="swarm-tree-")
    os.mkdir(os.path.join(shim, "swarm"))
    for folder in FOLDERS:
        os.symlink(os.path.join(root, folder), os.path.join(shim, "swarm", folder))
    return os.pathsep.join((shim, root))


def import_from(root: str, new: str, old: str):
    """Module ``new`` (its swarm.* name) of the checkout at ``root``, or ``old`` (its name
    before the namespace) in a checkout from before it."""
    return importlib.import_module(new if namespaced(root) else old)


def swarm_command() -> list[str]:
    """The ``swarm`` command installed beside this Python (what a user runs), else
    ``python -m swarm.orchestrator.cli``: this tree's, when it is the one installed."""
    found = shutil.which("swarm", path=os.path.dirname(sys.executable))
    return [found] if found else [sys.executable, "-m", "swarm.orchestrator.cli"]


def cli_module(root: str) -> str:
    """The module that is the `swarm` command in the checkout at ``root``."""
    return "swarm.orchestrator.cli" if namespaced(root) else "orchestrator.cli"


@contextlib.contextmanager
def checkout(repo: str, revision: str):
    """A temporary git worktree of ``revision`` of ``repo`` (detached), removed afterwards:
    a benchmark's baseline side."""
    path = tempfile.mkdtemp(prefix="swarm-baseline-")
    os.rmdir(path)  # git creates it
    subprocess.run(
        ["git", "-C", repo, "worktree", "add", "--detach", path, revision],
        check=True,
        capture_output=True,
    )
    try:
        yield path
    finally:
        subprocess.run(
            ["git", "-C", repo, "worktree", "remove", "--force", path],
            check=False,
            capture_output=True,
        )


def alternate(repo: str, baseline: str | None, repeat: int, run) -> dict[str, list]:
    """``run(name, root)`` for each side, the sides alternating ``repeat`` times: "after"
    (the tree at ``repo``) and, unless ``baseline`` is None, "before" (a checkout of that
    revision, removed afterwards). Each side's results, in order."""
    sides = {"after": repo}
    with contextlib.ExitStack() as stack:
        if baseline is not None:
            sides["before"] = stack.enter_context(checkout(repo, baseline))
        samples: dict[str, list] = {name: [] for name in sides}
        for _ in range(repeat):
            for name, root in sides.items():
                samples[name].append(run(name, root))
    return samples
