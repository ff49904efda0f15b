"""A joint-space disturbance observer: the torques a robot's model does not explain, estimated
from its motion and its wrist sensor, and fed back (model error: links heavier than the model,
unmodelled friction).

The model says ``A(q) q̈ + b(q, q̇) + g(q) = Γ + Γ_wrist + Γ_d`` with ``Γ_wrist = −J_fᵀ W`` the
torques of the wrench ``W`` the arm exerts on what it holds (``W``: the wrist sensor's reading,
world axes, moment about the flange; ``J_f``: the flange's Jacobian) and ``Γ_d`` the rest — the
model's error. Over one servo period ``dt`` the plant integrates the acceleration of the
torques applied then, so the residual of the last period,

    r_k = A_{k−1} (q̇_k − q̇_{k−1}) / dt + (b + g)_{k−1} − Γ_{k−1} + J_{f,k−1}ᵀ W_k,

is that period's ``Γ_d`` (``W_k``: the reading the sensor gives now, of the last period). Its
estimate is low-pass filtered at ``bandwidth`` (1/s), ``d̂ ← d̂ + ω dt (r_k − d̂)``, and the
controller's torques become ``Γ = Γ_ctl − d̂``: the model's error is cancelled below ω. A
known external wrench (the load, through the sensor) is not a disturbance: it stays the
controller's to compensate (its ``p`` of the load). Nothing here integrates: no wind-up; ``d̂``
is bounded by ``limit`` (N·m, N per joint).
"""

from __future__ import annotations

import numpy as np

from opspace._validate import number

__all__ = ["DisturbanceObserver"]


class DisturbanceObserver:
    """``d̂`` of the module docstring for one robot (``nv`` joints, servo period ``dt`` s)."""

    def __init__(self, nv: int, bandwidth: float, dt: float, limit):
        self.w_dt = min(number(bandwidth, "observer bandwidth (1/s)", 0.0, lo_open=True)
                        * number(dt, "observer dt (s)", 0.0, lo_open=True), 1.0)
        self.dt = dt
        self.limit = np.broadcast_to(np.asarray(limit, float), (nv,)).copy()
        self.d = np.zeros(nv)
        self._prev = None  # (A, b + g, J_f, Γ, q̇) of the last period

    def torque(self, data, v, tau_ctl, wrench, frame: str) -> np.ndarray:
        """``Γ_ctl − d̂`` for this period: ``data`` the controller's RobotData at this state (its
        ``A``, ``b + g`` and ``frame``'s Jacobian), ``v`` (nv,) the joint velocities, ``wrench``
        (6,) the sensor's reading now (world axes, N, N·m), within ``±limit`` of ``Γ_ctl``
        clipped to the torque limits by the caller."""
        if self._prev is not None:
            A, nle, J, tau, v0 = self._prev
            r = A @ ((v - v0) / self.dt) + nle - tau + J.T @ wrench
            self.d += self.w_dt * (r - self.d)
            np.clip(self.d, -self.limit, self.limit, out=self.d)
        return tau_ctl - self.d

    def remember(self, data, v, tau, frame: str) -> None:
        """Keep what the next period's residual needs: this state's A, b + g, the Jacobian of
        ``frame``, and the torques ``tau`` (nv,) actually commanded."""
        self._prev = (data.M.copy(), data.nle.copy(), data.jacobian(frame).copy(),
                      np.array(tau, float), np.array(v, float))

    def reset(self) -> None:
        self.d[:] = 0.0
        self._prev = None
