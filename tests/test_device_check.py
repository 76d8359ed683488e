"""The GPU device check (benchmarks/device): what it installs covers the project's needs, the imports stage
names what is missing, and the outcome stage's episode cap (CI runs the whole check in a bare venv:
benchmarks/device/ci_bare.sh)."""

from __future__ import annotations

import importlib.util
import json
import re
import tomllib
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
DEVICE = REPO / "benchmarks" / "device"


def _pins(lines) -> dict[str, str]:
    """``name -> specifier`` of requirement lines (names normalised, comments skipped)."""
    out = {}
    for line in lines:
        line = line.split("#")[0].strip()
        if line:
            name, spec = re.match(r"([A-Za-z0-9_.-]+)(.*)", line).groups()
            out[re.sub(r"[-_.]+", "-", name).lower()] = spec.strip()
    return out


def bench():
    spec = importlib.util.spec_from_file_location("bench_mjx", DEVICE / "bench_mjx.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_requirements_cover_the_project_at_its_tested_versions():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    needed = _pins(project["dependencies"] + project["optional-dependencies"]["mjx"])
    wanted = _pins((DEVICE / "requirements.txt").read_text().splitlines())
    tested = _pins((REPO / "constraints.txt").read_text().splitlines())
    # the machine has torch, JAX and numpy; mujoco-core holds the whole mujoco module
    assert set(needed) - {"torch", "jax", "numpy", "mujoco"} <= set(wanted) and "mujoco-core" in wanted
    for name, spec in wanted.items():
        if name in tested:
            assert spec == tested[name], (name, spec, tested[name])
    assert wanted["mujoco-core"] == wanted["mujoco-mjx"]  # mujoco-mjx needs MuJoCo of its own version


def test_imports_stage_names_what_is_missing(monkeypatch, capsys):
    module = bench()
    monkeypatch.setattr(module, "MODULES", ("json", "torchrl_ere_no_such_module"))
    with pytest.raises(SystemExit, match="1"):
        module.imports()
    line = json.loads(capsys.readouterr().out)
    assert line["stage"] == "imports" and line["missing"] == ["torchrl_ere_no_such_module"]
    assert list(line["failed"]) == ["torchrl_ere_no_such_module"]
    monkeypatch.setattr(module, "MODULES", ("json",))
    module.imports()
    assert json.loads(capsys.readouterr().out)["failed"] == {}


@pytest.mark.zoo
def test_outcomes_cut_after_max_steps(zoo_dir, monkeypatch, capsys):
    monkeypatch.setenv("TORCHRL_ERE_ZOO", str(zoo_dir))
    bench().outcomes("SumoAnts", 2, "mujoco", 3)
    line = json.loads(capsys.readouterr().out)
    assert (line["steps"], line["unfinished"], line["ties"], line["agent0_wins"]) == (3, 1.0, 0.0, 0.0)
