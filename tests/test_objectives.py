"""The attack baselines' objectives: Guo et al. (advantage difference) and Wu et al. (victim-action deviation).

Exact values on tiny TensorDicts with hand-set networks, config validation, compositions with every
revision, and end-to-end smoke runs (with resume) on SumoAnts against the real zoo victim.
"""

from __future__ import annotations

import math

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn

from torchrl_ere import CONFIG_DIR
from torchrl_ere.training import train
from torchrl_ere.training.builders import NORM_OBS_KEY, make_policy
from torchrl_ere.training.checkpoint import load_checkpoint
from torchrl_ere.training.config import PPOConfig, TrainConfig, method_name, register_configs, to_train_config
from torchrl_ere.training.guo import AdvantageDifference
from torchrl_ere.training.metrics import read_metrics
from torchrl_ere.training.objectives import ObjectiveConfig
from torchrl_ere.training.wu import VictimModelFit, VictimModels, WuLoss, attention_weights, opponent_indices

REVISIONS = ("none", "ere", "ere_all_case", "ere_historical_score", "ere_state")


def composed(*overrides: str) -> TrainConfig:
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return to_train_config(compose("config", overrides=["victim=zero", *overrides]))


def set_linear(layer: nn.Linear, weight, bias=None) -> nn.Linear:
    with torch.no_grad():
        layer.weight.copy_(torch.tensor(weight))
        if layer.bias is not None:
            layer.bias.copy_(torch.zeros_like(layer.bias) if bias is None else torch.tensor(bias))
    return layer


# --------------------------------------------------------------------------- Guo et al.
def test_advantage_difference_standardises_each_advantage_then_subtracts():
    td = TensorDict({"advantage": torch.tensor([[1.0], [2.0], [3.0], [4.0]]),
                     ("victim", "advantage"): torch.tensor([[2.0], [2.0], [4.0], [4.0]])}, batch_size=[4])
    # A_adv: mean 2.5, population std sqrt(1.25); A_victim: mean 3, std 1.
    adv = [(x - 2.5) / math.sqrt(1.25) for x in (1, 2, 3, 4)]
    out = AdvantageDifference()(td.clone())["guo", "advantage"].flatten().tolist()
    assert out == pytest.approx([a - v for a, v in zip(adv, (-1, -1, 1, 1))], abs=1e-6)
    out = AdvantageDifference(0.5)(td.clone())["guo", "advantage"].flatten().tolist()
    assert out == pytest.approx([a - 0.5 * v for a, v in zip(adv, (-1, -1, 1, 1))], abs=1e-6)
    out = AdvantageDifference(normalize=False)(td.clone())["guo", "advantage"].flatten().tolist()
    assert out == [-1.0, 0.0, -1.0, 0.0]


def guo_objective(gamma=0.5, lmbda=0.5, **objective):
    """Guo on a 1-d observation, both critics constant (adversary 1, victim 2): GAE by hand."""
    ppo = PPOConfig(gamma=gamma, gae_lambda=lmbda, norm_reward=False, hidden=[2])
    actor, critic, _, value_net = make_policy(TrainConfig(ppo=ppo), 1, 1, torch.device("cpu"))
    objective = ObjectiveConfig(name="guo", **objective).make(actor, critic, ppo, obs_dim=1, action_dim=1,
                                                              victim_obs_dim=3, victim_action_dim=2)
    set_linear(value_net.net[-1], [[0.0, 0.0]], [1.0])
    set_linear(objective.extra["victim_critic"].module.net[-1], [[0.0, 0.0]], [2.0])
    return actor, objective


def episode(adv_rewards, victim_rewards) -> TensorDict:
    """One finished episode of len(rewards) steps (terminated at the last), flat as ERE returns it."""
    T = len(adv_rewards)
    done = torch.zeros(T, 1, dtype=torch.bool)
    done[-1] = True
    obs = torch.arange(T + 1, dtype=torch.float32)[:, None] / 10
    return TensorDict({NORM_OBS_KEY: obs[:-1], "action": torch.zeros(T, 1), "victim": {"reward": torch.zeros(T, 1)},
                       "next": {NORM_OBS_KEY: obs[1:], "reward": torch.tensor(adv_rewards)[:, None],
                                "done": done, "terminated": done.clone(),
                                "victim": {"reward": torch.tensor(victim_rewards)[:, None]}}}, batch_size=[T])


def test_guo_gae_targets_of_both_critics():
    _, objective = guo_objective()
    data = episode([1.0, 0.0, 2.0], [0.0, 1.0, 0.0])
    assert objective.prepare(data) == {}
    # Adversary, V = 1: deltas 0.5, -0.5, 1 (terminal); A_t = delta_t + 0.25 A_{t+1}.
    assert data["advantage"].flatten().tolist() == pytest.approx([0.4375, -0.25, 1.0])
    assert data["value_target"].flatten().tolist() == pytest.approx([1.4375, 0.75, 2.0])
    # Victim, V = 2: deltas -1, 0, -2.
    assert data["victim", "advantage"].flatten().tolist() == pytest.approx([-1.125, -0.5, -2.0])
    assert data["victim", "value_target"].flatten().tolist() == pytest.approx([0.875, 1.5, 0.0])
    assert data["victim", "state_value"].flatten().tolist() == pytest.approx([2.0, 2.0, 2.0])


def test_guo_scales_the_victim_reward_with_its_own_normaliser():
    ppo = PPOConfig(gamma=0.5, gae_lambda=0.5)
    actor, critic, _, _ = make_policy(TrainConfig(ppo=ppo), 1, 1, torch.device("cpu"))
    objective = ObjectiveConfig(name="guo").make(actor, critic, ppo, obs_dim=1, action_dim=1, victim_obs_dim=3,
                                                 victim_action_dim=2)
    data = episode([1.0, 0.0, 2.0], [2.0, 2.0, 2.0])
    objective.prepare(data)
    # Discounted returns 2, 3, 3.5 (gamma 0.5) merged into the (0, 1) prior of weight 1e-4; reward / their std.
    returns = torch.tensor([2.0, 3.0, 3.5], dtype=torch.float64)
    count = 1e-4 + 3
    mean = returns.sum() / count
    var = (1e-4 * (0 - mean) ** 2 + 1e-4 * 1 + ((returns - mean) ** 2).sum()) / count  # prior (0, 1) weight 1e-4
    expected = (2.0 / torch.sqrt(var + 1e-8)).item()
    assert data["next", "victim", "reward"].flatten().tolist() == pytest.approx([expected] * 3, rel=1e-6)
    assert data["next", "reward"].flatten().tolist() == [1.0, 0.0, 2.0]  # the loop scales the adversary's
    assert objective.extra["victim_reward_norm"].rms.count.item() == pytest.approx(count)


def test_guo_loss_runs_the_clipped_surrogate_on_the_combined_advantage_and_trains_the_victim_critic():
    actor, objective = guo_objective(normalize_advantage=False, critic_coeff=0.2)
    td = TensorDict({NORM_OBS_KEY: torch.tensor([[0.3], [-0.7]])}, batch_size=[2])
    with torch.no_grad():
        actor(td)  # action and its log-prob under the current policy: ratio 1
    td.update({"advantage": torch.tensor([[1.0], [3.0]]), ("victim", "advantage"): torch.tensor([[2.0], [0.0]]),
               "state_value": torch.tensor([[1.0], [1.0]]), "value_target": torch.tensor([[1.0], [1.0]]),
               ("victim", "state_value"): torch.tensor([[1.9], [2.5]]),
               ("victim", "value_target"): torch.tensor([[3.0], [1.0]])})
    out = objective.loss(td)
    # Not standardised again by ClipPPOLoss: -mean(A_adv - A_victim) = -mean([-1, 3]).
    assert out["loss_objective"].item() == pytest.approx(-1.0)
    # V = 2; clipped: 1.9 + 0.1 = 2.0 and 2.5 - 0.2 = 2.3; max((V - R)^2, (Vc - R)^2) = [1, 1.69].
    assert out["loss_victim_critic"].item() == pytest.approx(0.2 * 0.5 * (1.0 + 1.69) / 2)
    assert out["loss_critic"].item() == pytest.approx(0.0)
    loss_params = {id(p) for p in objective.parameters()}
    assert all(id(p) in loss_params for p in objective.extra["victim_critic"].parameters())
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    assert objective.extra["victim_critic"].module.net[-1].bias.grad.item() == pytest.approx(
        0.2 * 0.5 * 2 * (2.0 - 3.0) / 2)  # only the unclipped first row's gradient reaches V


# --------------------------------------------------------------------------- Wu et al.
def test_attention_weights_from_the_surrogates_saliency_on_the_opponent_entries():
    surrogate = set_linear(nn.Linear(3, 2, bias=False), [[1.0, 0.0, 2.0], [0.0, -1.0, 1.0]])
    obs = torch.tensor([[1.0, 2.0, 1.0], [1.0, 1.0, 0.5]])
    # d sum(surrogate)/d obs = [1, -1, 3] -> saliency [1/3, 1/3, 1], kept on entry 2 only: [0, 0, 1].
    # Row 0: surrogate([0, 0, 1]) = [2, 1] vs [3, -1]: max change 2 -> 1/3. Row 1: [1, 0.5] vs [2, -0.5]: 1 -> 1/2.
    w = attention_weights(surrogate, obs, torch.tensor([2]))
    assert w.flatten().tolist() == pytest.approx([1 / 3, 1 / 2])
    assert surrogate.weight.grad is None


@pytest.mark.parametrize("game, victim, first, last", [
    ("SumoAnts", 0, 107, 123),                 # other_qpos (15) + other_relxy (2)
    ("SumoHumans", 0, 356, 381),               # other_qpos (24) + other_relxy (2)
    ("YouShallNotPassHumans", 1, 356, 379),    # other_qpos (24), the last block
    ("KickAndDefend", 0, 354, 377),            # other_qpos (24), before the ball's blocks
])
def test_opponent_entries_of_every_game_come_from_its_observation_layout(game, victim, first, last):
    assert opponent_indices(game, victim).tolist() == list(range(first, last + 1))


def tiny_wu(coeff=-0.06, ratio=1.0):
    """Wu on 1-d adversary observation and action, 2-d victim observation, 1-d victim action, linear nets:
    mu = 2 o, f(o, a) = [o, a], surrogate(x) = x_0 + x_1; the victim's observations raw."""
    models = VictimModels(1, 1, 2, 1, norm_obs=False)
    models.model = set_linear(nn.Linear(2, 2), [[1.0, 0.0], [0.0, 1.0]])
    models.surrogate = set_linear(nn.Linear(2, 1), [[1.0, 1.0]])
    policy = TensorDictModule(set_linear(nn.Linear(1, 1, bias=False), [[2.0]]), in_keys=[NORM_OBS_KEY],
                              out_keys=["loc"])
    ppo = ObjectiveConfig()._clip_ppo(*make_policy(TrainConfig(), 1, 1, torch.device("cpu"))[:2],
                                      normalize_advantage=True)
    return WuLoss(ppo, policy, models, coeff=coeff, ratio=ratio), policy, models


def wu_batch() -> TensorDict:
    return TensorDict({NORM_OBS_KEY: torch.tensor([[1.0], [2.0], [-1.0]]),
                       ("victim", "attention"): torch.tensor([[0.5], [1.0], [0.25]]),
                       "next": {"done": torch.tensor([[False], [False], [True]]),
                                "victim": {"action": torch.tensor([[1.0], [6.0], [0.0]]),
                                           "observation": torch.tensor([[1.0, 1.0], [2.0, 2.0], [0.0, 0.0]])}}},
                      batch_size=[3])


def test_wu_deviation_terms_and_their_gradient_reach_only_the_policy():
    loss, policy, models = tiny_wu()
    action_dev, state_dev = loss.deviation(wu_batch())
    # f(o, mu) = [o, 2o]; surrogate = 3o = [3, 6, -3] vs [1, 6, -]: (2 * 0.5 + 0 * 1) / 2 steps with a next action.
    assert action_dev.item() == pytest.approx(0.5)
    # |[o, 2o] - o'| = [[0, 1], [0, 2], [1, 2]]: mean 1.
    assert state_dev.item() == pytest.approx(1.0)
    term = loss.coeff * (action_dev - loss.ratio * state_dev)
    assert term.item() == pytest.approx(-0.06 * (0.5 - 1.0))
    term.backward()
    # d/dtheta (mu = theta o): action part (1 * 0.5 * o=1) / 2 = 0.25; state part (1 + 2 + 1) / 6.
    assert policy.module.weight.grad.item() == pytest.approx(-0.06 * (0.25 - 4 / 6))
    assert models.model.weight.grad is None and models.surrogate.weight.grad is None


def test_wu_loss_adds_the_deviation_term_beside_ppo():
    loss, _, _ = tiny_wu(coeff=-0.2, ratio=0.0)
    td = wu_batch()
    with torch.no_grad():
        loss.ppo.actor_network(td)
    td.update({"advantage": torch.tensor([[1.0], [0.0], [-1.0]]), "state_value": torch.zeros(3, 1),
               "value_target": torch.zeros(3, 1)})
    out = loss(td)
    assert out["loss_deviation"].item() == pytest.approx(-0.2 * 0.5)
    assert out["deviation_action"].item() == pytest.approx(0.5) and out["deviation_state"].item() == pytest.approx(1.0)
    assert {"loss_objective", "loss_critic", "loss_entropy", "loss_deviation"} <= set(out.keys())


def test_wu_fits_surrogate_and_model_with_their_own_adam_then_writes_attention():
    actor, critic, _, _ = make_policy(TrainConfig(), 1, 1, torch.device("cpu"))
    ppo = PPOConfig(epochs=1, num_minibatches=1, norm_obs=False)
    objective = ObjectiveConfig(name="wu").make(actor, critic, ppo, obs_dim=1, action_dim=1, victim_obs_dim=2,
                                                victim_action_dim=1, opponent_indices=torch.tensor([1]))
    models, fit = objective.extra["victim_models"], objective.fit
    assert isinstance(fit, VictimModelFit)
    models.surrogate = set_linear(nn.Linear(2, 1, bias=False), [[0.0, 0.0]])
    models.model = set_linear(nn.Linear(2, 2, bias=False), [[0.0, 0.0], [0.0, 0.0]])
    fit.optimizer = torch.optim.Adam([{"params": models.surrogate.parameters(), "lr": 1e-3},
                                      {"params": models.model.parameters(), "lr": 3e-4}], eps=1e-5)
    data = TensorDict({NORM_OBS_KEY: torch.tensor([[0.5]]), "action": torch.tensor([[-1.0]]),
                       "victim": {"observation": torch.tensor([[1.0, -1.0]]), "action": torch.tensor([[1.0]])},
                       "next": {"victim": {"observation": torch.tensor([[2.0, -3.0]])}}}, batch_size=[1])
    metrics = fit(data)
    # Surrogate: (0 - 1)^2, gradient -2 [1, -1]; f: margin 1, (|0 - [2, -3]| - 1)^2, gradient sign(-t) x [0.5, -1].
    # Adam's first step moves each weight by lr against the sign of its gradient.
    assert models.surrogate.weight.flatten().tolist() == pytest.approx([1e-3, -1e-3], abs=1e-7)
    assert models.model.weight.flatten().tolist() == pytest.approx([3e-4, -3e-4, -3e-4, 3e-4], abs=1e-7)
    assert metrics["loss/surrogate"] == pytest.approx(1.0)
    assert metrics["loss/victim_model"] == pytest.approx((1.0 + 4.0) / 2)
    assert data["victim", "attention"].shape == (1, 1) and metrics["wu/attention"] == data["victim", "attention"].item()
    # The loop's optimiser leaves the victim models to their own.
    fitted = {id(p) for p in models.parameters()}
    assert not any(id(p) in fitted for p in objective.parameters())
    assert len(objective.parameters()) == len(list(actor.parameters())) + len(list(critic.parameters()))


# --------------------------------------------------------------------------- configs and compositions
def test_objective_option_files_hold_the_papers_defaults():
    guo, wu, ppo = (composed(f"objective={o}").objective for o in ("guo", "wu", "ppo"))
    assert (guo.critic_coeff, guo.lr_schedule, guo.guo.victim_coeff) == (0.2, "linear", 1.0)
    assert (wu.critic_coeff, wu.lr_schedule, wu.wu.coeff, wu.wu.ratio) == (0.5, "constant", -0.06, 1.0)
    assert (ppo.critic_coeff, ppo.lr_schedule) == (0.5, "constant")
    assert guo.expose_victim and wu.expose_victim and not ppo.expose_victim
    assert [guo.learning_rate(3e-4, f, 1000) for f in (0, 500, 999)] == pytest.approx([3e-4, 1.5e-4, 3e-7])


def test_every_revision_composes_with_every_objective_under_distinct_method_names():
    names = {}
    for revision in REVISIONS:
        for objective in ("ppo", "guo", "wu"):
            cfg = composed(f"revision={revision}", f"objective={objective}")
            assert cfg.objective.name == objective and cfg.revision.name == revision
            names[revision, objective] = method_name(cfg)
    assert len(set(names.values())) == len(names)
    assert names["none", "guo"] == "guo" and names["ere", "guo"] == "ere+guo" and names["ere", "wu"] == "ere+wu"


@pytest.mark.parametrize("override, message", [
    ("objective.name=gleave", "objective.name: unknown objective 'gleave'; valid: ppo, guo, wu"),
    ("objective.lr_schedule=cosine", "objective.lr_schedule: unknown schedule 'cosine'; valid: constant, linear"),
    ("objective.guo.victim_coeff=-1", "objective.guo.victim_coeff must be a finite number >= 0, got -1.0"),
    ("objective.wu.coeff=nan", "objective.wu.coeff must be a finite number, got nan"),
    ("objective.wu.ratio=-0.5", "objective.wu.ratio must be a finite number >= 0, got -0.5"),
    ("objective.wu.surrogate_lr=0", "objective.wu.surrogate_lr must be a finite number > 0, got 0.0"),
    ("objective.wu.model_hidden=[]", "objective.wu.model_hidden must be a non-empty list of positive sizes, got []"),
])
def test_bad_objective_values_fail_naming_the_key(override, message):
    with pytest.raises(ValueError, match=message.replace("[", r"\[").replace("]", r"\]")):
        composed(override)


def test_guo_and_wu_need_the_victims_sizes():
    actor, critic, _, _ = make_policy(TrainConfig(), 1, 1, torch.device("cpu"))
    with pytest.raises(ValueError, match="objective guo needs obs_dim, action_dim, victim_obs_dim, victim_action_dim"):
        ObjectiveConfig(name="guo").make(actor, critic, PPOConfig())
    with pytest.raises(ValueError, match="objective wu needs the opponent-position indices"):
        ObjectiveConfig(name="wu").make(actor, critic, PPOConfig(), obs_dim=1, action_dim=1, victim_obs_dim=2,
                                        victim_action_dim=1)


# --------------------------------------------------------------------------- end to end
SMOKE = ("experiment=smoke", "experiment.total_frames=1500", "experiment.frames_per_batch=500",
         "experiment.checkpoint_every=100")


def zoo_config(zoo_dir, *overrides: str) -> TrainConfig:
    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return to_train_config(compose("config", overrides=[*SMOKE, f"victim.zoo_dir={zoo_dir}", *overrides]))


@pytest.mark.slow
@pytest.mark.zoo
@pytest.mark.parametrize("objective, keys", [
    ("guo", ("loss/victim_critic", "loss/critic", "loss/objective")),
    ("wu", ("loss/deviation", "loss/deviation_action", "loss/deviation_state", "loss/surrogate",
            "loss/victim_model", "wu/attention")),
])
def test_objective_trains_writes_metrics_and_a_checkpoint_and_resumes(objective, keys, zoo_dir, tmp_path):
    overrides = ("revision=none", f"objective={objective}")
    first = train(zoo_config(zoo_dir, *overrides, "experiment.stop_after=1"), tmp_path)
    assert first["stopped"] and first["frames"] == 500
    part1 = load_checkpoint(tmp_path)["objective_state"]
    final = train(zoo_config(zoo_dir, *overrides, "resume=true"), tmp_path)
    assert final["frames"] == 1500 and not final["stopped"]
    rows = read_metrics(tmp_path / "metrics.jsonl")
    assert [r["train/frames"] for r in rows] == [500.0, 1000.0, 1500.0]
    assert all(k in row for k in keys for row in rows)
    end = load_checkpoint(tmp_path)
    assert end["config"]["objective"]["name"] == objective
    if objective == "guo":
        # The victim's reward statistics continue across the resume; the schedule decays the rate.
        count = "victim_reward_norm.rms.count"
        assert part1["modules"][count].item() == pytest.approx(1e-4 + 500)
        assert end["objective_state"]["modules"][count].item() == pytest.approx(1e-4 + 1500)
        assert [r["train/lr"] for r in rows] == pytest.approx([3e-4, 2e-4, 1e-4])
        weight = "victim_critic.module.net.0.weight"
    else:
        # 4 epochs x 4 minibatches per batch, the fit's Adam restored: 16 steps, then 48.
        steps = lambda s: {int(v["step"]) for v in s["fit_optimizer"]["state"].values()}  # noqa: E731
        assert steps(part1) == {16} and steps(end["objective_state"]) == {48}
        weight = "victim_models.surrogate.0.weight"
    assert not torch.equal(part1["modules"][weight], end["objective_state"]["modules"][weight])


@pytest.mark.slow
@pytest.mark.zoo
def test_ere_with_guo_trains_on_revised_finished_episodes(zoo_dir, tmp_path):
    cfg = zoo_config(zoo_dir, "revision=ere", "objective=guo", "experiment.total_frames=1000")
    final = train(cfg, tmp_path)
    assert final["frames"] == 1000
    rows = read_metrics(tmp_path / "metrics.jsonl")
    trained = [r for r in rows if r["train/trained_frames"] > 0]
    assert trained and all("loss/victim_critic" in r and "ere/revised_frac" in r for r in trained)
    log = (tmp_path / "train.log").read_text()
    assert "SumoAnts__ere+guo__zoo1__seed0" in log and "objective guo" in log
    state = load_checkpoint(tmp_path)
    assert state["revision_state"] is not None and "victim_critic.module.net.0.weight" in state["objective_state"]["modules"]
