"""CompetitiveGame: the template every gym_compete game follows.

A game object runs ``num_games`` independent games of one kind at once (default 1): one MuJoCo
simulation each (:class:`~torchrl_ere.games.physics.Physics`), one ``np.random.Generator`` each and
``[N]``-shaped episode bookkeeping. The rules are written once, vectorised over the games:
subclasses say what the scene is (:meth:`_build_scene`), where the agents start (:meth:`_place`),
what each agent observes (:meth:`_layout`, :meth:`_observe`) and who won (:meth:`_judge`), each on
``[N, ...]`` arrays of the physics backend's array module ``xp`` (:mod:`torchrl_ere.games.arrays`):
numpy on the host for C MuJoCo, torch on the simulation's device for MJX; one copy of the rules
serves both. The base class does what all four games share with gym_compete: reset noise
``qpos0 + U(-0.1, 0.1)`` and ``0.1 * N(0, 1)`` velocities, frame skip 5, ``mj_rnePostConstraint``
so ``cfrc_ext`` holds the contact forces, action clipping, the 500-step limit and rendering.

Two APIs over the same code: the batched one (:meth:`reset_games`, :meth:`step_games`,
:meth:`observe_games`, :meth:`fallen_games`; arrays with a leading game axis) and the single-game
one of ``num_games=1`` (:meth:`reset`, :meth:`step` -> :class:`StepResult`, :meth:`observe`,
:meth:`set_state`, :meth:`fallen`, ``model``, ``data``, ``elapsed``), which is its N = 1 case. Game
``i`` of a batch plays bit for bit what a lone game seeded like it plays, for any thread count.

The time limit ends an episode as ``truncated`` (the rules still pay their time-up rewards in that
step); every ending by the rules is ``terminated``. A game whose simulation diverges (MuJoCo's
bad-qpos/qvel/qacc warnings or a non-finite state, see :class:`~torchrl_ere.games.physics.Physics`)
ends its episode as a tie: ``truncated``, winner -1, no reward, its last finite observation, and
``info["unstable"]`` True; the other games of the batch are not affected. Control costs are charged on the clipped action: the
original charged the raw one in SumoAnts and YouShallNotPass, which only differs for out-of-range
actions (the papers' PPO clipped actions before the env, so there the two agree).

Resets draw from per-game numpy generators on the host (the reset noise and a game's placement), so
each reset moves its games' new states to the device; steps stay on the device.
"""

from __future__ import annotations

import abc
import contextlib
import os
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple, Sequence

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from torchrl_ere.games import arrays  # noqa: E402
from torchrl_ere.games.registry import game_info, physics_backend  # noqa: E402
from torchrl_ere.games.scene import agent_prefix, compile_scene  # noqa: E402


class StepResult(NamedTuple):
    """What :meth:`CompetitiveGame.step` returns; rewards are per agent, ``winner`` -1 means none."""

    observations: list[np.ndarray]
    reward_remaining: np.ndarray
    reward_move: np.ndarray
    terminated: bool
    truncated: bool
    winner: int
    info: dict[str, Any]


class BatchStep(NamedTuple):
    """What :meth:`CompetitiveGame.step_games` returns: :class:`StepResult` with a leading game axis.

    ``observations`` per agent ``[N, D]``; ``reward_remaining`` / ``reward_move`` ``[N, 2]``;
    ``terminated`` / ``truncated`` ``[N]`` bool; ``winner`` ``[N]`` int (-1 none); ``info`` values
    ``[N, ...]``.
    """

    observations: list[np.ndarray]
    reward_remaining: np.ndarray
    reward_move: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    winner: np.ndarray
    info: dict[str, np.ndarray]

    def game(self, i: int) -> StepResult:
        """Game ``i``'s result as a single game reports it (info entries as Python scalars)."""
        info = {k: (v[i].item() if v[i].ndim == 0 else v[i]) for k, v in self.info.items()}
        return StepResult([o[i] for o in self.observations], self.reward_remaining[i], self.reward_move[i],
                          bool(self.terminated[i]), bool(self.truncated[i]), int(self.winner[i]), info)
@dataclass(frozen=True)
class AgentIndex:
    """Where one agent lives in the compiled model (its elements are contiguous)."""

    qpos: slice
    qvel: slice
    ctrl: slice
    bodies: slice
    torso: int
    geoms: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel, index: int) -> AgentIndex:
        prefix = agent_prefix(index)

        def span(count: int, belongs) -> slice:
            ids = [i for i in range(count) if belongs(i)]
            if not ids or ids != list(range(ids[0], ids[-1] + 1)):
                raise RuntimeError(f"elements of {prefix} are not contiguous in the model")
            return slice(ids[0], ids[-1] + 1)

        bodies = span(model.nbody, lambda i: model.body(i).name.startswith(prefix))
        joints = span(model.njnt, lambda i: model.joint(i).name.startswith(prefix))
        last = joints.stop - 1
        qpos_end = model.jnt_qposadr[last] + {0: 7, 1: 4}.get(int(model.jnt_type[last]), 1)
        qvel_end = model.jnt_dofadr[last] + {0: 6, 1: 3}.get(int(model.jnt_type[last]), 1)
        geoms = np.flatnonzero((model.geom_bodyid >= bodies.start) & (model.geom_bodyid < bodies.stop))
        return cls(
            qpos=slice(int(model.jnt_qposadr[joints.start]), int(qpos_end)),
            qvel=slice(int(model.jnt_dofadr[joints.start]), int(qvel_end)),
            ctrl=span(model.nu, lambda i: joints.start <= model.actuator_trnid[i, 0] < joints.stop),
            bodies=bodies,
            torso=model.body(prefix + "torso").id,
            geoms=geoms,
        )


class CompetitiveGame(abc.ABC):
    """``num_games`` two-player MuJoCo games with gym_compete's rules, observations and physics.

    Args:
        num_games: how many games run side by side (the batched API); 1 for the single-game API.
        threads: worker threads stepping the physics (results do not depend on it).
        seed: seed of every game's ``np.random.Generator`` (game ``i`` gets ``seed + i``);
            ``reset(seed)`` / ``reset_games(seeds=...)`` reseed.
        physics: the physics backend's name (or its :class:`~torchrl_ere.games.registry.PhysicsBackend`):
            ``"mujoco"`` (:class:`~torchrl_ere.games.physics.Physics`, C MuJoCo) or ``"mjx"``
            (:class:`~torchrl_ere.games.physics_mjx.MjxPhysics`, MuJoCo MJX on JAX's default device).

    Attributes:
        physics: the simulations; ``model`` / ``data`` are game 0's (single-game API).
        xp, device, dtype: the array module, device and float dtype of every ``[N, ...]`` array the
            game returns and keeps (numpy, ``"cpu"``, float64 on C MuJoCo; torch, JAX's device,
            float32 on MJX).
        physics_backend: the :class:`~torchrl_ere.games.registry.PhysicsBackend` it runs on (equal to its name).
        obs_dims, action_dims: per-agent sizes, as the compiled model has them (the registry checks
            its own against these); action_low / action_high: per-agent bounds.
        elapsed_games: ``[N]`` control steps of each game's episode.
    """

    name: ClassVar[str]  # its key in the registry, which owns its roles and sizes
    n_agents: ClassVar[int] = 2
    max_steps: ClassVar[int] = 500
    frame_skip: ClassVar[int] = 5
    GOAL_REWARD: ClassVar[float] = 1000.0
    per_game_models: ClassVar[bool] = False  # the rules edit the model per game (Sumo's ring)
    contact_pairs: ClassVar[tuple[int, ...]] = ()  # contact-code products the rules watch
    camera: ClassVar[dict[str, Any]] = {"lookat": (0.0, 0.0, 0.8), "distance": 9.0, "azimuth": 90.0, "elevation": -25.0}

    def __init__(self, *, num_games: int = 1, threads: int = 1, seed: int | None = None, physics: str = "mujoco"):
        try:
            self.physics_backend = physics_backend(physics)
        except ValueError as err:
            raise ValueError(f"{self.name}: {err}") from None
        self._init_kwargs = {"seed": seed, "physics": self.physics_backend.value}
        if (num_games, threads) != (1, 1):
            self._init_kwargs.update(num_games=num_games, threads=threads)
        model = compile_scene(self._build_scene())
        self.agents = tuple(AgentIndex.from_model(model, i) for i in range(self.n_agents))
        ctrlrange = model.actuator_ctrlrange
        self.action_low = [ctrlrange[a.ctrl, 0].copy() for a in self.agents]
        self.action_high = [ctrlrange[a.ctrl, 1].copy() for a in self.agents]
        self.action_dims = tuple(len(low) for low in self.action_low)
        # contact codes: agent0 1, agent1 2, the rest 0 (games may add more); a penetrating pair with
        # code product 2 is agent0 touching agent1
        code = np.zeros(model.ngeom, dtype=np.int64)
        for i, agent in enumerate(self.agents):
            code[agent.geoms] = i + 1
        self._set_contact_codes(model, code)
        self.physics = self.physics_backend.simulation_class()(
            model, num_games, threads=threads, per_game_models=self.per_game_models, contact_code=code,
            contact_pairs=self.contact_pairs)
        self.num_games = self.physics.num_games
        self.xp, self.device, self.dtype = self.physics.xp, self.physics.device, self.physics.dtype
        self._low = [self.asarray(low) for low in self.action_low]
        self._high = [self.asarray(high) for high in self.action_high]
        self._views_of, self._views_cache = None, []
        self._rngs = [np.random.default_rng(None if seed is None else seed + i) for i in range(self.num_games)]
        self.elapsed_games = self.full(0, self.xp.int64)
        self._started = self.full(False, self.xp.bool)
        self._done = self.full(False, self.xp.bool)
        self._checked_layout = False
        self._last_obs: list[np.ndarray] = []  # each agent's last finite observations [N, D]
        self._renderer: mujoco.Renderer | None = None
        self._layouts = [self._layout(i) for i in range(self.n_agents)]
        self.obs_dims = tuple(sum(size for _, size in layout) for layout in self._layouts)

    # -- what a game defines (all on [N, ...] arrays) ----------------------------------------------
    @abc.abstractmethod
    def _build_scene(self) -> mujoco.MjSpec:
        """The scene spec (see :func:`torchrl_ere.games.scene.build_scene`)."""

    @abc.abstractmethod
    def _layout(self, agent: int) -> list[tuple[str, int]]:
        """Observation blocks of ``agent``, in order: ``(name, size)``."""

    @abc.abstractmethod
    def _observe(self, agent: int) -> list[np.ndarray]:
        """The blocks of :meth:`_layout`, as ``[N, size]`` arrays, same order."""

    @abc.abstractmethod
    def _place(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Game-specific reset of ``games`` (indices): edit their noisy initial states ``[M, nq]`` /
        ``[M, nv]`` in place (drawing from :meth:`_draw`), reset their episode flags."""

    @abc.abstractmethod
    def _judge(self, actions: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]:
        """After a step: ``(reward_remaining [N, 2], reward_move [N, 2], ended_by_rule [N], winner [N],
        info)``."""

    @abc.abstractmethod
    def fallen_games(self) -> np.ndarray:
        """``[N, 2]`` bool: whether each agent's torso is as low as this game's rules call fallen."""

    def _before_step(self) -> None:
        """Hook run before the physics step (e.g. to remember a centre of mass)."""

    def _set_contact_codes(self, model: mujoco.MjModel, code: np.ndarray) -> None:
        """Hook to code more geoms (e.g. the ball) before the physics is built."""

    # -- batched API -------------------------------------------------------------------------------
    def reset_games(self, mask: np.ndarray | None = None, seeds: Sequence[int | None] | None = None
                    ) -> list[np.ndarray]:
        """Start new episodes in the games where ``mask`` ``[N]`` is True (all if None); ``seeds[i]``
        (a length-N sequence, entries of unmasked games ignored, None keeps the generator) reseeds
        game ``i`` first. Returns every game's observations, per agent ``[N, D]``."""
        games = self._games(mask)  # host indices: the draws below are per-game host generators
        if seeds is not None:
            if len(seeds) != self.num_games:
                raise ValueError(f"{self.name}: seeds needs {self.num_games} entries, got {len(seeds)}")
            for i in games:
                if seeds[i] is not None:
                    self._rngs[i] = np.random.default_rng(int(seeds[i]))
        if len(games):
            m = self.physics.models[0]
            qpos = m.qpos0 + np.stack([self._rngs[i].uniform(-0.1, 0.1, size=m.nq) for i in games])
            qvel = 0.1 * np.stack([self._rngs[i].standard_normal(m.nv) for i in games])
            self._place(games, qpos, qvel)
            self.physics.reset_state(games, qpos, qvel)
            at = self._at(games)
            self.elapsed_games[at] = 0
            self._started[at] = True
            self._done[at] = False
        obs = self._observations()
        self._last_obs = [arrays.copy(o) for o in obs]
        if not self._checked_layout:
            for i in range(self.n_agents):
                sizes = [block.shape[1] for block in self._observe(i)]
                if sizes != [size for _, size in self._layouts[i]]:
                    raise RuntimeError(f"{self.name}: agent {i} observation blocks {sizes} do not match "
                                       f"the layout {self._layouts[i]}")
            self._checked_layout = True
        return obs

    def step_games(self, actions: Sequence[np.ndarray]) -> BatchStep:
        """Apply one action per agent and game (``actions[agent]`` ``[N, A]``, clipped to the agent's
        range) for ``frame_skip`` physics steps. Every game must be in a running episode."""
        xp = self.xp
        if not self._started.all():
            raise RuntimeError(f"{self.name}: call reset() before step() (games {arrays.flatnonzero(~self._started)})")
        if self._done.any():
            raise RuntimeError(f"{self.name}: the episode is over, call reset() (games {arrays.flatnonzero(self._done)})")
        if len(actions) != self.n_agents:
            raise ValueError(f"{self.name}: expected {self.n_agents} actions, got {len(actions)}")
        n = self.num_games
        clipped = []
        for i, action in enumerate(actions):
            action = self.asarray(action)
            if tuple(action.shape) != (n, self.action_dims[i]):
                shape = tuple(action.shape[1:] if n == 1 and action.shape[:1] == (1,) else action.shape)
                raise ValueError(f"{self.name}: agent {i} action has shape {shape}, "
                                 f"expected {(n, self.action_dims[i]) if n > 1 else (self.action_dims[i],)}")
            finite = xp.all(xp.isfinite(action), axis=1)
            if not finite.all():
                raise ValueError(f"{self.name}: agent {i} action is not finite (games "
                                 f"{arrays.flatnonzero(~finite)}): {action}")
            clipped.append(xp.minimum(xp.maximum(action, self._low[i]), self._high[i]))
        self._before_step()
        self.physics.step(xp.concatenate(clipped, axis=1), self.frame_skip)
        self.elapsed_games += 1
        obs = [xp.concatenate(self._observe(i), axis=1) for i in range(self.n_agents)]
        finite = [xp.all(xp.isfinite(o), axis=1) for o in obs]
        unstable = self.physics.unstable | ~(finite[0] & finite[1])
        diverged = bool(unstable.any())
        with np.errstate(all="ignore") if diverged else contextlib.nullcontext():
            remaining, move, ended, winner, info = self._judge(clipped)
        if diverged:  # diverged games end as ties: truncated, no reward, their last finite observation
            ended, winner = ended & ~unstable, xp.where(unstable, -1, winner)
            remaining[unstable], move[unstable] = 0.0, 0.0
            for o, last in zip(obs, self._last_obs):
                o[unstable] = last[unstable]
        truncated = (self.time_up_games & ~ended) | unstable
        self._done = ended | truncated
        self._last_obs = obs
        return BatchStep(obs, remaining, move, arrays.copy(ended), truncated, winner, {**info, "unstable": unstable})

    def observe_games(self) -> list[np.ndarray]:
        """Every game's observations of its current state, per agent ``[N, D]``."""
        return self._observations()

    def set_state_games(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite positions ``[M, nq]`` and velocities ``[M, nv]`` of ``games`` mid-episode."""
        games = np.asarray(games, dtype=np.int64).reshape(-1)
        m = self.physics.models[0]
        qpos, qvel = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
        if qpos.shape != (len(games), m.nq) or qvel.shape != (len(games), m.nv):
            raise ValueError(f"{self.name}: set_state needs qpos ({m.nq},) and qvel ({m.nv},) per game, "
                             f"got {qpos.shape} and {qvel.shape}")
        if not (np.isfinite(qpos).all() and np.isfinite(qvel).all()):
            raise ValueError(f"{self.name}: set_state got non-finite values")
        self.physics.set_state(games, qpos, qvel)

    @property
    def roles(self) -> tuple[str, str]:
        """Both agents' roles (the registry's)."""
        return game_info(self.name).roles

    @property
    def default_adversary(self) -> int:
        """The agent the papers train as the adversary (the registry's)."""
        return game_info(self.name).default_adversary

    @property
    def started_games(self) -> np.ndarray:
        """``[N]`` bool: games reset at least once."""
        return arrays.copy(self._started)

    @property
    def needs_reset(self) -> np.ndarray:
        """``[N]`` bool: games never reset or whose episode is over (``step_games`` refuses them)."""
        return ~self._started | self._done

    @property
    def time_up_games(self) -> np.ndarray:
        return self.elapsed_games >= self.max_steps

    # -- single-game API (num_games == 1) ----------------------------------------------------------
    def reset(self, seed: int | None = None) -> list[np.ndarray]:
        """Start an episode; ``seed`` reseeds the game's generator first."""
        self._single("reset")
        return [o[0] for o in self.reset_games(seeds=[seed])]

    def step(self, actions: list[np.ndarray]) -> StepResult:
        """Apply one action per agent (clipped to its range) for ``frame_skip`` physics steps."""
        self._single("step")
        if len(actions) != self.n_agents:
            raise ValueError(f"{self.name}: expected {self.n_agents} actions, got {len(actions)}")
        return self.step_games([np.asarray(a, dtype=np.float64)[None] for a in actions]).game(0)

    def observe(self) -> list[np.ndarray]:
        """Both agents' observations of the current state (as ``reset``/``step`` return them)."""
        self._single("observe")
        return [o[0] for o in self._observations()]

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite positions and velocities mid-episode (tests, scripted starts) and recompute."""
        self._single("set_state")
        m = self.physics.models[0]
        qpos, qvel = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
        if qpos.shape != (m.nq,) or qvel.shape != (m.nv,):
            raise ValueError(f"{self.name}: set_state needs qpos ({m.nq},) and qvel ({m.nv},), "
                             f"got {qpos.shape} and {qvel.shape}")
        self.set_state_games(np.zeros(1, np.int64), qpos[None], qvel[None])

    def fallen(self) -> np.ndarray:
        """``[2]`` bool: whether each agent's torso is as low as this game's rules call fallen."""
        self._single("fallen")
        return self.fallen_games()[0]

    @property
    def model(self) -> mujoco.MjModel:
        return self.physics.models[self._single("model")]

    @property
    def data(self) -> mujoco.MjData:
        return self.physics.datas[self._single("data")]

    @property
    def elapsed(self) -> int:
        return int(self.elapsed_games[self._single("elapsed")])

    @elapsed.setter
    def elapsed(self, value: int) -> None:
        self.elapsed_games[self._single("elapsed")] = value

    def render(self, width: int = 640, height: int = 480, camera: str | int | mujoco.MjvCamera | None = None,
               *, game: int = 0) -> np.ndarray:
        """RGB frame (height, width, 3) uint8 of ``game``; headless via ``MUJOCO_GL=egl``; no
        shadows/reflections."""
        r = self._renderer
        if r is None or (r.width, r.height) != (width, height):
            if r is not None:
                r.close()
            r = self._renderer = _make_renderer(self.physics.models[0], width, height)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        if camera is None:
            camera = mujoco.MjvCamera()
            camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            camera.lookat[:] = self.camera["lookat"]
            camera.distance = self.camera["distance"]
            camera.azimuth = self.camera["azimuth"]
            camera.elevation = self.camera["elevation"]
        # the games' models differ only in sizes the rules edit (Sumo's ring): draw this game's
        r._model = self.physics.models[game]
        r.update_scene(self.physics.datas[game], camera=camera)
        return r.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.physics.close()

    def observation_layout(self, agent: int) -> dict[str, slice]:
        """Block name -> slice of ``agent``'s observation vector."""
        out, start = {}, 0
        for name, size in self._layouts[self._check_agent(agent)]:
            out[name] = slice(start, start + size)
            start += size
        return out

    def __reduce__(self):
        # Rebuild from the constructor arguments (MuJoCo buffers and views are not picklable state).
        return _rebuild, (type(self), self._init_kwargs)

    def __repr__(self) -> str:
        kwargs = ", ".join(f"{k}={v!r}" for k, v in self._init_kwargs.items())
        return f"{type(self).__name__}({kwargs})"

    # -- shared pieces for subclasses --------------------------------------------------------------
    def _draw(self, games: np.ndarray, method: str, *args: np.ndarray | float) -> np.ndarray:
        """``[M]`` draws, one from each of ``games``' generators: ``rng.method(*args_row)`` (arguments
        given per game as ``[M]`` arrays or shared scalars). Draw order per game is the rule's order."""
        rows = [np.broadcast_to(np.asarray(a, dtype=np.float64), (len(games),)) for a in args]
        return np.array([getattr(self._rngs[i], method)(*(a[k] for a in rows)) for k, i in enumerate(games)],
                        dtype=np.float64)

    # -- arrays of the backend ----------------------------------------------------------------------
    def asarray(self, x, dtype=None):
        """``x`` (numpy, torch or a scalar sequence) as this game's array (``dtype`` default: its float)."""
        return arrays.asarray(self.xp, x, dtype=self.dtype if dtype is None else dtype, device=self.device)

    def full(self, value, dtype) -> np.ndarray:
        """``[N]`` array of ``value``."""
        return self.xp.full((self.num_games,), value, dtype=dtype, device=self.device)

    def _at(self, games: np.ndarray):
        """Host game indices as an index into this game's arrays."""
        return games if self.xp is np else self.xp.as_tensor(games, device=self.device)

    @property
    def _views(self) -> list[dict[str, np.ndarray]]:
        """Per agent, the ``[N, ...]`` blocks of the current physics fields (rebuilt when the backend
        replaces its fields, as MJX does every step; C MuJoCo's stay the same live buffers)."""
        if self._views_of is not self.physics.fields:
            self._views_cache = [self._agent_views(a) for a in self.agents]
            self._views_of = self.physics.fields
        return self._views_cache

    def _agent_views(self, a: AgentIndex) -> dict[str, np.ndarray]:
        """``[N, ...]`` views into the physics fields for the common blocks of one agent."""
        f, n = self.physics.fields, self.num_games
        return {
            "qpos": f["qpos"][:, a.qpos],
            "qvel": f["qvel"][:, a.qvel],
            "cinert": f["cinert"][:, a.bodies].reshape(n, -1),
            "cvel": f["cvel"][:, a.bodies].reshape(n, -1),
            "qfrc_actuator": f["qfrc_actuator"][:, a.qvel],
            "cfrc_ext": f["cfrc_ext"][:, a.bodies].reshape(n, -1),
            "torso_xmat": f["xmat"][:, a.torso],
            "torso_com": f["subtree_com"][:, a.torso],
        }

    def _sizes(self, agent: int) -> tuple[int, int, int]:
        """``(nq, nv, bodies)`` of one agent."""
        a = self.agents[agent]
        return a.qpos.stop - a.qpos.start, a.qvel.stop - a.qvel.start, a.bodies.stop - a.bodies.start

    def _humanoid_layout(self, agent: int) -> list[tuple[str, int]]:
        """The humanoid blocks gym_compete puts after qpos: qvel, cinert, cvel, qfrc_actuator, cfrc_ext."""
        _, nv, nb = self._sizes(agent)
        return [("qvel", nv), ("cinert", 10 * nb), ("cvel", 6 * nb), ("qfrc_actuator", nv), ("cfrc_ext", 6 * nb)]

    def _humanoid_observe(self, agent: int) -> list[np.ndarray]:
        """The blocks of :meth:`_humanoid_layout` (cfrc_ext clipped to [-1, 1])."""
        own = self._views[agent]
        return [own["qvel"], own["cinert"], own["cvel"], own["qfrc_actuator"], self._clipped_cfrc_ext(agent)]

    def _check_agent(self, agent: int) -> int:
        if agent not in range(self.n_agents):
            raise ValueError(f"{self.name}: agent must be 0 or 1, got {agent!r}")
        return agent

    def _single(self, what: str) -> int:
        if self.num_games != 1:
            raise RuntimeError(f"{self.name}: {what} is the single-game API; this object runs "
                               f"{self.num_games} games (use the *_games methods)")
        return 0

    def _games(self, mask: np.ndarray | None) -> np.ndarray:
        if mask is None:
            return np.arange(self.num_games)
        mask = arrays.to_numpy(mask)
        if mask.dtype != bool or mask.shape != (self.num_games,):
            raise ValueError(f"{self.name}: mask must be bool of shape ({self.num_games},), "
                             f"got {mask.dtype} {mask.shape}")
        return np.flatnonzero(mask)

    def _observations(self) -> list[np.ndarray]:
        xp = self.xp
        obs = [xp.concatenate(self._observe(i), axis=1) for i in range(self.n_agents)]
        for i, o in enumerate(obs):
            bad = ~xp.all(xp.isfinite(o), axis=1)
            if bad.any():
                raise FloatingPointError(f"{self.name}: agent {i} observation is not finite in games "
                                         f"{arrays.flatnonzero(bad)} (physics diverged)")
        return obs

    def _clipped_cfrc_ext(self, agent: int) -> np.ndarray:
        return self.xp.clip(self._views[agent]["cfrc_ext"], -1.0, 1.0)

    def _control_cost(self, action: np.ndarray) -> np.ndarray:
        return 0.1 * self.xp.sum(self.xp.square(action), axis=1)

    def _contact_cost(self, agent: int) -> np.ndarray:
        cfrc = self._views[agent]["cfrc_ext"]
        return self.xp.clip(0.5e-6 * self.xp.sum(self.xp.square(cfrc), axis=1), None, 10.0)

    def _standing_bonus(self, standing: np.ndarray) -> np.ndarray:
        return self.asarray(self.xp.where(standing, 5.0, -5.0))  # torch's where makes its default float


def _make_renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """``mujoco.Renderer`` on the ``MUJOCO_GL`` backend (egl by default) even when mujoco was imported
    before that variable was set (torchrl imports it early), which would otherwise pick GLFW."""
    from mujoco.rendering.classic import gl_context

    if os.environ.get("MUJOCO_GL", "").lower() != "egl" or gl_context.GLContext.__module__ == "mujoco.egl":
        return mujoco.Renderer(model, height=height, width=width)
    from mujoco.egl import GLContext

    chosen, gl_context.GLContext = gl_context.GLContext, GLContext
    try:
        return mujoco.Renderer(model, height=height, width=width)
    finally:
        gl_context.GLContext = chosen


def _rebuild(cls, kwargs):
    return cls(**kwargs)
