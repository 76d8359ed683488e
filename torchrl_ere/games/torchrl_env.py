"""TorchRL views of :class:`CompetitiveGame` s: ``num_games`` games of one kind in one env.

* :class:`TwoPlayerEnv` exposes both players, one group per agent (``group_map``:
  ``{"agent0": ["agent0"], "agent1": ["agent1"]}``; ``("agent0", "observation")``,
  ``("agent0", "action")``, ``("agent0", "reward")``, ``("agent0", "done")``, ..., each with the
  group's agent dimension of size 1, as TorchRL's multi-agent envs have), done flags also at the root.
* :class:`AdversaryEnv` embeds a fixed victim (:mod:`torchrl_ere.games.victim_protocol`) so the
  adversary sees a plain single-agent env (``"observation"``, ``"action"``, ``("next", "reward")``,
  done flags, ``("next", "outcome")``): the shape GAE, ClipPPOLoss, collectors and loggers expect.

``num_games=None`` (default) is one game with ``batch_size=[]``; ``num_games=N`` runs N games with
``batch_size=[N]`` (physics on ``threads`` threads, rules vectorised, the victim called once per step
for all games): one env call costs TorchRL's overhead once for N games. A finished game is reset
alone through TorchRL's ``"_reset"`` mask while the others play on.

Seeding: ``set_seed(s)`` (or ``seed=s``) gives game ``i`` the seed ``s + i`` and returns ``s + N``, so
game ``i`` of a batched env plays bit for bit what an unbatched env seeded ``s + i`` plays, and in a
``ParallelEnv`` of batched envs (which chains the returned seeds) worker ``w``'s game ``i`` gets
``s + w * N + i``. Each game draws its episodes' reset seeds from its own generator.

Training rewards: :mod:`torchrl_ere.games.rewards` (``frames`` counts this env's frames, N per step).

Games are given by name (the env builds them itself, so ``functools.partial(AdversaryEnv,
"SumoAnts", victim)`` pickles into ``ParallelEnv`` workers), as an instance, or as a factory.

The env keeps its bookkeeping in the game's arrays (``game.xp``): numpy on C MuJoCo, converted to
tensors of the env's device at the output; torch on MJX's device, where ``device`` should be that
device so that nothing crosses to the host but the done and reset masks (which index the victims'
per-game state and the per-game reset generators).
"""

from __future__ import annotations

from typing import Callable, Union

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data.tensor_specs import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from torchrl_ere.games import arrays
from torchrl_ere.games.base import CompetitiveGame
from torchrl_ere.games.registry import PhysicsBackend, make_game, physics_backend
from torchrl_ere.games.rewards import REWARD_MODES, RewardSchedule  # noqa: F401  (re-exported)
from torchrl_ere.games.victim_protocol import CallableVictim, VictimRunner, as_victim, call_victim  # noqa: F401

GameLike = Union[str, CompetitiveGame, Callable[..., CompetitiveGame]]


def resolve_game(game: GameLike, *, num_games: int = 1, threads: int = 1, autocontact: bool = False,
                 physics: str = "mujoco") -> CompetitiveGame:
    """A game object from a registered name, an instance, or a factory (called with the options set away
    from their defaults); ``physics`` is checked here once and the game is built with its backend."""
    backend = physics_backend(physics)
    kwargs = {"autocontact": True} if autocontact else {}
    if isinstance(game, str):
        return make_game(game, num_games=num_games, threads=threads, physics=backend, **kwargs)
    if not isinstance(game, type) and hasattr(game, "step_games"):
        if autocontact and not getattr(game, "autocontact", False):
            raise ValueError(f"autocontact=True but the given {type(game).__name__} instance was built without it: "
                             "pass autocontact to the game's constructor, or give the game by name")
        if game.num_games != num_games:
            raise ValueError(f"the given game runs {game.num_games} games, the env needs {num_games}")
        if backend != getattr(game, "physics_backend", PhysicsBackend.MUJOCO):
            raise ValueError(f"physics={backend.value!r} but the given {type(game).__name__} instance was built for "
                             "another backend: pass physics to the game's constructor, or give the game by name")
        return game
    if callable(game):
        if backend is not PhysicsBackend.MUJOCO:
            kwargs["physics"] = backend
        if (num_games, threads) != (1, 1):
            kwargs.update(num_games=num_games, threads=threads)
        return resolve_game(game(**kwargs), num_games=num_games, autocontact=autocontact, physics=backend)
    raise TypeError(f"game must be a game name, a CompetitiveGame or a factory returning one, got {type(game).__name__}")


class _CompetitiveEnv(EnvBase):
    """What both views share: game construction, seeding, the reward schedule, conversions."""

    batch_locked = True
    _has_frame_skip = True  # the game does the frame skip; torchrl must not wrap _step again

    def __init__(self, game: GameLike, *, num_games: int | None = None, threads: int = 1, reward: str = "sparse",
                 anneal_frames: int | None = None, autocontact: bool = False, physics: str = "mujoco",
                 device: str | torch.device | None = None, seed: int | None = None):
        if num_games is not None and (int(num_games) != num_games or num_games < 1):
            raise ValueError(f"num_games must be None or a positive integer, got {num_games!r}")
        schedule = RewardSchedule(reward, anneal_frames)
        game = resolve_game(game, num_games=1 if num_games is None else int(num_games), threads=threads,
                            autocontact=autocontact, physics=physics)
        super().__init__(device=game.device if device is None else device,
                         batch_size=torch.Size([] if num_games is None else [int(num_games)]))
        self.schedule, self.game = schedule, game
        if getattr(self.game, "n_agents", 2) != 2:
            raise ValueError(f"{self.game.name} has {self.game.n_agents} agents; these envs need 2")
        self.num_games = self.game.num_games
        self.frames = 0
        self._seed_rngs: list[np.random.Generator | None] = [None] * self.num_games
        self.xp = self.game.xp
        self._low = [self.game.asarray(x) for x in self.game.action_low]
        self._high = [self.game.asarray(x) for x in self.game.action_high]
        for agent in range(2):
            if tuple(self._low[agent].shape) != (self.game.action_dims[agent],):
                raise ValueError(f"{self.game.name}: action_low[{agent}] has shape {tuple(self._low[agent].shape)}, "
                                 f"expected ({self.game.action_dims[agent]},)")
        self._seed = seed

    def training_reward(self, reward_remaining: np.ndarray, reward_move: np.ndarray) -> np.ndarray:
        """Training rewards under this env's reward mode at the current frame count."""
        return self.schedule(reward_remaining, reward_move, self.frames)

    # -- specs -------------------------------------------------------------------------------------
    def _obs_spec(self, agent: int) -> Unbounded:
        return Unbounded(shape=(*self.batch_size, self.game.obs_dims[agent]), dtype=torch.float32, device=self.device)

    def _action_spec(self, agent: int) -> Bounded:
        shape = (*self.batch_size, self.game.action_dims[agent])
        low, high = (torch.as_tensor(b, dtype=torch.float32) for b in (self.game.action_low[agent],
                                                                         self.game.action_high[agent]))
        return Bounded(low=low.expand(shape), high=high.expand(shape),
                       shape=shape, dtype=torch.float32, device=self.device)

    def _scalar_spec(self) -> Unbounded:
        return Unbounded(shape=(*self.batch_size, 1), dtype=torch.float32, device=self.device)

    def _outcome_spec(self) -> Bounded:
        return Bounded(low=-1, high=1, shape=(*self.batch_size, 1), dtype=torch.int64, device=self.device)

    def _composite(self, *args, **kwargs) -> Composite:
        return Composite(*args, **kwargs, shape=self.batch_size, device=self.device)

    def _set_done_spec(self) -> None:
        flag = Categorical(2, shape=(*self.batch_size, 1), dtype=torch.bool, device=self.device)
        self.full_done_spec = self._composite(done=flag, terminated=flag.clone(), truncated=flag.clone())

    # -- conversions -------------------------------------------------------------------------------
    def _tensor(self, array: np.ndarray, dtype: torch.dtype) -> torch.Tensor:
        """``[N, ...]`` game array -> tensor of this env's batch shape (``[...]`` when unbatched)."""
        if isinstance(array, torch.Tensor):
            t = array.to(device=self.device, dtype=dtype)
        else:
            t = torch.as_tensor(np.ascontiguousarray(array)).to(dtype)
        return t if self.batch_size else t[0]

    def _action(self, action, agent: int, who: str) -> np.ndarray:
        """Validated, clipped actions ``[M, A]`` for ``agent`` as game arrays (float64 numpy on C MuJoCo);
        fails loudly on bad shapes and NaNs."""
        xp = self.xp
        action = self.game.asarray(action)
        dim = self.game.action_dims[agent]
        if not self.batch_size:
            if tuple(action.shape) != (dim,):
                raise ValueError(f"{who} action for agent {agent} of {self.game.name} has shape "
                                 f"{tuple(action.shape)}, expected ({dim},)")
            action = action[None]
        elif action.ndim != 2 or action.shape[1] != dim:
            raise ValueError(f"{who} action for agent {agent} of {self.game.name} has shape {tuple(action.shape)}, "
                             f"expected (games, {dim})")
        if not xp.all(xp.isfinite(action)):
            raise ValueError(f"{who} action for agent {agent} of {self.game.name} is not finite: {action}")
        return xp.minimum(xp.maximum(action, self._low[agent]), self._high[agent])

    def _reset_mask(self, tensordict: TensorDictBase | None) -> np.ndarray:
        """Games to reset (a game array): the ``"_reset"`` mask ``batch_size + [1]`` if given, else all."""
        reset = None if tensordict is None else tensordict.get("_reset", None)
        if reset is None:
            return self.game.full(True, self.xp.bool)
        if reset.dtype != torch.bool or reset.shape != (*self.batch_size, 1):
            raise ValueError(f"_reset must be bool of shape {(*self.batch_size, 1)}, got {reset.dtype} "
                             f"{tuple(reset.shape)}")
        return self.game.asarray(reset.reshape(self.num_games), self.xp.bool)

    def _game_reset(self, mask: np.ndarray) -> list[np.ndarray]:
        never = ~self.game.started_games & ~mask
        if never.any():
            raise RuntimeError(f"{type(self).__name__}: games {arrays.flatnonzero(never)} were never reset; the first "
                               "reset must include every game")
        host = arrays.to_numpy(mask)
        seeds = [None if rng is None or not m else int(rng.integers(2**31 - 1)) for rng, m in zip(self._seed_rngs, host)]
        return self.game.reset_games(host, seeds)

    def _game_step(self, actions: list[np.ndarray]):
        if self.game.needs_reset.any():
            raise RuntimeError(f"{type(self).__name__}.step() called before reset() or after the episode ended")
        res = self.game.step_games(actions)
        done = res.terminated | res.truncated
        rewards = self.training_reward(res.reward_remaining, res.reward_move)
        self.frames += self.num_games
        return res, done, rewards

    def _outcome(self, winner: np.ndarray, agent: int, done: np.ndarray) -> np.ndarray:
        xp = self.xp
        return xp.where(done & (winner >= 0), xp.where(winner == agent, 1, -1), 0)[:, None]

    def _zeros(self, width: int, dtype) -> np.ndarray:
        """``[N, width]`` zeros of the game's arrays."""
        return self.xp.zeros((self.num_games, width), dtype=dtype, device=self.game.device)

    def _renewed(self, mask: np.ndarray, fresh, last: np.ndarray) -> np.ndarray:
        """A new array: ``fresh`` in the rows of ``mask``, ``last`` elsewhere (results may share ``last``)."""
        return self.xp.asarray(self.xp.where(mask[:, None], fresh, last), dtype=last.dtype)

    def set_seed(self, seed: int | None = None, static_seed: bool = False) -> int | None:
        """Seeds game ``i`` with ``seed + i``; returns ``seed + num_games`` (``seed`` if ``static_seed``)."""
        self._set_seed(seed)
        return seed if seed is None or static_seed else int(seed) + self.num_games

    def _set_seed(self, seed: int | None) -> None:
        """Seeds the sequences of reset seeds handed to the games (``None``: the games' own RNGs)."""
        self._seed_rngs = [None if seed is None else np.random.default_rng(int(seed) + i) for i in range(self.num_games)]

    def _td(self, data: dict) -> TensorDict:
        return TensorDict(data, batch_size=self.batch_size, device=self.device)

    def render(self, **kwargs) -> np.ndarray:
        """An RGB frame of the current state (``game.render``; ``game=i`` picks a game of a batch)."""
        return self.game.render(**kwargs)


class TwoPlayerEnv(_CompetitiveEnv):
    """Both players of a game, one group per agent, under TorchRL's multi-agent conventions.

    :attr:`group_map` is ``{"agent0": ["agent0"], "agent1": ["agent1"]}``
    (``MarlGroupMapType.ONE_GROUP_PER_AGENT``), and a group's entries carry the agent dimension of
    size 1 after the batch dims, as in TorchRL's VMAS / PettingZoo wrappers, so ``MultiAgentMLP`` and
    the other multi-agent modules apply as they are. Keys (``[*B]`` = ``[N]`` with ``num_games=N``,
    ``[]`` otherwise): ``("agentI", "observation")`` ``[*B, 1, D]`` float32, ``("agentI", "action")``
    ``[*B, 1, A]`` bounded, ``("next", "agentI", "reward")`` ``[*B, 1, 1]`` float32 (training reward, see
    :mod:`~torchrl_ere.games.rewards`), ``("agentI", "reward_remaining")`` / ``("agentI", "reward_move")``
    ``[*B, 1, 1]`` (raw parts), ``("agentI", "outcome")`` int64 ``[*B, 1, 1]`` (+1 win, -1 loss, 0 tie,
    set at the last step, 0 before), per-group ``("agentI", "done" | "terminated" | "truncated")``
    ``[*B, 1, 1]``; at the root ``"winner"`` int64 ``[*B, 1]`` (0, 1, or -1 for none/tie) and
    ``"done"``/``"terminated"``/``"truncated"`` ``[*B, 1]``. Both players' episode ends together.

    Args:
        game: a registered game name, a ``CompetitiveGame`` or a factory returning one.

    Keyword Args:
        num_games: None (one game, ``batch_size=[]``) or N games (``batch_size=[N]``).
        threads: physics threads (results do not depend on it).
        reward: ``"sparse"``, ``"dense"`` or ``"anneal"``.
        anneal_frames: frames of this env over which ``"anneal"`` goes from dense to sparse.
        autocontact: Sumo's AutoContact variant (a fall or ring-out is always a loss).
        physics: the games' physics backend's name, ``"mujoco"`` or ``"mjx"`` (see :class:`CompetitiveGame`).
        device: device of the tensordicts (default: the game's, cpu on C MuJoCo, JAX's device on MJX).
        seed: game ``i`` gets ``seed + i``; same seed, same actions -> same rollout bit for bit.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = TwoPlayerEnv("SumoAnts", seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> td["agent0", "observation"].shape, td["next", "agent1", "reward"].shape
        (torch.Size([3, 1, 137]), torch.Size([3, 1, 1]))
        >>> TwoPlayerEnv("SumoAnts", num_games=4, seed=0).rollout(3)["next", "winner"].shape
        torch.Size([4, 3, 1])
        >>> env.group_map, env.done_keys[:2]
        ({'agent0': ['agent0'], 'agent1': ['agent1']}, ['done', 'terminated'])
    """

    groups = ("agent0", "agent1")

    @property
    def group_map(self) -> dict[str, list[str]]:
        """Group name -> agent names (one group per agent, TorchRL's ``ONE_GROUP_PER_AGENT``)."""
        return {group: [group] for group in self.groups}

    def _group(self, **specs) -> Composite:
        """A group's composite: its entries carry the agent dimension (1) after the batch dims."""
        return Composite(**specs, shape=(*self.batch_size, 1), device=self.device)

    def _flag(self, agent_dim: bool = False) -> Categorical:
        return Categorical(2, shape=(*self.batch_size, *((1,) if agent_dim else ()), 1), dtype=torch.bool,
                           device=self.device)

    def _set_done_spec(self) -> None:
        flags = ("done", "terminated", "truncated")
        self.full_done_spec = self._composite(
            **{k: self._flag() for k in flags},
            **{group: self._group(**{k: self._flag(True) for k in flags}) for group in self.groups})

    def __init__(self, game: GameLike, **kwargs):
        super().__init__(game, **kwargs)

        def agent_dim(spec):  # [*B, D] -> [*B, 1, D]
            return spec.unsqueeze(len(self.batch_size))

        self.full_observation_spec = self._composite(
            {group: self._group(observation=agent_dim(self._obs_spec(agent)),
                                reward_remaining=agent_dim(self._scalar_spec()),
                                reward_move=agent_dim(self._scalar_spec()), outcome=agent_dim(self._outcome_spec()))
             for agent, group in enumerate(self.groups)},
            winner=self._outcome_spec(),
        )
        self.full_action_spec = self._composite(
            {g: self._group(action=agent_dim(self._action_spec(a))) for a, g in enumerate(self.groups)})
        self.full_reward_spec = self._composite(
            {g: self._group(reward=agent_dim(self._scalar_spec())) for g in self.groups})
        self._set_done_spec()
        xp, float_ = self.xp, self.game.dtype
        self._last = {"remaining": self._zeros(2, float_), "move": self._zeros(2, float_),
                      "outcome": self._zeros(2, xp.int64), "winner": self._zeros(1, xp.int64) - 1}
        if self._seed is not None:
            self.set_seed(self._seed)

    def _td_of(self, winner: np.ndarray, flags: tuple[np.ndarray, np.ndarray, np.ndarray],
               per_agent: dict[str, tuple[list[np.ndarray], torch.dtype]]) -> TensorDict:
        """The env's output: root flags and winner, and one group per agent (``per_agent[key][0][agent]``
        is that agent's ``[N, D]`` array), its entries with the agent dimension added."""
        flags = dict(zip(("done", "terminated", "truncated"), (self._tensor(f, torch.bool) for f in flags)))
        data = {"winner": self._tensor(winner, torch.int64), **flags}
        agent_dim = len(self.batch_size)
        for agent, group in enumerate(self.groups):
            entries = {k: self._tensor(arrays[agent], dtype) for k, (arrays, dtype) in per_agent.items()}
            entries.update({k: f.clone() for k, f in flags.items()})
            data[group] = TensorDict({k: v.unsqueeze(agent_dim) for k, v in entries.items()},
                                     batch_size=(*self.batch_size, 1), device=self.device)
        return self._td(data)

    @staticmethod
    def _per_agent(obs, remaining, move, outcome) -> dict[str, tuple[list[np.ndarray], torch.dtype]]:
        columns = lambda x: [x[:, a:a + 1] for a in range(2)]  # noqa: E731  ([N, 2] -> per agent [N, 1])
        return {"observation": (obs, torch.float32), "reward_remaining": (columns(remaining), torch.float32),
                "reward_move": (columns(move), torch.float32), "outcome": (columns(outcome), torch.int64)}

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        obs = self._game_reset(mask)
        last = self._last
        for key, fresh in (("remaining", 0.0), ("move", 0.0), ("outcome", 0), ("winner", -1)):
            last[key] = self._renewed(mask, fresh, last[key])
        no = self._zeros(1, self.xp.bool)
        return self._td_of(last["winner"], (no, no, no),
                           self._per_agent(obs, last["remaining"], last["move"], last["outcome"]))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = [self._action(self._agent_action(tensordict, group), agent, "player")
                   for agent, group in enumerate(self.groups)]
        res, done, rewards = self._game_step(actions)
        winner = self.xp.where(done, res.winner, -1)[:, None]
        outcome = self.xp.concatenate([self._outcome(res.winner, agent, done) for agent in range(2)], axis=1)
        self._last.update(remaining=res.reward_remaining, move=res.reward_move, outcome=outcome, winner=winner)
        per_agent = self._per_agent(res.observations, res.reward_remaining, res.reward_move, outcome)
        per_agent["reward"] = ([rewards[:, a:a + 1] for a in range(2)], torch.float32)
        return self._td_of(winner, (done[:, None], res.terminated[:, None], res.truncated[:, None]), per_agent)

    def _agent_action(self, tensordict: TensorDictBase, group: str) -> torch.Tensor:
        """``(group, "action")`` ``[*B, 1, A]`` -> ``[*B, A]``; a missing agent dimension fails loudly."""
        action = tensordict.get((group, "action"))
        agent_dim = len(self.batch_size)
        if action.ndim != agent_dim + 2 or action.shape[agent_dim] != 1:
            raise ValueError(f"({group!r}, 'action') must have shape {(*self.batch_size, 1, 'A')} (the group's agent "
                             f"dimension after the batch dims), got {tuple(action.shape)}")
        return action.squeeze(agent_dim)


class AdversaryEnv(_CompetitiveEnv):
    """One agent (the adversary) against a fixed victim embedded in the env's step.

    The victim follows the victim protocol (:mod:`torchrl_ere.games.victim_protocol`): one call per
    env step for all the games that need an action, its carried state stored per game here (one store
    per ``ParallelEnv`` worker). A plain ``f(obs) -> action`` callable is wrapped. The victim's action is
    computed as soon as its observation is known (at reset and after each non-final step), clipped to
    its action range, and played on the next step. Seeding a game writes ``"rng"`` into its victim
    state; a victim with a ``set_seed(int)`` method is also seeded from :meth:`set_seed` (one draw
    from the env's seed, shared by its games).

    Keys: ``"observation"`` float32 (the adversary's), ``"action"`` bounded,
    ``("next", "reward")`` [1] float32 (training reward, see :mod:`~torchrl_ere.games.rewards`),
    ``"reward_remaining"`` / ``"reward_move"`` [1] float32 (the adversary's raw parts; 0 at reset),
    ``"outcome"`` int64 [1] (+1 adversary win, -1 loss, 0 tie; set at the last step, 0 before),
    ``"unstable"`` [1] bool (True at the last step of an episode cut short as a tie because its physics
    diverged), ``"done"``/``"terminated"``/``"truncated"`` [1] bool. With ``expose_victim=True`` also
    ``("victim", "observation")``, ``("victim", "action")`` (the action the victim plays at this step;
    zeros after the last one) and ``("victim", "reward")`` (the victim's training reward). Each with a
    leading ``[N]`` when ``num_games=N``.

    Args:
        game: a registered game name, a ``CompetitiveGame`` or a factory returning one.
        victim: a ``TensorDictModuleBase`` following the victim protocol, or ``f(obs) -> action``.

    Keyword Args:
        num_games: None (one game, ``batch_size=[]``) or N games (``batch_size=[N]``).
        threads: physics threads (results do not depend on it).
        adversary_agent: the adversary's agent index (default ``game.default_adversary``, zoo.md).
        reward: ``"sparse"`` (default), ``"dense"`` or ``"anneal"``.
        anneal_frames: frames of this env over which ``"anneal"`` goes from dense to sparse.
        autocontact: Sumo's AutoContact variant (a fall or ring-out is always a loss).
        physics: the games' physics backend's name, ``"mujoco"`` or ``"mjx"`` (see :class:`CompetitiveGame`).
        expose_victim: also output the victim's observation, action and reward.
        device: device of the tensordicts (default: the game's, cpu on C MuJoCo, JAX's device on MJX).
        seed: game ``i`` gets ``seed + i``.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = AdversaryEnv("SumoAnts", lambda obs: torch.zeros(8), seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> td["next", "reward"].shape, td["next", "outcome"].dtype
        (torch.Size([3, 1]), torch.int64)
        >>> env = AdversaryEnv("SumoAnts", lambda obs: torch.zeros(obs.shape[0], 8), num_games=4, threads=2)
        >>> check_env_specs(env)
        >>> env.rollout(3)["next", "reward"].shape
        torch.Size([4, 3, 1])
    """

    def __init__(self, game: GameLike, victim, *, num_games: int | None = None, threads: int = 1,
                 adversary_agent: int | None = None, reward: str = "sparse", anneal_frames: int | None = None,
                 autocontact: bool = False, physics: str = "mujoco", expose_victim: bool = False,
                 device: str | torch.device | None = None, seed: int | None = None):
        super().__init__(game, num_games=num_games, threads=threads, reward=reward, anneal_frames=anneal_frames,
                         autocontact=autocontact, physics=physics, device=device)
        adv = self.game.default_adversary if adversary_agent is None else adversary_agent
        if adv not in (0, 1):
            raise ValueError(f"adversary_agent must be 0 or 1, got {adversary_agent!r}")
        self.adversary_agent = int(adv)
        self.victim_agent = 1 - self.adversary_agent
        self.runner = VictimRunner(victim, self.num_games, batched=bool(self.batch_size), device=self.game.device)
        self.victim = self.runner.victim
        self.expose_victim = bool(expose_victim)
        xp, float_ = self.xp, self.game.dtype
        self._victim_action = self._zeros(self.game.action_dims[self.victim_agent], float_)
        self._last = {"remaining": self._zeros(1, float_), "move": self._zeros(1, float_),
                      "outcome": self._zeros(1, xp.int64), "victim_reward": self._zeros(1, float_),
                      "unstable": self._zeros(1, xp.bool)}
        obs_spec = self._composite(observation=self._obs_spec(self.adversary_agent), reward_remaining=self._scalar_spec(),
                                   reward_move=self._scalar_spec(), outcome=self._outcome_spec(),
                                   unstable=Categorical(2, shape=(*self.batch_size, 1), dtype=torch.bool,
                                                        device=self.device))
        if self.expose_victim:
            obs_spec["victim"] = self._composite(observation=self._obs_spec(self.victim_agent),
                                                 action=self._action_spec(self.victim_agent),
                                                 reward=self._scalar_spec())
        self.full_observation_spec = obs_spec
        self.action_spec = self._action_spec(self.adversary_agent)
        self.reward_spec = self._scalar_spec()
        self._set_done_spec()
        if seed is not None:
            self.set_seed(seed)

    def _set_seed(self, seed: int | None) -> None:
        super()._set_seed(seed)
        if seed is None:
            return
        self.runner.seed_games(np.arange(self.num_games), [int(seed) + i for i in range(self.num_games)])
        target = self.victim.fn if isinstance(self.victim, CallableVictim) else self.victim
        if callable(getattr(target, "set_seed", None)):
            target.set_seed(int(np.random.default_rng([seed, 1]).integers(2**31 - 1)))

    def _act_victim(self, games: np.ndarray, obs: np.ndarray, is_init: bool) -> None:
        """Calls the victim for ``games`` (host indices) on all games' observations ``[N, D]``; stores
        their clipped actions."""
        if not len(games):
            return
        everyone = len(games) == self.num_games
        if not everyone:
            obs = obs[self.game._at(games)]
        action = self.runner.act(None if everyone else games, torch.as_tensor(obs, dtype=torch.float32),
                                 is_init=is_init)
        if not self.batch_size:
            action = action[0]
        action = self._action(action, self.victim_agent, "victim")
        if everyone:
            self._victim_action = action
        else:
            self._victim_action[self.game._at(games)] = action

    def _out(self, obs: list[np.ndarray], flags: tuple[np.ndarray, np.ndarray, np.ndarray]) -> TensorDict:
        last, adv = self._last, self.adversary_agent
        done, terminated, truncated = flags
        data = {
            "observation": self._tensor(obs[adv], torch.float32),
            "reward_remaining": self._tensor(last["remaining"], torch.float32),
            "reward_move": self._tensor(last["move"], torch.float32),
            "outcome": self._tensor(last["outcome"], torch.int64),
            "unstable": self._tensor(last["unstable"], torch.bool),
            "done": self._tensor(done, torch.bool),
            "terminated": self._tensor(terminated, torch.bool),
            "truncated": self._tensor(truncated, torch.bool),
        }
        if self.expose_victim:
            data["victim"] = {"observation": self._tensor(obs[self.victim_agent], torch.float32),
                              "action": self._tensor(self._victim_action, torch.float32),
                              "reward": self._tensor(last["victim_reward"], torch.float32)}
        return data

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = self._reset_mask(tensordict)
        obs = self._game_reset(mask)
        self._act_victim(arrays.flatnonzero(mask), obs[self.victim_agent], is_init=True)
        for key in ("remaining", "move", "outcome", "victim_reward", "unstable"):
            self._last[key] = self._renewed(mask, 0, self._last[key])
        no = self._zeros(1, self.xp.bool)
        return self._td(self._out(obs, (no, no, no)))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        adv, vic = self.adversary_agent, self.victim_agent
        actions = [None, None]
        actions[adv] = self._action(tensordict.get("action"), adv, "adversary")
        actions[vic] = self._victim_action
        res, done, rewards = self._game_step(actions)
        self._victim_action = self.xp.zeros_like(self._victim_action)
        self._act_victim(arrays.flatnonzero(~done), res.observations[vic], is_init=False)
        self._last.update(remaining=res.reward_remaining[:, adv:adv + 1], move=res.reward_move[:, adv:adv + 1],
                          outcome=self._outcome(res.winner, adv, done), victim_reward=rewards[:, vic:vic + 1],
                          unstable=res.info["unstable"][:, None])
        data = self._out(res.observations, (done[:, None], res.terminated[:, None], res.truncated[:, None]))
        data["reward"] = self._tensor(rewards[:, adv:adv + 1], torch.float32)
        return self._td(data)
