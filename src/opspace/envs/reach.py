"""``opspace/Reach-v0``: move the effector of the Stanford platform to a goal, beyond the arm's
reach, by displacing its operational-space target."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from opspace import robots
from opspace.envs._base import SessionEnv, box
from opspace.scenarios.reach import ReachSession

GOAL_LOW = np.array([0.3, -0.6, -0.25])  # goal − effector start (m), sampled uniformly
GOAL_HIGH = np.array([1.5, 0.6, 0.15])
MAX_STEP = 0.05  # m: largest target displacement per policy step (per axis)
SUCCESS = 0.03  # m: the episode ends once the effector is this close to the goal


class ReachEnv(SessionEnv):
    """Reach a goal with the effector of the 9-DOF Stanford platform (base + PUMA 560).

    The session is the ``reach`` scenario's (:class:`~opspace.scenarios.reach.ReachSession`):
    the effector task in operational space, F = Λ F* + μ + p, orientation held, the arm posture
    and base coordination in the dynamically consistent null space (the base follows through the
    posture; nothing commands it directly).

    **Action** ``Box(-0.05, 0.05, (3,))`` (m): a displacement of the effector's position target
    (world axes), clipped per axis to ``MAX_STEP``. Over the policy step the target moves along
    the straight segment at constant speed (velocity feed-forward Δx / T).

    **Observation** (``Dict``): ``q`` (nq, m / rad), ``v`` (nv, m/s / rad/s), ``task_error``
    (3, m) = target − effector, ``goal_error`` (3, m) = goal − effector, ``target_goal``
    (3, m) = goal − target, ``wrench`` (6, N, N·m): the wrist force/torque sensor.

    **Reward** −‖goal − effector‖ (m) per policy step. **Termination**: ‖goal − effector‖ <
    ``SUCCESS`` (3 cm); **truncation** after ``duration`` s (default 8 s, 160 steps at 20 Hz).
    Goals: the effector's start + U(``GOAL_LOW``, ``GOAL_HIGH``) (m), from the reset seed.
    """

    def __init__(self, *, policy_hz: float = 20.0, duration: float = 8.0,
                 render_mode: str | None = None, width: int = 480, height: int = 360):
        super().__init__(policy_hz=policy_hz, duration=duration, render_mode=render_mode,
                         width=width, height=height)
        self.action_space = box(3, -MAX_STEP, MAX_STEP)
        self.observation_space = gym.spaces.Dict(
            {**self.joint_spaces(robots.stanford_platform()), "task_error": box(3), "goal_error": box(3),
             "target_goal": box(3), "wrench": box(6)})

    def make_session(self, seed: int):
        rng = np.random.default_rng(seed)
        s = ReachSession(seed, self.duration, record=False, target=self._target)
        self.goal = s.x0 + rng.uniform(GOAL_LOW, GOAL_HIGH)
        self.x_from = self.x_to = s.x0.copy()
        self.t0, self.T = 0.0, 1.0 / self.policy_hz
        return s

    def _target(self, t: float):
        """Position, velocity, acceleration targets (m, m/s, m/s²) at plant time ``t``."""
        s = min(max((t - self.t0) / self.T, 0.0), 1.0)
        v = (self.x_to - self.x_from) / self.T if s < 1.0 else np.zeros(3)
        return self.x_from + s * (self.x_to - self.x_from), v, np.zeros(3)

    def _apply(self, action):
        self.x_from, self.x_to = self.x_to, self.x_to + action
        self.t0 = self.s.plant.time

    def effector(self) -> np.ndarray:
        """The effector's position (m, world)."""
        return self.s.model.frame_pose(self.s.port.q(), "ee")[0]

    def _obs(self):
        x = self.effector()
        return {**self.joint_obs(), "task_error": self.x_to - x, "goal_error": self.goal - x,
                "target_goal": self.goal - self.x_to, "wrench": self.wrench()}

    def _reward(self):
        d = float(np.linalg.norm(self.goal - self.effector()))
        return -d, d < SUCCESS

    def _info(self):
        return {**super()._info(), "distance": float(np.linalg.norm(self.goal - self.effector()))}
