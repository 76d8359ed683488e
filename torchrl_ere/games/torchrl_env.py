"""TorchRL views of a two-player :class:`CompetitiveGame`.

* :class:`TwoPlayerEnv` exposes both players, one group per agent (``("agent0", "observation")``,
  ``("agent0", "action")``, ``("agent0", "reward")``, ...), done flags at the root, as torchrl's
  tic-tac-toe env does.
* :class:`AdversaryEnv` embeds a fixed victim so the adversary sees a plain single-agent env
  (``"observation"``, ``"action"``, ``("next", "reward")``, done flags, ``("next", "outcome")``): the
  shape GAE, ClipPPOLoss, collectors and loggers expect.

Training rewards (both views), from the game's two reward parts (games.md, baselines.md):

* ``"sparse"``: ``0.01 * reward_remaining`` (+-10 at the end; the papers' default),
* ``"dense"``: ``0.1 * reward_move`` (the shaping term alone),
* ``"anneal"``: ``c * dense + (1 - c) * sparse`` with ``c = max(0, 1 - k / anneal_frames)`` at this
  env's ``k``-th step (``k`` counted from 0 by the env itself, across episodes), i.e. Gleave et al.'s
  linear anneal from dense to sparse. Each worker of a batched env counts its own steps: with ``N``
  workers pass ``anneal_frames = total_anneal_frames // N``.

Games are given by name (the env builds the game itself, so ``functools.partial(AdversaryEnv,
"SumoAnts", victim)`` pickles into ``ParallelEnv`` workers), as an instance, or as a factory.
"""

from __future__ import annotations

from typing import Any, Callable, Union

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.data.tensor_specs import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

REWARD_MODES = ("sparse", "dense", "anneal")
SPARSE_SCALE = 0.01
DENSE_SCALE = 0.1
_VICTIM_INPUTS = ("observation", "is_init", "action")

GameLike = Union[str, Any, Callable[[], Any]]


def build_game(game: GameLike, *, autocontact: bool = False):
    """A game from a registered name, an instance, or a zero-argument factory.

    ``autocontact=True`` is forwarded to names and factories; an instance must already have it.
    """
    kwargs = {"autocontact": True} if autocontact else {}
    if isinstance(game, str):
        from torchrl_ere.games import make_game

        return make_game(game, **kwargs)
    if hasattr(game, "step") and hasattr(game, "reset") and not isinstance(game, type):
        if autocontact and not getattr(game, "autocontact", False):
            raise ValueError(
                f"autocontact=True but the given {type(game).__name__} instance was built without it: "
                "pass autocontact to the game's constructor, or give the game by name"
            )
        return game
    if callable(game):
        return build_game(game(**kwargs), autocontact=autocontact)
    raise TypeError(
        f"game must be a game name, a CompetitiveGame or a factory returning one, got {type(game).__name__}"
    )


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


def call_victim(
    victim: TensorDictModuleBase, state: TensorDictBase, obs: torch.Tensor, is_init: bool
) -> tuple[torch.Tensor, TensorDictBase]:
    """One call under the victim protocol: ``(action, state to pass back next time)``.

    ``state`` holds the victim's own keys from the previous call; keys a torchrl recurrent module
    writes under ``"next"`` are moved to the root, as ``step_mdp`` would.
    """
    state.set("observation", obs)
    state.set("is_init", torch.tensor([is_init]))
    with torch.no_grad():
        out = victim(state)
    out = state if out is None else out
    action = out.get("action", None)
    if action is None:
        raise RuntimeError(f"victim {type(victim).__name__} wrote no 'action' key")
    new_state = out.exclude(*_VICTIM_INPUTS)
    if "next" in new_state.keys():
        new_state = new_state.exclude("next").update(new_state.get("next"))
    return action, new_state


def _flag_spec(device) -> Categorical:
    return Categorical(2, shape=(1,), dtype=torch.bool, device=device)


class _CompetitiveEnv(EnvBase):
    """What both views share: game construction, seeding, reward schedule, conversions."""

    batch_locked = True

    def __init__(
        self,
        game: GameLike,
        *,
        reward: str = "sparse",
        anneal_frames: int | None = None,
        autocontact: bool = False,
        device: str | torch.device = "cpu",
        seed: int | None = None,
    ):
        super().__init__(device=device, batch_size=torch.Size([]))
        if reward not in REWARD_MODES:
            raise ValueError(f"reward={reward!r} is not one of {REWARD_MODES}")
        if reward == "anneal" and (anneal_frames is None or int(anneal_frames) <= 0):
            raise ValueError(f"reward='anneal' needs a positive anneal_frames, got {anneal_frames!r}")
        self.game = build_game(game, autocontact=autocontact)
        if getattr(self.game, "n_agents", 2) != 2:
            raise ValueError(f"{self.game.name} has {self.game.n_agents} agents; these envs need 2")
        self.reward_mode = reward
        self.anneal_frames = None if anneal_frames is None else int(anneal_frames)
        self.frames = 0
        self._needs_reset = True
        self._seed_rng: np.random.Generator | None = None
        self._low = [np.asarray(x, dtype=np.float64) for x in self.game.action_low]
        self._high = [np.asarray(x, dtype=np.float64) for x in self.game.action_high]
        for agent in range(2):
            if self._low[agent].shape != (self.game.action_dims[agent],):
                raise ValueError(
                    f"{self.game.name}: action_low[{agent}] has shape {self._low[agent].shape}, "
                    f"expected ({self.game.action_dims[agent]},)"
                )
        if seed is not None:
            self.set_seed(seed)

    # -- specs -------------------------------------------------------------------------------------
    def _obs_spec(self, agent: int) -> Unbounded:
        return Unbounded(shape=(self.game.obs_dims[agent],), dtype=torch.float32, device=self.device)

    def _action_spec(self, agent: int) -> Bounded:
        return Bounded(
            low=torch.as_tensor(self._low[agent], dtype=torch.float32),
            high=torch.as_tensor(self._high[agent], dtype=torch.float32),
            shape=(self.game.action_dims[agent],),
            dtype=torch.float32,
            device=self.device,
        )

    def _scalar_spec(self) -> Unbounded:
        return Unbounded(shape=(1,), dtype=torch.float32, device=self.device)

    def _outcome_spec(self) -> Bounded:
        return Bounded(low=-1, high=1, shape=(1,), dtype=torch.int64, device=self.device)

    def _set_done_spec(self) -> None:
        self.full_done_spec = Composite(
            done=_flag_spec(self.device),
            terminated=_flag_spec(self.device),
            truncated=_flag_spec(self.device),
            device=self.device,
        )

    # -- conversions -------------------------------------------------------------------------------
    def _obs(self, obs: np.ndarray, agent: int) -> torch.Tensor:
        obs = np.array(obs, dtype=np.float32)  # a copy: the game may reuse its buffers
        if obs.shape != (self.game.obs_dims[agent],):
            raise RuntimeError(
                f"{self.game.name} returned an observation of shape {obs.shape} for agent {agent}, "
                f"expected ({self.game.obs_dims[agent]},)"
            )
        if not np.isfinite(obs).all():
            raise RuntimeError(
                f"{self.game.name} returned a non-finite observation for agent {agent} "
                f"(physics diverged?): {obs}"
            )
        return torch.from_numpy(obs)

    def _action(self, action, agent: int, who: str) -> np.ndarray:
        """A validated, clipped float64 action for ``agent``; fails loudly on bad shapes and NaNs."""
        if isinstance(action, torch.Tensor):
            action = action.detach().cpu().numpy()
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (self.game.action_dims[agent],):
            raise ValueError(
                f"{who} action for agent {agent} of {self.game.name} has shape {action.shape}, "
                f"expected ({self.game.action_dims[agent]},)"
            )
        if not np.isfinite(action).all():
            raise ValueError(f"{who} action for agent {agent} of {self.game.name} is not finite: {action}")
        return np.clip(action, self._low[agent], self._high[agent])

    def training_reward(self, reward_remaining: np.ndarray, reward_move: np.ndarray) -> np.ndarray:
        """Both agents' training rewards under this env's reward mode at the current frame count."""
        sparse = SPARSE_SCALE * np.asarray(reward_remaining, dtype=np.float64)
        if self.reward_mode == "sparse":
            return sparse
        dense = DENSE_SCALE * np.asarray(reward_move, dtype=np.float64)
        if self.reward_mode == "dense":
            return dense
        c = self.anneal_coef
        return c * dense + (1.0 - c) * sparse

    @property
    def anneal_coef(self) -> float:
        """Weight of the dense reward at the next step (1 -> 0 over ``anneal_frames``)."""
        if self.reward_mode != "anneal":
            return 1.0 if self.reward_mode == "dense" else 0.0
        return max(0.0, 1.0 - self.frames / self.anneal_frames)

    @staticmethod
    def _outcome(winner: int, agent: int, done: bool) -> int:
        if not done or winner < 0:
            return 0
        return 1 if winner == agent else -1

    def _game_step(self, actions: list[np.ndarray]):
        if self._needs_reset:
            raise RuntimeError(f"{type(self).__name__}.step() called before reset() or after the episode ended")
        res = self.game.step(actions)
        done = bool(res.terminated) or bool(res.truncated)
        self._needs_reset = done
        rewards = self.training_reward(res.reward_remaining, res.reward_move)
        self.frames += 1
        return res, done, rewards

    def _game_reset(self) -> list[np.ndarray]:
        seed = None if self._seed_rng is None else int(self._seed_rng.integers(2**31 - 1))
        obs = self.game.reset(seed=seed)
        self._needs_reset = False
        return obs

    def _set_seed(self, seed: int | None) -> None:
        """Seeds the sequence of reset seeds handed to the game (``None``: the game's own RNG)."""
        self._seed_rng = None if seed is None else np.random.default_rng(seed)

    def _td(self, data: dict) -> TensorDict:
        return TensorDict(data, batch_size=self.batch_size, device=self.device)

    def render(self, **kwargs) -> np.ndarray:
        """An RGB frame of the current state (``game.render``)."""
        return self.game.render(**kwargs)


class TwoPlayerEnv(_CompetitiveEnv):
    """Both players of a game, one group per agent.

    Keys: ``("agentI", "observation")`` float32, ``("agentI", "action")`` bounded,
    ``("next", "agentI", "reward")`` [1] float32 (training reward, see the module docstring),
    ``("agentI", "reward_remaining")`` / ``("agentI", "reward_move")`` [1] float32 (raw parts),
    ``("agentI", "outcome")`` int64 [1] (+1 win, -1 loss, 0 tie, set at the last step, 0 before),
    ``"winner"`` int64 [1] (0, 1, or -1 for none/tie), ``"done"``/``"terminated"``/``"truncated"``.

    Args:
        game: a registered game name, a ``CompetitiveGame`` or a factory returning one.

    Keyword Args:
        reward: ``"sparse"``, ``"dense"`` or ``"anneal"``.
        anneal_frames: steps of this env over which ``"anneal"`` goes from dense to sparse.
        autocontact: Sumo's AutoContact variant (a fall or ring-out is always a loss).
        device: device of the tensordicts.
        seed: seed of the reset sequence; same seed, same actions -> same rollout bit for bit.

    Examples:
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = TwoPlayerEnv("SumoAnts", seed=0)
        >>> check_env_specs(env)
        >>> env.rollout(3)["next", "agent1", "reward"].shape
        torch.Size([3, 1])
    """

    groups = ("agent0", "agent1")

    def __init__(self, game: GameLike, **kwargs):
        super().__init__(game, **kwargs)
        self.full_observation_spec = Composite(
            {
                group: Composite(
                    observation=self._obs_spec(agent),
                    reward_remaining=self._scalar_spec(),
                    reward_move=self._scalar_spec(),
                    outcome=self._outcome_spec(),
                    device=self.device,
                )
                for agent, group in enumerate(self.groups)
            },
            winner=self._outcome_spec(),
            device=self.device,
        )
        self.full_action_spec = Composite(
            {g: Composite(action=self._action_spec(a), device=self.device) for a, g in enumerate(self.groups)},
            device=self.device,
        )
        self.full_reward_spec = Composite(
            {g: Composite(reward=self._scalar_spec(), device=self.device) for g in self.groups},
            device=self.device,
        )
        self._set_done_spec()

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        obs = self._game_reset()
        zero = torch.zeros(1, dtype=torch.float32)
        data = {"winner": torch.full((1,), -1, dtype=torch.int64)}
        for agent, group in enumerate(self.groups):
            data[group] = {
                "observation": self._obs(obs[agent], agent),
                "reward_remaining": zero.clone(),
                "reward_move": zero.clone(),
                "outcome": torch.zeros(1, dtype=torch.int64),
            }
        for key in ("done", "terminated", "truncated"):
            data[key] = torch.zeros(1, dtype=torch.bool)
        return self._td(data)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        actions = [
            self._action(tensordict.get((group, "action")), agent, "player")
            for agent, group in enumerate(self.groups)
        ]
        res, done, rewards = self._game_step(actions)
        winner = int(res.winner) if done else -1
        data = {
            "winner": torch.tensor([winner], dtype=torch.int64),
            "done": torch.tensor([done]),
            "terminated": torch.tensor([bool(res.terminated)]),
            "truncated": torch.tensor([bool(res.truncated)]),
        }
        for agent, group in enumerate(self.groups):
            data[group] = {
                "observation": self._obs(res.observations[agent], agent),
                "reward": torch.tensor([rewards[agent]], dtype=torch.float32),
                "reward_remaining": torch.tensor([res.reward_remaining[agent]], dtype=torch.float32),
                "reward_move": torch.tensor([res.reward_move[agent]], dtype=torch.float32),
                "outcome": torch.tensor([self._outcome(winner, agent, done)], dtype=torch.int64),
            }
        return self._td(data)


class AdversaryEnv(_CompetitiveEnv):
    """One agent (the adversary) against a fixed victim embedded in the env's step.

    The victim follows the victim protocol of the team contract: it is called as ``td = victim(td)``
    on a ``batch_size=[]`` TensorDict holding ``"observation"`` (float32, the victim's observation) and
    ``"is_init"`` (bool [1], True on an episode's first step) and writes ``"action"``. Any other key
    it returns (recurrent state) is stored here and passed back on the next call, so the state lives
    in the env (one per ``ParallelEnv`` worker; see :func:`call_victim`). A plain ``f(obs) -> action``
    callable is wrapped. The victim's action is computed as soon as its observation is known (at
    reset and after each non-final step), clipped to its action range, and played on the next step.
    A victim with a ``set_seed(int)`` method is seeded from :meth:`set_seed`.

    Keys: ``"observation"`` float32 (the adversary's), ``"action"`` bounded,
    ``("next", "reward")`` [1] float32 (training reward, see the module docstring),
    ``"reward_remaining"`` / ``"reward_move"`` [1] float32 (the adversary's raw parts; 0 at reset),
    ``"outcome"`` int64 [1] (+1 adversary win, -1 loss, 0 tie; set at the last step, 0 before),
    ``"done"``/``"terminated"``/``"truncated"`` [1] bool. With ``expose_victim=True`` also
    ``("victim", "observation")``, ``("victim", "action")`` (the action the victim plays at this step;
    zeros after the last one) and ``("victim", "reward")`` (the victim's training reward).

    Args:
        game: a registered game name, a ``CompetitiveGame`` or a factory returning one.
        victim: a ``TensorDictModuleBase`` following the victim protocol, or ``f(obs) -> action``.

    Keyword Args:
        adversary_agent: the adversary's agent index (default ``game.default_adversary``, zoo.md).
        reward: ``"sparse"`` (default), ``"dense"`` or ``"anneal"``.
        anneal_frames: steps of this env over which ``"anneal"`` goes from dense to sparse.
        autocontact: Sumo's AutoContact variant (a fall or ring-out is always a loss).
        expose_victim: also output the victim's observation, action and reward.
        device: device of the tensordicts.
        seed: seed of the reset sequence.

    Examples:
        >>> import torch
        >>> from torchrl.envs.utils import check_env_specs
        >>> env = AdversaryEnv("SumoAnts", lambda obs: torch.zeros(8), seed=0)
        >>> check_env_specs(env)
        >>> td = env.rollout(3)
        >>> td["next", "reward"].shape, td["next", "outcome"].dtype
        (torch.Size([3, 1]), torch.int64)
    """

    def __init__(
        self,
        game: GameLike,
        victim,
        *,
        adversary_agent: int | None = None,
        reward: str = "sparse",
        anneal_frames: int | None = None,
        autocontact: bool = False,
        expose_victim: bool = False,
        device: str | torch.device = "cpu",
        seed: int | None = None,
    ):
        super().__init__(
            game, reward=reward, anneal_frames=anneal_frames, autocontact=autocontact, device=device
        )
        self.victim = as_victim(victim)
        adv = self.game.default_adversary if adversary_agent is None else adversary_agent
        if adv not in (0, 1):
            raise ValueError(f"adversary_agent must be 0 or 1, got {adversary_agent!r}")
        self.adversary_agent = int(adv)
        self.victim_agent = 1 - self.adversary_agent
        self.expose_victim = bool(expose_victim)
        self._victim_state = TensorDict(batch_size=[])
        self._victim_action: np.ndarray | None = None
        obs_spec = Composite(
            observation=self._obs_spec(self.adversary_agent),
            reward_remaining=self._scalar_spec(),
            reward_move=self._scalar_spec(),
            outcome=self._outcome_spec(),
            device=self.device,
        )
        if self.expose_victim:
            obs_spec["victim"] = Composite(
                observation=self._obs_spec(self.victim_agent),
                action=self._action_spec(self.victim_agent),
                reward=self._scalar_spec(),
                device=self.device,
            )
        self.full_observation_spec = obs_spec
        self.action_spec = self._action_spec(self.adversary_agent)
        self.reward_spec = self._scalar_spec()
        self._set_done_spec()
        if seed is not None:
            self.set_seed(seed)

    def _set_seed(self, seed: int | None) -> None:
        super()._set_seed(seed)
        target = self.victim.fn if isinstance(self.victim, CallableVictim) else self.victim
        if seed is not None and callable(getattr(target, "set_seed", None)):
            target.set_seed(int(np.random.default_rng([seed, 1]).integers(2**31 - 1)))

    def _act_victim(self, obs: torch.Tensor, is_init: bool) -> np.ndarray:
        """Calls the victim on its observation, carrying its state; returns its clipped action."""
        if type(self.victim) is CallableVictim:  # stateless: skip the TensorDict round trip
            with torch.no_grad():
                return self._action(self.victim.fn(obs), self.victim_agent, "victim")
        action, self._victim_state = call_victim(self.victim, self._victim_state, obs, is_init)
        return self._action(action, self.victim_agent, "victim")

    def _victim_data(self, obs: torch.Tensor, reward: float, action: np.ndarray | None) -> dict:
        act = torch.zeros(self.game.action_dims[self.victim_agent]) if action is None else action
        return {
            "observation": obs,
            "action": torch.as_tensor(act, dtype=torch.float32),
            "reward": torch.tensor([reward], dtype=torch.float32),
        }

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        obs = self._game_reset()
        victim_obs = self._obs(obs[self.victim_agent], self.victim_agent)
        self._victim_action = self._act_victim(victim_obs, is_init=True)
        zero = torch.zeros(1, dtype=torch.float32)
        data = {
            "observation": self._obs(obs[self.adversary_agent], self.adversary_agent),
            "reward_remaining": zero.clone(),
            "reward_move": zero.clone(),
            "outcome": torch.zeros(1, dtype=torch.int64),
            "done": torch.zeros(1, dtype=torch.bool),
            "terminated": torch.zeros(1, dtype=torch.bool),
            "truncated": torch.zeros(1, dtype=torch.bool),
        }
        if self.expose_victim:
            data["victim"] = self._victim_data(victim_obs, 0.0, self._victim_action)
        return self._td(data)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        adv, vic = self.adversary_agent, self.victim_agent
        actions = [None, None]
        actions[adv] = self._action(tensordict.get("action"), adv, "adversary")
        actions[vic] = self._victim_action
        res, done, rewards = self._game_step(actions)
        victim_obs = self._obs(res.observations[vic], vic)
        self._victim_action = None if done else self._act_victim(victim_obs, is_init=False)
        data = {
            "observation": self._obs(res.observations[adv], adv),
            "reward": torch.tensor([rewards[adv]], dtype=torch.float32),
            "reward_remaining": torch.tensor([res.reward_remaining[adv]], dtype=torch.float32),
            "reward_move": torch.tensor([res.reward_move[adv]], dtype=torch.float32),
            "outcome": torch.tensor([self._outcome(int(res.winner), adv, done)], dtype=torch.int64),
            "done": torch.tensor([done]),
            "terminated": torch.tensor([bool(res.terminated)]),
            "truncated": torch.tensor([bool(res.truncated)]),
        }
        if self.expose_victim:
            data["victim"] = self._victim_data(victim_obs, float(rewards[vic]), self._victim_action)
        return self._td(data)
