"""The revision inside TorchRL: collector postproc, replay-buffer transform, batched envs, and a PPO loop.

The env is a tiny honest EnvBase: a 1-D race against a scripted opponent that reports the episode's
outcome at its last step, the way the games do.
"""

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import NormalParamExtractor, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import Bounded, Categorical, Composite, LazyTensorStorage, ReplayBuffer, Unbounded
from torchrl.data.replay_buffers import SamplerWithoutReplacement
from torchrl.envs import EnvBase, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision



class RaceEnv(EnvBase):
    """First to 1.0 wins: +1 win, -1 loss, 0 tie (same step, or ``max_steps`` reached).

    Observation (agent position, opponent position, time fraction); the agent moves
    0.15 * (a + 1) / 2 per step, the opponent at a speed drawn per episode in [0.05, 0.1].
    Reward: the step's lead gained, plus the outcome at the last step.
    """

    def __init__(self, max_steps: int = 16, seed: int = 0):
        super().__init__(batch_size=torch.Size([]))
        self.max_steps = max_steps
        self.observation_spec = Composite(
            observation=Unbounded(shape=(3,)),
            outcome=Bounded(low=-1, high=1, shape=(1,), dtype=torch.int64),
        )
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(1,))
        self.reward_spec = Unbounded(shape=(1,))
        flag = Categorical(2, shape=(1,), dtype=torch.bool)
        self.done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone())
        self._rng = torch.Generator().manual_seed(seed)

    def _set_seed(self, seed):
        self._rng.manual_seed(int(seed))

    def _obs(self, outcome=0, terminated=False, truncated=False, reward=None):
        out = TensorDict({
            "observation": torch.tensor([self._pos, self._opp, self._t / self.max_steps]),
            "outcome": torch.tensor([outcome]),
            "done": torch.tensor([terminated or truncated]),
            "terminated": torch.tensor([terminated]),
            "truncated": torch.tensor([truncated]),
        })
        if reward is not None:
            out["reward"] = torch.tensor([reward], dtype=torch.float32)
        return out

    def _reset(self, tensordict=None, **kwargs):
        self._pos, self._opp, self._t = 0.0, 0.0, 0
        self._speed = 0.05 + 0.05 * torch.rand((), generator=self._rng).item()
        return self._obs()

    def _step(self, tensordict):
        a = tensordict["action"].clamp(-1, 1).item()
        lead = self._pos - self._opp
        self._pos += 0.15 * (a + 1) / 2
        self._opp += self._speed
        self._t += 1
        won, lost = self._pos >= 1.0, self._opp >= 1.0
        terminated = won or lost
        truncated = not terminated and self._t >= self.max_steps
        outcome = int(won) - int(lost)
        reward = (self._pos - self._opp) - lead + outcome
        return self._obs(outcome, terminated, truncated, reward)


def make_agent(seed=0):
    torch.manual_seed(seed)
    actor = ProbabilisticActor(
        TensorDictModule(nn.Sequential(nn.Linear(3, 16), nn.Tanh(), nn.Linear(16, 2), NormalParamExtractor()),
                         in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"], spec=RaceEnv().action_spec, distribution_class=TanhNormal,
        return_log_prob=True,
    )
    critic = ValueOperator(nn.Sequential(nn.Linear(3, 16), nn.Tanh(), nn.Linear(16, 1)), in_keys=["observation"])
    return actor, critic


def make_revision(mode="two_case", seed=0, **kwargs):
    torch.manual_seed(seed)
    memory = EpisodicMemory(obs_dim=3, hidden=32, mlp=32, fit_steps=4, fit_batch_size=32, seed=seed)
    return EpisodicRewardRevision(memory, k=3, group_size=4, eps=0.5, mode=mode, **kwargs)


def collector(env, actor, frames, total, **kwargs):
    env.set_seed(0)
    return Collector(env, actor, frames_per_batch=frames, total_frames=total,
                     auto_register_policy_transforms=False, **kwargs)


def test_race_env_passes_check_env_specs():
    check_env_specs(RaceEnv())
    check_env_specs(SerialEnv(2, RaceEnv))


def test_revision_is_not_an_env_transform():
    with pytest.raises(RuntimeError, match="not a per-step environment transform"):
        TransformedEnv(RaceEnv(), make_revision()).rollout(3)


@pytest.mark.parametrize("n_envs", [1, 2])
def test_collector_postproc_equals_revising_the_raw_batches(n_envs):
    make_env = (lambda: RaceEnv()) if n_envs == 1 else (lambda: SerialEnv(2, RaceEnv))
    actor, _ = make_agent()
    postproc, by_hand = make_revision(), make_revision()
    torch.manual_seed(1)
    raw = [b.clone() for b in collector(make_env(), actor, 40, 200)]
    torch.manual_seed(1)
    post = list(collector(make_env(), actor, 40, 200, postproc=postproc))
    expected = [by_hand(b) for b in raw]
    assert raw[0].batch_size == ((40,) if n_envs == 1 else (2, 20))
    for got, want in zip(post, expected, strict=True):
        assert got.batch_size == want.batch_size and got.batch_dims == 1
        assert (got == want).all()
    done = sum(int(b["next", "done"].sum()) for b in raw)
    revised_steps = sum(b.shape[0] for b in post)
    assert 0 < revised_steps <= 200 and by_hand.group.episodes.item() == sum(
        int(b["next", "done"].sum()) for b in expected) <= done


def test_replay_buffer_extend_revises_once_and_sample_does_not():
    actor, _ = make_agent()
    revision, reference = make_revision(), make_revision()
    torch.manual_seed(2)
    batches = [b.clone() for b in collector(SerialEnv(2, RaceEnv), actor, 30, 120)]
    rb = ReplayBuffer(storage=LazyTensorStorage(500), transform=revision, batch_size=500)
    calls = []
    revision.register_forward_pre_hook(lambda *_: calls.append("forward"))
    expected = []
    for batch in batches:
        before = revision.group.episodes.item()
        rb.extend(batch)
        out = reference.revise(batch)
        expected.append(out)
        assert revision.group.episodes.item() - before == int(out["next", "done"].sum())
    expected = torch.cat(expected)
    assert len(rb) == expected.shape[0] > 0
    episodes = revision.group.episodes.item()
    sample, info = rb.sample(return_info=True)
    sample_all = rb[:]
    assert calls == ["forward", "forward"]  # reads call forward, which passes revised data through
    assert revision.group.episodes.item() == episodes
    for got, index in ((sample, info["index"]), (sample_all, torch.arange(len(rb)))):
        assert torch.equal(got["next", "reward"], expected["next", "reward"][index])
        assert torch.equal(got["ere", "revised"], expected["ere", "revised"][index])
    assert expected["ere", "revised"].any()
    assert "_extra_state" in "".join(rb.state_dict()["_transforms"])


def test_replay_buffer_stores_nothing_until_an_episode_finishes():
    revision = make_revision()
    rb = ReplayBuffer(storage=LazyTensorStorage(100), transform=revision)
    actor, _ = make_agent()
    torch.manual_seed(3)
    batch = next(iter(collector(RaceEnv(), actor, 40, 40)))
    first_done = int(batch["next", "done"].squeeze(-1).nonzero()[0])
    rb.extend(batch[: first_done])
    assert len(rb) == 0 and revision.held_steps == first_done
    rb.extend(batch[first_done:])
    assert len(rb) >= first_done + 1


def _ppo_run(mode, iterations=4):
    revision = make_revision(mode)
    actor, critic = make_agent()
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=critic)
    loss_module = ClipPPOLoss(actor, critic)
    optim = torch.optim.Adam(loss_module.parameters(), lr=3e-3)
    rb = ReplayBuffer(storage=LazyTensorStorage(256), sampler=SamplerWithoutReplacement(), batch_size=32)
    torch.manual_seed(4)
    advantages, rewards = [], []
    for batch in collector(SerialEnv(2, RaceEnv), actor, 64, 64 * iterations):
        data = revision(batch)  # finished episodes, revised once
        with torch.no_grad():
            gae(data)  # advantages on the revised rewards
        rb.extend(data)  # once per batch
        advantages.append(data["advantage"].clone())
        rewards.append((data["next", "reward"].clone(), data["next", "reward_env"].clone(), data["ere", "revised"]))
        for _ in range(2):
            for minibatch in rb:
                losses = loss_module(minibatch)
                loss = losses["loss_objective"] + losses["loss_critic"] + losses["loss_entropy"]
                optim.zero_grad()
                loss.backward()
                optim.step()
        rb.empty()
    return advantages, rewards, revision


def test_ppo_pipeline_advantages_change_with_the_revision():
    adv_ere, rew_ere, revision = _ppo_run("two_case")
    adv_ppo, rew_ppo, _ = _ppo_run("memory_only")
    assert len(adv_ere) == len(adv_ppo) == 4
    assert not any(mask.any() for _, _, mask in rew_ppo)
    # Until the revision first changes a reward the two runs see identical data (same seeds); in
    # that batch the env rewards still agree, the revised ones differ exactly where marked, and so
    # do the advantages GAE computes from them.
    first = next(i for i, (_, _, mask) in enumerate(rew_ere) if mask.any())
    for i in range(first + 1):
        revised, env_reward, mask = rew_ere[i]
        assert torch.equal(env_reward, rew_ppo[i][1]) and torch.equal(rew_ppo[i][0], rew_ppo[i][1])
        assert torch.equal(revised[~mask], env_reward[~mask]) and (revised[mask] != env_reward[mask]).all()
        assert torch.equal(adv_ere[i], adv_ppo[i]) == (i < first)
    assert all(torch.isfinite(a).all() for a in adv_ere)
    stats = revision.diagnostics()
    assert stats["ere/episodes"] > 0 and stats["ere/memory_loss"] >= 0
