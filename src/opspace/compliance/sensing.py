"""The wrist force/torque sensor as a real one reads: the plant's ideal reading plus an offset and
noise (plant side). The controller removes the offset by taring and filters the noise
(:class:`opspace.tasks.force.WristForceSensor`).
"""

from __future__ import annotations

import mujoco
import numpy as np

from opspace.errors import ConfigError, FrameNotFoundError
from opspace.sim.plant import RobotPort

#: A strain-gauge F/T sensor's typical zero offset after mounting (N, N·m) and noise (1σ per sample
#: at 1 kHz): of the order of an ATI Gamma's. Deterministic: drawn from the run's seed.
DEFAULT_BIAS_FORCE = (1.8, -1.1, 2.4)
DEFAULT_BIAS_TORQUE = (0.06, -0.04, 0.03)
DEFAULT_NOISE_FORCE = 0.25
DEFAULT_NOISE_TORQUE = 0.01


class FTSensorModel:
    """``read()`` → ``{"ft_force": (3,), "ft_torque": (3,)}`` in sensor axes, like the plant's
    sensors ``ft_force``/``ft_torque`` of ``port`` plus a constant offset and Gaussian noise
    (seeded: the same seed gives the same readings). The noise is drawn ``BLOCK`` readings at a
    time (one generator call instead of one per servo cycle; the same stream of numbers)."""

    BLOCK = 1024

    def __init__(self, port: RobotPort, *, seed: int = 0, bias_force=DEFAULT_BIAS_FORCE,
                 bias_torque=DEFAULT_BIAS_TORQUE, noise_force: float = DEFAULT_NOISE_FORCE,
                 noise_torque: float = DEFAULT_NOISE_TORQUE):
        if not (noise_force >= 0 and noise_torque >= 0):
            raise ConfigError("sensor noise must be ≥ 0")
        self.port = port
        self.bias = np.concatenate([np.asarray(bias_force, float), np.asarray(bias_torque, float)])
        if self.bias.shape != (6,) or not np.all(np.isfinite(self.bias)):
            raise ConfigError(f"sensor bias must be 3 + 3 finite numbers, got {self.bias}")
        self.noise = np.array([noise_force] * 3 + [noise_torque] * 3, float)
        self.rng = np.random.default_rng(seed)
        m = port.plant.model
        self._adr = []
        for n in ("ft_force", "ft_torque"):
            sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, port.prefix + n)
            if sid < 0 or int(m.sensor_dim[sid]) != 3:
                raise FrameNotFoundError(f"no 3-D sensor {port.prefix + n!r} in the scene")
            self._adr.append(int(m.sensor_adr[sid]))
        self._data = port.plant.data
        a, b = self._adr
        self._contiguous = b == a + 3  # [force; torque] one slice of sensordata
        # the reading's view (MuJoCo keeps sensordata in place), None when not one slice
        self._reading = self._data.sensordata[a:a + 6] if self._contiguous else None
        self._offsets = np.zeros((0, 6))  # bias + noise of the coming readings
        self._k = 0

    def ideal(self) -> np.ndarray:
        """The plant's exact reading ``[f; τ]`` (the sensors ``ft_force``, ``ft_torque``)."""
        if self._reading is not None:
            return self._reading.copy()
        sd, (a, b) = self._data.sensordata, self._adr
        return np.concatenate([sd[a:a + 3], sd[b:b + 3]])

    def read(self) -> dict:
        k = self._k
        if k == len(self._offsets):
            self._offsets = self.rng.standard_normal((self.BLOCK, 6)) * self.noise + self.bias
            k = 0
        self._k = k + 1
        reading = self._reading
        w = (reading if reading is not None else self.ideal()) + self._offsets[k]
        return {"ft_force": w[:3], "ft_torque": w[3:]}
