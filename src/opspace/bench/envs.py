"""Environment steps per second of :mod:`opspace.envs`, in this thread's CPU time.

For each environment: policy steps per second (``env.step``: ``n_substeps`` servo steps of the
session + observation + reward), the servo steps per second that makes, and as the baseline
the bare session's servo steps per second (``session.step()`` in a loop, the same scenario,
measured in the same run) — their ratio is the environment's overhead.
"""

from __future__ import annotations

import time

import numpy as np


def env_rate(env_id: str, policy_steps: int = 40, **kwargs) -> dict:
    """Time ``policy_steps`` steps of ``env_id`` (zero action; Vacuum: a constant 20 N push)
    after a reset, and as many servo steps of a fresh session alone."""
    import gymnasium as gym

    import opspace.envs  # noqa: F401 - registers

    env = gym.make(env_id, duration=1e3, **kwargs).unwrapped
    env.reset(seed=0)
    a = np.zeros(env.action_space.shape)
    if env_id.endswith("Vacuum-v0"):
        a[2] = 20.0
    env.step(a)
    c0 = time.thread_time()
    for _ in range(policy_steps):
        env.step(a)
    env_s = (time.thread_time() - c0) / policy_steps
    n = env.n_substeps
    s = env.make_session(0)  # the bare session: its own servo loop, no env around it
    c0 = time.thread_time()
    for _ in range(policy_steps * n):
        s.step()
    servo_s = (time.thread_time() - c0) / (policy_steps * n)
    env.close()
    return {"policy_steps_per_s": 1.0 / env_s, "servo_steps_per_s": n / env_s,
            "substeps": n, "session_servo_steps_per_s": 1.0 / servo_s,
            "overhead_ratio": env_s / (n * servo_s),
            "realtime_factor": n * env.s.dt / env_s}


def suite(quick: bool = False) -> dict:
    steps = 10 if quick else 40
    return {env_id: env_rate(env_id, steps)
            for env_id in ("opspace/Reach-v0", "opspace/Vacuum-v0", "opspace/Avoid-v0",
                           "opspace/Carry-v0")}
