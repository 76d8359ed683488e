"""The victim protocol: how the adversary view (and the match video) calls a fixed player.

A victim is a ``TensorDictModuleBase`` called as ``td = victim(td)``:

* it reads ``"observation"`` (float32 ``[M, D]``; ``[D]`` in an unbatched env) and ``"is_init"``
  (bool ``[M, 1]``; ``[1]``), True on the first step of a game's episode;
* it writes ``"action"`` (``[M, A]``; ``[A]``), clipped by the env to the action range;
* any other key in the returned tensordict is that game's carried state (an LSTM's ``"zoo_policy_c"``
  / ``"zoo_policy_h"``, a masked victim's ``"mask_frozen_obs"``, ...): the env stores it per game and
  passes it back, for the same rows, on that game's next call; keys torchrl's recurrent modules write
  under ``"next"`` are moved to the root, as ``step_mdp`` would;
* ``"rng"`` (int64 ``[M, 2]``; ``[2]``) is written by the env into a game's carried state whenever the
  game is seeded: ``(key, 0)`` with ``key = rng_key(seed)`` (:func:`rng_key`, the same for a lone game
  and for game ``i`` of a batch seeded alike). A stochastic player draws its noise from a counter-based
  generator at ``(key, counter)`` and writes ``"rng"`` back with the counter advanced; the env keeps it
  like any other state (it survives episode resets; only re-seeding rewrites it). Deterministic
  players ignore it. So game ``i`` of a batch gets exactly the victim actions a lone env seeded like it
  gets.

``M`` is the number of games that need an action at this call: all ``N`` after a step that ended
none, the survivors after one that ended some, the reset subset at a partial reset. A plain callable
``f(obs) -> action`` (torch or numpy output) is wrapped by :class:`CallableVictim` (stateless; it gets
the ``[M, D]`` observations and must return ``[M, A]``).

Examples:
    >>> import torch
    >>> runner = VictimRunner(lambda obs: torch.zeros(obs.shape[0], 2), num_games=3, batched=True)
    >>> runner.act(np.array([0, 2]), torch.zeros(2, 5), is_init=True).shape
    torch.Size([2, 2])
    >>> runner.seed_games(np.arange(3), [7, 8, 9])
    >>> runner.state["rng"][:, 1].tolist(), rng_key(7) == int(runner.state["rng"][0, 0])
    ([0, 0, 0], True)
"""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase

_INPUTS = ("observation", "is_init", "action")
RNG_KEY = "rng"


def rng_key(seed: int) -> int:
    """The victim noise stream key of a game seeded ``seed`` (int in ``[0, 2**62)``)."""
    return int(np.random.default_rng([int(seed), 1]).integers(2**62))


class CallableVictim(TensorDictModuleBase):
    """Wraps a plain ``f(obs) -> action`` callable into the victim protocol (stateless)."""

    def __init__(self, fn: Callable[[torch.Tensor], Any]):
        super().__init__()
        if not callable(fn):
            raise TypeError(f"victim must be a TensorDictModuleBase or a callable, got {type(fn).__name__}")
        self.fn = fn
        self.in_keys = ["observation"]
        self.out_keys = ["action"]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = torch.as_tensor(self.fn(tensordict.get("observation")), dtype=torch.float32)
        return tensordict.set("action", action)


def as_victim(victim) -> TensorDictModuleBase:
    """The victim itself if it is a ``TensorDictModuleBase``, else a :class:`CallableVictim`."""
    return victim if isinstance(victim, TensorDictModuleBase) else CallableVictim(victim)


def call_victim(victim: TensorDictModuleBase, state: TensorDictBase, obs: torch.Tensor, is_init: bool | torch.Tensor
                ) -> tuple[torch.Tensor, TensorDictBase]:
    """One call under the protocol: ``(action, state to pass back next time)``.

    ``state`` holds the victim's own keys from the previous call (batch size ``[]`` or ``[M]``);
    ``is_init`` a bool, or a bool tensor of shape ``state.batch_size + [1]``.
    """
    state.set("observation", obs)
    if not isinstance(is_init, torch.Tensor):
        is_init = torch.full((*state.batch_size, 1), bool(is_init), device=obs.device)
    state.set("is_init", is_init)
    with torch.no_grad():
        out = victim(state)
    out = state if out is None else out
    action = out.get("action", None)
    if action is None:
        raise RuntimeError(f"victim {type(victim).__name__} wrote no 'action' key")
    new_state = out.exclude(*_INPUTS)
    if "next" in new_state.keys():
        new_state = new_state.exclude("next").update(new_state.get("next"))
    return action, new_state


class VictimRunner:
    """The env side of the protocol for ``num_games`` games: one batched call per env step, the
    carried state stored per game in a ``[num_games]`` tensordict.

    Args:
        victim: a protocol module or a plain callable.
        num_games: games of the env.

    Keyword Args:
        batched: False for an unbatched env (``num_games`` 1, the victim called at batch size ``[]``).
        device: where the carried state lives (the victim's and the observations' device).
    """

    def __init__(self, victim, num_games: int, *, batched: bool, device: torch.device | str = "cpu"):
        self.victim = as_victim(victim).to(device)  # a module's parameters move (in place) to the games' arrays
        self.num_games, self.batched, self.device = int(num_games), bool(batched), torch.device(device)
        if not batched and self.num_games != 1:
            raise ValueError("an unbatched victim runner plays exactly one game")
        self.state = TensorDict(batch_size=[self.num_games])
        self._stateless = type(self.victim) is CallableVictim

    def seed_games(self, games: np.ndarray, seeds: Sequence[int]) -> None:
        """Write ``"rng"`` = ``(rng_key(seed), 0)`` into the carried state of ``games``."""
        rng = self.state.get(RNG_KEY, None)
        if rng is None:
            rng = torch.zeros(self.num_games, 2, dtype=torch.int64, device=self.device)
        else:
            rng = rng.clone()
        rng[torch.as_tensor(games, dtype=torch.long, device=self.device)] = torch.tensor(
            [[rng_key(s), 0] for s in seeds], dtype=torch.int64, device=self.device).reshape(-1, 2)
        self.state.set(RNG_KEY, rng)

    def act(self, games: np.ndarray | None, obs: torch.Tensor, *, is_init: bool) -> torch.Tensor:
        """The victim's raw actions ``[M, A]`` for ``games`` (indices, None = all) observing ``obs``
        ``[M, D]``; updates their carried state."""
        if self._stateless:  # no state to carry: skip the tensordict round trip
            with torch.no_grad():
                out = self.victim.fn(obs if self.batched else obs[0])
            out = torch.as_tensor(out)
            return out if self.batched else out.unsqueeze(0)
        everyone = games is None or len(games) == self.num_games
        if not self.batched:
            action, new = call_victim(self.victim, self.state[0], obs[0], is_init)
            self.state = new.unsqueeze(0)
            return torch.as_tensor(action).unsqueeze(0)
        rows = None if everyone else torch.as_tensor(games, dtype=torch.long, device=self.device)
        sub = self.state.clone(recurse=False) if everyone else self.state[rows]
        action, new = call_victim(self.victim, sub, obs, is_init)
        if tuple(new.batch_size) != (obs.shape[0],):
            raise RuntimeError(f"victim {type(self.victim).__name__} returned batch size {tuple(new.batch_size)}, "
                               f"expected ({obs.shape[0]},)")
        if everyone:
            self.state = new
        else:
            for key, value in new.items(include_nested=True, leaves_only=True):
                if key not in self.state.keys(include_nested=True, leaves_only=True):
                    self.state.set(key, torch.zeros((self.num_games, *value.shape[1:]), dtype=value.dtype,
                                                    device=value.device))
            self.state[rows] = new
        return torch.as_tensor(action)
