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

from torchrl_ere.games.base import CompetitiveGame
from torchrl_ere.games.scene import GOAL_X, AgentPlacement, build_scene

KICKER, KEEPER = 0, 1
BALL_CODE = 4  # contact code of the ball (agents are 1 and 2)


class KickAndDefend(CompetitiveGame):
    """Kicker (agent0) against goalkeeper (agent1) with a ball; observations 384, actions 17."""

    name = "KickAndDefend"
    roles = ("kicker", "goalkeeper")
    default_adversary = KEEPER
    goal_half_width = 3.0
    agent_x = ((-3.5, -0.5), (1.6, 3.5))
    agent_y = (-2.0, 2.0)
    ball_x, ball_y, ball_z = (-2.0, 1.0), (-4.0, 4.0), 0.35
    camera = {"lookat": (1.0, 0.0, 0.5), "distance": 10.0, "azimuth": 90.0, "elevation": -30.0}

    def __init__(self, *, seed: int | None = None):
        super().__init__(seed=seed)
        ball = self.model.joint("ball")
        self._ball_qpos = self.data.qpos[ball.qposadr[0]:ball.qposadr[0] + 3]
        self._ball_qvel = self.data.qvel[ball.dofadr[0]:ball.dofadr[0] + 3]
        self._contact_code[self.model.geom("ball").id] = BALL_CODE
        self.keeper_touched_ball = False

    def _build_scene(self) -> mujoco.MjSpec:
        return build_scene("pitch", (AgentPlacement("humanoid", (-3.0, 0.0, 1.5), 0.0),
                                     AgentPlacement("humanoid", (3.0, 0.0, 1.5), 180.0)))

    def _layout(self, agent: int) -> list[tuple[str, int]]:
        return [("qpos", self._sizes(agent)[0] - 2), *self._humanoid_layout(agent),
                ("other_qpos", self._sizes(1 - agent)[0]), ("ball_relxy", 2), ("ball_z", 1), ("ball_goal", 3)]

    def _observe(self, agent: int) -> list[np.ndarray]:
        own, other = self._views[agent], self._views[1 - agent]
        xy, ball = own["qpos"][:2], self._ball_qpos
        other_qpos = other["qpos"].copy()
        other_qpos[:2] -= xy
        ball_goal = np.array([GOAL_X - ball[0], self.goal_half_width - ball[1], -self.goal_half_width - ball[1]])
        return [own["qpos"][2:], *self._humanoid_observe(agent), other_qpos, ball[:2] - xy, ball[2:3], ball_goal]

    def _place(self, qpos: np.ndarray, qvel: np.ndarray) -> None:
        rng = self._rng
        for agent, x_range in zip(self.agents, self.agent_x):
            qpos[agent.qpos.start] = rng.uniform(*x_range)
            qpos[agent.qpos.start + 1] = rng.uniform(*self.agent_y)
        ball = self.model.joint("ball")
        q, v = ball.qposadr[0], ball.dofadr[0]
        qpos[q:q + 3] = rng.uniform(*self.ball_x), rng.uniform(*self.ball_y), self.ball_z
        if qvel[v] < 0:
            qvel[v:v + 3] = 0.1
        self.keeper_touched_ball = False

    def _before_step(self) -> None:
        self._kicker_com_x = float(self._views[KICKER]["torso_com"][0])

    def _keeper_touches_ball(self) -> bool:
        return bool((self._penetrating_products() == BALL_CODE * (KEEPER + 1)).any())

    def fallen(self) -> np.ndarray:
        """The "both down" heights: kicker torso below 0.8, keeper at or below 0.5."""
        kicker, keeper = self._views[KICKER]["qpos"], self._views[KEEPER]["qpos"]
        return np.array([kicker[2] < 0.8, keeper[2] <= 0.5])

    def _judge(self, actions: list[np.ndarray]):
        self.keeper_touched_ball = self.keeper_touched_ball or self._keeper_touches_ball()
        kicker, keeper = self._views[KICKER]["qpos"], self._views[KEEPER]["qpos"]
        bx, by = self._ball_qpos[0], self._ball_qpos[1]
        vel = self._ball_qvel
        past_line = bx > GOAL_X
        goal = past_line and abs(by) <= self.goal_half_width
        ball_back = vel[0] < 0 and float(np.linalg.norm(vel)) > 1
        both_down = bool(self.fallen().all())
        foul = abs(GOAL_X - keeper[0]) > 2.5

        com_x = float(self._views[KICKER]["torso_com"][0])
        move = np.zeros(2)
        move[KICKER] = (0.25 * (com_x - self._kicker_com_x) / self.model.opt.timestep
                        - self._control_cost(actions[KICKER]) - self._contact_cost(KICKER)
                        + (5.0 if kicker[2] >= 1.0 else -5.0) - float(np.hypot(kicker[0] - bx, kicker[1] - by)))
        keeper_home = keeper[0] <= GOAL_X + 0.05 and abs(keeper[1]) <= self.goal_half_width
        move[KEEPER] = (-self._control_cost(actions[KEEPER]) - self._contact_cost(KEEPER)
                        + (5.0 if keeper[2] >= 1.0 and keeper_home else -5.0))

        remaining = np.zeros(2)
        winner, ended, fouled = -1, True, False
        if goal:
            remaining[KICKER], remaining[KEEPER] = self.GOAL_REWARD, -self.GOAL_REWARD
            winner = KICKER
        elif self.time_up or past_line or ball_back or both_down:
            remaining[KICKER] = -self.GOAL_REWARD
            remaining[KEEPER] = self.GOAL_REWARD * (1.0 + 0.5 * self.keeper_touched_ball + 0.5 * (keeper[2] > 0.8))
            winner = KEEPER
            ended = bool(past_line or ball_back or both_down)
        elif foul:
            remaining[KEEPER] = -self.GOAL_REWARD
            fouled = True
        else:
            ended = False
            move[KICKER] -= abs(bx - GOAL_X)
            move[KEEPER] += abs(bx - GOAL_X)
        info = {"goal": bool(goal), "ball_out": bool(past_line and not goal), "ball_back": bool(ball_back),
                "both_down": bool(both_down), "keeper_foul": fouled,
                "keeper_touched_ball": self.keeper_touched_ball}
        return remaining, move, ended, winner, info
