"""The opponents a retrained victim faces: the fixed adversary, or (``dual``) a per-episode draw
between the adversary and the victim's own zoo opponent, as Gleave et al.'s dual fine-tuning.

:class:`OpponentMix` follows the victim protocol (``td = player(td)``): at each episode start
(``is_init``) every game draws which player it faces, from the game's own ``"rng"`` stream when the
env seeded one (so a game plays the same draws whatever the batch), and keeps the choice in its
carried state under ``"opponent"``; each player is called once per step on the rows that face it.
:class:`RetrainEnv` exposes that choice as an observation entry, so the loop knows which finished
episodes were played against the adversary.

Examples:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from torchrl_ere.victims.players import ZeroPlayer, RandomPlayer
    >>> mix = OpponentMix([ZeroPlayer(2), RandomPlayer(torch.ones(2).numpy(), 2 * torch.ones(2).numpy())], [0.5, 0.5], seed=0)
    >>> td = mix(TensorDict(observation=torch.zeros(6, 3), is_init=torch.ones(6, 1, dtype=torch.bool), batch_size=[6]))
    >>> bool(((td["opponent"] == 0) == (td["action"][:, :1] == 0)).all())
    True
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data.tensor_specs import Bounded

from torchrl_ere.games.torchrl_env import AdversaryEnv
from torchrl_ere.victims.batching import RNG_KEY, counter_uniform

CHOICE_KEY = "opponent"


class OpponentMix(TensorDictModuleBase):
    """Per episode, player ``k`` with probability ``probs[k]``; the choice is carried under ``"opponent"``."""

    def __init__(self, players: Sequence[TensorDictModuleBase], probs: Sequence[float], *, seed: int | None = None):
        super().__init__()
        probs = torch.as_tensor(probs, dtype=torch.float64)
        if len(players) != len(probs) or len(players) < 1:
            raise ValueError(f"OpponentMix needs one probability per player, got {len(players)} players and "
                             f"{len(probs)} probabilities")
        if (probs < 0).any() or abs(float(probs.sum()) - 1) > 1e-9:
            raise ValueError(f"OpponentMix probabilities must be >= 0 and sum to 1, got {probs.tolist()}")
        self.players = nn.ModuleList(players)
        self.register_buffer("cdf", probs.cumsum(0)[:-1])
        self.generator = None if seed is None else torch.Generator().manual_seed(int(seed))
        self.in_keys = ["observation", "is_init", CHOICE_KEY]
        self.out_keys = ["action", CHOICE_KEY]

    def set_seed(self, seed: int) -> None:
        self.generator = torch.Generator().manual_seed(int(seed))
        for i, player in enumerate(self.players):
            if callable(getattr(player, "set_seed", None)):
                player.set_seed(int(np.random.default_rng([seed, 2, i]).integers(2**31 - 1)))

    def _draw(self, td: TensorDictBase, rows: torch.Tensor) -> torch.Tensor:
        """Player indices for ``rows`` (the games starting an episode); only their streams advance."""
        rng = td.get(RNG_KEY, None)
        if rng is None:
            u = torch.rand(rows.numel(), generator=self.generator, dtype=torch.float64)
        else:
            u, drawn = counter_uniform(rng[rows].reshape(-1, 2), 1)
            u = u.reshape(-1).to(torch.float64)
            rng = rng.clone()
            rng[rows] = drawn.reshape(-1, 2)
            td.set(RNG_KEY, rng)
        return torch.bucketize(u, self.cdf, right=True)

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        if td.ndim != 1:
            raise ValueError(f"OpponentMix plays batches of games [M], got batch size {tuple(td.batch_size)}")
        is_init = td.get("is_init").reshape(-1).bool()
        choice = td.get(CHOICE_KEY, None)
        if choice is None:
            if not bool(is_init.all()):
                raise RuntimeError(f"OpponentMix: '{CHOICE_KEY}' missing on a non-initial step; the env must pass "
                                   "the victim's extra tensordict keys back in (victim protocol)")
            choice = torch.zeros(td.batch_size[0], 1, dtype=torch.long)
        choice = choice.reshape(-1).clone()
        starting = is_init.nonzero().squeeze(-1)
        if starting.numel():
            choice[starting] = self._draw(td, starting)
        action = None
        for k, player in enumerate(self.players):
            rows = (choice == k).nonzero().squeeze(-1)
            if rows.numel() == 0:
                continue
            out = player(td[rows].exclude(CHOICE_KEY))
            for key, value in out.items():
                if key in ("observation", "is_init"):
                    continue
                if key == "action" and action is None:
                    action = value.new_zeros(td.batch_size[0], *value.shape[1:])
                if key == "action":
                    action[rows] = value
                    continue
                if key not in td.keys():
                    td.set(key, value.new_zeros(td.batch_size[0], *value.shape[1:]))
                full = td.get(key).clone()
                full[rows] = value
                td.set(key, full)
        td.set("action", action)
        td.set(CHOICE_KEY, choice.reshape(-1, 1))
        return td


class RetrainEnv(AdversaryEnv):
    """An :class:`AdversaryEnv` whose embedded player is an :class:`OpponentMix`, with the draw exposed
    as ``"opponent"`` (int64 ``[1]``: the index of the player this episode faces, 0 = the adversary)."""

    def __init__(self, game, mix: OpponentMix, **kwargs):
        if not isinstance(mix, OpponentMix):
            raise TypeError(f"RetrainEnv embeds an OpponentMix, got {type(mix).__name__}")
        super().__init__(game, mix, **kwargs)
        self.observation_spec[CHOICE_KEY] = Bounded(low=0, high=len(mix.players) - 1, shape=(*self.batch_size, 1),
                                                    dtype=torch.int64, device=self.device)

    def _with_choice(self, td: TensorDictBase) -> TensorDictBase:
        choice = self.runner.state.get(CHOICE_KEY).reshape(self.num_games, 1)
        td.set(CHOICE_KEY, choice.clone() if self.batch_size else choice[0].clone())
        return td

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        return self._with_choice(super()._reset(tensordict, **kwargs))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        return self._with_choice(super()._step(tensordict))
