"""What every opspace environment shares: the policy-rate loop over a scenario session, the
observation boxes, the wrist wrench and ``rgb_array`` rendering.

A policy step is ``n_substeps = round(1 / (policy_hz · dt))`` servo steps of the session (1 kHz
whole-body control with the posture behaviours in the null space); the episode is truncated
when the session's ``steps`` servo periods have run.
"""

from __future__ import annotations

import math

import gymnasium as gym
import mujoco
import numpy as np

from opspace.errors import ConfigError, StateError


def box(n: int, low: float = -np.inf, high: float = np.inf) -> gym.spaces.Box:
    """A float64 Box of ``n`` values in [low, high]."""
    return gym.spaces.Box(low, high, (n,), np.float64)


class SessionEnv(gym.Env):
    """Base of the opspace environments: subclasses build ``self.s`` (a scenario session with
    ``plant``, ``port``, ``dt``, ``steps``) in :meth:`make_session`, apply an action in
    :meth:`_apply`, and define :meth:`_obs`, :meth:`_reward`.

    ``policy_hz`` (Hz, default 20): policy steps per simulated second; ``duration`` (s): the
    episode length (truncation).  ``render_mode="rgb_array"``: :meth:`render` returns the
    (height, width, 3) uint8 image of the plant drawn by MuJoCo's offscreen renderer
    (importing ``opspace`` sets ``MUJOCO_GL=egl`` if unset: no display needed).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, *, policy_hz: float = 20.0, duration: float, render_mode: str | None = None,
                 width: int = 480, height: int = 360):
        if not (isinstance(policy_hz, (int, float)) and math.isfinite(policy_hz)
                and 0 < policy_hz <= 1000):
            raise ConfigError(f"policy_hz must be in (0, 1000] Hz, got {policy_hz!r}")
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ConfigError(f"duration must be a positive number of seconds, got {duration!r}")
        if render_mode not in (None, "rgb_array"):
            raise ConfigError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.policy_hz, self.duration, self.render_mode = float(policy_hz), float(duration), render_mode
        self.width, self.height = int(width), int(height)
        self.metadata = {**self.metadata, "render_fps": int(round(policy_hz))}
        self.s = None
        self._renderer = self._camera = None

    # -- what subclasses define ---------------------------------------------------------------
    def make_session(self, seed: int):
        raise NotImplementedError

    def _apply(self, action: np.ndarray) -> None:
        raise NotImplementedError

    def _obs(self) -> dict:
        raise NotImplementedError

    def _reward(self) -> tuple[float, bool]:
        """(reward, terminated) after a policy step."""
        raise NotImplementedError

    def _substep(self, k: int) -> None:  # noqa: B027 - optional hook, after each servo step
        pass

    # -- the loop ------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # the session's seed (sensor noise, goals) comes from the env's generator: same seed,
        # same episode; reset() without a seed continues the generator's stream
        self.s = self.make_session(int(self.np_random.integers(2 ** 31 - 1)))
        self.n_substeps = max(1, int(round(1.0 / (self.policy_hz * self.s.dt))))
        self.servo_steps = 0
        self._close_renderer()
        return self._obs(), {}

    def step(self, action):
        if self.s is None:
            raise StateError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self.action_space.shape or not np.all(np.isfinite(a)):
            raise ConfigError(f"action must be {self.action_space.shape} finite numbers, got {action!r}")
        self._apply(np.clip(a, self.action_space.low, self.action_space.high))
        step = self.s.step
        for k in range(self.n_substeps):
            step()
            self._substep(k)
        self.servo_steps += self.n_substeps
        if not np.all(np.isfinite(self.s.plant.data.qpos)):
            raise StateError("the plant state became non-finite")
        reward, terminated = self._reward()
        truncated = self.servo_steps >= self.s.steps and not terminated
        return self._obs(), float(reward), bool(terminated), bool(truncated), self._info()

    def _info(self) -> dict:
        return {"time": self.s.plant.time, "servo_steps": self.servo_steps}

    def wrench(self) -> np.ndarray:
        """The plant's wrist force/torque reading [f; τ] (N, N·m; sensor frame, tool weight in)."""
        port = self.s.port
        return np.concatenate([port.sensor("ft_force"), port.sensor("ft_torque")])

    def joint_obs(self) -> dict:
        return {"q": self.s.port.q().astype(np.float64), "v": self.s.port.v().astype(np.float64)}

    def joint_spaces(self, model) -> dict:
        return {"q": box(model.nq), "v": box(model.nv)}

    # -- rendering -------------------------------------------------------------------------------
    def render(self):
        if self.render_mode != "rgb_array" or self.s is None:
            return None
        from opspace.report import video

        plant = self.s.plant
        if self._renderer is None:
            w, h = video.even_size(self.width, self.height)
            vis = plant.model.vis.global_
            vis.offwidth, vis.offheight = max(int(vis.offwidth), w), max(int(vis.offheight), h)
            self._camera = video.resolve_camera(plant.model, None, None, w / h)
            video.ensure_headless_context()
            self._renderer = mujoco.Renderer(plant.model, height=h, width=w)
        self._renderer.update_scene(plant.data, camera=self._camera)
        return self._renderer.render().copy()

    def _close_renderer(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def close(self) -> None:
        self._close_renderer()
