"""NECSA (the Table 8 baseline): bin keys, table scores and revised rewards on hand-made episodes."""

from __future__ import annotations

import io
import random

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict

from torchrl_ere import CONFIG_DIR
from torchrl_ere.ere import NecsaConfig, NecsaMemory, NecsaRevision, RevisionConfig
from torchrl_ere.ere.necsa import GridAbstraction
from torchrl_ere.ere.necsa import PRIME_A, PRIME_B
from torchrl_ere.training.config import TrainConfig, register_configs

KEY = 2**31 + 1  # a pattern code c below both primes has key c * 2**31 + c


def batch(episodes: list[tuple[int, list[float], list[float], int]], action: list[float] | None = None) -> TensorDict:
    """Flat batch of whole episodes (traj id, observations [1-D], rewards, outcome)."""
    traj, obs, reward, done, outcome = [], [], [], [], []
    for tid, o, r, out in episodes:
        traj += [tid] * len(o)
        obs += o
        reward += r
        done += [False] * (len(o) - 1) + [True]
        outcome += [0] * (len(o) - 1) + [out]
    obs_t = torch.tensor(obs).unsqueeze(-1)
    td = TensorDict({
        "observation": obs_t,
        "collector": {"traj_ids": torch.tensor(traj)},
        "next": {"observation": obs_t + 0.01, "reward": torch.tensor(reward, dtype=torch.float32).unsqueeze(-1),
                 "done": torch.tensor(done).unsqueeze(-1), "outcome": torch.tensor(outcome).unsqueeze(-1)},
    }, batch_size=[len(obs)])
    if action is not None:
        td["action"] = torch.tensor(action).unsqueeze(-1)
    return td


FIRST = batch([(0, [0.5, 1.5, 2.5], [0, 0, 1], 1),            # bins 0 1 2, return +1, a win
               (1, [0.5, 1.5, 3.5, 3.2], [0, 0, 0, -1], -1)])  # bins 0 1 3 3, return -1, a loss
SECOND = batch([(2, [0.2, 1.9, 2.1, 0.7], [0, 0, 0, 1], 0)])  # bins 0 1 2 0, return +1, a tie


def revision(**kwargs) -> NecsaRevision:
    # bins = floor(x) on [0, 4); k = 2; coefficient eps * scale = 0.2 * 10 = 2
    return NecsaRevision(NecsaMemory(1, grid_num=4, low=[0.0], high=[4.0]), k=2, eps=0.2, **kwargs)


def test_bins_clip_to_the_range_and_keys_are_mixed_radix_residues():
    grid = GridAbstraction(2, grid_num=3, low=[-3.0, 0.0], high=[3.0, 6.0])  # units 2 and 2
    x = torch.tensor([[-9.0, 0.0], [-1.0, 1.99], [0.99, 2.0], [2.99, 5.99], [10.0, 100.0]])
    assert grid.bins(x).tolist() == [[0, 0], [1, 0], [1, 1], [2, 2], [2, 2]]
    memory = NecsaMemory(1, grid_num=4, low=[0.0], high=[4.0])
    states = torch.tensor([[0.5], [1.5], [2.5], [3.5]])
    index = torch.tensor([[0, 1], [1, 2], [3, 3], [2, 0]])  # codes b0 + 4 * b1: 4, 9, 15, 2
    assert memory.keys(states, index).tolist() == [4 * KEY, 9 * KEY, 15 * KEY, 2 * KEY]


def test_keys_of_wide_patterns_are_the_residues_of_the_whole_code():
    """400 entries x 3 states of 6 bins: a 2,000-bit code, reduced mod both primes without forming it."""
    dim, k, g = 400, 3, 6
    grid = GridAbstraction(dim, grid_num=g, low=0.0, high=float(g))
    gen = random.Random(0)
    bins = [[gen.randrange(g) for _ in range(dim)] for _ in range(5)]
    states = torch.tensor(bins, dtype=torch.float64) + 0.5
    index = torch.tensor([[0, 1, 2], [2, 3, 4], [4, 4, 0]])
    expected = []
    for row in index.tolist():
        code = sum(b * g**i for i, b in enumerate(v for s in row for v in bins[s]))  # Python's exact integers
        expected.append((code % PRIME_A) * 2**31 + code % PRIME_B)
    assert grid.pattern_keys(states, index).tolist() == expected
    assert len(set(expected)) == 3


def test_projection_is_necsas_fixed_uniform_matrix_with_the_range_projected():
    grid = GridAbstraction(380, grid_num=5, low=-6.0, high=6.0, proj_dim=24, seed=3)
    assert grid.projection.shape == (380, 24) and 0 <= grid.projection.min() and grid.projection.max() < 0.1
    assert torch.equal(grid.projection, GridAbstraction(380, proj_dim=24, seed=3).projection)
    assert grid.dim == 24 and torch.allclose(grid.low, -6.0 * grid.projection.sum(0))
    assert grid.bins(torch.full((1, 380), -6.0)).tolist() == [[0] * 24]
    assert grid.bins(torch.full((1, 380), 5.99)).tolist() == [[4] * 24]


def test_first_batch_is_stored_and_not_revised_then_scores_revise_unconditionally():
    rev = revision()
    out = rev(FIRST)
    assert not out["ere", "revised"].any() and torch.equal(out["next", "reward"], out["next", "reward_env"])
    # table: (0,1) returns +1 and -1 -> mean 0; (1,2) +1; (1,3) -1; (3,3) -1; min-max over means -> scores
    memory = rev.memory
    assert memory.size == 4 and memory.mean_score() == pytest.approx(0.375)
    probe = torch.tensor([[0.5], [1.5], [2.5], [3.5]])
    score, stored = memory.score_keys(memory.keys(probe, torch.tensor([[0, 1], [1, 2], [1, 3], [3, 3], [2, 0]])))
    assert score.tolist() == [0.5, 1.0, 0.0, 0.0, 0.0] and stored.tolist() == [True, True, True, True, False]

    out = rev(SECOND)  # a tie: NECSA revises whatever the outcome, with the table before this batch
    # t0 (0,1): 2 * (0.5 - 0.375); t1 (1,2): 2 * (1 - 0.375); t2 (2,0) new: nothing; t3 no full window
    assert out["next", "reward"].squeeze(-1).tolist() == [0.25, 1.25, 0.0, 1.0]
    assert out["ere", "revised"].squeeze(-1).tolist() == [True, True, False, False]
    assert out["ere", "h_score"].squeeze(-1).tolist() == [0.5, 1.0, 0.0, 0.0]
    assert out["ere", "delta"].squeeze(-1).tolist() == [0.125, 0.625, 0.0, 0.0]
    # then added: (0,1) mean 1/3 -> 2/3; (2,0) new, +1 -> 1; mean over 5 patterns 8/15
    assert memory.size == 5 and memory.mean_score() == pytest.approx(8 / 15)
    stats = rev.diagnostics()
    assert stats["ere/memory_size"] == 5 and stats["ere/stored_frac"] == pytest.approx(2 / 3)
    assert stats["ere/eps_residual_max"] == 0.0 and stats["ere/revised_frac"] == 0.5


def test_state_dict_survives_a_weights_only_checkpoint():
    rev = revision()
    rev(FIRST)
    rev(SECOND[:2])  # an unfinished fragment waits inside
    buffer = io.BytesIO()
    torch.save(rev.state_dict(), buffer)
    buffer.seek(0)
    fresh = revision()
    fresh.load_state_dict(torch.load(buffer, weights_only=True))
    assert fresh.memory.size == 4 and fresh.held_steps == 2
    for r in (rev, fresh):
        out = r(SECOND[2:])
        assert out["next", "reward"].squeeze(-1).tolist() == [0.25, 1.25, 0.0, 1.0]
    assert torch.equal(fresh.memory._keys, rev.memory._keys) and torch.equal(fresh.memory._sum, rev.memory._sum)


def test_action_appended_tells_apart_the_same_observations():
    rev = NecsaRevision(NecsaConfig(grid_num=2, low=0.0, high=4.0, action=True).make(1, 1), k=1, eps=0.2,
                        action_key="action")
    data = batch([(0, [1.0, 1.0, 1.0], [0, 0, 1], 1)], action=[-0.5, 0.5, 0.5])
    rev(data)
    assert rev.memory.size == 2  # (bin 0, action bin 0) and (bin 0, action bin 1)
    with pytest.raises(KeyError, match="action"):
        rev(batch([(1, [1.0, 2.0], [0, 1], 1)]))


def test_bad_input_fails_loudly():
    with pytest.raises(ValueError, match="grid_num"):
        NecsaConfig(grid_num=1)
    with pytest.raises(ValueError, match="low < high"):
        NecsaConfig(low=1.0, high=1.0)
    with pytest.raises(ValueError, match="pad must be null"):
        RevisionConfig(mode="necsa", pad="edge")
    with pytest.raises(TypeError, match="NecsaMemory"):
        NecsaRevision(torch.nn.Linear(1, 1))
    from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision
    with pytest.raises(ValueError, match="NecsaRevision"):
        EpisodicRewardRevision(EpisodicMemory(1, hidden=2, mlp=2), mode="necsa")


def test_revision_necsa_composes_with_the_typical_settings():
    from omegaconf import OmegaConf

    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        plain = compose("config", overrides=["revision=necsa"])
        raw = compose("config", overrides=["revision=necsa_unprojected", "revision.necsa.action=true"])
    cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), plain)).revision
    assert (cfg.name, cfg.mode, cfg.k, cfg.eps) == ("necsa", "necsa", 3, 0.2)
    assert (cfg.necsa.grid_num, cfg.necsa.low, cfg.necsa.high, cfg.necsa.proj_dim, cfg.necsa.scale) == (6, -6.0, 6.0, 24, 10.0)
    humans = cfg.make(380, None, action_dim=17)
    assert isinstance(humans, NecsaRevision) and humans.memory.abstraction.projection.shape == (380, 24)
    assert humans.action_key is None and humans.coefficient == 2.0
    cfg = OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), raw)).revision
    ants = cfg.make(137, None, action_dim=8)
    assert cfg.name == "necsa_unprojected" and ants.memory.abstraction.projection is None
    assert ants.memory.abstraction.dim == 145 and ants.action_key == "action"
    with pytest.raises(ValueError, match="action_dim"):
        cfg.make(137, None)


@pytest.mark.slow
@pytest.mark.zoo
def test_necsa_trains_against_a_zoo_victim_checkpoints_and_resumes(zoo_dir, tmp_path):
    """SumoAnts vs zoo:1, 2 batches of 1,000 frames (2 games: episodes finish in each batch), stopped and resumed."""
    from torchrl_ere.training import train
    from torchrl_ere.training.checkpoint import load_checkpoint
    from torchrl_ere.training.config import to_train_config
    from torchrl_ere.training.metrics import read_metrics

    def config(*extra):
        register_configs()
        with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
            return to_train_config(compose("config", overrides=[
                "revision=necsa", "experiment=smoke", "experiment.total_frames=2000", "experiment.frames_per_batch=1000",
                f"victim.zoo_dir={zoo_dir}", *extra]))

    first = train(config("experiment.stop_after=1"), tmp_path)
    assert first["stopped"] and first["frames"] == 1000
    table1 = load_checkpoint(tmp_path)["revision_state"]["memory._extra_state"]
    assert table1["keys"].numel() > 0 and table1["count"].sum() > 0
    final = train(config("resume=true"), tmp_path)
    assert final["frames"] == 2000 and not final["stopped"]
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["train/iteration"] for r in rows] == [1.0, 2.0]
    assert rows[0]["ere/revised_frac"] == 0.0 and rows[1]["ere/stored_frac"] > 0  # patterns recur (projected)
    assert rows[1]["ere/memory_size"] >= rows[0]["ere/memory_size"] == table1["keys"].numel()
    table2 = load_checkpoint(tmp_path)["revision_state"]["memory._extra_state"]
    assert table2["count"].sum() == table1["count"].sum() + round(rows[1]["ere/pattern_frac"] * rows[1]["train/trained_frames"])
