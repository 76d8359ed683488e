"""PettingZoo interface to the four games: a ``pettingzoo.ParallelEnv`` of both players.

Needs the ``pettingzoo`` extra (``pip install "torchrl_ere[pettingzoo]"``). Agents are named as the
groups of :class:`~torchrl_ere.games.TwoPlayerEnv` (``"agent0"``, ``"agent1"``); both act at every
step, and both leave together when the game ends. Rewards are the training rewards of
:mod:`~torchrl_ere.games.rewards` (``reward="sparse"`` by default, as the TorchRL envs); ``infos``
carry each agent's ``outcome`` (+1 win, -1 loss, 0 tie; set at the last step, 0 before), the
``winner`` (0, 1, or -1 for none/tie) and the two reward parts.

Examples:
    >>> env = parallel_env("SumoAnts")
    >>> obs, infos = env.reset(seed=0)
    >>> sorted(obs), obs["agent0"].shape
    (['agent0', 'agent1'], (137,))
    >>> actions = {agent: env.action_space(agent).sample() for agent in env.agents}
    >>> obs, rewards, terminations, truncations, infos = env.step(actions)
    >>> rewards["agent1"], infos["agent1"]["outcome"]
    (0.0, 0)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from torchrl_ere.games.registry import game_info, make_game
from torchrl_ere.games.rewards import RewardSchedule

AGENTS = ("agent0", "agent1")


class CompetitiveParallelEnv(ParallelEnv):
    """One game of :data:`~torchrl_ere.games.GAME_NAMES` as a two-agent PettingZoo ``ParallelEnv``.

    Args:
        game: the game's registered name.
        reward: ``"sparse"`` (default), ``"dense"`` or ``"anneal"`` (with ``anneal_frames``, counted
            in this env's steps).
        render_mode: ``None`` or ``"rgb_array"``; ``width``, ``height``: size of rendered frames.
        **options: game options (e.g. ``autocontact=True`` for Sumo).
    """

    metadata = {"render_modes": ["rgb_array"], "name": "torchrl_ere_v0", "is_parallelizable": True}

    def __init__(self, game: str, *, reward: str = "sparse", anneal_frames: int | None = None,
                 render_mode: str | None = None, width: int = 480, height: int = 360, **options: Any):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: only None and 'rgb_array' are supported")
        info = game_info(game)
        self.schedule = RewardSchedule(reward, anneal_frames)
        self.game = make_game(game, **options)
        self.render_mode, self.width, self.height = render_mode, int(width), int(height)
        self.metadata = {**self.metadata, "name": f"torchrl_ere_{info.name}_v0"}
        self.possible_agents = list(AGENTS)
        self.agents: list[str] = []
        self._observation_spaces = {
            agent: spaces.Box(-np.inf, np.inf, shape=(info.obs_dims[i],), dtype=np.float64)
            for i, agent in enumerate(AGENTS)}
        self._action_spaces = {
            agent: spaces.Box(np.asarray(self.game.action_low[i], np.float32),
                              np.asarray(self.game.action_high[i], np.float32), dtype=np.float32)
            for i, agent in enumerate(AGENTS)}
        self._rng = np.random.default_rng()
        self.frames = 0

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        obs = self.game.reset(seed=int(self._rng.integers(2**31 - 1)))
        self.agents = list(AGENTS)
        return ({a: np.asarray(o, np.float64) for a, o in zip(AGENTS, obs)},
                {a: {} for a in AGENTS})

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        if set(actions) != set(AGENTS):
            raise ValueError(f"step() takes one action per agent {list(AGENTS)}, got {sorted(actions)}")
        played = []
        for agent in AGENTS:
            a, space = np.asarray(actions[agent], dtype=np.float64), self._action_spaces[agent]
            if a.shape != space.shape:
                raise ValueError(f"action of {agent} has shape {a.shape}, expected {space.shape}")
            if not np.isfinite(a).all():
                raise ValueError(f"action of {agent} is not finite: {a}")
            played.append(np.clip(a, space.low, space.high))
        res = self.game.step(played)
        remaining = np.asarray(res.reward_remaining, np.float64)
        move = np.asarray(res.reward_move, np.float64)
        rewards = self.schedule(remaining[None], move[None], self.frames)[0]
        self.frames += 1
        terminated, truncated = bool(res.terminated), bool(res.truncated)
        done = terminated or truncated
        winner = int(res.winner) if done else -1
        obs = {a: np.asarray(o, np.float64) for a, o in zip(AGENTS, res.observations)}
        infos = {a: {"outcome": 0 if winner < 0 else (1 if winner == i else -1), "winner": winner,
                     "reward_remaining": float(remaining[i]), "reward_move": float(move[i])}
                 for i, a in enumerate(AGENTS)}
        if done:
            self.agents = []
        return (obs, {a: float(rewards[i]) for i, a in enumerate(AGENTS)},
                {a: terminated for a in AGENTS}, {a: truncated for a in AGENTS}, infos)

    def render(self):
        if self.render_mode != "rgb_array":
            raise RuntimeError("render() needs render_mode='rgb_array'")
        return self.game.render(width=self.width, height=self.height)

    def close(self):
        self.game.close()


def parallel_env(game: str, **kwargs: Any) -> CompetitiveParallelEnv:
    """PettingZoo's constructor convention: ``parallel_env("SumoAnts", reward="dense")``."""
    return CompetitiveParallelEnv(game, **kwargs)
