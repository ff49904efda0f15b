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

The numpy code here is the definition (:meth:`DisturbanceObserver.observe_reference`); with the
model's compiled backend one period runs in the kernel on the same arrays (``ObserverSpec``,
kernel/kernel.cpp; the same torques to round-off, tests/test_carry_faults.py).
"""

from __future__ import annotations

import numpy as np

from opspace import backend
from opspace._validate import number

__all__ = ["DisturbanceObserver", "WristTare", "observer_for"]

#: the disturbance observer's estimate stays within this fraction of each torque limit
OBSERVER_LIMIT = 0.3


class DisturbanceObserver:
    """``d̂`` of the module docstring for one robot (``nv`` joints, servo period ``dt`` s).

    What the next period's residual needs (``A``, ``b + g``, ``J_f``, ``Γ``, ``q̇`` of this one)
    is copied into buffers allocated once. ``model``: the robot's, for the compiled form of
    :meth:`observe` (None: the numpy reference only)."""

    def __init__(self, nv: int, bandwidth: float, dt: float, limit, model=None):
        self.w_dt = min(number(bandwidth, "observer bandwidth (1/s)", 0.0, lo_open=True)
                        * number(dt, "observer dt (s)", 0.0, lo_open=True), 1.0)
        self.dt = dt
        self.limit = np.broadcast_to(np.asarray(limit, float), (nv,)).copy()
        self._lo = -self.limit
        self.d = np.zeros(nv)
        # (A, b + g, J_f, Γ, q̇) of the last period, and whether they are set
        self._A, self._nle, self._J = np.zeros((nv, nv)), np.zeros(nv), np.zeros((6, nv))
        self._tau, self._v = np.zeros(nv), np.zeros(nv)
        self._r = np.zeros(nv)
        self._held = np.zeros(1)  # 1: the last period's buffers are set
        self._compiled = None if model is None else backend.observer_spec(
            model, self.w_dt, self.dt, self.limit, self.d, self._A, self._nle, self._J,
            self._tau, self._v, self._held)

    def torque(self, data, v, tau_ctl, wrench, frame: str) -> np.ndarray:  # noqa: ARG002
        """``Γ_ctl − d̂`` for this period: ``v`` (nv,) the joint velocities, ``wrench``
        (6,) the sensor's reading now (world axes, N, N·m), within ``±limit`` of ``Γ_ctl``
        clipped to the torque limits by the caller (``data``, ``frame``: as :meth:`remember`)."""
        if self._held[0]:
            r, d = self._r, self.d
            np.subtract(v, self._v, out=r)
            r /= self.dt
            r = self._A @ r  # A (q̇_k − q̇_{k−1}) / dt + (b + g) − Γ + J_fᵀ W, in place
            r += self._nle
            r -= self._tau
            r += self._J.T @ wrench
            r -= d  # d̂ += ω dt (r − d̂), within ±limit
            r *= self.w_dt
            d += r
            np.minimum(np.maximum(d, self._lo, out=d), self.limit, out=d)
        return tau_ctl - self.d

    def remember(self, data, v, tau, frame: str) -> None:
        """Keep what the next period's residual needs: this state's A, b + g, the Jacobian of
        ``frame`` (``data``: the controller's RobotData at this state), and the torques ``tau``
        (nv,) actually commanded."""
        np.copyto(self._A, data.M)
        np.copyto(self._nle, data.nle)
        np.copyto(self._J, data.jacobian(frame))
        np.copyto(self._tau, tau)
        np.copyto(self._v, v)
        self._held[0] = 1.0

    def observe(self, data, v, tau_ctl, wrench, frame: str, tau_limit) -> np.ndarray:
        """The torques to command this period (:meth:`observe_reference`), in the kernel when
        ``data`` is the compiled backend's and the inputs are finite float64 vectors."""
        if self._compiled is not None and data.kernel is not None:
            out = self._compiled.step(data.kernel, data.model.frame_id(frame), v, tau_ctl,
                                      wrench, tau_limit)
            if out is not None:
                return out
        return self.observe_reference(data, v, tau_ctl, wrench, frame, tau_limit)

    def observe_reference(self, data, v, tau_ctl, wrench, frame: str, tau_limit) -> np.ndarray:
        """:meth:`observe` in numpy: :meth:`torque` clipped to ``±tau_limit``, remembered for
        the next period's residual (:meth:`remember`)."""
        tau = self.torque(data, v, tau_ctl, wrench, frame)  # (a new array: clipped in place)
        np.minimum(np.maximum(tau, -tau_limit, out=tau), tau_limit, out=tau)
        self.remember(data, v, tau, frame)
        return tau

    def reset(self) -> None:
        self.d[:] = 0.0
        self._held[0] = 0.0


class WristTare:
    """A wrist force/torque sensor's tare: while nothing is held its reading is its bias, so the
    mean ``b`` of its last ``n`` readings before the gripper closes is subtracted from every
    later one, ``[f; m] − b`` (sensor axes, N, N·m). A bias that drifts after the tare stays
    (with two sensors on one rigid load, the part of a bias that squeezes the load cannot be
    told from a squeeze: only a tare with nothing held measures it)."""

    def __init__(self, n: int):
        self._ring = np.zeros((max(int(n), 0), 6))
        self._n = 0  # readings kept so far
        self.bias = np.zeros(6)
        self.tared = False

    def reading(self, ft_force, ft_torque, holding: bool):
        """The reading ``(f, m)`` less the bias: with ``holding`` False it is kept for the tare
        (and returned as is); the first ``holding`` True takes the tare."""
        ring = self._ring
        if not holding:
            if len(ring) and not self.tared:
                ring[self._n % len(ring), :3], ring[self._n % len(ring), 3:] = ft_force, ft_torque
                self._n += 1
            return ft_force, ft_torque
        if not self.tared:
            self.tared = True
            if self._n:
                self.bias = ring[:min(self._n, len(ring))].mean(axis=0)
        if not self._n:
            return ft_force, ft_torque
        return ft_force - self.bias[:3], ft_torque - self.bias[3:]


def observer_for(model, gains, dt: float) -> DisturbanceObserver | None:
    """A carrying robot's observer (``gains``: its CarryGains, ``k_observer`` the bandwidth;
    None when 0), its estimate within OBSERVER_LIMIT of each of ``model``'s torque limits."""
    if gains.k_observer <= 0.0:
        return None
    return DisturbanceObserver(model.nv, gains.k_observer, dt, OBSERVER_LIMIT * model.limits.tau,
                               model=model)
