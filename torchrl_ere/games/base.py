"""CompetitiveGame: the template every gym_compete game follows (numpy and MuJoCo only, no torch).

A game owns one MuJoCo model and data, an ``np.random.Generator`` and the episode bookkeeping.
Subclasses say what the scene is (:meth:`_build_scene`), where the agents start (:meth:`_place`),
what each agent observes (:meth:`_layout`, :meth:`_observe`) and who won (:meth:`_judge`). The
base class does what all four games share with gym_compete: reset noise ``qpos0 + U(-0.1, 0.1)``
and ``0.1 * N(0, 1)`` velocities, frame skip 5, ``mj_rnePostConstraint`` so ``cfrc_ext`` holds
the contact forces, action clipping, the 500-step limit and rendering.

The time limit ends an episode as ``truncated`` (the rules still pay their time-up rewards in that
step); every other ending is ``terminated``. Control costs are charged on the clipped action: the
original charged the raw one in SumoAnts and YouShallNotPass, which only differs for out-of-range
actions (the papers' PPO clipped actions before the env, so there the two agree).
"""

from __future__ import annotations

import abc
import os
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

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
    """Two-player MuJoCo game with gym_compete's rules, observations and physics.

    Args:
        seed: seed of the game's ``np.random.Generator``; ``reset(seed)`` reseeds it.

    Attributes:
        model, data: the MuJoCo model and data.
        obs_dims, action_dims: per-agent sizes; action_low / action_high: per-agent bounds.
    """

    name: ClassVar[str]
    roles: ClassVar[tuple[str, str]]
    default_adversary: ClassVar[int]
    n_agents: ClassVar[int] = 2
    max_steps: ClassVar[int] = 500
    frame_skip: ClassVar[int] = 5
    GOAL_REWARD: ClassVar[float] = 1000.0
    camera: ClassVar[dict[str, Any]] = {"lookat": (0.0, 0.0, 0.8), "distance": 9.0, "azimuth": 90.0, "elevation": -25.0}

    def __init__(self, *, seed: int | None = None):
        self._init_kwargs = {"seed": seed}
        self.model = compile_scene(self._build_scene())
        self.data = mujoco.MjData(self.model)
        self.agents = tuple(AgentIndex.from_model(self.model, i) for i in range(self.n_agents))
        ctrlrange = self.model.actuator_ctrlrange
        self.action_low = [ctrlrange[a.ctrl, 0].copy() for a in self.agents]
        self.action_high = [ctrlrange[a.ctrl, 1].copy() for a in self.agents]
        self.action_dims = tuple(len(low) for low in self.action_low)
        # contact codes: agent0 1, agent1 2, the rest 0 (games may add more); a penetrating pair with
        # code product 2 is agent0 touching agent1
        self._contact_code = np.zeros(self.model.ngeom, dtype=np.int64)
        for i, agent in enumerate(self.agents):
            self._contact_code[agent.geoms] = i + 1
        self._views = [self._agent_views(a) for a in self.agents]
        self._rng = np.random.default_rng(seed)
        self.elapsed = 0
        self._done: bool | None = None
        self._renderer: mujoco.Renderer | None = None
        self._layouts = [self._layout(i) for i in range(self.n_agents)]
        self.obs_dims = tuple(sum(size for _, size in layout) for layout in self._layouts)

    # -- what a game defines -------------------------------------------------------------------
    @abc.abstractmethod
    def _build_scene(self) -> mujoco.MjSpec:
        """The scene spec (see :func:`torchrl_ere.games.scene.build_scene`)."""

    @abc.abstractmethod
    def _layout(self, agent: int) -> list[tuple[str, int]]:
        """Observation blocks of ``agent``, in order: ``(name, size)``."""

    @abc.abstractmethod
    def _observe(self, agent: int) -> list[np.ndarray]:
        """The blocks of :meth:`_layout`, as arrays, same order."""

    @abc.abstractmethod
    def _place(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Game-specific reset: edit the noisy initial state in place, reset episode flags."""

    @abc.abstractmethod
    def _judge(self, actions: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray, bool, int, dict]:
        """After a step: ``(reward_remaining, reward_move, ended_by_rule, winner, info)``."""

    def _before_step(self) -> None:
        """Hook run before the physics step (e.g. to remember a centre of mass)."""

    @abc.abstractmethod
    def fallen(self) -> np.ndarray:
        """``[2]`` bool: whether each agent's torso is as low as this game's rules call fallen."""

    # -- public API ----------------------------------------------------------------------------
    def observation_layout(self, agent: int) -> dict[str, slice]:
        """Block name -> slice of ``agent``'s observation vector."""
        out, start = {}, 0
        for name, size in self._layouts[self._check_agent(agent)]:
            out[name] = slice(start, start + size)
            start += size
        return out

    def reset(self, seed: int | None = None) -> list[np.ndarray]:
        """Start an episode; ``seed`` reseeds the game's generator first."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        m = self.model
        mujoco.mj_resetData(m, self.data)
        qpos = m.qpos0 + self._rng.uniform(-0.1, 0.1, size=m.nq)
        qvel = 0.1 * self._rng.standard_normal(m.nv)
        self._place(qpos, qvel)
        self.set_state(qpos, qvel)
        self.elapsed = 0
        first, self._done = self._done is None, False
        obs = self._observations()
        if first:
            for i in range(self.n_agents):
                sizes = [len(block) for block in self._observe(i)]
                if sizes != [size for _, size in self._layouts[i]]:
                    raise RuntimeError(f"{self.name}: agent {i} observation blocks {sizes} do not match "
                                       f"the layout {self._layouts[i]}")
        return obs

    def step(self, actions: list[np.ndarray]) -> StepResult:
        """Apply one action per agent (clipped to its range) for ``frame_skip`` physics steps."""
        if self._done is None:
            raise RuntimeError(f"{self.name}: call reset() before step()")
        if self._done:
            raise RuntimeError(f"{self.name}: the episode is over, call reset()")
        if len(actions) != self.n_agents:
            raise ValueError(f"{self.name}: expected {self.n_agents} actions, got {len(actions)}")
        clipped = []
        for i, action in enumerate(actions):
            action = np.asarray(action, dtype=np.float64)
            if action.shape != (self.action_dims[i],):
                raise ValueError(f"{self.name}: agent {i} action has shape {action.shape}, "
                                 f"expected ({self.action_dims[i]},)")
            if not np.isfinite(action).all():
                raise ValueError(f"{self.name}: agent {i} action is not finite: {action}")
            clipped.append(np.minimum(np.maximum(action, self.action_low[i]), self.action_high[i]))
        self._before_step()
        m, d = self.model, self.data
        for agent, action in zip(self.agents, clipped):
            d.ctrl[agent.ctrl] = action
        mujoco.mj_step(m, d, nstep=self.frame_skip)
        mujoco.mj_rnePostConstraint(m, d)
        self.elapsed += 1
        reward_remaining, reward_move, ended, winner, info = self._judge(clipped)
        truncated = self.time_up and not ended
        self._done = ended or truncated
        return StepResult(self._observations(), reward_remaining, reward_move, bool(ended), bool(truncated),
                          int(winner), info)

    def set_state(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite positions and velocities mid-episode (tests, scripted starts) and recompute."""
        m, d = self.model, self.data
        qpos, qvel = np.asarray(qpos, dtype=np.float64), np.asarray(qvel, dtype=np.float64)
        if qpos.shape != (m.nq,) or qvel.shape != (m.nv,):
            raise ValueError(f"{self.name}: set_state needs qpos ({m.nq},) and qvel ({m.nv},), "
                             f"got {qpos.shape} and {qvel.shape}")
        if not (np.isfinite(qpos).all() and np.isfinite(qvel).all()):
            raise ValueError(f"{self.name}: set_state got non-finite values")
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(m, d)
        mujoco.mj_rnePostConstraint(m, d)

    def observe(self) -> list[np.ndarray]:
        """Both agents' observations of the current state (as ``reset``/``step`` return them)."""
        return self._observations()

    @property
    def time_up(self) -> bool:
        return self.elapsed >= self.max_steps

    def render(self, width: int = 640, height: int = 480, camera: str | int | mujoco.MjvCamera | None = None
               ) -> np.ndarray:
        """RGB frame (height, width, 3) uint8; headless via ``MUJOCO_GL=egl``; no shadows/reflections."""
        r = self._renderer
        if r is None or (r.width, r.height) != (width, height):
            if r is not None:
                r.close()
            r = self._renderer = _make_renderer(self.model, width, height)
            r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
            r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        if camera is None:
            camera = mujoco.MjvCamera()
            camera.type = mujoco.mjtCamera.mjCAMERA_FREE
            camera.lookat[:] = self.camera["lookat"]
            camera.distance = self.camera["distance"]
            camera.azimuth = self.camera["azimuth"]
            camera.elevation = self.camera["elevation"]
        r.update_scene(self.data, camera=camera)
        return r.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __reduce__(self):
        # Rebuild from the constructor arguments (MuJoCo buffers and views are not picklable state).
        return _rebuild, (type(self), self._init_kwargs)

    def __repr__(self) -> str:
        kwargs = ", ".join(f"{k}={v!r}" for k, v in self._init_kwargs.items())
        return f"{type(self).__name__}({kwargs})"

    # -- shared pieces for subclasses ----------------------------------------------------------
    def _agent_views(self, a: AgentIndex) -> dict[str, np.ndarray]:
        """Views into ``self.data`` for the common observation blocks of one agent."""
        d = self.data
        return {
            "qpos": d.qpos[a.qpos],
            "qvel": d.qvel[a.qvel],
            "cinert": d.cinert[a.bodies].reshape(-1),
            "cvel": d.cvel[a.bodies].reshape(-1),
            "qfrc_actuator": d.qfrc_actuator[a.qvel],
            "cfrc_ext": d.cfrc_ext[a.bodies].reshape(-1),
            "torso_xmat": d.xmat[a.torso],
            "torso_com": d.subtree_com[a.torso],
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

    def _observations(self) -> list[np.ndarray]:
        obs = [np.concatenate(self._observe(i)) for i in range(self.n_agents)]
        for i, o in enumerate(obs):
            if not np.isfinite(o).all():
                raise FloatingPointError(f"{self.name}: agent {i} observation is not finite (physics diverged)")
        return obs

    def _clipped_cfrc_ext(self, agent: int) -> np.ndarray:
        return np.minimum(np.maximum(self._views[agent]["cfrc_ext"], -1.0), 1.0)

    def _control_cost(self, action: np.ndarray) -> float:
        return 0.1 * float(np.dot(action, action))

    def _contact_cost(self, agent: int) -> float:
        cfrc = self._views[agent]["cfrc_ext"]
        return min(0.5e-6 * float(np.dot(cfrc, cfrc)), 10.0)

    def _penetrating_products(self) -> np.ndarray:
        """Products of the contact codes of both geoms of each penetrating contact (dist < 0)."""
        d = self.data
        if d.ncon == 0:
            return np.empty(0, dtype=np.int64)
        contact = d.contact
        codes = self._contact_code[contact.geom]
        return (codes[:, 0] * codes[:, 1])[contact.dist < 0]

    def _agents_touching(self) -> bool:
        return bool((self._penetrating_products() == 2).any())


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
