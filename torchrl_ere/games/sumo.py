"""Sumo: push the other agent off the ring or make it fall (SumoAnts, SumoHumans).

A fall (torso below the arena top plus a limit) or a ring-out costs the agent 1000; the other gets
+1000 and the win only if the two agents touched at least once this episode (a sticky flag set by
any penetrating contact between their geoms). ``autocontact=True`` (Gleave et al.) starts the flag
set, so every fall or ring-out is a loss. Time up: both -1000, a tie. The ring radius is drawn
anew at every reset; the scene is compiled at the largest radius and only ever shrunk.
"""

from __future__ import annotations

from typing import ClassVar

import mujoco
import numpy as np

from torchrl_ere.games import arrays
from torchrl_ere.games.base import CompetitiveGame
from torchrl_ere.games.scene import AgentPlacement, build_scene


class _Sumo(CompetitiveGame):
    per_game_models = True  # each game's ring radius lives in its own model
    contact_pairs = (2,)  # agent0 (code 1) touching agent1 (code 2)
    kind: ClassVar[str]
    min_radius: ClassVar[float]
    max_radius: ClassVar[float]
    fall_limit: ClassVar[float]  # fallen when torso z <= arena top + this
    stand_limit: ClassVar[float]  # standing (dense +5) when torso z - arena top >= this
    placements: ClassVar[tuple[AgentPlacement, AgentPlacement]]
    camera = {"lookat": (0.0, 0.0, 0.5), "distance": 10.0, "azimuth": 90.0, "elevation": -35.0}

    def __init__(self, *, autocontact: bool = False, num_games: int = 1, threads: int = 1, seed: int | None = None,
                 physics: str = "mujoco"):
        self.autocontact = bool(autocontact)
        super().__init__(num_games=num_games, threads=threads, seed=seed, physics=physics)
        self._init_kwargs["autocontact"] = self.autocontact
        self._arena = self.physics.models[0].geom("arena").id
        self.arena_top = 2 * float(self.physics.models[0].geom_size[self._arena, 1])
        self.radii = self.full(self.max_radius, self.dtype)
        self.touched_games = self.full(self.autocontact, self.xp.bool)

    @property
    def radius(self) -> float:
        """The ring radius of the episode (single-game API; ``radii`` ``[N]`` for all games)."""
        return float(self.radii[self._single("radius")])

    @property
    def touched(self) -> bool:
        """The sticky contact flag (single-game API; ``touched_games`` ``[N]`` for all games)."""
        return bool(self.touched_games[self._single("touched")])

    def _build_scene(self) -> mujoco.MjSpec:
        return build_scene("ring", self.placements)

    def _layout(self, agent: int) -> list[tuple[str, int]]:
        nq, nv, nb = self._sizes(agent)
        body = self._humanoid_layout(agent) if self.kind == "humanoid" else [("qvel", nv), ("cfrc_ext", 6 * nb)]
        return [("qpos", nq), *body, ("other_qpos", self._sizes(1 - agent)[0]), ("other_relxy", 2),
                ("torso_xmat", 9), ("arena", 4)]

    def _observe(self, agent: int) -> list[np.ndarray]:
        xp, own, other = self.xp, self._views[agent], self._views[1 - agent]
        q, other_q = own["qpos"], other["qpos"]
        r = self.radii
        arena = xp.stack([r, r - xp.hypot(q[:, 0], q[:, 1]), r - xp.hypot(other_q[:, 0], other_q[:, 1]),
                          self.asarray(self.max_steps - self.elapsed_games)], axis=1)
        if self.kind == "humanoid":
            body = self._humanoid_observe(agent)
        else:
            body = [own["qvel"], self._clipped_cfrc_ext(agent)]
        return [q, *body, other_q, other_q[:, :2] - q[:, :2], own["torso_xmat"], arena]

    def _place(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        radius = self._draw(games, "uniform", self.min_radius, self.max_radius)
        self.radii[self._at(games)] = self.asarray(radius)
        self.physics.set_geom_size(games, self._arena, 0, radius)  # shrinking only: collision bounds stay valid
        gap = 0.3 + self.min_radius / 2
        for i, agent in enumerate(self.agents):
            if i == 0:
                x = self._draw(games, "uniform", -radius + gap, -0.3)
            else:
                x = self._draw(games, "uniform", 0.3, radius - gap)
            y_lim = np.sqrt(radius**2 - x**2)
            qpos[:, agent.qpos.start] = x
            qpos[:, agent.qpos.start + 1] = self._draw(games, "uniform", -y_lim + gap, y_lim - gap)
        self.touched_games[self._at(games)] = self.autocontact

    def fallen_games(self) -> np.ndarray:
        return self.xp.stack([v["qpos"][:, 2] <= self.arena_top + self.fall_limit for v in self._views], axis=1)

    def _judge(self, actions: list[np.ndarray]):
        xp = self.xp
        self.touched_games = self.touched_games | self.physics.touching[:, 0]
        touched = self.touched_games
        qpos = [v["qpos"] for v in self._views]
        height = xp.stack([q[:, 2] for q in qpos], axis=1)
        dist = xp.stack([xp.hypot(q[:, 0], q[:, 1]) for q in qpos], axis=1)
        fallen = self.fallen_games()
        out = dist > self.radii[:, None]
        losers = xp.where(xp.any(fallen, axis=1, keepdims=True), fallen, out)
        ended = xp.any(losers, axis=1)
        winners = ~losers & ended[:, None] & touched[:, None]  # at most one: an ended game has a loser
        remaining = self.asarray(xp.where(losers, -self.GOAL_REWARD, xp.where(winners, self.GOAL_REWARD, 0.0)))
        remaining[~ended & self.time_up_games] = -self.GOAL_REWARD
        winner = xp.where(winners[:, 0], 0, xp.where(winners[:, 1], 1, -1))
        move = xp.stack([
            -dist[:, i] - self._control_cost(actions[i]) - self._contact_cost(i)
            + self._standing_bonus(height[:, i] - self.arena_top >= self.stand_limit)
            for i in range(2)
        ], axis=1)
        info = {"fallen": fallen, "out_of_ring": out, "touched": arrays.copy(touched), "radius": arrays.copy(self.radii)}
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
