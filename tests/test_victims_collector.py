"""A zoo victim embedded in the adversary view runs inside a TorchRL Collector over a ParallelEnv,
carrying its LSTM state in the env workers (checked by replaying it on the exposed observations)."""

from __future__ import annotations

import functools

import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv

pytest.importorskip("torchrl_ere.games")

from torchrl_ere.games import AdversaryEnv  # noqa: E402
from torchrl_ere.victims import make_player  # noqa: E402

pytestmark = pytest.mark.zoo

GAME = "SumoAnts"


def _replay(victim, obs: torch.Tensor, is_init: torch.Tensor, low: float, high: float) -> torch.Tensor:
    """The victim's actions over one worker's trajectory, run offline with a fresh tensordict."""
    td, out = TensorDict(), []
    with torch.no_grad():
        for t in range(len(obs)):
            td.set("observation", obs[t]).set("is_init", is_init[t].reshape(1))
            td = victim(td)
            out.append(td["action"].clamp(low, high))
    return torch.stack(out)


@pytest.mark.parametrize("masked", [False, True])
def test_zoo_victim_in_collector_with_parallel_env(zoo_dir, masked):
    victim = make_player("zoo:1", GAME, 0, zoo_dir=zoo_dir, masked=masked)
    make_env = functools.partial(AdversaryEnv, GAME, victim, expose_victim=True)
    env = ParallelEnv(2, make_env, mp_start_method="fork")
    try:
        env.set_seed(0)
        collector = Collector(env, policy=None, frames_per_batch=120, total_frames=120,
                              auto_register_policy_transforms=False)
        batch = next(iter(collector))
        collector.shutdown()
    finally:
        if not env.is_closed:
            env.close()
    assert batch.batch_size == (2, 60)
    vobs, vact = batch["victim", "observation"], batch["victim", "action"]
    assert vobs.shape == (2, 60, 137) and vact.shape == (2, 60, 8) and torch.isfinite(vact).all()
    assert (vact.abs() > 1e-3).any(), "the zoo victim should move"
    # The actions played equal the victim replayed with state carried across steps, reset at episode
    # starts: the state lived in the worker's env.
    is_init = torch.zeros(2, 60, dtype=torch.bool)
    is_init[:, 0] = True
    is_init[:, 1:] = batch["done"][:, :-1, 0]
    for w in range(2):
        torch.testing.assert_close(_replay(victim, vobs[w], is_init[w], -1.0, 1.0), vact[w], rtol=1e-4, atol=1e-5)
    stateless = torch.stack([_replay(victim, vobs[0, t:t + 1], torch.ones(1, dtype=torch.bool), -1.0, 1.0)[0]
                             for t in range(60)])
    assert not torch.allclose(stateless[5:], vact[0, 5:], atol=1e-3), "replay without state should differ"
