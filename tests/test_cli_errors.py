"""Every command: a user error is one line on stderr and exit status 2 (no traceback, no run folder), a
hostile checkpoint is refused without running its code, and ``--help`` works.

Every case fails before any env is built. Most run the real command in a subprocess (the exit path);
those that fake this machine (no CUDA, a missing extra) call the command's ``main`` in this process.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_ere import evaluate, match, retrain, train
from torchrl_ere.defense.config import RetrainConfig
from torchrl_ere.training import sweeps
from torchrl_ere.training.checkpoint import save_checkpoint
from torchrl_ere.training.config import TrainConfig
from torchrl_ere.victims.adversary import FORMAT_VERSION, RETRAINED_VICTIM_KIND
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


def error_line(capsys, main, *argv: str) -> str:
    """The one line a command's ``main(argv)`` prints failing with exit status 2, run in this process."""
    try:
        code = main(list(argv))
    except SystemExit as exit_:
        code = exit_.code
    lines = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(lines) == 1, lines
    return lines[0]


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


@pytest.fixture
def retrained_checkpoint(tmp_path) -> Path:
    """A retraining run's checkpoint (a victim, not an adversary) as ``torchrl_ere.retrain`` lays it out."""
    cfg = dataclasses.asdict(RetrainConfig(adversary=str(tmp_path / "adversary")))
    return save_checkpoint(tmp_path / "retrain" / "checkpoint.pt", {
        "config": cfg, "policy_state_dict": {}, "obs_norm_state": {},
        "policy_config": {"kind": f"{RETRAINED_VICTIM_KIND}_lstm", "game": "SumoAnts", "agent": 0, "zoo_version": 1}})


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
    (["victim.zoo_dir=/nonexistent/zoo"], ["does not exist", "python -m torchrl_ere.download_zoo --dest"]),
    (["victim.zoo_dir={empty}"], ["empty or incomplete zoo folder", "python -m torchrl_ere.download_zoo --dest"]),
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
                      "groups opponents, objective, ppo, logger, experiment", "keys adversary, victim_version")
    assert "+env" not in res.stderr
    assert_user_error(run("torchrl_ere.retrain", "victim.spec=zoo:2", cwd=tmp_path), "retrain has no 'victim'",
                      "victim_version=<v>")
    assert_user_error(run("torchrl_ere.train", "foo.bar=1", cwd=tmp_path), "train has no 'foo' (in 'foo.bar=1')",
                      "groups env, victim, revision, memory, objective, ppo, logger, experiment, method, sweep")
    assert_user_error(run("torchrl_ere.train", "opponents=dual", cwd=tmp_path), "train has no 'opponents'", "retrain's group")
    assert list(tmp_path.iterdir()) == []


def test_unknown_keys_are_refused_with_or_without_plus(capsys, tmp_path):
    """Hydra's fix for a typo, ``+key=...``, would add the key where nothing reads it."""
    for override in ("+experiment.totl_frames=100", "experiment.totl_frames=100", "++experiment.totl_frames=100"):
        line = error_line(capsys, train.main, "victim=zero", override)
        assert f"train has no 'experiment.totl_frames' (in '{override}') (did you mean 'experiment.total_frames'?); " \
               "experiment takes total_frames, frames_per_batch," in line, line
    assert "train has no 'foo' (in '+foo=1')" in error_line(capsys, train.main, "+foo=1")
    assert "retrain has no 'ppo.lrr' (in '+ppo.lrr=1') (did you mean 'ppo.lr'?)" in error_line(
        capsys, retrain.main, "adversary=x", "+ppo.lrr=1")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("logger, module", [("tensorboard", "tensorboard"), ("wandb", "wandb")])
def test_a_logger_without_its_extra_is_refused_before_the_run_folder(logger, module, capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, module, None)  # as if not installed
    line = error_line(capsys, train.main, "victim=zero", f"logger={logger}", f"hydra.run.dir={tmp_path / 'run'}")
    assert line == (f'torchrl_ere.train: error: logger={logger} needs the {logger} extra ({module} is not installed): '
                    f'pip install "torchrl_ere[{logger}]"')
    assert list(tmp_path.iterdir()) == []


def test_a_missing_device_is_refused_before_the_run_folder_or_any_job(capsys, monkeypatch, tmp_path):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    line = error_line(capsys, train.main, "victim=zero", "device=cuda", f"hydra.run.dir={tmp_path / 'run'}")
    assert line.startswith("torchrl_ere.train: error: device=cuda but CUDA is not available on this machine"), line
    with pytest.raises(SystemExit):
        train.main(["-m", "victim=zero", "device=cpu,cuda", f"hydra.sweep.dir={tmp_path / 'multirun'}"])
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2 and "job 1 (victim=zero device=cuda): device=cuda but CUDA is not available" in lines[0]
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("launcher, plugin", [("joblib", "hydra_plugins.hydra_joblib_launcher"),
                                              ("submitit_local", "hydra_plugins.hydra_submitit_launcher"),
                                              ("submitit_slurm_cluster", "hydra_plugins.hydra_submitit_launcher")])
def test_a_launcher_without_the_launchers_extra_names_it(launcher, plugin, capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, plugin, None)
    line = error_line(capsys, train.main, "-m", "seed=0,1", "victim=zero", f"hydra/launcher={launcher}",
                      f"hydra.sweep.dir={tmp_path / 'multirun'}")
    assert line == (f"torchrl_ere.train: error: hydra/launcher={launcher} needs the launchers extra ({plugin} is not "
                    'installed): pip install "torchrl_ere[launchers]"')
    assert list(tmp_path.iterdir()) == []


def test_config_errors_are_one_line_without_hydras_search_path(capsys, monkeypatch, tmp_path):
    line = error_line(capsys, train.main, "env=Nope")
    assert "Could not find 'env/Nope'" in line and "SumoAnts" in line and "search path" not in line, line
    monkeypatch.delenv("TORCHRL_ERE_ZOO", raising=False)
    line = error_line(capsys, train.main, f"hydra.run.dir={tmp_path / 'run'}")  # the main job, with no zoo
    assert "TORCHRL_ERE_ZOO is not set" in line and "victim=zero" in line, line
    # Hydra skips a missing option of an optional group (method, sweep): it would train the default method.
    assert "method=nppo: method has no option 'nppo' (did you mean 'ppo'?); its options: ere, ere_fresh, ere_heldout, guo" in \
        error_line(capsys, train.main, "victim=zero", "method=nppo")
    assert "sweep has no option 'tabel8' (did you mean 'table8'?)" in error_line(capsys, sweeps.main, "sweep=tabel8")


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


def test_evaluate_checks_its_outputs_and_extras_before_playing(fake_checkpoint, capsys, monkeypatch, tmp_path):
    """A video without the video extra fails before any episode; a result file's new folder is made, not lost."""
    monkeypatch.setitem(sys.modules, "imageio", None)
    line = error_line(capsys, evaluate.main, f"checkpoint={fake_checkpoint}", f"video={tmp_path / 'match.mp4'}")
    assert 'video=<file> needs the video extra (imageio is not installed): pip install "torchrl_ere[video]"' in line
    cfg = evaluate.parse([f"checkpoint={fake_checkpoint}", f"out={tmp_path / 'new' / 'dir' / 'r.json'}"])
    evaluate.check(cfg)
    evaluate.emit(cfg, {"win_rate": 0.5})
    assert json.loads((tmp_path / "new" / "dir" / "r.json").read_text()) == {"win_rate": 0.5}
    line = error_line(capsys, evaluate.main, f"checkpoint={fake_checkpoint}", "episode=10")
    assert "evaluate has no key 'episode' (did you mean 'episodes'?); it takes checkpoint, episodes," in line, line
    assert "(did you mean 'player1'?): expected key=value" in error_line(capsys, match.main, "player=zero")


def test_a_retrained_victim_checkpoint_says_what_it_is_and_what_takes_it(retrained_checkpoint, capsys):
    said = (f"checkpoint {retrained_checkpoint} holds a victim retrained by torchrl_ere.retrain (zoo:1 of SumoAnts "
            "agent0), not a trained adversary: evaluate, match and retrain adversary= take torchrl_ere.train's "
            "checkpoints; continue this run with `python -m torchrl_ere.retrain resume=true")
    for main, argv in ((evaluate.main, [f"checkpoint={retrained_checkpoint}"]),
                       (evaluate.main, [f"checkpoint={retrained_checkpoint.parent}"]),
                       (match.main, ["player0=zero", f"player1={retrained_checkpoint}"]),
                       (retrain.main, [f"adversary={retrained_checkpoint}", "victim_version=1"])):
        line = error_line(capsys, main, *argv)
        assert said in line, line


def test_match_user_errors(tmp_path):
    (tmp_path / "empty").mkdir()
    assert_user_error(run("torchrl_ere.match", "player0=zoo:5", cwd=tmp_path, zoo=str(tmp_path / "empty")),
                      "no zoo agent zoo:5 for SumoAnts agent0")
    assert_user_error(run("torchrl_ere.match", "player0=zoo:1", cwd=tmp_path, zoo=str(tmp_path / "empty")),
                      "empty or incomplete zoo folder", "python -m torchrl_ere.download_zoo --dest")
    assert_user_error(run("torchrl_ere.match", "player1=zoo:1", f"zoo_dir={tmp_path}/none", cwd=tmp_path),
                      "does not exist", "python -m torchrl_ere.download_zoo --dest")


def test_report_and_download_user_errors(tmp_path):
    assert_user_error(run("torchrl_ere.report", str(tmp_path / "none"), cwd=tmp_path), "no such directory")
    (tmp_path / "file").write_text("")
    assert_user_error(run("torchrl_ere.download_zoo", "--dest", f"{tmp_path}/file/zoo", cwd=tmp_path),
                      "cannot write the zoo folder")


@pytest.mark.parametrize("command", ["torchrl_ere.train", "torchrl_ere.retrain", "torchrl_ere.evaluate",
                                     "torchrl_ere.match", "torchrl_ere.report", "torchrl_ere.download_zoo"])
def test_help_works_for_every_command(command, tmp_path):
    res = run(command, "--help", cwd=tmp_path)
    assert res.returncode == 0 and "Traceback" not in res.stderr and len(res.stdout.splitlines()) > 3, res.stderr
    assert "``" not in res.stdout and ":func:" not in res.stdout  # plain text, not the docstring's reST
    assert list(tmp_path.iterdir()) == []
    if command in ("torchrl_ere.train", "torchrl_ere.retrain"):  # the groups the command composes, no others
        groups = res.stdout.split("== Configuration groups ==")[1].split("== Config ==")[0]
        listed = {line.split(":")[0]: line.split(": ")[1] for line in groups.splitlines() if ": " in line}
        if command == "torchrl_ere.train":
            assert list(listed) == ["env", "victim", "revision", "memory", "objective", "ppo", "logger", "experiment",
                                    "method", "sweep"]
            assert listed["method"] == "ere, ere_fresh, ere_heldout, guo, necsa, outcome_shaping, ppo, wu" and "jsonl" in listed["logger"]
        else:
            assert listed == {"opponents": "dual, single", "objective": "ppo", "ppo": "default",
                              "logger": "csv, jsonl, tensorboard, wandb", "experiment": "default, gpu, paper, smoke"}
        assert res.stdout.startswith(f"python -m {command} ")


def test_the_sweep_lister_runs_as_a_module_without_warnings(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl"}
    res = subprocess.run([sys.executable, "-m", "torchrl_ere.training.sweeps", "revision.k=1,3", "victim=zero"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0 and "Warning" not in res.stderr, res.stderr[-3000:]
    assert res.stdout.splitlines()[-1] == "2 jobs: python -m torchrl_ere.train -m revision.k=1,3 victim=zero"
