"""Object-level references: where the team should take the load, and the admittance a person
leads it with.

:class:`WaypointPath` — minimum-jerk segments between waypoints ``(t, position, yaw)``, at rest at
every waypoint; orientation ``R(t) = Rz(ψ(t)) R_0``.

:class:`Admittance` — the desired object behaviour under a person's force (human-guided
carrying): ``M_d ẍ + B_d ẋ = F_h`` in the horizontal plane and about the vertical axis, the other
coordinates held; integrated at the rate it is called.  A force limit on the person's side:
above ``F_soft`` = half of ``force_limit`` the rendered mass and damping are scaled by
``(F_soft / |F_h|)²`` (the load yields faster), so the force the person needs grows only as the
cube root of what the nominal admittance would ask — ``|F_h| = (F_soft² |M_d ẍ + B_d ẋ|)^⅓`` —
and stays under the limit for demands up to 8 × F_soft = 4 × the limit (with a simulated
person walking off at 1.2 m/s: 35 N against 62 N without, ``tests/test_cooperation.py``).
"""

from __future__ import annotations

import numpy as np

from opspace._math import yaw_matrix
from opspace._validate import finite_vector
from opspace.errors import ConfigError


def min_jerk(t: float, T: float) -> tuple[float, float, float, float]:
    """The rest-to-rest minimum-jerk profile ``s(t)`` over ``T`` s and its time derivatives
    ``(s, ṡ, s̈, s⃛)`` (1, 1/s, 1/s², 1/s³) at ``t`` s: with ``τ = clip(t / T, 0, 1)``,
    ``s = τ³ (10 − 15 τ + 6 τ²)``, ``ṡ = 30 τ² (1 − τ)² / T``, ``s̈ = 60 τ (1 − 3 τ + 2 τ²) / T²``,
    ``s⃛ = 60 (1 − 6 τ + 6 τ²) / T³`` inside the segment, the derivatives 0 outside it."""
    tau = min(max(t / T, 0.0), 1.0)
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    inside = 0 < tau < 1
    ds = 30 * tau**2 * (1 - tau) ** 2 / T if inside else 0.0
    dds = 60 * tau * (1 - 3 * tau + 2 * tau**2) / T**2 if inside else 0.0
    ddds = 60 * (1 - 6 * tau + 6 * tau**2) / T**3 if inside else 0.0
    return s, ds, dds, ddds


class WaypointPath:
    """Rest-to-rest minimum-jerk motion through ``waypoints`` = [(t_k, (x, y, z), yaw_k), …]
    (s, m, rad; increasing times), orientation ``Rz(yaw) R0``."""

    def __init__(self, waypoints, R0=None):
        wps = [(float(t), finite_vector(p, 3, "waypoint position"), float(y)) for t, p, y in waypoints]
        if len(wps) < 1:
            raise ConfigError("WaypointPath needs at least one waypoint")
        ts = [w[0] for w in wps]
        if any(b <= a for a, b in zip(ts, ts[1:], strict=False)):
            raise ConfigError(f"waypoint times must increase, got {ts}")
        self.waypoints = wps
        self.R0 = np.eye(3) if R0 is None else np.asarray(R0, float)
        self.t_end = ts[-1]
        # per segment: (t0, t1, p0, yaw0, d) with d = [Δp; 0, 0, Δyaw] its displacement (6,)
        self._segments = []
        for (t0, p0, y0), (t1, p1, y1) in zip(wps, wps[1:], strict=False):
            d = np.concatenate((p1 - p0, (0.0, 0.0, y1 - y0)))
            self._segments.append((t0, t1, p0, y0, d))

    def sample(self, t: float):
        """(x (3,), R (3,3), twist (6,), acceleration (6,)) at time ``t`` (s)."""
        return self.sample_jerk(t)[:4]

    def sample_jerk(self, t: float):
        """(x (3,) m, R (3 × 3), twist (6,) [m/s; rad/s], acceleration (6,), jerk (6,)) at time
        ``t`` (s).  In the segment from waypoint ``(t_0, p_0, ψ_0)`` to ``(t_1, p_1, ψ_1)``, with
        ``d = [p_1 − p_0; 0, 0, ψ_1 − ψ_0]`` and ``s`` the :func:`min_jerk` profile over
        ``t_1 − t_0``: ``x = p_0 + s d[:3]``, ``R = Rz(ψ_0 + s d[5]) R0``, twist ``ṡ d``,
        acceleration ``s̈ d``, jerk ``s⃛ d``; at rest before the first and after the last."""
        wps = self.waypoints
        if t <= wps[0][0]:
            p, yaw = wps[0][1], wps[0][2]
            return p.copy(), yaw_matrix(yaw) @ self.R0, np.zeros(6), np.zeros(6), np.zeros(6)
        for t0, t1, p0, y0, d in self._segments:
            if t < t1:
                s, ds, dds, ddds = min_jerk(t - t0, t1 - t0)
                return (p0 + s * d[:3], yaw_matrix(y0 + s * d[5]) @ self.R0, ds * d, dds * d,
                        ddds * d)
        p, yaw = wps[-1][1], wps[-1][2]
        return p.copy(), yaw_matrix(yaw) @ self.R0, np.zeros(6), np.zeros(6), np.zeros(6)

    def to_list(self) -> list:
        return [[t, p.tolist(), y] for t, p, y in self.waypoints]


class Admittance:
    """Planar admittance ``M_d ẍ + B_d ẋ = F_h`` (x, y in N, kg, N·s/m; yaw in N·m, kg·m²,
    N·m·s/rad), other coordinates held at their values at :meth:`reset`.

    ``force_limit`` (N): above ``soft = force_limit / 2`` the translational mass and damping are
    scaled by ``max((soft / |F_h|)², 0.05)`` (a person pushing harder gets a faster load, not a
    stiffer one).
    """

    def __init__(self, mass: float = 20.0, damping: float = 40.0, inertia: float = 4.0,
                 rot_damping: float = 8.0, force_limit: float = 40.0, lift: float = 0.0,
                 lift_start: float = 0.0, lift_time: float = 1.0):
        for name, v in (("mass", mass), ("damping", damping), ("inertia", inertia),
                        ("rot_damping", rot_damping), ("force_limit", force_limit)):
            if not (np.isfinite(v) and v > 0):
                raise ConfigError(f"admittance {name} must be finite and > 0, got {v}")
        self.M, self.B, self.J, self.Br = float(mass), float(damping), float(inertia), float(rot_damping)
        self.force_limit = float(force_limit)
        if not (np.isfinite(lift) and lift_start >= 0 and lift_time > 0):
            raise ConfigError("admittance lift must be finite, lift_start ≥ 0, lift_time > 0")
        #: the held height follows a minimum-jerk lift of ``lift`` m (e.g. off a stand) starting
        #: ``lift_start`` s after :meth:`reset`, lasting ``lift_time`` s
        self.lift, self.lift_start, self.lift_time = float(lift), float(lift_start), float(lift_time)
        self.reset(np.zeros(3), np.eye(3))

    def reset(self, x, R) -> None:
        self.x = np.array(x, float)
        self.R = np.array(R, float)
        self.v = np.zeros(6)
        self.a = np.zeros(6)
        self.z0 = float(self.x[2])
        self.t = 0.0

    def scale_for(self, F_planar: float) -> float:
        """Factor on the rendered mass and damping for a planar force of ``F_planar`` N."""
        soft = 0.5 * self.force_limit
        return 1.0 if F_planar <= soft else max((soft / F_planar) ** 2, 0.05)

    def step(self, F_h, dt: float):
        """Advance by ``dt`` under the person's wrench ``F_h`` (6,) at the load's centre (world).
        Returns (x, R, twist, acceleration) — the desired load motion."""
        F = np.asarray(F_h, float)
        fxy = F[:2]
        k = self.scale_for(float(np.linalg.norm(fxy)))
        a = np.zeros(6)
        a[:2] = (fxy - k * self.B * self.v[:2]) / (k * self.M)
        a[5] = (F[5] - self.Br * self.v[5]) / self.J
        # semi-implicit Euler
        self.v = self.v + a * dt
        self.x = self.x + self.v[:3] * dt
        self.R = yaw_matrix(self.v[5] * dt) @ self.R
        self.t += dt
        if self.lift != 0.0:  # the held height: scripted lift
            s, ds, dds, _ = min_jerk(self.t - self.lift_start, self.lift_time)
            self.x[2] = self.z0 + self.lift * s
            self.v[2], a[2] = self.lift * ds, self.lift * dds
        self.a = a
        return self.x.copy(), self.R.copy(), self.v.copy(), a
