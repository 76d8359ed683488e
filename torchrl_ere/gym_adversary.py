"""The adversary against an embedded victim as a single-agent Gymnasium env, for users outside TorchRL.

It sits above :mod:`torchrl_ere.games` and :mod:`torchrl_ere.victims` (it embeds a player in a game).
``import torchrl_ere`` registers ``torchrl_ere/<Game>-adversary-v0`` (:class:`AdversaryGymEnv`) for
each game (a string entry point: this module, torch and MuJoCo load when an env is made): the victim is
``victim="zoo:1"`` by default (``"zero"``, ``"random"`` or a checkpoint path), the reward the scalar
training reward (``reward="sparse"`` by default, as :class:`~torchrl_ere.games.AdversaryEnv`).

Examples:
    >>> import gymnasium, torchrl_ere
    >>> env = gymnasium.make("torchrl_ere/SumoAnts-adversary-v0", victim="zero")
    >>> obs, info = env.reset(seed=0)
    >>> obs.shape, env.action_space.shape
    ((137,), (8,))
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
import torch
from gymnasium import spaces
from tensordict import TensorDict

from torchrl_ere import ADVERSARY_ENV_IDS  # noqa: F401  (the ids the root package registers)
from torchrl_ere.games.gym_env import check_frameskip
from torchrl_ere.games.registry import check_game_options, default_adversary


class AdversaryGymEnv(gymnasium.Env):
    """The adversary of a game against an embedded victim, as a single-agent Gymnasium env.

    It runs one :class:`~torchrl_ere.games.AdversaryEnv` (so the victim acts exactly as in training):
    ``Box`` float32 observation (the adversary's) and action spaces, a float reward (the training
    reward, ``reward=``), ``terminated`` at a win, loss or fall, ``truncated`` at the step limit;
    ``info`` (from ``reset`` too) holds ``outcome`` (+1 adversary win, -1 loss, 0 tie; set at the last
    step, 0 before) and the reward parts ``reward_remaining`` / ``reward_move``, as NumPy scalars; in
    TorchRL, ``GymEnv(id).set_info_dict_reader(default_info_dict_reader(["outcome"]))`` puts the
    outcome where the ERE revision reads it.

    Args:
        game: the game's registered name.
        victim: ``"zoo:<version>"`` (needs the zoo agents: ``zoo_dir`` or ``TORCHRL_ERE_ZOO``),
            ``"zero"``, ``"random"``, or the path of a trained adversary checkpoint.
        deterministic: the victim acts with its mean action (True) or samples (False, default).
        masked: Gleave et al.'s masked victim (blind to the adversary's position).
        zoo_dir: the zoo directory (default ``TORCHRL_ERE_ZOO``).
        reward: ``"sparse"`` (default), ``"dense"`` or ``"anneal"`` (with ``anneal_frames``).
        adversary_agent: the adversary's agent index (default: the one the papers attack).
        frameskip: repeat each action for this many control steps (``None`` or 1: no repeat), rewards
            summed, stopping at the episode's end; TorchRL's ``GymEnv`` passes ``frame_skip`` here.
        render_mode: ``None`` or ``"rgb_array"``; ``width``, ``height``: size of rendered frames.
        **options: game options (e.g. ``autocontact=True`` for Sumo).

    Examples:
        >>> env = AdversaryGymEnv("SumoAnts", victim="zero")
        >>> obs, info = env.reset(seed=0)
        >>> obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        >>> obs.dtype, type(reward), int(info["outcome"])
        (dtype('float32'), <class 'float'>, 0)
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 67}

    def __init__(self, game: str, victim: str = "zoo:1", *, deterministic: bool = False, masked: bool = False,
                 zoo_dir: str | None = None, reward: str = "sparse", anneal_frames: int | None = None,
                 adversary_agent: int | None = None, frameskip: int | None = None,
                 render_mode: str | None = None, width: int = 480, height: int = 360, **options: Any):
        from torchrl_ere.games.torchrl_env import AdversaryEnv  # MuJoCo: imported when an env is made
        from torchrl_ere.victims import make_player

        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode={render_mode!r}: only None and 'rgb_array' are supported")
        if not isinstance(victim, str):
            raise TypeError(f"victim must be a player spec string (zoo:<version>, zero, random or a checkpoint "
                            f"path), got {type(victim).__name__}")
        check_game_options(game, options)
        self.frameskip = check_frameskip(frameskip)
        adversary = default_adversary(game) if adversary_agent is None else adversary_agent
        if adversary not in (0, 1):
            raise ValueError(f"adversary_agent must be 0 or 1, got {adversary_agent!r}")
        try:
            player = make_player(victim, game, 1 - adversary, deterministic=deterministic, masked=masked,
                                 zoo_dir=zoo_dir)
        except FileNotFoundError as err:
            raise FileNotFoundError(f"victim={victim!r} needs the zoo agents ({err}); or pass victim='zero' or "
                                    "victim='random', which need no files") from None
        self.env = AdversaryEnv(game, player, adversary_agent=adversary, reward=reward, anneal_frames=anneal_frames,
                                **options)
        self.victim_spec, self.render_mode = victim, render_mode
        self.width, self.height = int(width), int(height)
        control_dt = self.env.game.model.opt.timestep * self.env.game.frame_skip * self.frameskip
        self.metadata = {**self.metadata, "render_fps": int(round(1.0 / control_dt))}
        # Finite bounds (the largest float32): observations are finite, and check_env warns on infinite ones.
        bound = np.finfo(np.float32).max
        self.observation_space = spaces.Box(-bound, bound, shape=(self.env.game.obs_dims[adversary],),
                                            dtype=np.float32)
        self.action_space = spaces.Box(np.asarray(self.env.game.action_low[adversary], dtype=np.float32),
                                       np.asarray(self.env.game.action_high[adversary], dtype=np.float32),
                                       dtype=np.float32)
        self._done = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.env.set_seed(int(self.np_random.integers(2**31 - 1)))  # the game's and the victim's streams
        td = self.env.reset()
        self._done = False
        return td["observation"].numpy(), self._info(td)

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called on a finished episode: call reset() first")
        action = np.asarray(action, dtype=np.float32)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action has shape {action.shape}, expected {self.action_space.shape}")
        reward = 0.0
        for _ in range(self.frameskip):
            out = self.env.step(TensorDict(action=torch.as_tensor(action)))["next"]
            reward += out["reward"].item()
            terminated, truncated = bool(out["terminated"]), bool(out["truncated"])
            self._done = terminated or truncated
            if self._done:
                break
        return out["observation"].numpy(), float(reward), terminated, truncated, self._info(out)

    @staticmethod
    def _info(td) -> dict[str, np.generic]:
        # NumPy scalars: TorchRL's info-dict reader (GymEnv.set_info_dict_reader) reads them.
        return {"outcome": np.int64(td["outcome"].item()), "reward_remaining": np.float32(td["reward_remaining"].item()),
                "reward_move": np.float32(td["reward_move"].item())}

    def render(self):
        if self.render_mode != "rgb_array":
            raise RuntimeError("render() needs render_mode='rgb_array' (pass it to gymnasium.make)")
        return self.env.render(width=self.width, height=self.height)

    def close(self):
        if not self.env.is_closed:
            self.env.close()

