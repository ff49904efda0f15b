"""``opspace/Vacuum-v0``: vacuum a floor area, steering the nozzle in the floor plane and choosing
the force that presses it on the floor."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from opspace.compliance.coverage import CoverageGrid
from opspace.envs._base import SessionEnv, box
from opspace.scenarios.vacuum import ACTIVE_N, AREA, VacuumSession

MAX_STEP = 0.02  # m: largest nozzle target displacement per policy step (per axis)
PUSH_RANGE = (5.0, 40.0)  # N: the desired normal force
MARGIN = 0.1  # m: the nozzle target stays within the area grown by this margin
COVERED = 0.95  # the episode ends once this fraction of the area is covered
FORCE_COST = 0.01  # reward per N of normal-force error


class PolicyWork:
    """The nozzle's behaviour under a policy (stands in for the scenario's path follower,
    :class:`~opspace.compliance.behaviors.SurfaceWork`, with its ``phase``/``target``/``update``):
    each servo period it sets the force task's motion target — planar position ``xy`` moving at
    constant speed from ``xy_from`` to ``xy_to`` over the policy step of ``T`` s starting at
    ``t0``, the height ``n_hover`` until the first contact (the force task then approaches the
    floor itself and force-controls the normal in contact), orientation ``R`` held."""

    def __init__(self, task, xy, R, n_hover: float, T: float, dt: float):
        self.task, self.R, self.n_hover, self.T, self.dt = task, R, float(n_hover), T, dt
        self.xy_from, self.xy_to = xy.copy(), xy.copy()
        self.t = self.t0 = 0.0
        self.phase, self.clock = "approach", 0.0
        self.target = np.zeros(3)

    def move(self, dxy, lo, hi) -> None:
        self.xy_from, self.xy_to = self.xy_to, np.clip(self.xy_to + dxy, lo, hi)
        self.t0 = self.t

    def update(self) -> None:
        task = self.task
        if task.state == "contact":
            self.phase = "work"
        s = min((self.t - self.t0) / self.T, 1.0)
        v = (self.xy_to - self.xy_from) / self.T if s < 1.0 else np.zeros(2)
        xy = self.xy_from + s * (self.xy_to - self.xy_from)
        n = self.n_hover if self.phase == "approach" else float(task.x[2])
        self.target[:] = (xy[0], xy[1], n)
        task.set_target(self.target, self.R, (v[0], v[1], 0.0), None, (0.0, 0.0, 0.0))
        self.t += self.dt


class VacuumEnv(SessionEnv):
    """Vacuum the 2 m × 1.5 m floor area of the ``vacuum`` scenario
    (:class:`~opspace.scenarios.vacuum.VacuumSession`): a Stanford platform with a vacuum wand on
    its wrist force/torque sensor; a unified motion/force task at the nozzle, F = Λ Ω F*_motion
    + Ω̄ F*_force + μ + p (force along the floor normal once in contact, motion in the five other
    directions), the base moved only by the posture behaviour in the null space. The episode
    starts with the sensor tare and the force task's own approach to the floor.

    **Action** ``Box([-0.02, -0.02, 5], [0.02, 0.02, 40])``: the nozzle target's displacement in
    the floor plane (m, world x, y; clipped to ±``MAX_STEP`` per step and to the area grown by
    ``MARGIN``), and the desired normal force (N, applied once in contact).

    **Observation** (``Dict``): ``q``, ``v``; ``task_error`` (3, m) = target − nozzle (the
    height is force-controlled in contact); ``tip_pos`` (3, m); ``wrench`` (6, N, N·m): the wrist
    sensor; ``normal_force`` (1, N): the plant's floor contact force; ``in_contact`` (1): 1 when
    the force task is in contact; ``coverage`` (1): fraction of the area cleaned.

    **Reward** per policy step: 100 × the newly cleaned area (m²; the nozzle footprint where the
    plant's contact force exceeds 2 N, on a 1 cm grid) − ``FORCE_COST`` × |f_n − f_d| (N) while
    in contact. **Termination**: coverage ≥ ``COVERED``; **truncation** after ``duration`` s
    (default 20 s).
    """

    def __init__(self, *, policy_hz: float = 20.0, duration: float = 20.0,
                 render_mode: str | None = None, width: int = 480, height: int = 360):
        super().__init__(policy_hz=policy_hz, duration=duration, render_mode=render_mode,
                         width=width, height=height)
        self.action_space = gym.spaces.Box(np.array([-MAX_STEP, -MAX_STEP, PUSH_RANGE[0]]),
                                           np.array([MAX_STEP, MAX_STEP, PUSH_RANGE[1]]),
                                           dtype=np.float64)
        model = VacuumSession(0, 0.01).sc.model
        self.observation_space = gym.spaces.Dict(
            {**self.joint_spaces(model), "task_error": box(3), "tip_pos": box(3),
             "wrench": box(6), "normal_force": box(1), "in_contact": box(1, 0.0, 1.0),
             "coverage": box(1, 0.0, 1.0)})
        x0, y0, lx, ly = AREA
        self.lo = np.array([x0 - MARGIN, y0 - MARGIN])
        self.hi = np.array([x0 + lx + MARGIN, y0 + ly + MARGIN])

    def make_session(self, seed: int):
        s = VacuumSession(seed, self.duration)
        x0, R0 = s.sc.model.frame_pose(s.port.q(), s.sc.tool.tip_site)
        s.behaviour = self.work = PolicyWork(s.task, x0[:2], R0, x0[2], 1.0 / self.policy_hz,
                                             s.dt)
        self.grid = CoverageGrid(AREA, cell=0.01)
        self.covered = 0.0
        return s

    def _apply(self, action):
        self.work.move(action[:2], self.lo, self.hi)
        self.s.task.set_push(float(action[2]))

    def _substep(self, k: int) -> None:
        last = self.s.last
        if k % 5 == 0 and last["fn_plant"] > ACTIVE_N:
            (x, y, _), (hd, hw) = last["tip_pos"], self.s.half
            self.grid.mark(x, y, last["tip_yaw"], hd, hw)

    def _obs(self):
        s = self.s
        tip = s.plant.data.site_xpos[s.site].copy()
        return {**self.joint_obs(), "task_error": self.work.target - tip, "tip_pos": tip,
                "wrench": self.wrench(),
                "normal_force": np.array([s.friction.last_normal], float),
                "in_contact": np.array([float(s.task.in_contact)]),
                "coverage": np.array([self.grid.coverage])}

    def _reward(self):
        area = self.grid.coverage * AREA[2] * AREA[3]
        gained, self.covered = area - self.covered, area
        task = self.s.task
        err = abs(self.s.friction.last_normal - task.push) if task.in_contact else 0.0
        return 100.0 * gained - FORCE_COST * err, self.grid.coverage >= COVERED

    def _info(self):
        return {**super()._info(), "coverage": self.grid.coverage, "state": self.s.task.state}
