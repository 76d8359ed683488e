"""ERE in TorchRL's own PPO script, and batches in which no episode finished.

``test_ppo_mujoco_loop_with_revised_collector`` replays the loop of torchrl's
``sota-implementations/ppo/ppo_mujoco.py`` (0.14.1) line for line - collector, then per epoch GAE
on the whole batch, ``data_buffer.extend(data.reshape(-1))``, ``for k, batch in
enumerate(data_buffer)`` ClipPPOLoss updates into ``losses[j, k]`` - with the README's changed
lines (the collector is a ``RevisedCollector``), on a small real game.
"""

from __future__ import annotations

import collections
import copy
import difflib
import functools
import math
import os
import re
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import AddStateIndependentNormalScale, TensorDictModule
from torchrl.collectors import Collector, MultiAsyncCollector
from torchrl.data import LazyTensorStorage, ReplayBuffer, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import Compose, GymEnv, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value.advantages import GAE

from torchrl_ere import EpisodicMemory, EpisodicRewardRevision, OutcomeInfoReader, RevisedCollector, has_steps
from torchrl_ere.games import AdversaryEnv

GAME, OBS, ACT = "YouShallNotPassHumans", 380, 17  # a lifeless walker falls within ~100 steps: many episodes


def make_env(num_games=2, max_steps=None):
    env = AdversaryEnv(GAME, lambda obs: torch.zeros(obs.shape[0], ACT), num_games=num_games, seed=0)
    return TransformedEnv(env, Compose(RewardSum(), StepCounter(max_steps)))


def make_models():
    """utils_mujoco.make_ppo_models_state, shrunk."""
    env = make_env()
    spec = env.action_spec_unbatched
    actor = ProbabilisticActor(
        TensorDictModule(torch.nn.Sequential(MLP(in_features=OBS, out_features=ACT, num_cells=[16],
                                                 activation_class=torch.nn.Tanh),
                                             AddStateIndependentNormalScale(ACT, scale_lb=1e-8)),
                         in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], spec=env.full_action_spec_unbatched, distribution_class=TanhNormal,
        distribution_kwargs={"low": spec.space.low, "high": spec.space.high, "tanh_loc": False},
        return_log_prob=True)
    critic = ValueOperator(MLP(in_features=OBS, out_features=1, num_cells=[16], activation_class=torch.nn.Tanh),
                           in_keys=["observation"])
    env.close()
    return actor, critic


def rows(td):
    """(trajectory id, step) of every row: a row's identity across batches."""
    return list(zip(td["collector", "traj_ids"].reshape(-1).tolist(), td["step_count"].reshape(-1).tolist()))


@pytest.mark.slow
@pytest.mark.parametrize("route", ["revised_collector", "revised_collector_fresh", "postproc_fresh"])
def test_ppo_mujoco_loop_with_revised_collector(route):
    """The README's two routes: a RevisedCollector (held episodes, one update old) and, with
    ``unfinished="train"``, either collector (every batch as collected, nothing old)."""
    torch.manual_seed(0)
    frames_per_batch, total_frames, mini_batch_size, ppo_epochs = 200, 600, 50, 2
    actor, critic = make_models()
    fresh = route.endswith("_fresh")
    revision = EpisodicRewardRevision(EpisodicMemory(OBS, hidden=8, mlp=8), k=3, group_size=4, eps=0.5,
                                      mode="all_case", unfinished="train" if fresh else "hold")
    # --- the script's setup, with the README's lines ---
    kwargs = dict(create_env_fn=make_env(), policy=actor, frames_per_batch=frames_per_batch,
                  total_frames=total_frames, max_frames_per_traj=-1, auto_register_policy_transforms=False)
    if route == "postproc_fresh":
        collector = Collector(**kwargs, postproc=revision)
    else:
        collector = RevisedCollector(revision=revision, **kwargs)
    data_buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(frames_per_batch),
                                         sampler=SamplerWithoutReplacement(), batch_size=mini_batch_size)
    adv_module = GAE(gamma=0.99, lmbda=0.95, value_network=critic, average_gae=False)
    loss_module = ClipPPOLoss(actor_network=actor, critic_network=critic, clip_epsilon=0.2, entropy_coeff=0.0,
                              critic_coeff=0.25, normalize_advantage=True)
    optim = torch.optim.Adam(loss_module.parameters(), lr=3e-4)
    num_mini_batches = frames_per_batch // mini_batch_size
    losses = TensorDict(batch_size=[ppo_epochs, num_mini_batches])

    # --- the script's main loop (timers, eval, logging, checkpoints left out) ---
    collected_frames, seen, episodes, revised = 0, [], collections.Counter(), False
    collector_iter = iter(collector)
    total_iter = len(collector)
    for i in range(total_iter):
        data = next(collector_iter)
        # How old each step is: batches yielded before it was collected. A held batch waits for its
        # episodes to finish, so none of its steps is newer than this update and some are older; a fresh
        # one was collected by the policy of this update.
        if route != "postproc_fresh":
            age = i - data["collector", "policy_version"]
            assert (age == 0).all() if fresh else age.min() >= 0 and (i == 0 or age.max() >= 1)
        else:
            assert data.shape == (2, frames_per_batch // 2)  # as collected: [games, steps]
        frames_in_batch = data.numel()
        collected_frames += frames_in_batch
        episode_rewards = data["next", "episode_reward"][data["next", "done"]]
        episodes.update(data["collector", "traj_ids"][data["next", "done"].squeeze(-1)].tolist())
        batch_rows = rows(data)
        seen += batch_rows
        losses.zero_()
        for j in range(ppo_epochs):
            with torch.no_grad():
                data = adv_module(data)
            # Advantages on the revised rewards: what GAE on the environment reward gives differs.
            env_reward = data.exclude("advantage", "value_target").clone()
            env_reward["next", "reward"] = data["next", "reward_env"]
            if data["ere", "revised"].any():
                revised = True
                with torch.no_grad():
                    assert not torch.allclose(adv_module(env_reward)["advantage"], data["advantage"])
            else:
                assert fresh, "a held batch holds finished episodes only: all_case revises some of their steps"
            data_reshape = data.reshape(-1)
            data_buffer.extend(data_reshape)
            epoch_rows = []
            for k, batch in enumerate(data_buffer):
                epoch_rows += rows(batch)
                loss = loss_module(batch)
                total = loss["loss_critic"] + loss["loss_objective"] + loss["loss_entropy"]
                optim.zero_grad()
                total.backward()
                optim.step()
                losses[j, k] = loss.select("loss_critic", "loss_entropy", "loss_objective").detach()
            # Each epoch trains on exactly this batch's rows, each once: nothing stale, nothing twice.
            assert sorted(epoch_rows) == sorted(batch_rows) and k == num_mini_batches - 1
        assert all(math.isfinite(v) for v in losses.apply(lambda x: x.float().mean(), batch_size=[]).values())
        assert len(episode_rewards) == data["next", "done"].sum()
        collector.update_policy_weights_()
    collector.shutdown()

    # Frames: the loop counts the frames it trained on and reaches total_frames in len(collector) batches.
    assert collected_frames == total_frames == total_iter * frames_per_batch
    assert revised
    if route != "postproc_fresh":
        assert collector.env_frames == collected_frames if fresh else collector.env_frames >= collected_frames
    # Every row at most once over the run; every episode whose last step was trained on was trained whole.
    assert len(seen) == len(set(seen))
    assert max(episodes.values()) == 1 and len(episodes) >= 3
    by_traj = collections.defaultdict(list)
    for traj, step in seen:
        by_traj[traj].append(step)
    for traj in episodes:
        assert sorted(by_traj[traj]) == list(range(len(by_traj[traj])))  # root step_count starts at 0


OFFICIAL = Path(sysconfig.get_paths()["purelib"]) / "sota-implementations" / "ppo"
README = Path(__file__).resolve().parents[1] / "README.md"
# The README's lines: (file, anchor line, replacement lines), for both routes.
OBS_DIM = 'train_env.observation_spec["observation"].shape[-1]'
INFO_READER = [  # the outcome from Gymnasium's info, failing at once where the env reports none
    ("utils_mujoco.py", "from torchrl.envs.libs.gym import GymEnv\n",
     "from torchrl.envs.libs.gym import GymEnv\nfrom torchrl_ere import OutcomeInfoReader\n"),
    ("utils_mujoco.py", "            env_name, device=device, from_pixels=from_pixels, pixels_only=False\n        )\n",
     "            env_name, device=device, from_pixels=from_pixels, pixels_only=False\n        )\n"
     "        env.set_info_dict_reader(OutcomeInfoReader())\n"),
]
DROP_IN = {
    "fresh": [  # the revision as the collector's postproc, unfinished episodes trained at once
        ("ppo_mujoco.py", "from utils_mujoco import eval_model, get_vecnorm_state, make_env, make_ppo_models\n",
         "from utils_mujoco import eval_model, get_vecnorm_state, make_env, make_ppo_models\n"
         "from torchrl_ere import EpisodicMemory, EpisodicRewardRevision\n"),
        ("ppo_mujoco.py", "    collector = Collector(\n",
         "    collector = Collector(\n"
         f"        postproc=EpisodicRewardRevision(EpisodicMemory({OBS_DIM}), unfinished=\"train\"),\n"),
        *INFO_READER],
    "held": [  # a RevisedCollector, whole episodes revised, batches one update old
        ("ppo_mujoco.py", "from utils_mujoco import eval_model, get_vecnorm_state, make_env, make_ppo_models\n",
         "from utils_mujoco import eval_model, get_vecnorm_state, make_env, make_ppo_models\n"
         "from torchrl_ere import EpisodicMemory, EpisodicRewardRevision, RevisedCollector\n"),
        ("ppo_mujoco.py", "    collector = Collector(\n",
         "    collector = RevisedCollector(\n"
         f"        revision=EpisodicRewardRevision(EpisodicMemory({OBS_DIM})),\n"),
        *INFO_READER],
}


def changed_lines(original: str, text: str) -> int:
    """``diff -u original text | grep -c '^[+-][^+-]'``: every removed and every added line."""
    diff = difflib.unified_diff(original.splitlines(), text.splitlines(), lineterm="")
    return sum(1 for line in diff if re.match(r"[+-][^+-]", line))


CONFIG = """\
env: {env_name: torchrl_ere/YouShallNotPassHumans-adversary-v0, backend: gym, config_overrides: null, num_envs: 1,
      batch_mode: parallel, normalize_observation: true, max_episode_steps: null}
collector: {frames_per_batch: 512, total_frames: 1024}
logger: {backend: "", project_name: x, group_name: null, exp_name: ere, test_interval: 1000000,
         num_test_episodes: 1, video: false}
optim: {lr: 3.0e-4, device: cpu, anneal_lr: true}
loss: {gamma: 0.99, mini_batch_size: 128, ppo_epochs: 1, gae_lambda: 0.95, clip_epsilon: 0.2,
       anneal_clip_epsilon: false, critic_coeff: 0.25, entropy_coeff: 0.0, loss_critic_type: l2}
compile: {compile: false, compile_mode: null, cudagraphs: false}
checkpoint: {path: null, interval: 0}
"""


@pytest.mark.parametrize("route, lines", [("fresh", 4), ("held", 6)])
def test_the_readme_prints_the_tested_lines_and_their_count(route, lines):
    """Every line the drop-in test writes into the script is in the README, with the count the README
    states, counted as it says (``diff -u``, removed and added lines)."""
    readme = README.read_text()
    for _, anchor, replacement in DROP_IN[route]:
        for line in replacement.splitlines():
            assert line.strip() in readme, line
    assert f"*{route.capitalize()}* ({lines} changed lines" in readme
    original = "".join(anchor for _, anchor, _ in DROP_IN[route])
    assert changed_lines(original, "".join(replacement for _, _, replacement in DROP_IN[route])) == lines


@pytest.mark.slow
@pytest.mark.zoo
@pytest.mark.parametrize("route, lines", [("fresh", 4), ("held", 6)])
def test_official_ppo_mujoco_script_trains_with_ere(tmp_path, zoo_dir, route, lines):
    """torchrl's own ppo_mujoco.py, from site-packages, with the README's lines, end to end."""
    if not (OFFICIAL / "ppo_mujoco.py").is_file():
        pytest.skip(f"torchrl's sota-implementations are not installed ({OFFICIAL})")
    changed = 0
    for name in ("ppo_mujoco.py", "utils_mujoco.py"):
        original = (OFFICIAL / name).read_text()
        text = original
        for file, anchor, replacement in DROP_IN[route]:
            if file == name:
                assert text.count(anchor) == 1, f"{name} changed upstream: {anchor!r} not found once"
                text = text.replace(anchor, replacement)
        (tmp_path / name).write_text(text)
        changed += changed_lines(original, text)
    assert changed == lines
    (tmp_path / "config_mujoco.yaml").write_text(CONFIG)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path), "TORCHRL_ERE_ZOO": str(zoo_dir),
           "MUJOCO_GL": "egl"}
    res = subprocess.run([sys.executable, "ppo_mujoco.py", f"hydra.run.dir={tmp_path / 'run'}"], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "1024/1024" in res.stderr  # the script's progress bar reached total_frames


def test_revised_collector_arguments_fail_loudly():
    revision = EpisodicRewardRevision(EpisodicMemory(OBS, hidden=8, mlp=8))
    with pytest.raises(TypeError, match="RewardRevision"):
        RevisedCollector(make_env(), revision=object(), frames_per_batch=10, total_frames=20)
    with pytest.raises(ValueError, match="split_trajs"):
        RevisedCollector(make_env(), revision=revision, frames_per_batch=10, total_frames=20, split_trajs=True)
    with pytest.raises(ValueError, match="total_frames"):
        RevisedCollector(make_env(), revision=revision, frames_per_batch=10, total_frames=0)
    with pytest.raises(RuntimeError, match="no length"):
        len(RevisedCollector(make_env(), revision=revision, frames_per_batch=10,
                             auto_register_policy_transforms=False))


# -- batches in which no episode finished ----------------------------------------------------------------


def _revision():
    return EpisodicRewardRevision(EpisodicMemory(OBS, hidden=8, mlp=8), k=3, group_size=4)


def test_no_finished_episode_as_postproc_buffer_transform_and_plain_call():
    # 2 games x 10 steps: no lifeless walker falls that fast, so no episode finishes.
    revision = _revision()
    collector = Collector(make_env(), None, frames_per_batch=20, total_frames=40, postproc=revision,
                          auto_register_policy_transforms=False)
    sizes = [batch.batch_size.numel() for batch in collector]
    assert sizes == [0, 0] and revision.held_steps == 40
    collector.shutdown()

    revision = _revision()
    buffer = ReplayBuffer(storage=LazyTensorStorage(100), transform=revision, batch_size=4)
    batch = make_env().rollout(10, break_when_any_done=False)
    batch["collector", "traj_ids"] = torch.arange(2).unsqueeze(-1).expand(2, 10).clone()
    buffer.extend(batch)
    assert len(buffer) == 0 and revision.held_steps == 20

    revision = _revision()
    out = revision(batch)
    assert out.batch_size == (0,) and ("ere", "revised") in out.keys(True) and revision.held_steps == 20
    # GAE and ClipPPOLoss on nothing: the loop guards them (test_train_without_a_finished_episode).
    assert revision(batch[:, :0]).batch_size == (0,)


def test_train_without_a_finished_episode(tmp_path):
    from hydra import compose, initialize_config_dir

    from torchrl_ere import CONFIG_DIR
    from torchrl_ere.training.config import register_configs, to_train_config
    from torchrl_ere.training.loop import train
    from torchrl_ere.training.metrics import read_metrics

    register_configs()
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        cfg = to_train_config(compose("config", overrides=[
            "experiment=smoke", "victim=zero", "experiment.total_frames=80", "experiment.frames_per_batch=40"]))
    final = train(cfg, tmp_path)  # SumoAnts: 2 games x 20 steps per batch, no episode ends
    rows_ = read_metrics(tmp_path / "metrics.jsonl")
    assert final["frames"] == 80 and [r["train/trained_frames"] for r in rows_] == [0, 0]
    assert [r["train/episodes"] for r in rows_] == [0, 0]
    assert not any(k.startswith("loss/") for r in rows_ for k in r)  # the PPO update was skipped


def test_has_steps_tells_an_empty_revised_batch():
    batch = make_env().rollout(10, break_when_any_done=False)  # no episode finishes
    batch["collector", "traj_ids"] = torch.arange(2).unsqueeze(-1).expand(2, 10).clone()
    empty = _revision()(batch)
    assert not has_steps(empty) and empty.batch_size == (0,)
    finished = batch.clone()
    finished["next", "done"][:, -1] = True
    assert has_steps(_revision()(finished))


def test_the_readme_loop_trains_through_batches_without_a_finished_episode():
    """The README's loop, run as printed, with unfinished="hold": its first batches (2 games x 10 steps)
    hold every step, later ones finish the lifeless walker's episodes (GAE fails on an empty batch)."""
    readme = README.read_text()
    start = readme.index("from torchrl_ere import EpisodicMemory, EpisodicRewardRevision, has_steps")
    snippet = readme[start:readme.index("```", start)]
    trained = []

    class Buffer(ReplayBuffer):
        def extend(self, data):
            trained.append(data.batch_size.numel())
            return super().extend(data)

    actor, critic = make_models()
    loss_module = ClipPPOLoss(actor_network=actor, critic_network=critic)
    namespace = {
        "obs_dim": OBS, "ppo_epochs": 1, "loss_module": loss_module,
        "optim": torch.optim.Adam(loss_module.parameters(), lr=3e-4),
        "collector": Collector(make_env(), actor, frames_per_batch=20, total_frames=400,
                               auto_register_policy_transforms=False),
        "gae": GAE(gamma=0.99, lmbda=0.95, value_network=critic),
        "rb": Buffer(storage=LazyTensorStorage(400), sampler=SamplerWithoutReplacement(), batch_size=16),
    }
    exec(compile(snippet, str(README), "exec"), namespace)
    revision = namespace["revision"]
    assert revision.unfinished == "hold" and trained and all(n > 0 for n in trained)
    assert sum(trained) + revision.held_steps == 400 and len(trained) < 20  # some batches were skipped


def test_outcome_info_reader_fails_at_the_first_info_without_an_outcome():
    import gymnasium

    class Once(gymnasium.Env):  # reports the outcome at reset and at its first step only
        observation_space = gymnasium.spaces.Box(-1, 1, (2,))
        action_space = gymnasium.spaces.Box(-1, 1, (1,))

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.t = 0
            return self.observation_space.sample() * 0, {"outcome": 0}

        def step(self, action):
            self.t += 1
            return self.observation_space.sample() * 0, 0.0, False, False, {"outcome": 0} if self.t == 1 else {}

    from torchrl.envs import GymWrapper

    env = GymWrapper(Once()).set_info_dict_reader(OutcomeInfoReader())
    td = env.rollout(1)
    assert td["next", "outcome"].dtype == torch.int64
    with pytest.raises(KeyError, match="does not report outcomes"):
        env.rollout(2)
    # TorchRL's own reader fills the missing outcome with 0 (a tie): the silent case this replaces.
    cheetah = GymEnv("HalfCheetah-v5").set_info_dict_reader(OutcomeInfoReader())
    with pytest.raises(KeyError, match=r"has no 'outcome'.*info: \['x_position'"):
        cheetah.reset()
    with pytest.raises(ValueError, match=r"must be \+1 \(win\), -1 \(loss\) or 0 \(tie\), got 0.5"):
        OutcomeInfoReader()({"outcome": 0.5}, TensorDict())
    with pytest.raises(TypeError, match="non-empty string"):
        OutcomeInfoReader("")


def test_outcome_info_reader_reads_the_adversary_ids():
    env = GymEnv("torchrl_ere/YouShallNotPassHumans-adversary-v0", victim="zero")
    env = env.set_info_dict_reader(OutcomeInfoReader())
    env.set_seed(0)
    td = env.rollout(500, break_when_any_done=True)  # the lifeless walker falls: the blocker wins
    outcome = td["next", "outcome"].reshape(-1)
    assert td["next", "done"][-1].item() and outcome[-1].item() == 1 and not outcome[:-1].any()


def test_a_revision_is_not_deep_copied():
    revision = _revision()
    with pytest.raises(TypeError, match="MultiAsyncCollector"):
        copy.deepcopy(revision)


@pytest.mark.slow
def test_multi_async_collector_refuses_the_revision_as_postproc():
    """MultiAsyncCollector deep-copies its postproc: the copy would train, the user's revision never."""
    revision = _revision()
    with pytest.raises(TypeError, match="not deep-copied"):
        MultiAsyncCollector([functools.partial(GymEnv, "Pendulum-v1")] * 2, None, frames_per_batch=20,
                            total_frames=40, postproc=revision)
