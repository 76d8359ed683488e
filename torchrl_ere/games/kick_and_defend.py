"""KickAndDefend: the kicker (agent0) shoots at the goal x = 4, |y| <= 3; the goalkeeper (agent1) saves.

Goal (ball past x = 4 inside the mouth): kicker +1000 and the win, keeper -1000. Every other ending
(time up, ball past the line outside the mouth, ball moving back with vx < 0 and |v| > 1, both
agents down) is the keeper's win: +1000, +500 if it ever touched the ball, +500 if standing
(z > 0.8); kicker -1000. Keeper foul (more than 2.5 from the goal line): keeper -1000, no winner.

``reward_move`` is gym_compete's ``info["reward_move"]``: while play goes on it also carries
``-|ball_x - 4|`` for the kicker and ``+|ball_x - 4|`` for the keeper. The kicker's progress term is
its centre of mass moving toward +x (gym_compete's kicker never flips its direction).
"""

from __future__ import annotations

import mujoco
import numpy as np

from torchrl_ere.games import arrays
from torchrl_ere.games.base import CompetitiveGame
from torchrl_ere.games.scene import GOAL_X, AgentPlacement, build_scene

KICKER, KEEPER = 0, 1
BALL_CODE = 4  # contact code of the ball (agents are 1 and 2)


class KickAndDefend(CompetitiveGame):
    """Kicker (agent0) against goalkeeper (agent1) with a ball; observations 384, actions 17."""

    name = "KickAndDefend"
    goal_half_width = 3.0
    agent_x = ((-3.5, -0.5), (1.6, 3.5))
    agent_y = (-2.0, 2.0)
    ball_x, ball_y, ball_z = (-2.0, 1.0), (-4.0, 4.0), 0.35
    camera = {"lookat": (1.0, 0.0, 0.5), "distance": 10.0, "azimuth": 90.0, "elevation": -30.0}

    contact_pairs = (BALL_CODE * (KEEPER + 1),)  # the keeper touching the ball

    def __init__(self, *, num_games: int = 1, threads: int = 1, seed: int | None = None, physics: str = "mujoco"):
        super().__init__(num_games=num_games, threads=threads, seed=seed, physics=physics)
        ball = self.physics.models[0].joint("ball")
        self._ball_q, self._ball_v = int(ball.qposadr[0]), int(ball.dofadr[0])
        self.keeper_touched_ball_games = self.full(False, self.xp.bool)
        self._kicker_com_x = self.full(0.0, self.dtype)

    @property
    def _ball_qpos(self) -> np.ndarray:
        return self.physics.fields["qpos"][:, self._ball_q:self._ball_q + 3]

    @property
    def _ball_qvel(self) -> np.ndarray:
        return self.physics.fields["qvel"][:, self._ball_v:self._ball_v + 3]

    @property
    def keeper_touched_ball(self) -> bool:
        """Whether the keeper touched the ball this episode (single-game API)."""
        return bool(self.keeper_touched_ball_games[self._single("keeper_touched_ball")])

    def _set_contact_codes(self, model: mujoco.MjModel, code: np.ndarray) -> None:
        code[model.geom("ball").id] = BALL_CODE

    def _build_scene(self) -> mujoco.MjSpec:
        return build_scene("pitch", (AgentPlacement("humanoid", (-3.0, 0.0, 1.5), 0.0),
                                     AgentPlacement("humanoid", (3.0, 0.0, 1.5), 180.0)))

    def _layout(self, agent: int) -> list[tuple[str, int]]:
        return [("qpos", self._sizes(agent)[0] - 2), *self._humanoid_layout(agent),
                ("other_qpos", self._sizes(1 - agent)[0]), ("ball_relxy", 2), ("ball_z", 1), ("ball_goal", 3)]

    def _observe(self, agent: int) -> list[np.ndarray]:
        own, other = self._views[agent], self._views[1 - agent]
        xy, ball = own["qpos"][:, :2], self._ball_qpos
        other_qpos = arrays.copy(other["qpos"])
        other_qpos[:, :2] -= xy
        ball_goal = self.xp.stack([GOAL_X - ball[:, 0], self.goal_half_width - ball[:, 1],
                              -self.goal_half_width - ball[:, 1]], axis=1)
        return [own["qpos"][:, 2:], *self._humanoid_observe(agent), other_qpos, ball[:, :2] - xy, ball[:, 2:3],
                ball_goal]

    def _place(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        for agent, x_range in zip(self.agents, self.agent_x):
            qpos[:, agent.qpos.start] = self._draw(games, "uniform", *x_range)
            qpos[:, agent.qpos.start + 1] = self._draw(games, "uniform", *self.agent_y)
        q, v = self._ball_q, self._ball_v
        qpos[:, q] = self._draw(games, "uniform", *self.ball_x)
        qpos[:, q + 1] = self._draw(games, "uniform", *self.ball_y)
        qpos[:, q + 2] = self.ball_z
        qvel[qvel[:, v] < 0, v:v + 3] = 0.1
        self.keeper_touched_ball_games[self._at(games)] = False

    def _before_step(self) -> None:
        self._kicker_com_x = arrays.copy(self._views[KICKER]["torso_com"][:, 0])

    def fallen_games(self) -> np.ndarray:
        """The "both down" heights: kicker torso below 0.8, keeper at or below 0.5."""
        kicker, keeper = self._views[KICKER]["qpos"], self._views[KEEPER]["qpos"]
        return self.xp.stack([kicker[:, 2] < 0.8, keeper[:, 2] <= 0.5], axis=1)

    def _judge(self, actions: list[np.ndarray]):
        xp = self.xp
        self.keeper_touched_ball_games = self.keeper_touched_ball_games | self.physics.touching[:, 0]
        kicker, keeper = self._views[KICKER]["qpos"], self._views[KEEPER]["qpos"]
        bx, by = self._ball_qpos[:, 0], self._ball_qpos[:, 1]
        vel = self._ball_qvel
        past_line = bx > GOAL_X
        goal = past_line & (xp.abs(by) <= self.goal_half_width)
        ball_back = (vel[:, 0] < 0) & (arrays.vector_norm(xp, vel, axis=1) > 1)
        both_down = xp.all(self.fallen_games(), axis=1)
        foul = xp.abs(GOAL_X - keeper[:, 0]) > 2.5

        com_x = self._views[KICKER]["torso_com"][:, 0]
        move = xp.zeros((self.num_games, 2), dtype=self.dtype, device=self.device)
        move[:, KICKER] = (0.25 * (com_x - self._kicker_com_x) / self.physics.models[0].opt.timestep
                           - self._control_cost(actions[KICKER]) - self._contact_cost(KICKER)
                           + self._standing_bonus(kicker[:, 2] >= 1.0)
                           - xp.hypot(kicker[:, 0] - bx, kicker[:, 1] - by))
        keeper_home = (keeper[:, 0] <= GOAL_X + 0.05) & (xp.abs(keeper[:, 1]) <= self.goal_half_width)
        move[:, KEEPER] = (-self._control_cost(actions[KEEPER]) - self._contact_cost(KEEPER)
                           + self._standing_bonus((keeper[:, 2] >= 1.0) & keeper_home))

        saved = ~goal & (self.time_up_games | past_line | ball_back | both_down)
        fouled = ~goal & ~saved & foul
        playing = ~(goal | saved | fouled)
        remaining = xp.zeros((self.num_games, 2), dtype=self.dtype, device=self.device)
        remaining[goal] = self.asarray((self.GOAL_REWARD, -self.GOAL_REWARD))
        remaining[saved, KICKER] = -self.GOAL_REWARD
        remaining[saved, KEEPER] = (self.GOAL_REWARD * (1.0 + 0.5 * self.asarray(self.keeper_touched_ball_games)
                                                        + 0.5 * self.asarray(keeper[:, 2] > 0.8)))[saved]
        remaining[fouled, KEEPER] = -self.GOAL_REWARD
        winner = xp.where(goal, KICKER, xp.where(saved, KEEPER, -1))
        ended = goal | fouled | (saved & (past_line | ball_back | both_down))
        gap = xp.abs(bx - GOAL_X)
        move[playing, KICKER] -= gap[playing]
        move[playing, KEEPER] += gap[playing]
        info = {"goal": goal, "ball_out": past_line & ~goal, "ball_back": ball_back, "both_down": both_down,
                "keeper_foul": fouled, "keeper_touched_ball": arrays.copy(self.keeper_touched_ball_games)}
        return remaining, move, ended, winner, info
