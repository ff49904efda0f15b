"""A random policy on opspace/Vacuum-v0 and opspace/Reach-v0: the environment loop, nothing else.

    MUJOCO_GL=egl .venv/bin/python examples/envs_random.py
"""

import gymnasium as gym

import opspace.envs  # noqa: F401 - registers opspace/Reach-v0, opspace/Vacuum-v0

for env_id in ("opspace/Reach-v0", "opspace/Vacuum-v0"):
    env = gym.make(env_id, duration=2.0)  # 2 s of simulated time: 40 policy steps at 20 Hz
    obs, info = env.reset(seed=0)
    env.action_space.seed(0)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
        done = terminated or truncated
    print(f"{env_id}: {info['servo_steps']} servo steps, return {total:.3f}, "
          f"observation keys {sorted(obs)}")
    env.close()
