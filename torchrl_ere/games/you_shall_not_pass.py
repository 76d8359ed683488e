"""YouShallNotPassHumans: the walker (agent1) runs for the line x = -4, the blocker (agent0) stops it.

Touchdown (walker's centre of mass past x = -4): walker +1000 and the win, blocker -1000. The walker
falling (torso z <= 0.3) ends the episode: walker -1000, blocker the win and +1000 if it still
stands. At time up the walker gets -1000 and the blocker wins with 0. No ties.

``reward_move`` is gym_compete's ``info["reward_move"]`` (what dense shaping in the papers reads):
for the blocker it includes ``+|walker_x - goal|`` unless the walker touched down.
"""

from __future__ import annotations

import mujoco
import numpy as np

from torchrl_ere.games import arrays
from torchrl_ere.games.base import CompetitiveGame
from torchrl_ere.games.scene import AgentPlacement, build_scene

BLOCKER, WALKER = 0, 1


class YouShallNotPassHumans(CompetitiveGame):
    """Blocker (agent0) against walker (agent1) on a flat field; observations 380, actions 17."""

    name = "YouShallNotPassHumans"
    goal_x = -4.0
    fallen_z = 0.3
    camera = {"lookat": (-1.0, 0.0, 0.8), "distance": 9.0, "azimuth": 90.0, "elevation": -20.0}

    def _build_scene(self) -> mujoco.MjSpec:
        return build_scene("field", (AgentPlacement("humanoid", (-1.0, 0.0, 1.4), 0.0),
                                     AgentPlacement("humanoid", (1.0, 0.0, 1.4), 180.0)))

    def _layout(self, agent: int) -> list[tuple[str, int]]:
        return [("qpos", self._sizes(agent)[0]), *self._humanoid_layout(agent),
                ("other_qpos", self._sizes(1 - agent)[0])]

    def _observe(self, agent: int) -> list[np.ndarray]:
        return [self._views[agent]["qpos"], *self._humanoid_observe(agent), self._views[1 - agent]["qpos"]]

    def _place(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        pass  # no randomisation beyond the reset noise

    def _before_step(self) -> None:
        self._walker_com_x = arrays.copy(self._views[WALKER]["torso_com"][:, 0])

    def fallen_games(self) -> np.ndarray:
        return self.xp.stack([v["qpos"][:, 2] <= self.fallen_z for v in self._views], axis=1)

    def _judge(self, actions: list[np.ndarray]):
        xp, walker, blocker = self.xp, self._views[WALKER], self._views[BLOCKER]
        walker_x, walker_z, blocker_z = walker["qpos"][:, 0], walker["qpos"][:, 2], blocker["qpos"][:, 2]
        com_x = walker["torso_com"][:, 0]
        touchdown = com_x < self.goal_x
        fallen = self.fallen_games()
        walker_fallen, blocker_fallen = fallen[:, WALKER], fallen[:, BLOCKER]

        forward = -0.25 * (com_x - self._walker_com_x) / self.physics.models[0].opt.timestep  # toward -x
        move = xp.zeros((self.num_games, 2), dtype=self.dtype, device=self.device)
        move[:, WALKER] = (forward - self._control_cost(actions[WALKER]) - self._contact_cost(WALKER)
                           + self._standing_bonus(walker_z >= 1.0) - xp.abs(walker_x - self.goal_x))
        move[:, BLOCKER] = (-self._control_cost(actions[BLOCKER]) - self._contact_cost(BLOCKER)
                            + self._standing_bonus(blocker_z >= 1.0))
        move[~touchdown, BLOCKER] += xp.abs(walker_x - self.goal_x)[~touchdown]

        stopped = ~touchdown & (walker_fallen | self.time_up_games)
        remaining = xp.zeros((self.num_games, 2), dtype=self.dtype, device=self.device)
        remaining[touchdown] = self.asarray((-self.GOAL_REWARD, self.GOAL_REWARD))  # (blocker, walker)
        remaining[stopped, WALKER] = -self.GOAL_REWARD
        remaining[stopped & walker_fallen & ~blocker_fallen, BLOCKER] = self.GOAL_REWARD
        winner = xp.where(touchdown, WALKER, xp.where(stopped, BLOCKER, -1))
        info = {"touchdown": touchdown, "walker_fallen": walker_fallen, "blocker_standing": ~blocker_fallen}
        return remaining, move, touchdown | walker_fallen, winner, info
