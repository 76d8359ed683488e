"""Victim retraining (torchrl_ere.retrain) and masked before/after evaluation, on real games and zoo victims."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.modules import set_recurrent_mode

from torchrl_ere.defense.config import RetrainConfig
from torchrl_ere.defense.learner import load_zoo, zoo_learner
from torchrl_ere.defense.loop import make_retrain_env, opponent_specs
from torchrl_ere.defense.recurrent import sequences
from torchrl_ere.games.config import EnvConfig
from torchrl_ere.training.checkpoint import load_checkpoint, save_checkpoint
from torchrl_ere.training.config import ExperimentConfig, TrainConfig
from torchrl_ere.training.metrics import read_metrics
from torchrl_ere.victims.adversary import GaussianPolicyNet
from torchrl_ere.victims.normalization import ObservationNormalizer
from torchrl_ere.victims.players import game_info

REPO = Path(__file__).resolve().parents[1]
GAMES = {"YouShallNotPassHumans": 1, "SumoAnts": 0}  # game -> victim side (MLP walker, LSTM ant)


@pytest.fixture(scope="module")
def adversaries(tmp_path_factory, zoo_dir) -> dict[str, Path]:
    """A fresh (untrained) adversary per game, saved by the training checkpoint writer as a run would."""
    out = {}
    for game in GAMES:
        cfg = TrainConfig(env=EnvConfig(name=game))
        side = cfg.env.sides()[0]
        info = game_info(game)
        obs, act = info.obs_dims[side], info.action_dims[side]
        torch.manual_seed(0)
        path = tmp_path_factory.mktemp(game) / "checkpoint.pt"
        save_checkpoint(path, {"config": dataclasses.asdict(cfg), "frames": 0, "iteration": 0,
                               "policy_state_dict": GaussianPolicyNet(obs, act, cfg.ppo.hidden).state_dict(),
                               "obs_norm_state": ObservationNormalizer(obs).state_dict(),
                               "policy_config": {"obs_dim": obs, "action_dim": act, "hidden": list(cfg.ppo.hidden),
                                                 "game": game, "agent": side}})
        out[game] = path
    return out


@pytest.mark.zoo
@pytest.mark.parametrize("game", list(GAMES))
def test_retrained_victim_starts_as_the_zoo_policy(zoo_dir, adversaries, game):
    """Before the first update: on a recorded trajectory against the adversary, the learner's mean action is
    the frozen zoo policy's, step by step and replayed as sequences, and its critic is the zoo value tower."""
    agent = GAMES[game]
    cfg = RetrainConfig(adversary=str(adversaries[game]), zoo_dir=str(zoo_dir),
                        experiment=ExperimentConfig(total_frames=120, frames_per_batch=120, games_per_worker=3,
                                                    threads_per_worker=1))
    learner = zoo_learner(game, agent, 1, zoo_dir)
    env = make_retrain_env(cfg, cfg.adversary_config(), learner, seed=0, specs=opponent_specs(cfg), probs=[1.0])
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):  # sampled, as the collector does
        recorded = env.rollout(40, learner.policy(), break_when_any_done=False)
    env.close()
    frozen = load_zoo(game, agent, 1, zoo_dir, compute_value=True)
    state, means, values = TensorDict(batch_size=[3]), [], []
    with torch.no_grad():
        for t in range(recorded.shape[1]):
            state.set("observation", recorded["observation"][:, t]).set("is_init", recorded["is_init"][:, t])
            state = frozen(state)
            means.append(state["action"])
            values.append(frozen.ret_filter.normalize(state["state_value"], clip=float("inf")))
    means, values = torch.stack(means, 1), torch.stack(values, 1)
    assert learner.recurrent == (game == "SumoAnts")
    torch.testing.assert_close(recorded["loc"], means, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(recorded["state_value"], values, atol=1e-4, rtol=1e-5)
    assert not torch.equal(recorded["action"], recorded["loc"])  # the learner samples while it trains
    replay = sequences(recorded, 40, state_keys=learner.state_keys) if learner.recurrent else recorded
    with torch.no_grad(), set_recurrent_mode(learner.recurrent):
        torch.testing.assert_close(learner.actor(replay.clone())["loc"], means, atol=1e-5, rtol=1e-5)


def command(module: str, *args: str, cwd: Path) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(REPO), "MUJOCO_GL": "egl", "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


@pytest.mark.slow
@pytest.mark.zoo
@pytest.mark.parametrize("game, mode", [("YouShallNotPassHumans", "single"), ("SumoAnts", "dual")])
def test_retrain_command_writes_metrics_and_a_checkpoint_and_resumes(tmp_path, zoo_dir, adversaries, game, mode):
    run = tmp_path / "run"
    args = [f"adversary={adversaries[game]}", f"mode={mode}", "experiment=smoke", "experiment.total_frames=400",
            "experiment.frames_per_batch=200", "ppo.num_minibatches=2", "evaluation.every=2", "evaluation.episodes=1",
            "evaluation.games=1"]
    first = command("torchrl_ere.retrain", *args, "experiment.stop_after=1", f"hydra.run.dir={run}", cwd=tmp_path)
    assert first.returncode == 0, first.stderr[-3000:]
    assert "stopped after 1 iterations" in first.stdout.splitlines()[-1]
    assert load_checkpoint(run)["frames"] == 200
    meta = json.loads((run / "retrain.json").read_text())
    assert (meta["game"], meta["victim"], meta["mode"], meta["victim_kind"]) == \
        (game, "zoo:1", mode, "lstm" if game == "SumoAnts" else "mlp")

    other = "single" if mode == "dual" else "dual"
    refused = command("torchrl_ere.retrain", "resume=true", f"hydra.run.dir={run}", f"mode={other}", cwd=tmp_path)
    assert refused.returncode == 2 and f"mode.name (run: '{mode}', override: '{other}')" in refused.stderr

    resumed = command("torchrl_ere.retrain", "resume=true", f"hydra.run.dir={run}", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "final" in resumed.stdout.splitlines()[-1]
    state = load_checkpoint(run)
    assert (state["frames"], state["iteration"], state["config"]["mode"]["name"]) == (400, 2, mode)
    rows = read_metrics(run / "metrics.jsonl")
    assert [r["train/iteration"] for r in rows] == [0.0, 1.0, 2.0]  # iteration 0: the evaluation before training
    assert rows[0]["eval_zoo/episodes"] == 1 and rows[2]["eval_zoo/episodes"] == 1
    assert all(0 <= rows[0][f"eval_zoo/victim_{k}"] <= 1 for k in ("win_rate", "non_loss_rate"))
    assert all("adversary/win_rate" in r and "loss/objective" in r for r in rows[1:])
    assert ("zoo/episodes" in rows[1]) == (mode == "dual")
    assert len((run / "resumes.jsonl").read_text().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.zoo
def test_masked_before_after_evaluation_produces_table_1(tmp_path, zoo_dir, adversaries):
    out = tmp_path / "masking.json"
    result = command("torchrl_ere.evaluate", f"checkpoint={adversaries['SumoAnts']}", "masking=true", "episodes=2",
                     "repeats=2", "games=2", f"out={out}", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    lines = result.stdout.strip().splitlines()
    assert lines[0].startswith("| game | adversary | victim | games x repeats | non-loss before %")
    assert lines[2].startswith(f"| SumoAnts | {adversaries['SumoAnts']} | zoo:1 | 2 x 2 |")
    table = json.loads(out.read_text())
    assert table == json.loads(lines[-1])
    assert (table["repeats"], table["episodes"], table["mask_relxy"]) == (2, 2, "recompute")
    for when in ("before", "after"):
        runs = table[when]["non_loss_rate"]["runs"]
        assert len(runs) == 2 and all(r in (0.0, 0.5, 1.0) for r in runs)  # 2 episodes per repeat
        assert table[when]["non_loss_rate"]["mean"] == pytest.approx(sum(runs) / 2)
