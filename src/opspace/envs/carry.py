"""``opspace/Carry-v0``: lead a load that two platforms carry, the way a person leads it by its
handle, to a goal on the floor."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import mujoco
import numpy as np

from opspace import robots
from opspace.cooperation.mission import Mission
from opspace.cooperation.runner import T_GRASP
from opspace.cooperation.scene import object_state
from opspace.envs._base import SessionEnv, box
from opspace.scenarios import guided
from opspace.scenarios._run import RunConfig

MAX_STEP = 0.0125  # m: largest displacement of the handle target per policy step (0.25 m/s at 20 Hz)
MAX_LEAD = 1.5  # m: the handle target stays within this distance of its start (per axis)
GOAL_DIST = (0.5, 0.9)  # m: how far the goal is from the load's start, sampled from the seed
GOAL_TOL = 0.1  # m: success once the load's centre is this close to the goal (and slow)
FORCE_COST = 0.002  # reward per N of the person's force (the lead's effort)


class PolicyIntention:
    """Where the person wants the handle (the :class:`~opspace.cooperation.human.SimulatedPerson`
    's ``intention``), set by the policy: each policy step of ``T`` s moves it at constant speed
    from ``x_from`` to ``x_to`` (m, world), from the plant time ``t0``."""

    def __init__(self, x0, T: float):
        self.x_from, self.x_to = np.array(x0, float), np.array(x0, float)
        self.T, self.t0 = float(T), 0.0
        self.zero = np.zeros(6)

    def move(self, d, lo, hi, t: float) -> None:
        self.x_from, self.x_to = self.x_to, np.clip(self.x_to + d, lo, hi)
        self.t0 = t

    def sample(self, t: float):
        """(x (3,) m, None, twist (6,) [m/s; rad/s], None) at plant time ``t``."""
        s = min(max((t - self.t0) / self.T, 0.0), 1.0)
        twist = self.zero.copy()
        if s < 1.0:
            twist[:3] = (self.x_to - self.x_from) / self.T
        return self.x_from + s * (self.x_to - self.x_from), None, twist, None


class CarryEnv(SessionEnv):
    """Lead the table top that two Stanford platforms carry (the ``guided`` scenario's team,
    :class:`~opspace.cooperation.runner.TeamSession`): the platforms grasp the 8 kg load at
    0.2 s, take up its weight, lift it 6 cm and render an admittance to the force at its handle; each robot
    servoes the load through its own grasp at 1 kHz (decentralized, 100 Hz / 10 ms messages),
    the virtual linkage holding a 20 N squeeze. An episode starts once the team holds the load's
weight (0.7 s of simulation in :meth:`reset`). The policy is the person at the handle: it moves
    where the person wants the handle to be, and the person pulls it there like a spring-damper
    (150 N/m, 30 N·s/m, at most 60 N, horizontal). The goal is ``GOAL_DIST`` m away in a random
    direction (from the reset seed).

    **Action** ``Box(-0.0125, 0.0125, (2,))`` (m): the displacement of the person's handle target
    (world x, y), clipped per axis to ``MAX_STEP`` per step and to ±``MAX_LEAD`` from its start.

    **Observation** (``Dict``): ``q``, ``v`` (2 × 9: both platforms); ``object_pos`` (3, m),
    ``object_quat`` (4, w x y z), ``object_vel`` (6, m/s, rad/s): the load's pose and twist;
    ``goal_error`` (2, m) = goal − load centre; ``handle_error`` (2, m) = handle target − handle;
    ``human_force`` (3, N): the person's force on the handle; ``tension`` (1, N): the internal
    force between the grasps (negative: squeeze); ``wrench`` (2 × 6, N, N·m): both wrist sensors.

    **Reward** per step: 10 × the load's progress towards the goal (m) − ``FORCE_COST`` × ‖F_h‖
    (N). **Termination**: a grasp let go (failure) or the load within ``GOAL_TOL`` of the goal,
    slower than 0.05 m/s (success, ``info["success"]``); **truncation** after ``duration`` s
    (default 12 s).
    """

    def __init__(self, *, policy_hz: float = 20.0, duration: float = 12.0,
                 render_mode: str | None = None, width: int = 480, height: int = 360):
        super().__init__(policy_hz=policy_hz, duration=duration, render_mode=render_mode,
                         width=width, height=height)
        self.action_space = box(2, -MAX_STEP, MAX_STEP)
        nq, nv = robots.stanford_platform().nq, robots.stanford_platform().nv
        self.observation_space = gym.spaces.Dict(
            {"q": box(2 * nq), "v": box(2 * nv), "object_pos": box(3),
             "object_quat": box(4, -1.0, 1.0), "object_vel": box(6), "goal_error": box(2),
             "handle_error": box(2), "human_force": box(3), "tension": box(1),
             "wrench": box(12)})

    def make_session(self, seed: int):
        if self.s is not None:
            self.s.close()
        rng = np.random.default_rng(seed)
        # the episode starts once the team holds the load's weight (grasp, then the weight ramp);
        # the team lifts it 6 cm in the episode's first 1.3 s
        t_ready = T_GRASP + Mission.ramp_time
        s = guided.session(RunConfig(out=Path("."), seed=seed, duration=t_ready + self.duration,
                                     progress=False, video=False))
        scene = s.scene
        self.warm = int(round(t_ready / s.dt))
        for _ in range(self.warm):
            s.step()
        h0 = s.person.handle_state()[0]
        self.intention = PolicyIntention(h0, 1.0 / self.policy_hz)
        s.person.intention, s.person.start = self.intention, 0.0
        self.lo, self.hi = h0 - [MAX_LEAD, MAX_LEAD, 0.0], h0 + [MAX_LEAD, MAX_LEAD, 0.0]
        phi, r = rng.uniform(-np.pi, np.pi), rng.uniform(*GOAL_DIST)
        self.goal = scene.object_pos[:2] + r * np.array([np.cos(phi), np.sin(phi)])
        self.dist = float(np.linalg.norm(self.goal - scene.object_pos[:2]))
        return s

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = super().reset(seed=seed, options=options)
        self.servo_steps = self.warm  # the session's steps so far: truncation after `duration`
        return obs, info

    def _apply(self, action):
        self.intention.move(np.r_[action, 0.0], self.lo, self.hi, self.s.plant.time)

    def object(self):
        """The load's position (3,), rotation (3 × 3), twist (6,) (plant state)."""
        return object_state(self.s.plant)

    def joint_obs(self) -> dict:
        ports = self.s.ports
        return {"q": np.concatenate([p.q() for p in ports]),
                "v": np.concatenate([p.v() for p in ports])}

    def _obs(self):
        s = self.s
        x, R, tw = self.object()
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, R.reshape(-1))
        last = s.last
        handle = s.person.handle_state()[0]
        wrench = np.concatenate([np.concatenate(s.grip.readings(k)) for k in range(s.n)])
        return {**self.joint_obs(), "object_pos": x, "object_quat": quat, "object_vel": tw,
                "goal_error": self.goal - x[:2],
                "handle_error": (self.intention.x_to - handle)[:2],
                "human_force": np.asarray(last.get("human_force", np.zeros(3)), float),
                "tension": np.atleast_1d(np.asarray(last.get("tension", [0.0]), float))[:1],
                "wrench": wrench}

    def success(self) -> bool:
        x, _, tw = self.object()
        return (self.s.released_at is None and float(np.linalg.norm(self.goal - x[:2])) < GOAL_TOL
                and float(np.linalg.norm(tw[:3])) < 0.05)

    def _reward(self):
        x = self.object()[0]
        d = float(np.linalg.norm(self.goal - x[:2]))
        progress, self.dist = self.dist - d, d
        force = float(np.linalg.norm(self.s.last.get("human_force", np.zeros(3))))
        r = 10.0 * progress - FORCE_COST * force
        return r, self.s.released_at is not None or self.success()

    def _info(self):
        return {**super()._info(), "success": self.success(),
                "released": self.s.released_at is not None,
                "distance": float(np.linalg.norm(self.goal - self.object()[0][:2]))}

    def close(self) -> None:
        if self.s is not None:
            self.s.close()
        super().close()
