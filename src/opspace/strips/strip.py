"""The elastic strip (Brock & Khatib, IJRR 2002): a path of configurations deformed in real time.

A strip is a sequence of configurations ``q^0 … q^n`` (``q^0`` the robot's reference, ``q^n`` the
goal). Each configuration carries the control points ``p_i^j = p_i(q^j)`` of the robot's protective
hull. One :meth:`ElasticStrip.update`:

1. kinematics of all configurations at once (:class:`BatchKinematics`);
2. clearance of every control sphere and the repulsion of the nearest obstacle
   (:func:`strip_clearance`): ``V_ext = ½ k_r (d0 − d)²`` for ``d < d0``, ``F_ext = −∇V_ext``;
3. internal contraction on every control point of the interior configurations,
   ``F_int = k_c ( d^{j−1}/(d^{j−1}+d^j) (p^{j+1} − p^{j−1}) − (p^j − p^{j−1}) )``, with ``d^j`` the
   rest distance of ``p^j``–``p^{j+1}`` (the initial one; split in halves when a configuration is
   inserted, added when one is removed; for the first segment, which the executor shortens as the
   robot advances, its current length). ``F_int = −∂V_int/∂p^j`` of
   ``V_int = ½ k_c ‖p^j − ((1 − r) p^{j−1} + r p^{j+1})‖²``, ``r = d^{j−1}/(d^{j−1}+d^j)``
   (neighbours held), whose minimum keeps the ratio of distances of three consecutive points;
4. forces → configuration changes through the control-point Jacobians,
   ``Δq^j = α W⁻¹ Σ_i J_i(q^j)ᵀ (F_int + F_ext)_i`` (+ an optional posture attraction), ``W`` a
   constant diagonal metric (:func:`point_metric`: ``diag Σ_i J_iᵀ J_i`` at the plan's start, the
   kinetic energy matrix of unit masses on the control points — a Jacobi preconditioner of the
   internal potential, so one ``α`` (m/N) suits base and wrist alike), clamped per joint;
5. task consistency: ``Δq`` is projected into the task's null space (:class:`JointTask`: the
   task's joints do not move; :class:`FrameTask`: ``N = I − W⁻¹Jᵀ(J W⁻¹ Jᵀ)⁻¹ J`` plus a Newton
   correction of the task error), so the task is kept while the rest moves out of the way;
6. the tunnel (:mod:`opspace.strips.tunnel`) is checked; configurations are inserted where a gap
   opens or the spacing grows, removed where they crowd, within ``max_configs``.

Failures are explicit, in :attr:`StripStatus.failure`: ``"initial_collision"`` (the plan given to
the strip is in collision), ``"collision"`` (a configuration has a control sphere closer than
``d_min`` to an obstacle: an obstacle closed the tunnel), ``"tunnel_broken"`` (a gap that
insertion cannot close), ``"local_minimum"`` (the strip is held against an obstacle and stopped
moving, or its detour exceeds ``max_length_ratio``). Units: m, rad, N, N·m, s.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from opspace._validate import finite_vector, number
from opspace.errors import ConfigError, StateError
from opspace.model import RobotModel
from opspace.strips import compiled
from opspace.strips.clearance import StripClearance, strip_clearance
from opspace.strips.geometry import Obstacles, distance_matrix
from opspace.strips.kinematics import BatchKinematics, KinematicState
from opspace.strips.tunnel import Tunnel, check_tunnel

__all__ = ["StripParams", "StripStatus", "ElasticStrip", "JointTask", "FrameTask",
           "chord_targets", "internal_forces", "internal_potential", "point_metric", "resample_path"]


#: updates between two checks of a chord found blocked (StripParams.shortcut_margin): 0.1 s at
#: the scenarios' 100 Hz strip
CHORD_RECHECK = 10


@dataclass(frozen=True)
class StripParams:
    """Gains and limits of an elastic strip (SI units).

    k_c: contraction stiffness (N/m). k_r: repulsion stiffness (N/m). d0: influence distance (m).
    d0_human: influence distance of obstacles tagged human (m; ≥ d0). d_min / d_min_human: a
    control sphere closer than this to an obstacle / a person is a collision (m). step: α (m/N;
    stable for α k_c < 0.5 and α k_r < 2 with the default metric).
    max_step: largest change of one coordinate per update (m or rad; scalar or (nv,)).
    spacing: target largest control-point displacement between consecutive configurations (m);
    configurations are inserted above 1.5× and removed below 0.5× of it. max_configs: cap on the
    number of configurations. k_posture: attraction of the joints to ``q_posture``: each update
    moves them ``α k_posture`` of the way (N/m: α k_posture is a fraction per update).
    max_length_ratio: a detour longer than this × the straight
    distance (measured on the fastest control point) is reported as a local minimum. stall_updates:
    updates with a configuration closer than ``d_stall`` and no motion before "local_minimum".
    horizon: a collision or gap farther ahead along the strip than this (m, fastest control
    point) is reported in the status (``ahead``) but is not yet a failure: the strip keeps pushing
    it out while the robot approaches; within the horizon (≥ the stopping distance) it is one.
    predict: horizon (s) of the obstacle prediction: with the strip's ``speed`` set (the
    executor sets its nominal speed) and sensed obstacle velocities, configuration j meets each
    obstacle where it will be when the robot arrives, ``t_j = min(along_j / speed, predict)``
    (along_j the fastest control point's path length from the robot); 0: off (the default).
    Where an obstacle was seen to turn back (``Obstacles.turn_lo/turn_hi``) its motion is
    reflected there (:func:`~opspace.strips.clearance.predicted_shift`). ``avoid`` and
    ``avoid-person`` (straight crossings) use 4 s; so does ``avoid-many`` (obstacles that turn
    back every 2–18 s), since the turns are learned: of its 12 seed-0 evaluation layouts it
    reached 7 without prediction, 9 with 1 s of straight-line prediction (0 of 3 with 4 s), 10
    with 4 s and learned turns (not its own seed-0 scenario layout, which it reaches without),
    with the strip at 200 Hz; 7 with the multi-rate loop (strip 100 Hz, perception 50 Hz).
    straighten: the fraction of the way (per update) that configurations out of every influence
    zone move towards the chord between the held ones (0: off). shortcut_margin: with
    ``straighten`` on, when the straight chord from the robot to the goal keeps this clearance
    (m) from every obstacle where it will be when the robot gets there (:meth:`is_free` with the
    prediction), every configuration contracts towards that chord — the shortest path — even
    inside an influence zone, the repulsion still acting (0: off).
    """

    k_c: float = 40.0
    k_r: float = 300.0
    d0: float = 0.45
    d0_human: float = 0.9
    d_min: float = 0.03
    d_min_human: float = 0.25
    step: float = 0.009
    max_step: float | np.ndarray = 0.01
    spacing: float = 0.15
    max_configs: int = 80
    k_posture: float = 0.0
    max_length_ratio: float = 3.0
    stall_updates: int = 200
    d_stall: float = 0.06
    move_start: bool = True
    horizon: float = 1.0
    predict: float = 0.0
    straighten: float = 0.0
    shortcut_margin: float = 0.0

    def __post_init__(self):
        for name in ("k_c", "k_r", "d0", "d0_human", "d_min", "step", "spacing"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise ConfigError(f"StripParams.{name} must be finite and > 0, got {v!r}")
        if self.d0_human < self.d0:
            raise ConfigError("StripParams.d0_human must be >= d0")
        number(self.d_min_human, "StripParams.d_min_human", 0.0, lo_open=True)
        try:
            max_step = np.asarray(self.max_step, dtype=float)
        except (TypeError, ValueError):
            max_step = np.full(2, np.nan)
        if max_step.ndim > 1 or not (np.isfinite(max_step).all() and (max_step > 0).all()):
            raise ConfigError(f"StripParams.max_step must be finite and > 0 (a scalar or one "
                              f"per coordinate), got {self.max_step!r}")
        number(self.max_configs, "StripParams.max_configs", 3, integer=True)
        number(self.stall_updates, "StripParams.stall_updates", 1, integer=True)
        number(self.max_length_ratio, "StripParams.max_length_ratio", 1.0, lo_open=True)
        for name in ("k_posture", "d_stall", "horizon", "predict"):
            number(getattr(self, name), f"StripParams.{name}", 0.0)
        number(self.straighten, "StripParams.straighten", 0.0, 1.0)
        number(self.shortcut_margin, "StripParams.shortcut_margin", 0.0)


@dataclass
class StripStatus:
    """Result of one update. failure: None or "initial_collision" | "collision" |
    "tunnel_broken" | "local_minimum"; message names where. min_clearance (m) over all control
    spheres; min_clearance_human (m, +inf if none); n: configurations; inserted/removed this
    update; update_s: wall time of the update (s); update_cpu_s: its thread CPU time (s), when
    measured by the caller (:class:`StripExecutor`; a CPU-time clock read is a system call of
    several µs, more than a tenth of the update itself); length: path
    length of the fastest control point (m); moved: largest |Δq| this update."""

    failure: str | None = None
    message: str = ""
    min_clearance: float = np.inf
    min_clearance_human: float = np.inf
    n: int = 0
    inserted: int = 0
    removed: int = 0
    gaps: int = 0
    ahead: str = ""
    update_s: float = 0.0
    update_cpu_s: float = 0.0
    length: float = 0.0
    moved: float = 0.0
    pairs: int = 0

    @property
    def ok(self) -> bool:
        return self.failure is None


# --------------------------------------------------------------------------------------------
# internal forces
# --------------------------------------------------------------------------------------------


def internal_forces(points, rest, k_c: float) -> np.ndarray:
    """``F_int`` (n, P, 3) on every control point; zero on the end configurations.

    points (n, P, 3); rest (n−1, P) rest distances ``d^j`` between ``p^j`` and ``p^{j+1}`` (m).
    ``F^j = k_c ((1 − r) p^{j−1} + r p^{j+1} − p^j)``, ``r = d^{j−1}/(d^{j−1} + d^j)`` — the
    paper's ``k_c (r (p^{j+1} − p^{j−1}) − (p^j − p^{j−1}))``.
    """
    p = np.asarray(points, dtype=float)
    F = np.zeros_like(p)
    if p.shape[0] < 3:
        return F
    d = np.asarray(rest, dtype=float)
    s = d[:-1] + d[1:]
    r = np.divide(d[:-1], s, out=np.full_like(s, 0.5), where=s > 1e-12)[..., None]
    F[1:-1] = k_c * ((1.0 - r) * p[:-2] + r * p[2:] - p[1:-1])
    return F


def internal_potential(points, rest, k_c: float) -> np.ndarray:
    """``V_int^j = ½ k_c ‖p^j − ((1 − r) p^{j−1} + r p^{j+1})‖²`` (n, P) in J; zero at the ends.
    ``F_int^j = −∂V_int^j/∂p^j`` with the neighbours held (the strip's spring law)."""
    p = np.asarray(points, dtype=float)
    V = np.zeros(p.shape[:2])
    if p.shape[0] < 3:
        return V
    d = np.asarray(rest, dtype=float)
    s = d[:-1] + d[1:]
    r = np.divide(d[:-1], s, out=np.full_like(s, 0.5), where=s > 1e-12)[..., None]
    e = p[1:-1] - ((1.0 - r) * p[:-2] + r * p[2:])
    V[1:-1] = 0.5 * k_c * np.einsum("jpc,jpc->jp", e, e)
    return V


def chord_targets(Q, rest, anchored) -> np.ndarray:
    """Each free run of a strip on the chord between its anchors (n, nq).

    Q (n, nq) configurations; rest (n−1, P) rest lengths ``d^j`` (m); anchored (n,) bool, the
    configurations held (the ends always are). Between consecutive anchors a < b, configuration
    j goes to ``q^a + (S^j − S^a)/(S^b − S^a) (q^b − q^a)``, ``S^j = Σ_{i<j} max_P d^i`` the
    rest length of the fastest control point up to j: three consecutive points then keep their
    rest-length ratio ``r = d^{j−1}/(d^{j−1} + d^j)``, so ``V_int = 0`` — the chord is the
    minimum of the internal potential with the anchors held (exactly when the control points
    move affinely with q along it, a translating base; to first order in the yaw otherwise).
    Anchors map to themselves."""
    Q = np.asarray(Q, dtype=float)
    a = np.asarray(anchored, dtype=bool).copy()
    a[[0, -1]] = True
    S = np.concatenate([[0.0], np.cumsum(np.asarray(rest, dtype=float).max(axis=1))])
    idx = np.flatnonzero(a)
    k = np.searchsorted(idx, np.arange(Q.shape[0]), side="right") - 1  # anchor at or before j
    lo = idx[np.minimum(k, idx.size - 1)]
    hi = idx[np.minimum(k + 1, idx.size - 1)]
    span = S[hi] - S[lo]
    f = np.divide(S - S[lo], span, out=np.zeros_like(S), where=span > 1e-12)[:, None]
    out = Q[lo] + f * (Q[hi] - Q[lo])
    out[a] = Q[a]
    return out


# --------------------------------------------------------------------------------------------
# tasks
# --------------------------------------------------------------------------------------------


class JointTask:
    """Keep some joints at their planned values (e.g. the arm's posture during transport): the
    strip's change of those joints is zero (their null space is the other joints). Exact."""

    def __init__(self, model: RobotModel, joints: list[str]):
        self.index = np.array([model.dof_index(j) for j in joints], dtype=np.intp)
        self.nv = model.nv
        self.index64 = self.index.astype(np.int64)  # for the compiled kernel
        i = self.index
        # consecutive joints (an arm): a slice, which numpy indexes without a copy
        self._cols = slice(int(i[0]), int(i[-1]) + 1) if i.size and np.all(np.diff(i) == 1) \
            else i

    def init_targets(self, kin: BatchKinematics, Q: np.ndarray) -> np.ndarray:
        return Q[:, self.index].copy()

    def interpolate(self, a, b):
        return 0.5 * (a + b)

    def blend(self, a, b, f: float):
        """The target a fraction f of the way from a to b."""
        return a + f * (b - a)

    def project(self, kin, st, Q, dq, targets, Winv):  # noqa: ARG002
        dq[:, self._cols] = targets - Q[:, self._cols]
        return dq

    def error(self, kin, st, targets) -> np.ndarray:  # noqa: ARG002
        """(n,) largest deviation of the task joints from their targets (rad or m)."""
        return np.abs(st.q[:, self.index] - targets).max(axis=1)


class FrameTask:
    """Keep a frame on its planned pose at each configuration (e.g. the effector on its path):
    ``Δq ← N Δq − J̄ e`` with ``J̄ = W⁻¹ Jᵀ (J W⁻¹ Jᵀ)⁻¹`` (the W-consistent inverse),
    ``N = I − J̄ J`` and ``e = [x − x_d; log(R R_dᵀ)]`` (m, rad) — the modification moves the robot
    only in the task's null space, and the Newton term removes the first-order drift. ``rows``
    selects task directions (default all six)."""

    def __init__(self, model: RobotModel, frame: str, rows=None):
        model.frame_id(frame)
        self.frame = frame
        self.rows = np.arange(6) if rows is None else np.asarray(rows, dtype=np.intp)

    def init_targets(self, kin: BatchKinematics, Q: np.ndarray):
        st = kin.forward(Q)
        x, R = kin.frame_poses(st, self.frame)
        return np.concatenate([x, R.reshape(-1, 9)], axis=1)

    def interpolate(self, a, b):
        return self.blend(a, b, 0.5)

    def blend(self, a, b, f: float):
        """The pose a fraction f of the way from a to b (position linear, rotation geodesic)."""
        Ra, Rb = a[3:].reshape(3, 3), b[3:].reshape(3, 3)
        Rm = Ra @ pin.exp3(f * pin.log3(Ra.T @ Rb))
        return np.concatenate([a[:3] + f * (b[:3] - a[:3]), Rm.ravel()])

    def _err(self, kin, st, targets):
        x, R = kin.frame_poses(st, self.frame)
        Rd = targets[:, 3:].reshape(-1, 3, 3)
        M = R @ np.transpose(Rd, (0, 2, 1))
        # rotation vector of R R_dᵀ (batched log map)
        c = np.clip(0.5 * (np.trace(M, axis1=1, axis2=2) - 1.0), -1.0, 1.0)
        th = np.arccos(c)
        v = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], 1)
        s = np.sin(th)
        k = np.where(s > 1e-9, th / (2.0 * np.where(s > 1e-9, s, 1.0)), 0.5)
        return np.concatenate([x - targets[:, :3], k[:, None] * v], axis=1)

    def project(self, kin, st, Q, dq, targets, Winv):  # noqa: ARG002
        J = kin.frame_jacobians(st, self.frame)[:, self.rows]  # (n, m, nv)
        e = self._err(kin, st, targets)[:, self.rows]
        JW = J * Winv[None, None, :]
        A = JW @ np.transpose(J, (0, 2, 1))
        A += 1e-9 * np.eye(A.shape[1])
        # dq − J̄ (J dq + e): null-space projection and Newton correction in one solve
        rhs = np.einsum("kmv,kv->km", J, dq) + e
        lam = np.linalg.solve(A, rhs[..., None])[..., 0]
        return dq - np.einsum("kmv,km->kv", JW, lam)

    def error(self, kin, st, targets) -> np.ndarray:
        """(n,) task error norm per configuration (position m and rotation rad, combined)."""
        return np.linalg.norm(self._err(kin, st, targets)[:, self.rows], axis=1)


def point_metric(kin: BatchKinematics, q) -> np.ndarray:
    """``W_d = Σ_i ‖∂p_i/∂q_d‖²`` (nv,) at q: the diagonal of the control points' kinetic energy
    matrix with unit masses (m²/rad²; the number of points moved for a prismatic joint)."""
    J = kin.point_jacobians(kin.forward(q))[0]  # (P, 3, nv)
    w = np.einsum("pcv,pcv->v", J, J)
    return np.maximum(w, 1e-6 * max(float(w.max()), 1e-12))


# --------------------------------------------------------------------------------------------
# resampling
# --------------------------------------------------------------------------------------------


def _segment_lengths(points: np.ndarray) -> np.ndarray:
    """Largest control-point displacement of each segment (n−1,) (m)."""
    return np.linalg.norm(np.diff(points, axis=0), axis=2).max(axis=1)


def resample_path(kin: BatchKinematics, waypoints, spacing: float) -> np.ndarray:
    """Subdivide a waypoint path (m, nq) linearly in q so that no control point moves more than
    ``spacing`` (m) between consecutive configurations (iterated: the chord error of rotating
    joints is measured, not assumed)."""
    W = np.asarray(waypoints, dtype=float)
    if W.ndim != 2 or W.shape[1] != kin.nq or W.shape[0] < 2:
        raise StateError(f"a plan needs at least 2 configurations of size {kin.nq}, got {W.shape}")
    if not np.all(np.isfinite(W)):
        raise StateError("plan has non-finite entries")
    for _ in range(8):
        L = _segment_lengths(kin.points(W))
        k = np.maximum(1, np.ceil(L / spacing - 1e-9)).astype(int)
        if np.all(k == 1):
            return W
        out = [W[0]]
        for j in range(W.shape[0] - 1):
            t = np.arange(1, k[j] + 1)[:, None] / k[j]
            out.extend(W[j] + t * (W[j + 1] - W[j]))
        W = np.array(out)
    return W


# --------------------------------------------------------------------------------------------
# the strip
# --------------------------------------------------------------------------------------------


@dataclass
class _Last:
    st: KinematicState | None = None
    cl: StripClearance | None = None
    gaps: np.ndarray | None = None


class StripEvaluation(NamedTuple):
    """What one update computes before its decisions (the numpy reference and the compiled kernel
    return the same): st kinematics; cl clearance and repulsion; tun the tunnel; steps (n−1, P)
    control-point displacements per segment (m); seg (n−1,) their maximum; dq (n, nv) the clamped
    ``α W⁻¹ Σ Jᵀ(F_int + F_ext)`` (+ posture), projected by the task (then clamped to 4
    max_step); Q the next configurations ``Q + dq``; moved ``max |dq|``; min_clearance,
    min_clearance_human (m; +inf without people); length (m) of the fastest control point;
    need (n−1,) segments to split (a gap, or longer than 1.5 spacing); crowded (n−2,)
    ``crowded[j]``: configuration j + 1 may go (its two segments < 0.75 spacing together; never
    j = 0, next to the robot); collision, any_need, any_crowded: their any(); broken: the number
    of broken segments."""

    st: KinematicState
    cl: StripClearance
    tun: Tunnel
    steps: np.ndarray
    seg: np.ndarray
    dq: np.ndarray
    min_clearance: float
    min_clearance_human: float
    length: float
    need: np.ndarray
    crowded: np.ndarray
    collision: bool
    any_need: bool
    any_crowded: bool
    broken: int
    Q: np.ndarray
    moved: float


class ElasticStrip:
    """An elastic strip over a plan (see the module doc).

    Args:
        kin: batched kinematics of the robot (its protective hull inside).
        plan: (m, nq) configurations from a planner: a straight line (2 rows), a waypoint list or
            a global planner's path; resampled to ``params.spacing``.
        params: :class:`StripParams`.
        task: None, a :class:`JointTask` or a :class:`FrameTask` (task-consistent modification).
        metric: (nv,) diagonal metric W; default :func:`point_metric` at the plan's start (the
            diagonal of ``Σ_i J_iᵀ J_i``: the kinetic energy matrix of unit masses at the control
            points, m²/rad² or 1 per point for prismatic joints). ``diag A`` is another choice.
        active: (nv,) bool, coordinates the strip may change (default all).
        q_posture: (nq,) posture the joints are attracted to with ``params.k_posture`` (NaN: a
            coordinate left free, e.g. the base during a manipulation task).
    """

    def __init__(self, kin: BatchKinematics, plan, params: StripParams | None = None, *,
                 task=None, metric=None, active=None, q_posture=None):
        self.kin = kin
        self.params = params or StripParams()
        self.task = task
        nv = kin.nv
        W0 = np.asarray(plan, dtype=float)
        if metric is None:
            metric = point_metric(kin, W0[0])
        self.metric = np.asarray(metric, dtype=float).reshape(nv)
        if np.any(self.metric <= 0):
            raise ConfigError("strip metric must be > 0")
        self.active = np.ones(nv, bool) if active is None else np.asarray(active, bool).reshape(nv)
        self.Winv = np.where(self.active, 1.0 / self.metric, 0.0)
        self.max_step = np.broadcast_to(np.asarray(self.params.max_step, float), (nv,)).copy()
        self._max_task_step = 4 * self.max_step  # the clamp after the task projection
        self.q_posture = None if q_posture is None else np.asarray(q_posture, float).reshape(nv)
        #: speed of the fastest control point along the strip (m/s) for the obstacle prediction
        #: (None: obstacles are met where they are now)
        self.speed: float | None = None
        mask = None if self.q_posture is None else self.active & ~np.isnan(self.q_posture)
        self._kernel = compiled.strip_kernel(
            kin, self.params, self.Winv, self.max_step, self.params.step * self.params.k_posture,
            None if mask is None else np.where(mask, self.q_posture, 0.0), mask)
        if self._kernel is not None:  # the whole update (update_strip); no FrameTask there
            compiled.configure_update(self._kernel, self.params.straighten,
                                      self.params.shortcut_margin, self.params.max_configs,
                                      self.params.horizon, self.active)
        self.reset(plan)

    # ------------------------------------------------------------------ state
    def reset(self, plan) -> None:
        """Start over from a new plan (e.g. a global planner's path after a failure)."""
        Q = resample_path(self.kin, plan, self.params.spacing)
        self.Q = Q
        pts = self.kin.points(Q)
        self.rest = np.linalg.norm(np.diff(pts, axis=0), axis=2)  # (n−1, P)
        self.targets = None if self.task is None else self.task.init_targets(self.kin, Q)
        self.straight = float(np.linalg.norm(pts[-1] - pts[0], axis=1).max())
        self._stall = 0
        self._last = _Last()
        self._seg = None
        self.updates = 0
        self._chord_blocked_until = 0  # updates: the chord was found blocked; not checked before
        self.initial_checked = False

    @property
    def n(self) -> int:
        """Number of configurations."""
        return self.Q.shape[0]

    @property
    def goal(self) -> np.ndarray:
        return self.Q[-1]

    def set_start(self, q) -> None:
        """Make ``q`` the first configuration (the robot's reference as it advances); the last
        update's segment lengths no longer hold (:meth:`segment_lengths` measures them)."""
        self.Q[0] = q
        self._seg = None

    def advance_start(self, f: float) -> None:
        """Move the first configuration (and its task target) the fraction f towards the second."""
        self.Q[0] = self.Q[0] + f * (self.Q[1] - self.Q[0])
        if self.targets is not None:
            self.targets[0] = self.task.blend(self.targets[0], self.targets[1], f)

    def drop_first(self) -> None:
        """Remove the first configuration (the robot has passed it); the next one becomes q^0."""
        if self.n <= 2:
            return
        if getattr(self, "_seg", None) is not None and self._seg.shape[0] == self.n - 1:
            self._seg = self._seg[1:]
        self.Q = self.Q[1:]
        self.rest = self.rest[1:]
        if self.targets is not None:
            self.targets = self.targets[1:]

    def length(self, points=None) -> float:
        """Path length of the fastest control point (m)."""
        p = self.kin.points(self.Q) if points is None else points
        return float(np.linalg.norm(np.diff(p, axis=0), axis=2).sum(axis=0).max())

    def segment_lengths(self) -> np.ndarray:
        """(n−1,) largest control-point displacement per segment at the last update (m)."""
        seg = getattr(self, "_seg", None)
        if seg is not None and seg.shape[0] == self.n - 1:
            return seg.copy()  # from the last update (before its step of at most max_step)
        return _segment_lengths(self.kin.points(self.Q))

    # ------------------------------------------------------------------ checks
    def clearance(self, Q, obstacles: Obstacles) -> StripClearance:
        """Clearance of configurations Q (K, nq) against obstacles (see strip_clearance)."""
        st = self.kin.forward(Q)
        return self._clearance(st, obstacles)

    def _clearance(self, st, obstacles, t=None, d_cap=None):
        """strip_clearance of the kinematic state ``st``; distances capped at ``d_cap`` (m;
        default the influence distance or 2 spacings: exact forces; :meth:`is_free` caps at its
        margin, where only distances below it matter and the broad phase keeps fewer pairs)."""
        p = self.params
        has_h = bool(np.any(obstacles.human)) if obstacles.n else False
        if d_cap is None:
            d_cap = max(p.d0_human if has_h else p.d0, 2.0 * p.spacing)
        return strip_clearance(st.points, st.group_centres, self.kin.group_lo, self.kin.group_hi,
                               self.kin.group_radius, self.kin.radii, obstacles, d_cap=d_cap,
                               d0=p.d0, k_r=p.k_r, d0_human=p.d0_human if has_h else None, t=t)

    def human_distance(self, q, obstacles: Obstacles, d_cap: float = 10.0) -> float:
        """Least distance (m) between the protective hull at ``q`` (nq,) and the people among
        ``obstacles`` (``min_p min_j d_j(x_p) − ρ_p``, sphere surfaces to people's surfaces, the
        obstacles as given), capped at ``d_cap`` (m); +inf without people. The compiled
        clearance when the kernel is on (:meth:`is_free`'s), else the numpy distances."""
        q = finite_vector(q, self.kin.nq, "ElasticStrip.human_distance q")
        d_cap = number(d_cap, "ElasticStrip.human_distance d_cap (m)", 0.0, lo_open=True)
        if not (obstacles.n and np.any(obstacles.human)):
            return np.inf
        Q = q.reshape(1, -1)
        if self._kernel is not None:
            _, hd = compiled.clearance(self._kernel, np.ascontiguousarray(Q), obstacles,
                                       d_cap=d_cap)
            return float(hd.min())
        D = distance_matrix(self.kin.points(Q)[0], obstacles, select=obstacles.human)
        return float(min((D.min(axis=0) - self.kin.radii).min(), d_cap))

    def _predicting(self, obstacles: Obstacles) -> bool:
        return bool(self.speed) and self.params.predict > 0 and obstacles.n > 0 \
            and obstacles.moving

    def is_free(self, Q, obstacles: Obstacles, margin: float | None = None,
                start=None) -> np.ndarray:
        """(K,) bool: configurations whose every control sphere is at least ``margin`` (default
        d_min; d_min_human from people) from every obstacle. With ``start`` (nq,) and the
        prediction on (see StripParams.predict), configuration q meets the moving obstacles
        where they will be when the robot, leaving ``start`` now, gets there at the earliest:
        ``t = min(max_i |p_i(q) − p_i(start)| / speed, predict)`` (as the strip will see it)."""
        Q = np.atleast_2d(Q)
        m = self.params.d_min if margin is None else margin
        has_h = bool(obstacles.n) and bool(np.any(obstacles.human))
        cap = max(m, self.params.d_min_human) if has_h else m
        predict = start is not None and self._predicting(obstacles)
        if self._kernel is not None:  # the compiled clearance (kernel/strips.cpp)
            d, hd = compiled.clearance(
                self._kernel, np.ascontiguousarray(Q, dtype=float), obstacles,
                np.asarray(start, dtype=float) if predict else None,
                self.speed if predict else 0.0, self.params.predict, cap + 1e-9)
            return self._free(d, hd, obstacles, m)
        st = self.kin.forward(Q)
        t = None
        if predict:
            p0 = self.kin.points(np.asarray(start, dtype=float))[0]
            far = np.linalg.norm(st.points - p0, axis=2).max(axis=1)
            t = np.minimum(far / self.speed, self.params.predict)
        cl = self._clearance(st, obstacles, t, d_cap=cap + 1e-9)
        return self._free(cl.distance, cl.human_distance, obstacles, m)

    def free_states(self, st: KinematicState, obstacles: Obstacles, margin: float) -> np.ndarray:
        """(K,) bool: the configurations of the kinematic state ``st`` whose every control sphere
        is at least ``margin`` (m; ``d_min_human`` from people) from the obstacles as given."""
        has_h = bool(obstacles.n) and bool(np.any(obstacles.human))
        cap = max(margin, self.params.d_min_human) if has_h else margin
        cl = self._clearance(st, obstacles, d_cap=cap + 1e-9)
        return self._free(cl.distance, cl.human_distance, obstacles, margin)

    def _free(self, distance, human_distance, obstacles: Obstacles, m: float) -> np.ndarray:
        """(K,) bool from the (K, P) clearances (m): every point ≥ m, ≥ d_min_human from people."""
        ok = distance.min(axis=1) >= m
        if obstacles.n and np.any(obstacles.human):
            ok &= human_distance.min(axis=1) >= max(m, self.params.d_min_human)
        return ok

    # ------------------------------------------------------------------ the update
    def evaluate(self, obstacles: Obstacles) -> StripEvaluation:
        """Kinematics, clearance, tunnel, forces and ``Δq`` of the current strip (the compiled
        kernel when it is on, else :meth:`_evaluate_numpy`, the reference). Sets ``rest[0]`` to
        the first segment's current lengths (the executor moves q^0 along it)."""
        if self._kernel is None:
            return self._evaluate_numpy(obstacles)
        joint = type(self.task) is JointTask  # the kernel projects; other tasks: _project
        pred = self._predicting(obstacles)
        (x, R, o, ax, d, hd, hu, f, pot, steps, gaps, ic, br, seg, dq, pairs, mc, mch, length,
         connected, *rest) = compiled.evaluate(
            self._kernel, self.Q, self.rest, obstacles, self.task.index64 if joint else None,
            self.targets if joint else None, obstacles.velocity if pred else None,
            self.speed if pred else 0.0, self.params.predict)
        ev = StripEvaluation(KinematicState(self.Q, R, o, ax, x),
                             StripClearance(d, f, pot, hu, hd, pairs),
                             Tunnel(gaps, br, ic, connected), steps, seg, dq, mc, mch, length,
                             *rest)
        return ev if self.task is None or joint else self._project(ev)

    def _project(self, ev: StripEvaluation) -> StripEvaluation:
        """The task-consistent modification: Δq projected by the task, clamped to 4 max_step."""
        dq = self.task.project(self.kin, ev.st, self.Q, ev.dq, self.targets, self.Winv)
        dq[-1] = 0.0
        np.minimum(dq, self._max_task_step, out=dq)
        np.maximum(dq, -self._max_task_step, out=dq)
        return ev._replace(dq=dq, Q=self.Q + dq, moved=float(np.abs(dq).max()))

    def _evaluate_numpy(self, obstacles: Obstacles) -> StripEvaluation:
        """The reference of :meth:`evaluate`, in whole-array numpy (see the module doc)."""
        p = self.params
        kin = self.kin
        st = kin.forward(self.Q)
        pts = st.points
        steps = np.sqrt(np.einsum("jpc,jpc->jp", *(2 * (np.diff(pts, axis=0),))))  # (n−1, P)
        seg = steps.max(axis=1)
        t = None
        if self._predicting(obstacles):  # arrival time of the robot at each configuration
            t = np.minimum(np.concatenate([[0.0], np.cumsum(seg)]) / self.speed, p.predict)
        cl = self._clearance(st, obstacles, t)
        # tunnel check with d_min (d_min_human from people)
        dmin = np.where(cl.human, p.d_min_human, p.d_min) if cl.human.any() else p.d_min
        # the executor moves q^0 along the first segment: its rest length is its current length
        self.rest[0] = np.maximum(steps[0], 1e-9)
        tun = check_tunnel(pts, np.minimum(cl.distance, cl.human_distance), dmin, steps=steps)
        # forces on control points
        F = internal_forces(pts, self.rest, p.k_c)
        F += cl.force
        Qg = kin.generalized_force(st, F)
        dq = p.step * Qg * self.Winv
        if self.q_posture is not None and p.k_posture > 0:  # NaN entries of q_posture: free
            e = self.Q - self.q_posture
            dq -= p.step * p.k_posture * np.where(self.active & ~np.isnan(self.q_posture), e, 0.0)
        dq[-1] = 0.0
        if not p.move_start:
            dq[0] = 0.0
        # (the start only yields to obstacles: F_int is zero on the end configurations)
        np.clip(dq, -self.max_step, self.max_step, out=dq)
        mc = float(cl.distance.min()) if cl.distance.size else np.inf
        mch = float(cl.human_distance.min()) if obstacles.n and np.any(obstacles.human) \
            else np.inf
        need = tun.broken | (seg > 1.5 * p.spacing)
        crowded = seg[:-1] + seg[1:] < 0.75 * p.spacing
        crowded[:1] = False  # keep the configuration next to the robot
        ev = StripEvaluation(st, cl, tun, steps, seg, dq, mc, mch,
                             float(steps.sum(axis=0).max()), need, crowded,
                             bool(tun.in_collision.any()), bool(need.any()), bool(crowded.any()),
                             int(tun.broken.sum()), self.Q + dq, float(np.abs(dq).max()))
        return ev if self.task is None else self._project(ev)

    def update(self, obstacles: Obstacles) -> StripStatus:
        """One strip update against the obstacles as perceived now (see the module doc). After
        the first (which checks the plan as given), with the kernel on and no
        :class:`FrameTask`, the whole update is one compiled call (:meth:`_update_compiled`);
        what follows here is its reference."""
        t0 = time.perf_counter()
        if self._kernel is not None and self.initial_checked \
                and not isinstance(self.task, FrameTask):
            return self._update_compiled(obstacles, t0)
        p = self.params
        n = self.n
        ev = self.evaluate(obstacles)
        st, cl, tun, seg = ev.st, ev.cl, ev.tun, ev.seg
        status = StripStatus(n=n, pairs=cl.pairs, min_clearance=ev.min_clearance,
                             min_clearance_human=ev.min_clearance_human, length=ev.length,
                             gaps=ev.broken)
        if not self.initial_checked:  # the plan as given, checked as the planner checks it
            self.initial_checked = True
            bad = ev.tun.in_collision if not self._predicting(obstacles) else \
                ~self.is_free(self.Q, obstacles, start=self.Q[0])
            if bad.any():
                j = int(np.flatnonzero(bad)[0])
                status.failure = "initial_collision"
                status.message = f"the plan is in collision at configuration {j} of {n}"
                return self._finish(status, t0, st, cl, tun)
        self.Q = ev.Q
        status.moved = ev.moved
        if p.straighten > 0.0 and n >= 3 and not isinstance(self.task, FrameTask):
            status.moved = max(status.moved, self._straighten(ev, obstacles))
        # failures: a configuration too close (ahead of the robot), a gap insertion cannot close
        self._seg = seg
        # distance along the strip of each configuration from the robot (fastest control point)
        along = near = None
        if ev.collision:
            along = np.concatenate([[0.0], np.cumsum(seg)])
            near = along <= p.horizon
            msg = self._collision_message(tun, cl, along)
            if np.any(tun.in_collision & near):
                status.failure = "collision"
                status.message = msg
                return self._finish(status, t0, st, cl, tun)
            status.ahead = msg
        # structure: insert where a gap opens or the spacing grows; remove where crowded
        if ev.any_need:
            if near is None:
                near = np.concatenate([[0.0], np.cumsum(seg)]) <= p.horizon
            room = p.max_configs - n
            idx = np.flatnonzero(ev.need)
            if room < idx.size:
                if np.any(tun.broken & near[:-1]) and room <= 0:
                    status.failure = "tunnel_broken"
                    status.message = self._gap_message(tun)
                    return self._finish(status, t0, st, cl, tun)
                idx = idx[:max(room, 0)]
            if idx.size:
                self._seg = None
                self._insert(idx)
                status.inserted = int(idx.size)
        elif n > 3 and ev.any_crowded:  # does skipping j keep j−1 and j+1 connected?
            c = np.flatnonzero(ev.crowded)
            dd = np.maximum(cl.distance, 0.0)
            pts = st.points
            gap_skip = np.linalg.norm(pts[c + 2] - pts[c], axis=2) - (dd[c + 2] + dd[c])
            ok = np.all(gap_skip <= 0.0, axis=1)
            if ok.any():
                j = int(c[np.flatnonzero(ok)[0]]) + 1
                self._seg = None
                self._remove(j)
                status.removed = 1
        self._progress(status)
        return self._finish(status, t0, st, cl, tun)

    def _update_compiled(self, obstacles: Obstacles, t0: float) -> StripStatus:
        """:meth:`update` after the first as one call of the kernel (:func:`compiled.update_strip
        <opspace.strips.compiled.update_strip>`: evaluation, :meth:`_straighten`, the failures,
        :meth:`_insert` / :meth:`_remove`); here only its status and messages."""
        p = self.params
        n = self.n
        pred = self._predicting(obstacles)
        joint = self.task is not None
        u = compiled.update_strip(
            self._kernel, self.Q, self.rest, self.targets if joint else None, obstacles,
            self.task.index64 if joint else None, obstacles.velocity if pred else None,
            self.speed if pred else 0.0, p.predict,
            check_chord=self.updates >= self._chord_blocked_until)
        self.Q, self.rest = u.Q, u.rest
        if joint:
            self.targets = u.targets
        if u.chord_checked and not u.chord_free:
            self._chord_blocked_until = self.updates + CHORD_RECHECK
        cl = u.clearance
        tun = Tunnel(u.gaps, u.broken, u.in_collision, not u.collision and u.n_broken == 0)
        status = StripStatus(n=n, pairs=cl.pairs, min_clearance=u.min_clearance,
                             min_clearance_human=u.min_clearance_human, length=u.length,
                             gaps=u.n_broken, moved=u.moved, inserted=u.inserted,
                             removed=u.removed)
        self._seg = None if u.inserted or u.removed else u.seg
        if u.collision:
            msg = self._collision_message(tun, cl, np.concatenate([[0.0], np.cumsum(u.seg)]))
            if u.failure == 1:
                status.failure, status.message = "collision", msg
                return self._finish(status, t0, None, cl, tun)
            status.ahead = msg
        if u.failure == 2:
            status.failure, status.message = "tunnel_broken", self._gap_message(tun)
            return self._finish(status, t0, None, cl, tun)
        self._progress(status)
        return self._finish(status, t0, None, cl, tun)

    def _collision_message(self, tun: Tunnel, cl: StripClearance, along) -> str:
        """The first configuration in collision, ``along`` (n,) m from the robot."""
        j = int(np.flatnonzero(tun.in_collision)[0])
        return (f"configuration {j} of {tun.in_collision.size} ({along[j]:.2f} m ahead) is "
                f"{cl.distance[j].min():.3f} m from an obstacle (< d_min): the tunnel is closed")

    @staticmethod
    def _gap_message(tun: Tunnel) -> str:
        j = int(np.flatnonzero(tun.broken)[0])
        return (f"gap of {tun.gaps[j].max():.3f} m between configurations {j} and {j + 1} and "
                f"no room for more configurations")

    def _progress(self, status: StripStatus) -> None:
        """The local minimum (a failure of ``status``): held against an obstacle without moving
        (``stall_updates`` in a row), or a detour over ``max_length_ratio``."""
        p = self.params
        if status.length > p.max_length_ratio * max(self.straight, 1e-6) and self.straight > 0.05:
            status.failure = "local_minimum"
            status.message = (f"detour {status.length:.2f} m > {p.max_length_ratio}× the straight "
                              f"distance {self.straight:.2f} m")
        elif status.min_clearance < p.d_stall and status.moved < 1e-4:
            self._stall += 1
            if self._stall >= p.stall_updates:
                status.failure = "local_minimum"
                status.message = (f"the strip rests {status.min_clearance:.3f} m from an obstacle "
                                  f"for {self._stall} updates")
        else:
            self._stall = 0

    def _straighten(self, ev: StripEvaluation, obstacles: Obstacles) -> float:
        """Move the configurations out of every influence zone (no repulsion on any of their
        control points) the fraction ``straighten`` of the way to the chord between the held
        ones (:func:`chord_targets`), the update's total change of a coordinate within
        ``max_step`` (or the forces' own, if larger); task joints and inactive coordinates
        stay. Returns the largest total change of this update."""
        free = ~np.any(ev.cl.potential > 0.0, axis=1)
        if self.params.shortcut_margin > 0.0 and not free[1:-1].all() and self._chord_free(obstacles):
            free[:] = True  # the straight path is free: all of the strip contracts to it
        free[[0, -1]] = False
        if not free.any():
            return 0.0
        c = self.params.straighten * (chord_targets(self.Q, self.rest, ~free) - self.Q)
        c[~free] = 0.0
        c[:, ~self.active] = 0.0
        if isinstance(self.task, JointTask):
            c[:, self.task.index] = 0.0
        lim = np.maximum(self.max_step, np.abs(ev.dq))
        total = np.clip(ev.dq + c, -lim, lim)
        self.Q = self.Q + (total - ev.dq)
        return float(np.abs(total).max())

    def _chord_free(self, obstacles: Obstacles) -> bool:
        """The chord from the robot to the goal (:func:`chord_targets`, only the ends held) keeps
        ``shortcut_margin`` (m) from every obstacle where it will be when the robot gets there.
        A chord found blocked is not checked again for :data:`CHORD_RECHECK` updates (the check
        is a whole clearance evaluation; a shortcut then starts at most that many updates late,
        never early)."""
        if self.updates < self._chord_blocked_until:
            return False
        ends = np.zeros(self.n, dtype=bool)
        chord = chord_targets(self.Q, self.rest, ends)
        free = bool(self.is_free(chord, obstacles, margin=self.params.shortcut_margin,
                                 start=self.Q[0]).all())
        if not free:
            self._chord_blocked_until = self.updates + CHORD_RECHECK
        return free

    def _finish(self, status, t0, st, cl, tun):
        self._last = _Last(None, cl, tun.gaps)
        self.updates += 1
        status.n = self.n
        status.update_s = time.perf_counter() - t0
        return status

    def _insert(self, idx: np.ndarray) -> None:
        """Insert the midpoint configuration of each segment j in idx (splitting its rest length)."""
        Q, rest, tg = list(self.Q), list(self.rest), None if self.targets is None else list(self.targets)
        for j in sorted((int(i) for i in idx), reverse=True):
            mid = 0.5 * (Q[j] + Q[j + 1])
            Q.insert(j + 1, mid)
            half = 0.5 * rest[j]
            rest[j] = half
            rest.insert(j + 1, half.copy())
            if tg is not None:
                tg.insert(j + 1, self.task.interpolate(tg[j], tg[j + 1]))
        self.Q = np.array(Q)
        self.rest = np.array(rest)
        if tg is not None:
            self.targets = np.array(tg)

    def _remove(self, j: int) -> None:
        """Remove interior configuration j (its two rest lengths are added)."""
        self.rest = np.concatenate([self.rest[:j - 1], [self.rest[j - 1] + self.rest[j]],
                                    self.rest[j + 1:]])
        self.Q = np.delete(self.Q, j, axis=0)
        if self.targets is not None:
            self.targets = np.delete(self.targets, j, axis=0)

    # ------------------------------------------------------------------ inspection
    def task_error(self) -> np.ndarray:
        """(n,) task error of each configuration (0 without a task)."""
        if self.task is None:
            return np.zeros(self.n)
        return self.task.error(self.kin, self.kin.forward(self.Q), self.targets)

    def last_clearance(self) -> StripClearance | None:
        return self._last.cl

    def copy(self) -> ElasticStrip:
        s = object.__new__(ElasticStrip)  # this strip's state, its own arrays, no last evaluation
        s.__dict__.update(self.__dict__, Q=self.Q.copy(), rest=self.rest.copy(),
                          targets=None if self.targets is None else self.targets.copy(),
                          _last=_Last())
        return s

