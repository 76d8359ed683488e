"""A memory and a revision class of the user's own, outside the package, chosen on the command line (``_target_``).

The class lives in a module written to a temporary folder (on ``PYTHONPATH``), its option file in a
``--config-dir``: nothing of it is in torchrl_ere. The revision accepts it by type (``PatternMemory``), the
training loop fits and scores with it and checkpoints its state, and a bad ``_target_`` fails by name.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import open_dict

from torchrl_ere import CONFIG_DIR
from torchrl_ere.composition import compose
from torchrl_ere.ere import EpisodicRewardRevision, PatternMemory
from torchrl_ere.ere.config import RevisionConfig, memory_config
from torchrl_ere.training.config import register_configs, to_train_config

REPO = Path(__file__).resolve().parents[1]
#: A k-nearest-neighbour table: h(p) = the mean return of the stored patterns nearest to p.
NEAREST_RETURNS = '''
import torch
from torch import nn

from torchrl_ere.ere import EpisodicRewardRevision


class NearestReturns(nn.Module):
    """Keeps the last `capacity` patterns (flattened) with their returns; scores by the mean of the nearest."""

    def __init__(self, obs_dim, neighbours=4, capacity=2048, seed=0):
        super().__init__()
        self.neighbours, self.capacity, self.seed = neighbours, capacity, seed
        self.keys, self.values = torch.zeros(0, 0), torch.zeros(0, dtype=torch.float64)

    def fit(self, states, index, targets):
        flat = states[index].flatten(1)
        self.keys = (flat if not self.values.numel() else torch.cat([self.keys, flat]))[-self.capacity:]
        self.values = torch.cat([self.values, targets.to(torch.float64)])[-self.capacity:]
        return None

    def score_indexed(self, states, index):
        if not self.values.numel():
            return torch.zeros(index.shape[0], dtype=torch.float64)
        distance = torch.cdist(states[index].flatten(1), self.keys)
        nearest = distance.topk(min(self.neighbours, self.values.numel()), largest=False).indices
        return self.values[nearest].mean(1)

    def get_extra_state(self):
        return {"keys": self.keys, "values": self.values}

    def set_extra_state(self, state):
        self.keys, self.values = state["keys"], state["values"]


class CountingRevision(EpisodicRewardRevision):
    """ERE that also logs how many patterns each batch scored."""

    def _feedback(self, idx, returns, outcome, reward):
        *out, stats = super()._feedback(idx, returns, outcome, reward)
        return (*out, {**stats, "ere/patterns_scored": float(idx.step.numel())})
'''


@pytest.fixture
def outside(tmp_path, monkeypatch):
    """``(folder with my_ere.py, config dir with memory/knn.yaml)``, the folder importable."""
    (tmp_path / "my_ere.py").write_text(NEAREST_RETURNS)
    (tmp_path / "conf" / "memory").mkdir(parents=True)
    (tmp_path / "conf" / "memory" / "knn.yaml").write_text("_target_: my_ere.NearestReturns\nneighbours: 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path, tmp_path / "conf"


def composed(*overrides: str, config_dir=None):
    register_configs()
    cfg = compose(list(overrides), config_dir=None if config_dir is None else str(config_dir))
    with open_dict(cfg):
        del cfg["hydra"]
    return to_train_config(cfg)


def test_a_memory_class_from_outside_is_composed_built_and_accepted_by_type(outside):
    _, conf = outside
    cfg = composed("victim=zero", "memory=knn", "memory.neighbours=2", config_dir=conf)
    assert cfg.memory == {"_target_": "my_ere.NearestReturns", "neighbours": 2}
    revision = cfg.revision.make(4, cfg.memory, seed=5)
    assert isinstance(revision, EpisodicRewardRevision) and isinstance(revision.memory, PatternMemory)
    assert (type(revision.memory).__name__, revision.memory.neighbours, revision.memory.seed) == ("NearestReturns", 2, 5)
    states = torch.arange(12.0).reshape(6, 2)
    index = torch.tensor([[0, 1], [1, 2], [4, 5]])
    revision.memory.fit(states, index, torch.tensor([1.0, 2.0, 9.0], dtype=torch.float64))
    assert revision.score(states, index).tolist() == [1.5, 1.5, 5.5]  # the 2 nearest stored patterns' mean


def test_a_bad_target_or_an_ignored_memory_group_fails_by_name(outside):
    _, conf = outside
    with pytest.raises(ValueError, match=r"memory._target_=my_ere.Missing: cannot import"):
        memory_config({"_target_": "my_ere.Missing"})
    with pytest.raises(ValueError, match=r"memory._target_=torch.nn.Linear is not an nn.Module class with fit"):
        memory_config({"_target_": "torch.nn.Linear"})
    with pytest.raises(ValueError, match=r"unknown key\(s\) hiden for the LSTM memory"):
        memory_config({"hiden": 3})
    with pytest.raises(ValueError, match=r"unknown key\(s\) hiden for the LSTM memory"):
        composed("+memory.hiden=3")  # appended to the composed group: the root schema does not type it
    with pytest.raises(ValueError, match=r"memory=knn: revision mode 'necsa' does not use memory"):
        composed("method=necsa", "memory=knn", config_dir=conf)
    with pytest.raises(ValueError, match=r"revision.k=5: revision mode 'none' does not use revision.k"):
        composed("method=ppo", "revision.k=5")
    assert RevisionConfig(mode="necsa").learns_memory is False and RevisionConfig().ignored() == ("revision.necsa",)
    with pytest.raises(ValueError, match=r"revision._target_=my_ere.CountingRevision is not a subclass of NecsaRevision"):
        composed("method=necsa", "revision._target_=my_ere.CountingRevision")


@pytest.mark.slow
def test_train_with_a_memory_and_a_revision_class_from_outside_chosen_on_the_command_line(outside, tmp_path):
    folder, conf = outside
    run = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(folder), str(REPO)]), "MUJOCO_GL": "egl"}
    command = [sys.executable, "-m", "torchrl_ere.train", "--config-dir", str(conf), "memory=knn",
               "revision._target_=my_ere.CountingRevision", "env=SumoAnts",
               "victim=zero", "experiment=smoke", "experiment.threads=1", f"hydra.run.dir={run}"]
    done = subprocess.run(command, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert any(r.get("ere/episodes", 0) > 0 and r["ere/h_mean"] == r["ere/h_mean"] for r in rows)
    assert any(r.get("ere/patterns_scored", 0) > 0 for r in rows)  # the revision subclass ran
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert state["config"]["memory"] == {"_target_": "my_ere.NearestReturns", "neighbours": 3}
    assert state["revision_state"]["memory._extra_state"]["values"].numel() > 0  # its table was checkpointed
    assert (CONFIG_DIR / "memory").is_dir() and not (CONFIG_DIR / "memory" / "knn.yaml").exists()
