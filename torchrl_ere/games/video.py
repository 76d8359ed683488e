"""Headless RGB rendering of a game and mp4 videos of matches.

Rendering uses MuJoCo's offscreen renderer with EGL (``MUJOCO_GL=egl``, which must be set before
``mujoco`` is first imported; this module sets it when it is the first). Shadows and reflections are
off: about 5x faster frames on software GL (games.md). Writing mp4 needs ``imageio`` and
``imageio-ffmpeg`` (the ``video`` extra).
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402
from typing import Any, Callable  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from tensordict.nn import TensorDictModuleBase  # noqa: E402
from torchrl.envs.utils import step_mdp  # noqa: E402


def _check_gl() -> None:
    """Fails with the fix when mujoco picked GLFW on a machine with no display."""
    from mujoco.rendering.classic import gl_context

    selected = getattr(gl_context, "_MUJOCO_GL", "")
    if sys.platform.startswith("linux") and selected in ("", "glfw") and not os.environ.get("DISPLAY"):
        raise RuntimeError(
            "mujoco was imported without MUJOCO_GL set and there is no display, so it picked GLFW, "
            "which cannot render headless: set MUJOCO_GL=egl in the environment before starting Python"
        )


class FrameRenderer:
    """Offscreen RGB frames of one model, shadows and reflections off.

    Args:
        model: the ``mujoco.MjModel`` to draw.
        width, height: frame size in pixels (at most the model's offscreen buffer, 640x480 by default).
        camera: a camera name or id of the model, an ``mjvCamera``, or ``None`` for a free camera
            looking at the arena centre from the side and above.
        distance: the free camera's distance (``None``: from the model's extent).
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        width: int = 480,
        height: int = 360,
        camera: int | str | mujoco.MjvCamera | None = None,
        distance: float | None = None,
    ):
        _check_gl()
        self.model = model
        self._renderer = mujoco.Renderer(model, height=int(height), width=int(width))
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        if camera is None:
            camera = mujoco.MjvCamera()
            mujoco.mjv_defaultFreeCamera(model, camera)
            camera.lookat[:] = (0.0, 0.0, 0.5)
            camera.distance = float(distance) if distance else 1.2 * float(model.stat.extent)
            camera.azimuth, camera.elevation = 90.0, -30.0
        self.camera = camera

    def __call__(self, data: mujoco.MjData) -> np.ndarray:
        """An ``(height, width, 3)`` uint8 frame of ``data``."""
        self._renderer.update_scene(data, camera=self.camera)
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()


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
    inner = getattr(target, "unwrapped", target)
    game = getattr(inner, "game", inner)
    if not callable(getattr(game, "render", None)):
        raise TypeError(f"cannot render {type(target).__name__}: it is not a game or an env holding one")
    return game


class _Player:
    """One player of a match under the victim protocol (state carried between calls)."""

    def __init__(self, policy, action_dim: int):
        from torchrl_ere.games.torchrl_env import as_victim

        if policy is None:
            policy = _Zeros(action_dim)
        self.module = as_victim(policy)
        self.state = TensorDict(batch_size=[])

    def __call__(self, obs: np.ndarray, is_init: bool) -> np.ndarray:
        td = self.state
        td.set("observation", torch.as_tensor(np.asarray(obs, dtype=np.float32)))
        td.set("is_init", torch.tensor([is_init]))
        with torch.no_grad():
            out = self.module(td)
        out = td if out is None else out
        action = out.get("action").detach().cpu().numpy().astype(np.float64)
        state = out.exclude("observation", "is_init", "action")
        if "next" in state.keys():
            state = state.exclude("next").update(state.get("next"))
        self.state = state
        return action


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
    ``adversary`` policy (the victim is the one the env embeds). ``max_steps`` caps each episode.

    Returns:
        ``{"path", "frames", "winners"}``: frames written and each episode's winner (-1 none/tie;
        ``None`` for an episode cut by ``max_steps``).
    """
    import imageio.v2 as imageio

    from torchrl_ere.games.torchrl_env import AdversaryEnv, build_game

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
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
        game = getattr(env_or_game, "game", None) or build_game(env_or_game)
        players = [_Player(p, game.action_dims[i]) for i, p in enumerate((policy0, policy1))]
    fps = fps or int(round(1.0 / getattr(game, "dt", 0.015)))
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
