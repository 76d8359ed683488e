"""A normal install: the configs ship inside the package, and users add theirs with --config-dir."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_ere import CONFIG_DIR

REPO = Path(__file__).resolve().parents[1]


def test_configs_are_package_data():
    assert CONFIG_DIR.parent == Path(__import__("torchrl_ere").__file__).parent
    assert (CONFIG_DIR / "config.yaml").is_file() and (CONFIG_DIR / "experiment" / "smoke.yaml").is_file()
    assert not (REPO / "conf").exists()  # one copy, the packaged one
    pyproject = (REPO / "pyproject.toml").read_text()
    assert 'torchrl_ere = ["conf/**/*.yaml"]' in pyproject
    pins = dict(line.split("==") for line in (REPO / "constraints.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    assert pins["torchrl"] == "0.14.1" and pins["tensordict"] == "0.14.3" and pins["mujoco"] == "4.0.1"


@pytest.mark.slow  # a fresh interpreter imports torch
def test_user_config_dir_from_another_directory(tmp_path):
    (tmp_path / "my_conf" / "experiment").mkdir(parents=True)
    (tmp_path / "my_conf" / "experiment" / "my_run.yaml").write_text(
        "# @package _global_\nexperiment:\n  total_frames: 1234\n")
    res = subprocess.run([sys.executable, "-m", "torchrl_ere.train", "--config-dir", "my_conf", "experiment=my_run",
                          "victim=zero", "--cfg", "job"], cwd=tmp_path, capture_output=True, text=True, timeout=180,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert res.returncode == 0, res.stderr[-2000:]
    assert "total_frames: 1234" in res.stdout and "spec: zero" in res.stdout


def _scripts() -> dict[str, str]:
    """``[project.scripts]`` of pyproject.toml: script name -> ``module:function``."""
    section = (REPO / "pyproject.toml").read_text().split("[project.scripts]")[1].split("\n[")[0]
    return dict(re.findall(r'^(\S+) = "(\S+)"$', section, re.MULTILINE))


def test_every_script_is_declared():
    assert sorted(_scripts()) == ["torchrl_ere-download-zoo", "torchrl_ere-evaluate", "torchrl_ere-match",
                                  "torchrl_ere-report", "torchrl_ere-retrain", "torchrl_ere-train"]


@pytest.mark.slow  # a fresh interpreter per script imports torch
@pytest.mark.parametrize("script", sorted(_scripts()))
def test_every_script_entry_point_starts_from_another_directory(script, tmp_path):
    """What the installed console script runs (its function imported, not ``python -m``, whose module is
    ``__main__``): the Hydra commands must find their packaged configs there too, from any folder."""
    module, function = _scripts()[script].split(":")
    code = (f"import importlib, sys; sys.argv = [{script!r}, '--help']; "
            f"sys.exit(getattr(importlib.import_module({module!r}), {function!r})())")
    installed = shutil.which(script)
    commands = [[sys.executable, "-c", code]] + ([[installed, "--help"]] if installed else [])
    for command in commands:  # the entry point, and the installed script when this install has one on PATH
        res = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=180,
                             env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "MUJOCO_GL": "egl"})
        assert res.returncode == 0 and "Traceback" not in res.stderr, (command, res.stderr[-3000:])
        assert len(res.stdout.splitlines()) > 3 and list(tmp_path.iterdir()) == [], res.stdout[-2000:]
