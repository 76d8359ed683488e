"""A normal install: the top-level conf/ ships inside the package, and users add theirs with --config-dir."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra

import torchrl_ere
from torchrl_ere import CONFIG_DIR

REPO = Path(__file__).resolve().parents[1]
#: The repository's configs, relative to conf/: what every install must find.
YAMLS = sorted(p.relative_to(REPO / "conf").as_posix() for p in (REPO / "conf").rglob("*.yaml"))


def visible_configs(config_dir: Path) -> list[str]:
    """The yaml files of ``config_dir`` that Hydra, started on it as the commands start it, offers as
    primary configs or group options (``group/option.yaml``)."""
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        loader = GlobalHydra.instance().config_loader()
        folders = {p.parent.relative_to(config_dir) for p in config_dir.rglob("*.yaml")}
        return sorted((folder / f"{option}.yaml").as_posix() for folder in folders
                      for option in loader.get_group_options("" if folder == Path(".") else folder.as_posix())
                      if (config_dir / folder / f"{option}.yaml").is_file())


def test_a_checkout_reads_its_top_level_conf():
    """Imported from this checkout (editable install, PYTHONPATH), the commands read conf/, the one copy."""
    if Path(torchrl_ere.__file__).resolve().parent != REPO / "torchrl_ere":
        pytest.skip(f"torchrl_ere is imported from {torchrl_ere.__file__}, not from this checkout")
    assert CONFIG_DIR == REPO / "conf" and not (REPO / "torchrl_ere" / "conf").exists()
    assert "config.yaml" in YAMLS and "retrain.yaml" in YAMLS and "experiment/smoke.yaml" in YAMLS
    assert visible_configs(CONFIG_DIR) == YAMLS


@pytest.mark.slow  # builds the wheel; a fresh interpreter imports torch
def test_the_wheel_ships_conf_as_package_data(tmp_path):
    """The wheel holds every conf/ yaml as ``torchrl_ere/conf/...``, and an install of it reads them there
    (a missing package-data rule in setup.py fails this)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "setup.py", "README.md"):
        shutil.copy(REPO / name, src / name)
    for folder in ("torchrl_ere", "conf"):
        shutil.copytree(REPO / folder, src / folder, ignore=shutil.ignore_patterns("__pycache__"))
    res = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
                          "-q", "-w", str(tmp_path / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    (wheel,) = (tmp_path / "dist").glob("torchrl_ere-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        shipped = sorted(n.removeprefix("torchrl_ere/conf/") for n in archive.namelist()
                         if n.startswith("torchrl_ere/conf/"))
        archive.extractall(tmp_path / "site")
    assert shipped == YAMLS
    res = subprocess.run([sys.executable, "-c", "import torchrl_ere; print(torchrl_ere.CONFIG_DIR)"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=180,
                         env={**os.environ, "PYTHONPATH": str(tmp_path / "site"), "MUJOCO_GL": "egl"})
    assert res.returncode == 0, res.stderr[-3000:]
    installed = Path(res.stdout.strip())
    assert installed == tmp_path / "site" / "torchrl_ere" / "conf", res.stdout
    assert visible_configs(installed) == YAMLS


def test_constraints_pin_the_tested_set():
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
