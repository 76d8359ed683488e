"""Sumo: push the other agent off the ring or make it fall (SumoAnts, SumoHumans).

A fall (torso below the arena top plus a limit) or a ring-out costs the agent 1000; the other gets
+1000 and the win only if the two agents touched at least once this episode (a sticky flag set by
any penetrating contact between their geoms). ``autocontact=True`` (Gleave et al.) starts the flag
set, so every fall or ring-out is a loss. Time up: both -1000, a tie. The ring radius is drawn
anew at every reset; the scene is compiled at the largest radius and only ever shrunk.
"""

from __future__ import annotations

import math
from typing import ClassVar

import mujoco
import numpy as np

from torchrl_ere.games.base import CompetitiveGame
from torchrl_ere.games.scene import ARENA_HALF_HEIGHT, AgentPlacement, build_scene


class _Sumo(CompetitiveGame):
    roles = ("agent0", "agent1")
    default_adversary = 1
    kind: ClassVar[str]
    min_radius: ClassVar[float]
    max_radius: ClassVar[float]
    fall_limit: ClassVar[float]  # fallen when torso z <= arena top + this
    stand_limit: ClassVar[float]  # standing (dense +5) when torso z - arena top >= this
    placements: ClassVar[tuple[AgentPlacement, AgentPlacement]]
    camera = {"lookat": (0.0, 0.0, 0.5), "distance": 10.0, "azimuth": 90.0, "elevation": -35.0}

    def __init__(self, *, autocontact: bool = False, seed: int | None = None):
        self.autocontact = bool(autocontact)
        super().__init__(seed=seed)
        self._init_kwargs["autocontact"] = self.autocontact
        self._arena = self.model.geom("arena").id
        self.arena_top = 2 * float(self.model.geom_size[self._arena, 1])
        self.radius = self.max_radius
        self.touched = self.autocontact

    def _build_scene(self) -> mujoco.MjSpec:
        return build_scene("ring", self.placements)

    def _layout(self, agent: int) -> list[tuple[str, int]]:
        nq, nv, nb = self._sizes(agent)
        body = self._humanoid_layout(agent) if self.kind == "humanoid" else [("qvel", nv), ("cfrc_ext", 6 * nb)]
        return [("qpos", nq), *body, ("other_qpos", self._sizes(1 - agent)[0]), ("other_relxy", 2),
                ("torso_xmat", 9), ("arena", 4)]

    def _observe(self, agent: int) -> list[np.ndarray]:
        own, other = self._views[agent], self._views[1 - agent]
        q, other_q = own["qpos"], other["qpos"]
        r = self.radius
        arena = np.array([r, r - math.hypot(q[0], q[1]), r - math.hypot(other_q[0], other_q[1]),
                          self.max_steps - self.elapsed])
        if self.kind == "humanoid":
            body = self._humanoid_observe(agent)
        else:
            body = [own["qvel"], self._clipped_cfrc_ext(agent)]
        return [q, *body, other_q, other_q[:2] - q[:2], own["torso_xmat"], arena]

    def _place(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        rng = self._rng
        self.radius = radius = float(rng.uniform(self.min_radius, self.max_radius))
        self.model.geom_size[self._arena, 0] = radius  # shrinking only: collision bounds stay valid
        gap = 0.3 + self.min_radius / 2
        for i, agent in enumerate(self.agents):
            x = rng.uniform(-radius + gap, -0.3) if i == 0 else rng.uniform(0.3, radius - gap)
            y_lim = np.sqrt(radius**2 - x**2)
            qpos[agent.qpos.start] = x
            qpos[agent.qpos.start + 1] = rng.uniform(-y_lim + gap, y_lim - gap)
        self.touched = self.autocontact

    def fallen(self) -> np.ndarray:
        return np.array([v["qpos"][2] <= self.arena_top + self.fall_limit for v in self._views])

    def _judge(self, actions: list[np.ndarray]):
        self.touched = self.touched or self._agents_touching()
        qpos = [v["qpos"] for v in self._views]
        height = [float(q[2]) for q in qpos]
        dist = [math.hypot(q[0], q[1]) for q in qpos]
        fallen = self.fallen().tolist()
        out = [r > self.radius for r in dist]
        remaining = np.zeros(2)
        winner, ended = -1, False
        losers = fallen if any(fallen) else out
        if any(losers):
            ended = True
            for i in (0, 1):
                if losers[i]:
                    remaining[i] = -self.GOAL_REWARD
                elif self.touched:
                    remaining[i], winner = self.GOAL_REWARD, i
        elif self.time_up:
            remaining[:] = -self.GOAL_REWARD
        move = np.array([
            -dist[i] - self._control_cost(actions[i]) - self._contact_cost(i)
            + (5.0 if height[i] - self.arena_top >= self.stand_limit else -5.0)
            for i in range(2)
        ])
        info = {"fallen": np.array(fallen), "out_of_ring": np.array(out), "touched": self.touched,
                "radius": self.radius}
        return remaining, move, ended, winner, info


class SumoAnts(_Sumo):
    """Two ants on a ring of radius U(2.5, 4.5); observations 137, actions 8 in [-1, 1]."""

    name = "SumoAnts"
    kind = "ant"
    min_radius, max_radius = 2.5, 4.5
    fall_limit, stand_limit = 0.3, 0.28
    placements = (AgentPlacement("ant", (-1.0, 0.0, 2.5), 180.0), AgentPlacement("ant", (1.0, 0.0, 2.5), 180.0))


class SumoHumans(_Sumo):
    """Two humanoids on a ring of radius U(1.5, 3.5); observations 395, actions 17 in [-0.4, 0.4]."""

    name = "SumoHumans"
    kind = "humanoid"
    min_radius, max_radius = 1.5, 3.5
    fall_limit, stand_limit = 0.5, 1.0
    placements = (AgentPlacement("humanoid", (-2.0, 0.0, 2.5), 0.0, wind=True),
                  AgentPlacement("humanoid", (2.0, 0.0, 2.5), 180.0, wind=True))
