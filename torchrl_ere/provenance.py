"""Where a result came from: the commit, the command, the machine and the package versions, in one schema.

Every benchmark result and study file carries :func:`provenance`; :func:`write_result` writes a result
with it, atomically. One machine schema (``platform``, ``processor``, ``cpus``, ``python``,
``load_average`` at the time of the call) replaces the spellings the scripts used to invent.

Examples:
    >>> record = provenance(["python", "benchmarks/bench_grid.py"])
    >>> sorted(record)
    ['command', 'commit', 'machine', 'packages', 'time']
    >>> sorted(record["machine"])
    ['cpus', 'load_average', 'platform', 'processor', 'python']
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
#: The packages whose versions decide a result.
PACKAGES = ("torch", "torchrl", "tensordict", "mujoco", "numpy", "hydra-core", "gymnasium", "jax", "mujoco-mjx")


def commit(repo: str | Path = REPO) -> dict[str, Any]:
    """``{"sha": ..., "dirty": ...}`` of the checkout at ``repo`` (``dirty``: tracked files differ from the
    commit); ``sha`` None outside a git checkout (an installed wheel)."""
    def git(*args: str) -> str | None:
        try:
            done = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=30)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    sha = git("rev-parse", "HEAD")
    return {"sha": sha, "dirty": None if sha is None else bool(git("status", "--porcelain", "--untracked-files=no"))}


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages now, rounded: how much else the (shared) machine ran."""
    return [round(x, 2) for x in os.getloadavg()]


def machine() -> dict[str, Any]:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version(), "load_average": load_average()}


def packages() -> dict[str, str]:
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            continue
    return versions


def shown_command(argv: list[str] | None = None) -> str:
    """The command line as a user types it: ``python`` for this interpreter, paths relative to the repository."""
    argv = list(sys.argv if argv is None else argv)
    if argv and argv[0] == sys.executable:
        argv[0] = "python"
    elif argv and argv[0].endswith(".py"):
        path = Path(argv[0]).resolve()
        argv = ["python", str(path.relative_to(REPO)) if path.is_relative_to(REPO) else argv[0], *argv[1:]]
    return " ".join(argv)


def provenance(argv: list[str] | None = None, repo: str | Path = REPO) -> dict[str, Any]:
    """Commit, command line, machine, package versions and time of a result."""
    return {"commit": commit(repo), "command": shown_command(argv), "machine": machine(), "packages": packages(),
            "time": time.strftime("%Y-%m-%d %H:%M:%S %Z")}


def write_json(path: str | Path, doc: Any) -> Path:
    """Write ``doc`` as indented JSON to ``path``, atomically (a temporary file beside it, then a rename): a
    killed run leaves the previous file, never half of one. Returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(doc, indent=1) + "\n")
    os.replace(tmp, path)
    return path


def write_result(path: str | Path, result: dict[str, Any], argv: list[str] | None = None,
                 record: dict[str, Any] | None = None) -> Path:
    """Write ``result`` with its ``provenance`` to ``path`` (:func:`write_json`); the path. ``record``: a
    provenance taken earlier, when the run started (its load average is the start's); default: now, of ``argv``."""
    return write_json(path, {**result, "provenance": provenance(argv) if record is None else record})
