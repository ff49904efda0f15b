"""Recording a run: every step's MuJoCo state plus what the scenario logs, into ``log.npz``."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from opspace.sim.plant import Plant

_S = mujoco.mjtState
#: the plant state a sample holds, in MuJoCo's state layout (``mj_getState``: these parts in this
#: order, one row): time, qpos, qvel, ctrl, mocap positions and quaternions
STATE_PARTS = (("time", _S.mjSTATE_TIME), ("qpos", _S.mjSTATE_QPOS), ("qvel", _S.mjSTATE_QVEL),
               ("ctrl", _S.mjSTATE_CTRL), ("mocap_pos", _S.mjSTATE_MOCAP_POS),
               ("mocap_quat", _S.mjSTATE_MOCAP_QUAT))


class Recorder:
    """Preallocated log of ``steps`` samples: time, qpos, qvel, ctrl, mocap poses, channels.

    ``channel(name, shape)`` declares an extra per-step array; ``record(**values)`` stores one
    sample of the plant state and of the given channels. Saved with :meth:`save` as ``log.npz``
    so that anyone can replay the run in plain MuJoCo from ``scene.xml`` + ``log.npz``.

    The plant state of a sample is one row of MuJoCo's state vector (:data:`STATE_PARTS`),
    written by one ``mj_getState`` call; ``arrays["time"]``, ``["qpos"]``, … are views of its
    columns ((steps,), (steps, nq), …, mocap (steps, nmocap, 3 | 4)).
    """

    def __init__(self, plant: Plant, steps: int):
        m = plant.model
        self.plant, self.steps, self.n = plant, int(steps), 0
        parts = [(k, int(bit)) for k, bit in STATE_PARTS
                 if m.nmocap or not k.startswith("mocap")]
        self._spec = sum(bit for _, bit in parts)
        self._state = np.zeros((self.steps, mujoco.mj_stateSize(m, self._spec)))
        self.arrays: dict[str, np.ndarray] = {}
        a = 0
        for k, bit in parts:
            size = mujoco.mj_stateSize(m, bit)
            cols = self._state[:, a:a + size]
            self.arrays[k] = cols[:, 0] if k == "time" else \
                cols.reshape(self.steps, m.nmocap, size // m.nmocap) if k.startswith("mocap") \
                else cols
            a += size

    def channel(self, name: str, shape: tuple[int, ...] = (), dtype=float) -> None:
        self.arrays[name] = np.zeros((self.steps, *shape), dtype=dtype)

    def record(self, **values) -> None:
        i = self.n
        if i >= self.steps:
            return
        plant = self.plant
        mujoco.mj_getState(plant.model, plant.data, self._state[i], self._spec)
        a = self.arrays
        for k, val in values.items():
            a[k][i] = val
        self.n = i + 1

    def sample(self, keys) -> dict:
        """The last recorded sample of the channels ``keys``: name → row (a view; empty before
        the first record)."""
        i = self.n - 1
        return {k: self.arrays[k][i] for k in keys} if i >= 0 else {}

    def log(self) -> dict[str, np.ndarray]:
        """The recorded samples (trimmed to the number recorded)."""
        return {k: v[:self.n] for k, v in self.arrays.items()}

    def save(self, out_dir: str | Path) -> Path:
        path = Path(out_dir) / "log.npz"
        np.savez_compressed(path, **self.log())
        return path
