"""The Gymnasium environments: API conformance (gymnasium's own checker), seeded reproducibility,
async vectorisation, and a scripted policy that really reaches (the effector error, measured
from the plant's state by Pinocchio forward kinematics, shrinks below a threshold)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import opspace.envs  # noqa: F401 - registers the environments
from opspace.envs.reach import MAX_STEP, SUCCESS

IDS = list(opspace.envs.ENV_IDS)
SHORT = {"opspace/Reach-v0": dict(duration=1.0), "opspace/Vacuum-v0": dict(duration=1.0),
         "opspace/Avoid-v0": dict(duration=1.0)}


@pytest.mark.parametrize("env_id", IDS)
def test_check_env(env_id):
    env = gym.make(env_id, **SHORT[env_id], render_mode="rgb_array", width=64, height=48)
    check_env(env.unwrapped)  # its render check included
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_seeded_resets_reproduce(env_id):
    def rollout(seed):
        env = gym.make(env_id, **SHORT[env_id])
        env.action_space.seed(seed)
        obs, _ = env.reset(seed=seed)
        seq = [obs]
        for _ in range(4):
            seq.append(env.step(env.action_space.sample())[0])
        env.close()
        return seq

    a, b, c = rollout(3), rollout(3), rollout(4)
    for oa, ob in zip(a, b, strict=True):
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k], err_msg=k)
    # a different seed is a different episode (Reach: another goal; Vacuum: other sensor noise)
    assert any(not np.array_equal(a[-1][k], c[-1][k]) for k in a[-1])


def test_async_vector_env():
    envs = gym.make_vec("opspace/Reach-v0", num_envs=2, vectorization_mode="async", duration=1.0)
    try:
        obs, _ = envs.reset(seed=[0, 1])
        assert obs["q"].shape[0] == 2
        # seeds 0 and 1 give different goals: the goal errors differ between the sub-envs
        assert not np.allclose(obs["goal_error"][0], obs["goal_error"][1])
        for _ in range(3):
            obs, rew, term, trunc, _ = envs.step(np.zeros((2, 3)))
        assert np.all(np.isfinite(rew)) and rew.shape == (2,)
        # reward = −‖goal − effector‖: the goal_error observation gives it back independently
        np.testing.assert_allclose(rew, -np.linalg.norm(obs["goal_error"], axis=1), rtol=1e-9)
    finally:
        envs.close()


def test_scripted_policy_reaches_goal():
    """Move the target toward the goal: the effector ends within SUCCESS of it (error from the
    plant's joint state by forward kinematics, not from the env's reward)."""
    env = gym.make("opspace/Reach-v0", duration=6.0).unwrapped
    obs, _ = env.reset(seed=5)
    d0 = np.linalg.norm(obs["goal_error"])
    assert d0 > 0.3
    base0 = obs["q"][:2].copy()
    terminated = truncated = False
    while not (terminated or truncated):
        obs, r, terminated, truncated, info = env.step(
            np.clip(obs["target_goal"], -MAX_STEP, MAX_STEP))
    x = env.s.model.frame_pose(env.s.port.q(), "ee")[0]
    assert terminated and not truncated
    assert np.linalg.norm(env.goal - x) < SUCCESS
    # nothing commands the base: the posture behaviour in the null space moved it
    assert np.linalg.norm(env.s.port.q()[:2] - base0) > 0.1
    env.close()


def test_vacuum_presses_with_commanded_force():
    """A constant push command: once in contact the plant's floor force (MuJoCo contact forces)
    settles near the commanded force, and the cleaned area grows."""
    env = gym.make("opspace/Vacuum-v0", duration=4.0).unwrapped
    env.reset(seed=0)
    forces = []
    for _ in range(80):  # contact is made after ~2.2 s (sensor tare, then the approach)
        obs, r, term, trunc, info = env.step(np.array([0.01, 0.0, 15.0]))
        if obs["in_contact"][0]:
            forces.append(obs["normal_force"][0])
    assert len(forces) > 20
    assert abs(np.mean(forces[-10:]) - 15.0) < 1.5
    assert obs["coverage"][0] > 0.0


def test_render_rgb_array():
    env = gym.make("opspace/Reach-v0", duration=0.5, render_mode="rgb_array", width=64, height=48)
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
    assert img.std() > 0  # something drawn, not a blank frame
    env.close()


def test_bad_action_is_typed_error():
    from opspace.errors import ConfigError
    env = gym.make("opspace/Reach-v0", duration=0.5).unwrapped
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="action"):
        env.step(np.array([np.nan, 0.0, 0.0]))


def test_avoid_offset_moves_the_base():
    """A steady +y offset command: the offset saturates at MAX_OFFSET and the base, driven only
    through its reference by the whole-body controller, settles near the plan (y = 0) + offset."""
    from opspace.envs.avoid import MAX_OFFSET
    env = gym.make("opspace/Avoid-v0", duration=2.5).unwrapped
    obs, _ = env.reset(seed=0)
    assert abs(obs["q"][1]) < 1e-3
    for _ in range(40):
        obs, r, term, trunc, info = env.step(np.array([0.0, 0.05]))
    assert obs["offset"][1] == MAX_OFFSET
    assert abs(env.s.port.q()[1] - MAX_OFFSET) < 0.15
    assert not info["contact"]
