"""Headless RGB frames of a game and mp4 videos of matches.

Frames come from the game's own offscreen renderer (``CompetitiveGame.render``: EGL via
``MUJOCO_GL=egl``, shadows and reflections off, about 5x faster on software GL). Writing mp4 needs
``imageio`` and ``imageio-ffmpeg`` (the ``video`` extra).

Examples:
    >>> from torchrl_ere.games import make_game
    >>> game = make_game("SumoAnts")
    >>> _ = game.reset(seed=0)
    >>> render(game, width=64, height=48).shape
    (48, 64, 3)
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402
from typing import Any, Callable  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from tensordict.nn import TensorDictModuleBase  # noqa: E402
from torchrl.envs.utils import step_mdp  # noqa: E402

from torchrl_ere.games.torchrl_env import AdversaryEnv, resolve_game  # noqa: E402
from torchrl_ere.games.victim_protocol import as_victim, call_victim  # noqa: E402


def render(target: Any, **kwargs) -> np.ndarray:
    """An RGB frame of a game, a TorchRL env of this package, or a Gymnasium env of it.

    ``kwargs`` go to the game's ``render`` (e.g. ``width``, ``height``). Fails loudly on anything
    that is not an ``(H, W, 3)`` uint8 array.
    """
    game = _game_of(target)
    frame = np.asarray(game.render(**kwargs))
    if frame.ndim != 3 or frame.shape[-1] != 3 or frame.dtype != np.uint8:
        raise RuntimeError(
            f"{type(game).__name__}.render returned {frame.dtype} {frame.shape}, expected (H, W, 3) uint8"
        )
    return frame


def _game_of(target: Any):
    inner = getattr(target, "unwrapped", target)  # Gymnasium wrappers
    inner = getattr(inner, "base_env", inner)  # TorchRL TransformedEnv
    game = getattr(inner, "game", inner)
    if not callable(getattr(game, "render", None)):
        raise TypeError(f"cannot render {type(target).__name__}: it is not a game or an env holding one")
    return game


class _Player:
    """One player of a match under the victim protocol (state carried between calls)."""

    def __init__(self, policy, action_dim: int):
        if policy is None:
            policy = _Zeros(action_dim)
        self.module = as_victim(policy)
        self.state = TensorDict(batch_size=[])

    def __call__(self, obs: np.ndarray, is_init: bool) -> np.ndarray:
        obs = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        action, self.state = call_victim(self.module, self.state, obs, is_init)
        return torch.as_tensor(action).detach().cpu().numpy().astype(np.float64)


class _Zeros:
    def __init__(self, dim: int):
        self.dim = dim

    def __call__(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros(self.dim)


def write_match_video(
    path: str | os.PathLike,
    env_or_game: Any,
    policy0: Callable | TensorDictModuleBase | None = None,
    policy1: Callable | TensorDictModuleBase | None = None,
    *,
    adversary: Callable | TensorDictModuleBase | None = None,
    episodes: int = 1,
    fps: int | None = None,
    width: int = 480,
    height: int = 360,
    max_steps: int | None = None,
    seed: int | None = None,
) -> dict:
    """Plays ``episodes`` matches and writes them, one after the other, to an mp4 at ``path``.

    Either give a game (name, ``CompetitiveGame``, or a ``TwoPlayerEnv``) and one policy per agent
    (victim protocol: a ``TensorDictModuleBase`` reading ``"observation"``/``"is_init"`` and writing
    ``"action"``, or ``f(obs) -> action``; ``None`` plays zeros), or an :class:`AdversaryEnv` and its
    ``adversary`` policy (the victim is the one the env embeds; of a ``TransformedEnv`` only the
    base env is used, so the policy must read raw observations). ``max_steps`` caps each episode.

    Returns:
        ``{"path", "frames", "winners"}``: frames written and each episode's winner (-1 none/tie;
        ``None`` for an episode cut by ``max_steps``).
    """
    import imageio.v2 as imageio

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    env_or_game = getattr(env_or_game, "base_env", env_or_game)  # a TransformedEnv: its base env
    if isinstance(env_or_game, AdversaryEnv):
        if policy0 is not None or policy1 is not None:
            raise ValueError("with an AdversaryEnv pass the adversary's policy as adversary=")
        env = env_or_game
        game = env.game
        players = [None, None]
        players[env.adversary_agent] = _Player(adversary, game.action_dims[env.adversary_agent])
    else:
        if adversary is not None:
            raise ValueError("adversary= is for an AdversaryEnv; for a game pass policy0 and policy1")
        env = None
        game = getattr(env_or_game, "game", None) or resolve_game(env_or_game)
        players = [_Player(p, game.action_dims[i]) for i, p in enumerate((policy0, policy1))]
    fps = fps or int(round(1.0 / (game.model.opt.timestep * game.frame_skip)))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if env is not None and seed is not None:
        env.set_seed(seed)
    rng = np.random.default_rng(seed)
    frames, winners = 0, []
    writer = imageio.get_writer(path, fps=fps, codec="libx264", macro_block_size=2)
    try:
        for _ in range(episodes):
            episode_seed = None if seed is None else int(rng.integers(2**31 - 1))
            winner, n = _play(game, env, players, writer.append_data, width, height, max_steps, episode_seed)
            winners.append(winner)
            frames += n
    finally:
        writer.close()
    return {"path": str(path), "frames": frames, "winners": winners}


def _play(game, env, players, emit, width, height, max_steps, seed) -> tuple[int | None, int]:
    """One episode, each frame passed to ``emit``; returns (winner or None if cut, frames)."""
    draw = lambda: emit(render(game, width=width, height=height))  # noqa: E731
    if env is None:
        obs = game.reset(seed=seed)
    else:
        td = env.reset()
        obs = {env.adversary_agent: td.get("observation").numpy()}
    draw()
    frames, step, is_init = 1, 0, True
    while max_steps is None or step < max_steps:
        actions = {i: p(obs[i], is_init) for i, p in enumerate(players) if p is not None}
        if env is None:
            res = game.step([actions[0], actions[1]])
            obs, done, winner = res.observations, bool(res.terminated or res.truncated), int(res.winner)
        else:
            a = env.adversary_agent
            td = env.step(td.set("action", torch.as_tensor(actions[a], dtype=torch.float32)))
            nxt = td.get("next")
            done = bool(nxt.get("done"))
            outcome = int(nxt.get("outcome"))
            winner = -1 if outcome == 0 else (a if outcome > 0 else 1 - a)
            td = step_mdp(td)
            obs = {a: td.get("observation").numpy()}
        draw()
        frames, step, is_init = frames + 1, step + 1, False
        if done:
            return winner, frames
    return None, frames
