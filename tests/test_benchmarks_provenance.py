"""Every benchmark result says where it came from: each script under benchmarks/ writes its JSON through
``torchrl_ere.provenance`` (commit, command line, one machine schema, package versions), imports as a module of
the ``benchmarks`` package, and a real run of a cheap one records this checkout's commit."""

from __future__ import annotations

import ast
import importlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_ere import provenance as prov

REPO = Path(__file__).resolve().parents[1]
SCRIPTS = sorted((REPO / "benchmarks").glob("bench_*.py"))  # benchmarks/device/ has an owner of its own
OLD_SPELLINGS = re.compile(r"cpu_count\"|loadavg|load_avg|load_before|load_after|load_average_1min|load_average_before")


def called_name(node: ast.Call) -> str:
    """``json.dumps`` for ``json.dumps(...)``, ``write_text`` for ``(a / b).write_text(...)``."""
    func, parts = node.func, []
    while isinstance(func, ast.Attribute):
        parts.insert(0, func.attr)
        func = func.value
    return ".".join([func.id, *parts]) if isinstance(func, ast.Name) else ".".join(parts)


def calls(tree: ast.AST) -> set[str]:
    """What a module calls, by name and by last name (``os.getloadavg`` and ``getloadavg``)."""
    names = {called_name(node) for node in ast.walk(tree) if isinstance(node, ast.Call)}
    return names | {name.rsplit(".", 1)[-1] for name in names}


def raw_json_writes(tree: ast.AST) -> list[int]:
    """Lines that write JSON past ``torchrl_ere.provenance``: ``json.dump(...)``, ``x.write_text(json.dumps(...))``."""
    return [node.lineno for node in ast.walk(tree) if isinstance(node, ast.Call) and (
        called_name(node) == "json.dump" or called_name(node).endswith("write_text") and any(
            isinstance(a, ast.Call) and called_name(a) == "json.dumps" for arg in node.args for a in ast.walk(arg)))]


def test_the_scripts_are_found():
    assert {"bench_batched.py", "bench_necsa.py", "bench_study.py"} <= {s.name for s in SCRIPTS}


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda s: s.stem)
def test_every_result_is_written_with_its_provenance(script):
    source = script.read_text()
    tree = ast.parse(source)
    called = calls(tree)
    assert called & {"write_result", "started", "provenance"}, f"{script.name} records no provenance"
    if "write_result" not in called:  # a file merged over runs embeds each run's provenance
        assert called & {"started", "provenance"}, f"{script.name} writes with write_json but takes no provenance"
    assert called & {"write_result", "write_json"}, f"{script.name} writes no result through torchrl_ere.provenance"
    assert not raw_json_writes(tree), f"{script.name}: JSON written directly at lines {raw_json_writes(tree)}"
    own_machine = sorted(c for c in called if c.startswith("platform.") or c == "os.getloadavg")
    assert not own_machine, f"{script.name} describes the machine itself ({own_machine}), not with provenance's"
    assert not OLD_SPELLINGS.search(source), f"{script.name}: {OLD_SPELLINGS.search(source).group()}"


@pytest.mark.parametrize("script", SCRIPTS, ids=lambda s: s.stem)
def test_every_script_imports_as_a_module_of_the_package(script):
    module = importlib.import_module(f"benchmarks.{script.stem}")
    assert callable(module.main)


def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t", *args],
                          check=True, capture_output=True, text=True).stdout.strip()


def test_commit_and_dirty_flag_of_a_checkout(tmp_path):
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.txt").write_text("1\n")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-q", "-m", "one")
    sha = _git(tmp_path, "rev-parse", "HEAD")
    assert prov.commit(tmp_path) == {"sha": sha, "dirty": False}
    (tmp_path / "new.txt").write_text("untracked\n")  # untracked files do not make it dirty
    assert prov.commit(tmp_path) == {"sha": sha, "dirty": False}
    (tmp_path / "a.txt").write_text("2\n")
    assert prov.commit(tmp_path) == {"sha": sha, "dirty": True}


def test_outside_a_checkout_the_commit_is_unknown(tmp_path, monkeypatch):
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path.parent))  # no checkout above tmp_path counts
    assert prov.commit(tmp_path) == {"sha": None, "dirty": None}
    assert prov.provenance(["x.py"], repo=tmp_path)["commit"]["sha"] is None


def test_command_as_typed():
    assert prov.shown_command([sys.executable, "-m", "benchmarks.bench_grid", "--quick"]) == \
        "python -m benchmarks.bench_grid --quick"
    assert prov.shown_command([str(REPO / "benchmarks" / "bench_ere.py"), "--k", "3"]) == \
        "python benchmarks/bench_ere.py --k 3"


def test_write_result_is_atomic_and_keeps_a_provenance_taken_at_the_start(tmp_path):
    start = prov.provenance(["bench.py", "--a"])
    path = prov.write_result(tmp_path / "sub" / "r.json", {"x": 1}, record=start)
    assert json.loads(path.read_text()) == {"x": 1, "provenance": start}
    assert [p.name for p in path.parent.iterdir()] == ["r.json"]  # no temporary file left
    now = json.loads(prov.write_result(path, {"x": 2}, ["bench.py", "--b"]).read_text())["provenance"]
    assert now["command"] == "python bench.py --b" and len(now["machine"]["load_average"]) == 3


@pytest.mark.slow
def test_a_real_run_records_the_checkout_it_ran_from(tmp_path):
    """bench_necsa at toy sizes (seconds), run as documented from another folder, without PYTHONPATH."""
    out = tmp_path / "necsa.json"
    args = ["--envs", "2", "--horizon", "64", "--episode-len", "16", "--obs-dim", "8", "--warmup", "1",
            "--repeats", "1", "--out", str(out)]
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_necsa.py"), *args], cwd=tmp_path, env=env,
                   check=True, capture_output=True, timeout=120)
    result = json.loads(out.read_text())
    record = result["provenance"]
    assert record["commit"] == prov.commit(REPO) and re.fullmatch(r"[0-9a-f]{40}", record["commit"]["sha"] or "")
    assert record["command"] == "python benchmarks/bench_necsa.py " + " ".join(args)
    assert sorted(record["machine"]) == ["cpus", "load_average", "platform", "processor", "python"]
    assert {"torch", "torchrl", "mujoco"} <= set(record["packages"]) and len(result["load_average_at_end"]) == 3
