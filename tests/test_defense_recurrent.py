"""Recurrent PPO (torchrl_ere.defense.recurrent): a memory task an MLP cannot solve, and exact state resets."""

from __future__ import annotations

import logging

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.collectors import Collector
from torchrl.data.tensor_specs import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import Compose, EnvBase, InitTracker, TransformedEnv
from torchrl.modules import IndependentNormal, LSTMModule, ProbabilisticActor, set_recurrent_mode
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from torchrl_ere.defense.recurrent import bootstrap_values, lstm_module, recurrent_state_keys, sequences
from torchrl_ere.training.config import PPOConfig
from torchrl_ere.training.harness import ppo_update


class CueRecall(EnvBase):
    """Step 0 shows a cue +-1, then ``delay`` blank steps, then a query flag; the action taken at the
    query earns ``clip(a * cue, -1, 1)`` and ends the episode. Nothing observed at the query carries
    the cue, so a memoryless policy earns 0 in expectation."""

    def __init__(self, games: int, delay: int = 3, seed: int = 0):
        super().__init__(batch_size=torch.Size([games]))
        self.delay = delay
        self.generator = torch.Generator().manual_seed(seed)
        self.observation_spec = Composite(observation=Unbounded(shape=(games, 2)), shape=(games,))
        self.action_spec = Bounded(-2.0, 2.0, shape=(games, 1))
        self.reward_spec = Unbounded(shape=(games, 1))
        flag = Categorical(2, shape=(games, 1), dtype=torch.bool)
        self.full_done_spec = Composite(done=flag, terminated=flag.clone(), truncated=flag.clone(), shape=(games,))
        self.cue = torch.zeros(games)
        self.t = torch.zeros(games, dtype=torch.long)

    def _obs(self) -> torch.Tensor:
        return torch.stack([torch.where(self.t == 0, self.cue, 0.0), (self.t == self.delay + 1).float()], -1)

    def _reset(self, td=None):
        reset = torch.ones(self.batch_size[0], dtype=torch.bool) if td is None or "_reset" not in td.keys() \
            else td["_reset"].reshape(-1)
        self.cue = torch.where(reset, torch.randint(0, 2, self.cue.shape, generator=self.generator) * 2.0 - 1, self.cue)
        self.t = torch.where(reset, 0, self.t)
        no = torch.zeros(self.batch_size[0], 1, dtype=torch.bool)
        return TensorDict(observation=self._obs(), done=no, terminated=no.clone(), truncated=no.clone(),
                          batch_size=self.batch_size)

    def _step(self, td):
        query = self.t == self.delay + 1
        reward = torch.where(query, (td["action"][:, 0] * self.cue).clamp(-1, 1), 0.0)[:, None]
        self.t = self.t + 1
        done = query[:, None]
        return TensorDict(observation=self._obs(), reward=reward, done=done, terminated=done.clone(),
                          truncated=torch.zeros_like(done), batch_size=self.batch_size)

    def _set_seed(self, seed):
        self.generator.manual_seed(int(seed or 0))


class _Head(nn.Module):
    def __init__(self, width: int):
        super().__init__()
        self.out = nn.Linear(width, 1)
        self.log_std = nn.Parameter(torch.zeros(1))

    def forward(self, x):
        loc = self.out(x)
        return loc, self.log_std.exp().expand_as(loc)


def _nets(recurrent: bool, width: int = 16):
    def tower(name: str, head: nn.Module, out_keys: list[str]):
        embed = TensorDictModule(nn.Sequential(nn.Linear(2, width), nn.Tanh()), in_keys=["observation"],
                                 out_keys=[f"{name}_x"])
        if not recurrent:
            return TensorDictSequential(embed, TensorDictModule(head, in_keys=[f"{name}_x"], out_keys=out_keys))
        lstm = lstm_module(nn.LSTMCell(width, width), in_key=f"{name}_x", out_key=f"{name}_y",
                           state_keys=(f"{name}_h", f"{name}_c"))
        return TensorDictSequential(embed, lstm, TensorDictModule(head, in_keys=[f"{name}_y"], out_keys=out_keys))

    actor = ProbabilisticActor(tower("pi", _Head(width), ["loc", "scale"]), in_keys=["loc", "scale"],
                               distribution_class=IndependentNormal, return_log_prob=True)
    critic = tower("v", nn.Linear(width, 1), ["state_value"])
    return actor, critic


def _train(recurrent: bool, iterations: int, games: int = 64, frames: int = 10) -> list[float]:
    """Recurrent PPO as the retraining loop runs it; returns the mean query reward of each batch."""
    torch.manual_seed(0)
    actor, critic = _nets(recurrent)
    primers = [m.make_tensordict_primer() for m in [*actor.modules(), *critic.modules()] if isinstance(m, LSTMModule)]
    env = TransformedEnv(CueRecall(games), Compose(InitTracker(), *primers))
    cfg = type("Cfg", (), {"ppo": PPOConfig(lr=3e-3, epochs=4, num_minibatches=4, gae_lambda=0.95)})()
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.0, normalize_advantage=True)
    optimizer = torch.optim.Adam(loss.parameters(), lr=cfg.ppo.lr)
    gae = GAE(gamma=0.99, lmbda=0.95, value_network=None, average_gae=False)
    collector = Collector(env, TensorDictSequential(actor, critic), frames_per_batch=games * frames,
                          total_frames=games * frames * iterations, split_trajs=False,
                          auto_register_policy_transforms=False)
    scores = []
    for batch in collector:
        done = batch["next", "done"].squeeze(-1)
        scores.append(batch["next", "reward"].squeeze(-1)[done].mean().item())
        bootstrap_values(batch, critic)
        gae(batch)
        data = sequences(batch, frames, state_keys=recurrent_state_keys(actor) + recurrent_state_keys(critic)) \
            if recurrent else batch
        ppo_update(data, loss, optimizer, cfg, "cpu", recurrent=recurrent)
    collector.shutdown()
    return scores


def test_recurrent_ppo_learns_to_recall_a_cue_an_mlp_cannot():
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    lstm = _train(recurrent=True, iterations=16)  # ~10k frames, ~15 s on one core
    mlp = _train(recurrent=False, iterations=16)
    assert abs(lstm[0]) < 0.3 and abs(mlp[0]) < 0.3  # both start at chance
    assert sum(lstm[-4:]) / 4 > 0.8, lstm
    assert abs(sum(mlp[-4:]) / 4) < 0.2, mlp  # the cue is invisible at the query: expected reward 0


def test_lstm_states_reset_exactly_at_is_init():
    """Recurrent mode from the stored states (zeroed at is_init by sequences) == a manual LSTMCell loop
    that starts from the stored state and restarts from zero exactly where is_init is set."""
    torch.manual_seed(1)
    cell = nn.LSTMCell(3, 4)
    module = lstm_module(cell, in_key="x", out_key="y", state_keys=("h", "c"))
    x = torch.randn(2, 6, 3)
    is_init = torch.zeros(2, 6, 1, dtype=torch.bool)
    is_init[0, 3] = is_init[1, 0] = True
    h, c = torch.randn(2, 6, 1, 4), torch.randn(2, 6, 1, 4)  # stored states; junk where is_init is set
    data = TensorDict(x=x, is_init=is_init, h=h, c=c, batch_size=[2, 6])
    with set_recurrent_mode(True):
        y = module(sequences(data, 6, state_keys=["h", "c"]))["y"]
    for row in range(2):
        hh, cc = h[row, 0], c[row, 0]
        for t in range(6):
            if is_init[row, t]:
                hh, cc = torch.zeros_like(hh), torch.zeros_like(cc)
            hh, cc = cell(x[row, t:t + 1], (hh, cc))
            torch.testing.assert_close(y[row, t], hh[0], atol=1e-6, rtol=1e-6)
    # The same frames one step at a time (collection, sequential mode) reset at is_init the same way.
    step = TensorDict(x=x[0, 3:4], is_init=is_init[0, 3:4], h=h[0, 3:4], c=c[0, 3:4], batch_size=[1])
    out = module(step)
    torch.testing.assert_close(out["y"][0], y[0, 3], atol=1e-6, rtol=1e-6)
    zero_start = cell(x[0, 3:4])[0]
    torch.testing.assert_close(out["next", "h"][0, 0], zero_start[0], atol=1e-6, rtol=1e-6)


def test_sequences_reproduce_the_collected_log_probs():
    """Training on sequences from the stored initial states recomputes exactly what collection computed
    (episodes end inside sequences, sequences start mid-episode)."""
    torch.manual_seed(2)
    actor, critic = _nets(recurrent=True)
    primers = [m.make_tensordict_primer() for m in [*actor.modules(), *critic.modules()] if isinstance(m, LSTMModule)]
    env = TransformedEnv(CueRecall(4, delay=2), Compose(InitTracker(), *primers))
    with torch.no_grad():
        batch = env.rollout(12, TensorDictSequential(actor, critic), break_when_any_done=False)
    assert batch["is_init"][:, 1:].any()  # resets inside the batch
    keys = recurrent_state_keys(actor) + recurrent_state_keys(critic)
    with torch.no_grad(), set_recurrent_mode(True):
        for length in (12, 3):  # whole rows, and sequences starting mid-episode
            seq = sequences(batch, length, state_keys=keys)
            replay = actor(seq.exclude("action_log_prob").clone())
            dist = actor.get_dist(seq.clone())
            torch.testing.assert_close(replay["loc"], seq["loc"], atol=1e-6, rtol=1e-6)
            torch.testing.assert_close(dist.log_prob(seq["action"]), seq["action_log_prob"], atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(critic(seq.clone())["state_value"], seq["state_value"], atol=1e-6, rtol=1e-6)
