"""Recording a run: every step's MuJoCo state plus what the scenario logs, into ``log.npz``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from opspace.sim.plant import Plant


class Recorder:
    """Preallocated log of ``steps`` samples: time, qpos, qvel, ctrl, mocap poses, channels.

    ``channel(name, shape)`` declares an extra per-step array; ``record(**values)`` stores one
    sample of the plant state and of the given channels. Saved with :meth:`save` as ``log.npz``
    so that anyone can replay the run in plain MuJoCo from ``scene.xml`` + ``log.npz``.
    """

    def __init__(self, plant: Plant, steps: int):
        m = plant.model
        self.plant, self.steps, self.n = plant, int(steps), 0
        self.arrays: dict[str, np.ndarray] = {
            "time": np.zeros(steps),
            "qpos": np.zeros((steps, m.nq)),
            "qvel": np.zeros((steps, m.nv)),
            "ctrl": np.zeros((steps, m.nu)),
        }
        if m.nmocap:
            self.arrays["mocap_pos"] = np.zeros((steps, m.nmocap, 3))
            self.arrays["mocap_quat"] = np.zeros((steps, m.nmocap, 4))

    def channel(self, name: str, shape: tuple[int, ...] = (), dtype=float) -> None:
        self.arrays[name] = np.zeros((self.steps, *shape), dtype=dtype)

    def record(self, **values) -> None:
        i = self.n
        if i >= self.steps:
            return
        d = self.plant.data
        a = self.arrays
        a["time"][i] = d.time
        a["qpos"][i] = d.qpos
        a["qvel"][i] = d.qvel
        a["ctrl"][i] = d.ctrl
        if "mocap_pos" in a:
            a["mocap_pos"][i] = d.mocap_pos
            a["mocap_quat"][i] = d.mocap_quat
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
