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
from torchrl_ere.games.registry import action_dim, obs_dim

REPO = Path(__file__).resolve().parents[1]
GAMES = {"YouShallNotPassHumans": 1, "SumoAnts": 0}  # game -> victim side (MLP walker, LSTM ant)


@pytest.fixture(scope="module")
def adversaries(tmp_path_factory, zoo_dir) -> dict[str, Path]:
    """A fresh (untrained) adversary per game, saved by the training checkpoint writer as a run would."""
    out = {}
    for game in GAMES:
        cfg = TrainConfig(env=EnvConfig(name=game))
        side = cfg.env.sides()[0]
        obs, act = obs_dim(game, side), action_dim(game, side)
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


SMOKE = ["experiment=smoke", "experiment.total_frames=200", "experiment.frames_per_batch=100", "ppo.num_minibatches=2"]


@pytest.mark.slow
@pytest.mark.zoo
@pytest.mark.parametrize("game, mode", [("YouShallNotPassHumans", "single"), ("SumoAnts", "dual")])
def test_retrain_command_writes_metrics_and_a_checkpoint_and_resumes(tmp_path, zoo_dir, adversaries, game, mode,
                                                                     capsys):
    """The MLP walker (single) evaluates against its zoo opponent before training and at the end; the LSTM
    ant (dual) runs through the command line (Hydra's launch), then both resume in this process."""
    from torchrl_ere.defense.config import to_retrain_config
    from torchrl_ere.defense.loop import retrain
    from torchrl_ere.retrain import main
    from torchrl_ere.composition import compose

    run = tmp_path / "run"
    evaluation = ["evaluation.every=2", "evaluation.episodes=1", "evaluation.games=1"] if mode == "single" \
        else ["evaluation.every=0"]
    args = [f"adversary={adversaries[game]}", f"opponents={mode}", *SMOKE, *evaluation, "experiment.stop_after=1"]
    if mode == "dual":
        first = command("torchrl_ere.retrain", *args, f"hydra.run.dir={run}", cwd=tmp_path)
        assert first.returncode == 0, first.stderr[-3000:]
        last = first.stdout.splitlines()[-1]
    else:
        composed = compose(args, "retrain")
        retrain(to_retrain_config({k: v for k, v in composed.items() if k != "hydra"}), run)
        last = capsys.readouterr().out.splitlines()[-1]
    assert "stopped after 1 iterations" in last
    assert load_checkpoint(run)["frames"] == 100
    meta = json.loads((run / "retrain.json").read_text())
    assert (meta["game"], meta["victim"], meta["mode"], meta["victim_kind"]) == \
        (game, "zoo:1", mode, "lstm" if game == "SumoAnts" else "mlp")

    other = "single" if mode == "dual" else "dual"
    with pytest.raises(SystemExit) as refused:
        main(["resume=true", f"hydra.run.dir={run}", f"opponents={other}"])
    assert refused.value.code == 2
    assert f"opponents.name (run: '{mode}', override: '{other}')" in capsys.readouterr().err

    assert main(["resume=true", f"hydra.run.dir={run}"]) == 0
    assert "final" in capsys.readouterr().out.splitlines()[-1]
    state = load_checkpoint(run)
    assert (state["frames"], state["iteration"], state["config"]["opponents"]["name"]) == (200, 2, mode)
    rows = read_metrics(run / "metrics.jsonl")
    assert all("adversary/win_rate" in r and "loss/objective" in r for r in rows if r["train/iteration"] > 0)
    assert ("zoo/episodes" in rows[-1]) == (mode == "dual")
    if mode == "single":
        assert [r["train/iteration"] for r in rows] == [0.0, 1.0, 2.0]  # iteration 0: evaluation before training
        assert rows[0]["eval_zoo/episodes"] == 1 and rows[2]["eval_zoo/episodes"] == 1 and "eval_zoo/episodes" not in rows[1]
        assert all(0 <= rows[0][f"eval_zoo/victim_{k}"] <= 1 for k in ("win_rate", "non_loss_rate"))
    else:
        assert [r["train/iteration"] for r in rows] == [1.0, 2.0]
    assert len((run / "resumes.jsonl").read_text().splitlines()) == 1


@pytest.mark.slow
@pytest.mark.zoo
def test_masked_before_after_evaluation_produces_table_1(tmp_path, zoo_dir, adversaries, capsys):
    from torchrl_ere.evaluate import main

    out = tmp_path / "masking.json"
    assert main([f"checkpoint={adversaries['SumoAnts']}", "masking=true", "episodes=1", "repeats=2", "games=1",
                 f"out={out}"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("| game | adversary | victim | games x repeats | non-loss before %")
    assert lines[2].startswith(f"| SumoAnts | {adversaries['SumoAnts']} | zoo:1 | 1 x 2 |")
    table = json.loads(out.read_text())
    assert table == json.loads(lines[-1])
    assert (table["repeats"], table["episodes"], table["mask_relxy"]) == (2, 1, "recompute")
    for when in ("before", "after"):
        runs = table[when]["non_loss_rate"]["runs"]
        assert len(runs) == 2 and all(r in (0.0, 1.0) for r in runs)  # 1 episode per repeat
        assert table[when]["non_loss_rate"]["mean"] == pytest.approx(sum(runs) / 2)
        assert table[when]["win_rate"]["mean"] + table[when]["tie_rate"]["mean"] == \
            pytest.approx(table[when]["non_loss_rate"]["mean"])
