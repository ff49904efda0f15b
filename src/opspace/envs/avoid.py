"""``opspace/Avoid-v0``: drive the Stanford platform along its 5.2 m line while the second
platform crosses it, steering the base's reference away from the plan to keep clear."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from opspace import robots
from opspace.envs._base import SessionEnv, box
from opspace.scenarios.avoid import spec
from opspace.strips.scenario import AvoidanceSession

MAX_STEP = 0.05  # m: largest change of the base offset per policy step (per axis)
MAX_OFFSET = 1.2  # m: the offset from the plan stays within ±MAX_OFFSET per axis
GOAL_TOL = 0.05  # m: success once the base is this close to the goal (and at rest)
D_SAFE = 0.3  # m: clearance below which the reward is penalised
CROSSING_X = (-0.5, 1.5)  # m: where platform 2 crosses the line, sampled from the reset seed
T_CROSS = (7.0, 10.0)  # s: when (platform 1 passes x = 0.6 m at about 7 s)


class PolicySession(AvoidanceSession):
    """The ``avoid`` scenario's session with the ``potential`` method's seam — the plan's base
    reference displaced by ``pf_offset`` (x, y, yaw; m, m, rad) — set by the policy instead of
    by the potential field."""

    def __init__(self, seed: int, duration: float):
        rng = np.random.default_rng(seed)
        sp = spec(seed, crossing_x=float(rng.uniform(*CROSSING_X)),
                  t_cross=float(rng.uniform(*T_CROSS)), duration=duration)
        super().__init__(sp, "potential", seed=seed, duration=duration, record=False)

    def _potential_field(self, q_ref) -> None:  # the policy sets pf_offset
        pass


class AvoidEnv(SessionEnv):
    """Keep clear of a crossing platform while driving to the goal (the ``avoid`` scenario).

    Platform 1 (holonomic base + PUMA 560) follows the straight plan from (−2.6, 0) to (2.6, 0)
    at 0.5 m/s; the whole-body controller (1 kHz) tracks the base reference as a task, with the
    arm posture and the obstacle potential in the null space. Platform 2 crosses the line at
    x ~ U(``CROSSING_X``) m, time ~ U(``T_CROSS``) s (from the reset seed), at 0.3 m/s.

    **Action** ``Box(-0.05, 0.05, (2,))`` (m): the change of the base reference's offset from
    the plan (world x, y), clipped per axis to ``MAX_STEP`` per step and the offset to
    ±``MAX_OFFSET``.

    **Observation** (``Dict``): ``q``, ``v``; ``task_error`` (2, m) = base reference − base;
    ``wrench`` (6, N, N·m): the wrist sensor; ``clearance`` (1, m): the smallest distance from
    platform 1's geoms to the obstacles' (the other platform, walls; capped); ``obstacle``
    (2, m): platform 2's base − platform 1's; ``goal_error`` (2, m); ``offset`` (2, m).

    **Reward** per step: 10 × the progress towards the goal (m) − 10 × max(0, ``D_SAFE`` −
    clearance) (m). **Termination**: a contact with an obstacle (failure) or the base at rest
    within ``GOAL_TOL`` (5 cm) of the goal (success, ``info["success"]``); **truncation** after
    ``duration`` s (default 18 s).
    """

    def __init__(self, *, policy_hz: float = 20.0, duration: float = 18.0,
                 render_mode: str | None = None, width: int = 480, height: int = 360):
        super().__init__(policy_hz=policy_hz, duration=duration, render_mode=render_mode,
                         width=width, height=height)
        self.action_space = box(2, -MAX_STEP, MAX_STEP)
        self.observation_space = gym.spaces.Dict(
            {**self.joint_spaces(robots.stanford_platform()), "task_error": box(2), "wrench": box(6),
             "clearance": box(1), "obstacle": box(2), "goal_error": box(2),
             "offset": box(2, -MAX_OFFSET, MAX_OFFSET)})

    def make_session(self, seed: int):
        s = PolicySession(seed, self.duration)
        self.goal = np.asarray(s.spec.goal[:2], float)
        self.dist = float(np.linalg.norm(self.goal - s.port.q()[:2]))
        self.contact = False
        return s

    def _apply(self, action):
        off = self.s.pf_offset
        off[:2] = np.clip(off[:2] + action, -MAX_OFFSET, MAX_OFFSET)

    def _substep(self, k: int) -> None:
        if k % 5 == 0 and not self.contact:
            self.contact = self.s.monitor.contacts(self.s.plant.data) > 0

    def _obs(self):
        s = self.s
        q = s.port.q()
        ref = s.last["ref_xy"] if s.last else q[:2]  # the plan's reference + the offset
        return {**self.joint_obs(), "task_error": np.asarray(ref - q[:2], float),
                "wrench": self.wrench(), "clearance": np.array([float(s.clear_now)]),
                "obstacle": s.port2.q()[:2] - q[:2], "goal_error": self.goal - q[:2],
                "offset": s.pf_offset[:2].copy()}

    def success(self) -> bool:
        """At the goal (within ``GOAL_TOL``), nearly at rest (< 0.05 m/s), no contact so far."""
        port = self.s.port
        return (not self.contact and float(np.linalg.norm(self.goal - port.q()[:2])) < GOAL_TOL
                and float(np.linalg.norm(port.v()[:2])) < 0.05)

    def _reward(self):
        d = float(np.linalg.norm(self.goal - self.s.port.q()[:2]))
        progress, self.dist = self.dist - d, d
        r = 10.0 * progress - 10.0 * max(0.0, D_SAFE - float(self.s.clear_now))
        return r, self.contact or self.success()

    def _info(self):
        return {**super()._info(), "success": self.success(), "contact": self.contact,
                "clearance": float(self.s.clear_now)}
