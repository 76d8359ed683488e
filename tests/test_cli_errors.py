"""Every command: a user error is one line on stderr and exit status 2 (no traceback, no run folder), a
hostile checkpoint is refused without running its code, and ``--help`` works.

Each case runs the real command in a subprocess; all of them fail before any env is built.
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_ere.training.checkpoint import save_checkpoint
from torchrl_ere.training.config import TrainConfig
from torchrl_ere.victims.adversary import FORMAT_VERSION
from torchrl_ere.victims.config import VictimConfig

REPO = Path(__file__).resolve().parents[1]


def run(*args: str, cwd: Path, zoo: str | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", "PYTHONWARNINGS": "ignore"}
    if zoo is not None:
        env["TORCHRL_ERE_ZOO"] = zoo
    return subprocess.run([sys.executable, "-m", *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def assert_user_error(res: subprocess.CompletedProcess, *fragments: str) -> None:
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, res.stderr[-3000:]
    assert "Traceback" not in res.stderr and lines[0].startswith("torchrl_ere.")
    for fragment in fragments:
        assert fragment in lines[0], lines[0]


class Hostile:
    """A pickle whose loading would create ``marker``."""

    def __init__(self, marker: Path):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def hostile_checkpoint(path: Path, marker: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    torch.save({"format_version": FORMAT_VERSION, "config": {}, "policy_state_dict": Hostile(marker),
                "policy_config": {}, "obs_norm_state": {}}, path)
    return path


@pytest.fixture
def fake_checkpoint(tmp_path) -> Path:
    """A checkpoint of the right format whose config trained against the lifeless victim (no weights needed
    to fail on the opponent)."""
    cfg = dataclasses.asdict(TrainConfig(victim=VictimConfig(spec="zero")))
    return save_checkpoint(tmp_path / "run" / "checkpoint.pt", {"config": cfg, "policy_state_dict": {},
                                                               "policy_config": {}, "obs_norm_state": {}})


# -- hostile checkpoints: refused by every command that reads one, and nothing runs -------------------------

@pytest.mark.parametrize("command", ["evaluate", "match", "train"])
def test_hostile_checkpoint_is_refused_by_every_command(command, tmp_path):
    marker = tmp_path / "pwned"
    evil = hostile_checkpoint(tmp_path / "run" / "checkpoint.pt", marker)
    args = {"evaluate": ["torchrl_ere.evaluate", f"checkpoint={evil}", "episodes=1"],
            "match": ["torchrl_ere.match", "player0=zero", f"player1={evil}", "episodes=1"],
            "train": ["torchrl_ere.train", "resume=true", f"hydra.run.dir={evil.parent}"]}[command]
    res = run(*args, cwd=tmp_path)
    assert_user_error(res, "refused without running it")
    assert not marker.exists()


# -- train -----------------------------------------------------------------------------------------------

@pytest.mark.parametrize("overrides, fragments", [
    (["victim.zoo_dir=/nonexistent/zoo"], ["does not exist", "python -m torchrl_ere.victims.download --dest"]),
    (["victim.zoo_dir={empty}"], ["empty or incomplete zoo folder", "python -m torchrl_ere.victims.download --dest"]),
    (["victim.spec=zoo:9"], ["no zoo agent zoo:9 for SumoAnts agent0", "zoo:1, zoo:2, zoo:3, zoo:4"]),
    (["ppo.epochs=0"], ["ppo.epochs must be >= 1"]),
    (["seed=abc"], ["seed=abc"]),
    (["victim=zero", "hydra.run.dir={file}/run"], ["cannot write the run folder", "is not a folder"]),
])
def test_train_user_errors_leave_no_run_folder(overrides, fragments, tmp_path):
    (tmp_path / "empty").mkdir()
    (tmp_path / "file").write_text("")
    overrides = [o.format(empty=tmp_path / "empty", file=tmp_path / "file") for o in overrides]
    if not any(o.startswith("hydra.run.dir=") for o in overrides):
        overrides.append(f"hydra.run.dir={tmp_path / 'run'}")
    res = run("torchrl_ere.train", *overrides, cwd=tmp_path, zoo=str(tmp_path / "empty"))
    assert_user_error(res, *fragments)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "file"]  # no run folder, no outputs/


def test_unknown_keys_name_what_the_command_takes(tmp_path):
    """Hydra's own answer ("append with +env=...") would be wrong: the schema rejects the key in turn."""
    res = run("torchrl_ere.retrain", "env=SumoHumans", cwd=tmp_path)
    assert_user_error(res, "retrain has no 'env' (in 'env=SumoHumans')", "come from the adversary checkpoint",
                      "groups mode, objective, ppo, logger, experiment", "keys adversary, victim_version")
    assert "+env" not in res.stderr
    assert_user_error(run("torchrl_ere.retrain", "victim.spec=zoo:2", cwd=tmp_path), "retrain has no 'victim'",
                      "victim_version=<v>")
    assert_user_error(run("torchrl_ere.train", "foo.bar=1", cwd=tmp_path), "train has no 'foo' (in 'foo.bar=1')",
                      "groups env, victim, revision, memory, objective, ppo, logger, experiment, method, sweep")
    assert_user_error(run("torchrl_ere.train", "mode=dual", cwd=tmp_path), "train has no 'mode'", "retrain's group")
    assert list(tmp_path.iterdir()) == []


def test_a_sweep_checks_every_job_before_the_first_starts(tmp_path):
    """One line per bad job (its number, overrides and error), exit status 2, and no folder at all."""
    res = run("torchrl_ere.train", "-m", "revision.k=-1,3", "ppo.epochs=0,1", "victim=zero",
              f"hydra.sweep.dir={tmp_path / 'multirun'}", cwd=tmp_path)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr[-3000:]
    assert lines == [
        "torchrl_ere.train: error: job 0 (revision.k=-1 ppo.epochs=0 victim=zero): revision: pattern length k must be "
        "an integer >= 1, got -1",
        "torchrl_ere.train: error: job 1 (revision.k=-1 ppo.epochs=1 victim=zero): revision: pattern length k must be "
        "an integer >= 1, got -1",
        "torchrl_ere.train: error: job 2 (revision.k=3 ppo.epochs=0 victim=zero): ppo.epochs must be >= 1, got 0",
        "torchrl_ere.train: error: 3 problems found before the sweep started: no job was launched"], lines
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "file").write_text("")
    res = run("torchrl_ere.train", "-m", "revision.k=1,3", "victim=zero", f"hydra.sweep.dir={tmp_path}/file/multirun",
              cwd=tmp_path)
    assert res.returncode == 2 and "cannot write the sweep folder" in res.stderr.splitlines()[0], res.stderr[-3000:]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_train_resume_errors(tmp_path):
    missing = run("torchrl_ere.train", "resume=true", cwd=tmp_path)
    assert_user_error(missing, "resume=true needs the run folder", "hydra.run.dir=<run dir>")
    (tmp_path / "run").mkdir()
    assert_user_error(run("torchrl_ere.train", "resume=true", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path),
                      "no checkpoint at")
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"PK\x03\x04 torn")
    assert_user_error(run("torchrl_ere.train", "resume=true", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path),
                      "corrupt")


# -- evaluate, match, report, download -------------------------------------------------------------------

def test_evaluate_user_errors(fake_checkpoint, tmp_path):
    assert_user_error(run("torchrl_ere.evaluate", f"checkpoint={tmp_path / 'nope.pt'}", cwd=tmp_path),
                      "no checkpoint at")
    (tmp_path / "torn.pt").write_bytes(b"not a checkpoint")
    assert_user_error(run("torchrl_ere.evaluate", f"checkpoint={tmp_path / 'torn.pt'}", cwd=tmp_path), "corrupt")
    assert_user_error(run("torchrl_ere.evaluate", f"checkpoint={fake_checkpoint}", "opponent=zoo:7", cwd=tmp_path),
                      "no zoo agent zoo:7 for SumoAnts agent0", "zoo:1, zoo:2")
    (tmp_path / "file").write_text("")
    assert_user_error(run("torchrl_ere.evaluate", f"checkpoint={fake_checkpoint}", f"out={tmp_path}/file/r.json",
                          cwd=tmp_path), "cannot write the result file")


def test_match_user_errors(tmp_path):
    (tmp_path / "empty").mkdir()
    assert_user_error(run("torchrl_ere.match", "player0=zoo:5", cwd=tmp_path, zoo=str(tmp_path / "empty")),
                      "no zoo agent zoo:5 for SumoAnts agent0")
    assert_user_error(run("torchrl_ere.match", "player0=zoo:1", cwd=tmp_path, zoo=str(tmp_path / "empty")),
                      "empty or incomplete zoo folder", "python -m torchrl_ere.victims.download --dest")
    assert_user_error(run("torchrl_ere.match", "player1=zoo:1", f"zoo_dir={tmp_path}/none", cwd=tmp_path),
                      "does not exist", "python -m torchrl_ere.victims.download --dest")


def test_report_and_download_user_errors(tmp_path):
    assert_user_error(run("torchrl_ere.report", str(tmp_path / "none"), cwd=tmp_path), "no such directory")
    (tmp_path / "file").write_text("")
    assert_user_error(run("torchrl_ere.victims.download", "--dest", f"{tmp_path}/file/zoo", cwd=tmp_path),
                      "cannot write the zoo folder")


@pytest.mark.parametrize("command", ["torchrl_ere.train", "torchrl_ere.retrain", "torchrl_ere.evaluate",
                                     "torchrl_ere.match", "torchrl_ere.report", "torchrl_ere.victims.download"])
def test_help_works_for_every_command(command, tmp_path):
    res = run(command, "--help", cwd=tmp_path)
    assert res.returncode == 0 and "Traceback" not in res.stderr and len(res.stdout.splitlines()) > 3, res.stderr
    assert list(tmp_path.iterdir()) == []
    if command in ("torchrl_ere.train", "torchrl_ere.retrain"):  # the groups the command composes, no others
        groups = res.stdout.split("== Configuration groups ==")[1].split("== Config ==")[0]
        listed = {line.split(":")[0]: line.split(": ")[1] for line in groups.splitlines() if ": " in line}
        if command == "torchrl_ere.train":
            assert list(listed) == ["env", "victim", "revision", "memory", "objective", "ppo", "logger", "experiment",
                                    "method", "sweep"]
            assert listed["method"] == "ere, ere_fresh, guo, necsa, ppo, wu" and "jsonl" in listed["logger"]
        else:
            assert listed == {"mode": "dual, single", "objective": "ppo", "ppo": "default",
                              "logger": "csv, jsonl, tensorboard, wandb", "experiment": "default, gpu, paper, smoke"}
        assert res.stdout.startswith(f"python -m {command} ")
