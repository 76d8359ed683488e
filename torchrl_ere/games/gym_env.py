"""Gymnasium interface to the four games, for users outside TorchRL: both agents, as gym_compete.

``import torchrl_ere`` registers ``torchrl_ere/<Game>-v0`` (:class:`CompetitiveGymEnv`) for each game
(a string entry point: nothing of MuJoCo is imported until an env is made); the single-agent
``torchrl_ere/<Game>-adversary-v0``, which embeds a victim, lives above the games and the victims, in
:mod:`torchrl_ere.gym_adversary`.

Like gym_compete, a two-agent env is two-agent: observation and action spaces are ``Tuple`` s of one ``Box`` per agent,
``step`` takes a tuple of actions and returns a tuple of per-agent rewards (the game's full step
reward, ``reward_remaining + reward_move``), the episode's ``terminated`` and ``truncated`` flags,
and an ``info`` dict with ``winner`` (0, 1, or -1 for none/tie), per-agent ``outcome``
(+1 win, -1 loss, 0 tie; set at the last step, 0 before), the two reward parts and the game's flags.

Examples:
    >>> import gymnasium, torchrl_ere.games
    >>> env = gymnasium.make("torchrl_ere/SumoAnts-v0")
    >>> obs, info = env.reset(seed=0)
    >>> len(obs), env.action_space[0].shape
    (2, (8,))
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from torchrl_ere.games.registry import GAME_NAMES, make_game

ENV_IDS = {name: f"torchrl_ere/{name}-v0" for name in GAME_NAMES}


def check_frameskip(frameskip: int | None) -> int:
    """``frameskip`` (TorchRL's ``GymEnv`` passes it): control steps each action is repeated for."""
    if frameskip is None:
        return 1
    if isinstance(frameskip, bool) or not isinstance(frameskip, (int, np.integer)) or frameskip < 1:
        raise ValueError(f"frameskip must be None or an integer >= 1, got {frameskip!r}")
    return int(frameskip)


class CompetitiveGymEnv(gymnasium.Env):
    """One game of :data:`GAME_NAMES` as a two-agent Gymnasium env.

    Args:
        game: the game's registered name.
        render_mode: ``None`` or ``"rgb_array"``.
        width, height: size of rendered frames.
        frameskip: repeat each pair of actions for this many control steps (``None`` or 1: each step
            is one control step of 5 MuJoCo substeps, as gym_compete), rewards summed, stopping at
            the episode's end.
        **game_kwargs: forwarded to ``make_game`` (e.g. ``autocontact=True`` for Sumo).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 67}

    def __init__(
        self,
        game: str,
        render_mode: str | None = None,
        width: int = 480,
        height: int = 360,
        frameskip: int | None = None,
        **game_kwargs: Any,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: only None and 'rgb_array' are supported")
        self.frameskip = check_frameskip(frameskip)
        self.game = make_game(game, **game_kwargs)
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        control_dt = self.game.model.opt.timestep * self.game.frame_skip
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / control_dt))}
        self.observation_space = spaces.Tuple(
            spaces.Box(-np.inf, np.inf, shape=(d,), dtype=np.float64) for d in self.game.obs_dims
        )
        self.action_space = spaces.Tuple(
            spaces.Box(
                np.asarray(lo, dtype=np.float32), np.asarray(hi, dtype=np.float32), dtype=np.float32
            )
            for lo, hi in zip(self.game.action_low, self.game.action_high)
        )
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs = self.game.reset(seed=int(self.np_random.integers(2**31 - 1)))
        self._done = False
        return tuple(np.asarray(o, dtype=np.float64) for o in obs), {}

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        if len(action) != 2:
            raise ValueError(f"step() takes a tuple of 2 actions (one per agent), got {len(action)}")
        actions = []
        for agent, (a, space) in enumerate(zip(action, self.action_space)):
            a = np.asarray(a, dtype=np.float64)
            if a.shape != space.shape:
                raise ValueError(f"action of agent {agent} has shape {a.shape}, expected {space.shape}")
            actions.append(np.clip(a, space.low, space.high))
        rewards = np.zeros(2)
        for _ in range(self.frameskip):
            res = self.game.step(actions)
            terminated, truncated = bool(res.terminated), bool(res.truncated)
            self._done = terminated or truncated
            rewards += np.asarray(res.reward_remaining, np.float64) + np.asarray(res.reward_move, np.float64)
            if self._done:
                break
        winner = int(res.winner) if self._done else -1
        outcome = tuple(0 if winner < 0 else (1 if winner == i else -1) for i in range(2))
        info = {
            **res.info,
            "winner": winner,
            "outcome": outcome,
            "reward_remaining": np.asarray(res.reward_remaining, np.float64),
            "reward_move": np.asarray(res.reward_move, np.float64),
        }
        obs = tuple(np.asarray(o, dtype=np.float64) for o in res.observations)
        return obs, tuple(float(r) for r in rewards), terminated, truncated, info

    def render(self):
        if self.render_mode != "rgb_array":
            raise RuntimeError("render() needs render_mode='rgb_array' (pass it to gymnasium.make)")
        return self.game.render(width=self.width, height=self.height)

    def close(self):
        self.game.close()


def register_games() -> None:
    """Registers the two-agent id of the four games with Gymnasium (idempotent; imports nothing of MuJoCo)."""
    for name in GAME_NAMES:
        if ENV_IDS[name] not in gymnasium.registry:
            gymnasium.register(
                id=ENV_IDS[name],
                entry_point=f"{__name__}:CompetitiveGymEnv",
                kwargs={"game": name},
                # The game ends episodes itself (500 steps); the checker expects scalar rewards.
                disable_env_checker=True,
            )


register_games()
