"""Reference trajectories for tasks: position, velocity and acceleration at time t."""

from __future__ import annotations

import numpy as np

from opspace.errors import ConfigError


def min_jerk(x0, x1, duration: float, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk motion from ``x0`` to ``x1`` in ``duration`` s (Flash & Hogan 1985).

    ``x(t) = x0 + (x1 − x0) s(τ)``, ``s = 10τ³ − 15τ⁴ + 6τ⁵``, ``τ = t / duration`` clipped to
    [0, 1]; returns ``(x, ẋ, ẍ)`` in the units of ``x0`` (per s, per s²). ``t`` a float, or an
    array of n times: then each is (n, dim), row k at ``t[k]`` (a trajectory sampled once).
    """
    if not duration > 0:
        raise ConfigError(f"min_jerk duration must be > 0, got {duration}")
    x0, x1 = np.asarray(x0, float), np.asarray(x1, float)
    d = x1 - x0
    if np.ndim(t):
        tau = np.clip(np.asarray(t, float) / duration, 0.0, 1.0)
        s, ds, dds = (c[:, None] for c in min_jerk_phase(tau, duration))
    else:
        s, ds, dds = min_jerk_phase(min(max(t / duration, 0.0), 1.0), duration)
    return x0 + s * d, ds * d, dds * d


def min_jerk_phase(tau, duration: float):
    """``(s, ṡ, s̈)`` of the minimum-jerk phase ``s = 10τ³ − 15τ⁴ + 6τ⁵`` at ``τ`` ∈ [0, 1]
    (clipped by the caller), per s and per s² for a motion of ``duration`` s; a float or an
    array of phases (e.g. every servo step of a plan at once). ṡ and s̈ vanish at τ = 0 and 1,
    so a clipped phase holds still before and after the motion."""
    s = tau**3 * (10 - 15 * tau + 6 * tau**2)
    ds = 30 * tau**2 * (1 - tau) ** 2 / duration
    dds = 60 * tau * (1 - 3 * tau + 2 * tau**2) / duration**2
    return s, ds, dds
