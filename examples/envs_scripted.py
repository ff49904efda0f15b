"""Scripted policies: Reach moves the effector target toward the goal; Vacuum steers the nozzle
along the scenario's back-and-forth lanes, pushing with 20 N (both save a frame in runs/); Avoid shifts
the base off its plan to pass behind the crossing platform.

    MUJOCO_GL=egl .venv/bin/python examples/envs_scripted.py
"""

from pathlib import Path

import gymnasium as gym
import imageio.v3 as iio
import numpy as np

import opspace.envs  # noqa: F401 - registers the environments
from opspace.envs import reach

out = Path("runs")
out.mkdir(exist_ok=True)

env = gym.make("opspace/Reach-v0", render_mode="rgb_array")
obs, _ = env.reset(seed=1)
done = False
while not done:  # the target steps toward the goal, at most 5 cm per policy step
    action = np.clip(obs["target_goal"], -reach.MAX_STEP, reach.MAX_STEP)
    obs, reward, terminated, truncated, info = env.step(action)
    done = terminated or truncated
print(f"Reach: {'success' if terminated else 'timeout'} after {info['time']:.2f} s, "
      f"effector {1e3 * info['distance']:.1f} mm from the goal")
iio.imwrite(out / "env_reach.png", env.render())

env = gym.make("opspace/Vacuum-v0", duration=60.0, render_mode="rgb_array")
obs, _ = env.reset(seed=1)
lanes, k, done = env.unwrapped.s.points, 0, False  # the scenario's lane way points (m)
while not done:
    to_go = lanes[k] - env.unwrapped.work.xy_to
    if np.linalg.norm(to_go) < 1e-3 and obs["in_contact"][0]:
        k = min(k + 1, len(lanes) - 1)  # next way point once the target reached this one
    step = np.clip(to_go, -0.015, 0.015) if obs["in_contact"][0] else np.zeros(2)
    obs, reward, terminated, truncated, info = env.step([*step, 20.0])
    done = terminated or truncated
print(f"Vacuum: {100 * info['coverage']:.1f} % of the floor cleaned in {info['time']:.1f} s, "
      f"normal force {obs['normal_force'][0]:.1f} N (desired 20 N)")
iio.imwrite(out / "env_vacuum.png", env.render())

env = gym.make("opspace/Avoid-v0")  # zero actions (the plan alone) collide with platform 2
obs, _ = env.reset(seed=0)
side, done = 0.0, False
while not done:  # once platform 2 is near, shift the base 1.2 m to pass behind it, then return
    rel = obs["obstacle"]
    if side == 0.0 and np.all(np.abs(rel) < 2.0):
        side = np.sign(rel[1]) or -1.0
    want = side * 1.2 if rel[0] > -0.8 else 0.0
    obs, reward, terminated, truncated, info = env.step(
        [0.0, np.clip(want - obs["offset"][1], -0.05, 0.05)])
    done = terminated or truncated
print(f"Avoid: {'success' if info['success'] else 'failure'} at {info['time']:.1f} s, "
      f"contact {info['contact']}")
