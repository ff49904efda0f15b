"""The compiled strip update ``opspace._strips`` (``kernel/strips.cpp``) behind the numpy reference.

One call evaluates a whole strip: batched forward kinematics of the K configurations and their
control points, broad-phase clearance and repulsion against every obstacle (spheres — other
robots' hulls among them —, capsules, boxes), the tunnel check, the internal contraction forces,
``Σ_i J_iᵀ F_i`` and the clamped configuration change ``Δq`` — the numpy reference
:meth:`ElasticStrip._evaluate_numpy <opspace.strips.strip.ElasticStrip>` transcribed, same formulas
in the same order (``tests/test_strips_kernel.py`` compares the two to ~1e-12). After a strip's
first update (which checks the plan as given), :func:`update_strip` is the whole
:meth:`ElasticStrip.update <opspace.strips.strip.ElasticStrip.update>` in that one call: the
evaluation, the straightening towards the chord (``_straighten``, with the shortcut's check of
``_chord_free``), the failures and the insertion or removal of configurations — Python keeps
only the status and its messages (compared update by update with the reference, same test).

The kernel gets the kinematic tree as the constant arrays of :class:`BatchKinematics` (read from
the controller's Pinocchio model): no Pinocchio object crosses to nanobind, and both agree exactly.

On/off: the backend of the kinematics' model (``kin.model.backend``: ``RobotModel.from_mjcf(path,
backend=...)``, :func:`opspace.backend.default` for ``None``), read when a strip is made.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from opspace import backend
from opspace.errors import StateError
from opspace.strips.clearance import StripClearance

if TYPE_CHECKING:
    from opspace.strips.geometry import Obstacles
    from opspace.strips.kinematics import BatchKinematics

__all__ = ["enabled", "KernelParams", "StripUpdate", "WholeUpdate", "strip_kernel",
           "configure_update", "evaluate", "update_strip", "clearance"]


@dataclass(frozen=True)
class KernelParams:
    """The gains and limits the kernel's strip takes (SI units; the fields of
    :class:`~opspace.strips.strip.StripParams` of the same names, which is one). A repulsive
    potential alone (:class:`~opspace.behaviors.obstacles.ObstacleAvoidance`) has no internal
    forces (``k_c = 0``), no insertion (``spacing = 0``) and no collision distance (``d_min = 0``),
    which a strip's parameters do not allow.

    k_c contraction stiffness (N/m); k_r repulsion stiffness (N/m); d0, d0_human influence
    distances (m); d_min, d_min_human collision distances (m); spacing target control-point
    displacement between configurations (m); step α (m/N); move_start: whether configuration 0
    moves."""

    k_c: float
    k_r: float
    d0: float
    d0_human: float
    d_min: float
    d_min_human: float
    spacing: float
    step: float
    move_start: bool


class StripUpdate(NamedTuple):
    """What ``k.update`` returns, by name (the strip's n configurations, P control points, N
    obstacles; see :class:`opspace.strips.strip.StripEvaluation` for their meaning): points
    (n, P, 3), R (n, J, 3, 3), o (n, J, 3), axis (n, J, 3) the kinematics; distance,
    human_distance (n, P) clearances (m); human (n, P) bool; force (n, P, 3) repulsion (N);
    potential (n, P) (J); steps (n−1, P), gaps, in_collision, broken the tunnel; seg (n−1,);
    dq (n, nv) the clamped configuration change; pairs; min_clearance, min_clearance_human (m);
    length (m); connected; need, crowded; collision, any_need, any_crowded; n_broken; Q (n, nv)
    ``Q + dq``; moved ``max |dq|``."""

    points: np.ndarray
    R: np.ndarray
    o: np.ndarray
    axis: np.ndarray
    distance: np.ndarray
    human_distance: np.ndarray
    human: np.ndarray
    force: np.ndarray
    potential: np.ndarray
    steps: np.ndarray
    gaps: np.ndarray
    in_collision: np.ndarray
    broken: np.ndarray
    seg: np.ndarray
    dq: np.ndarray
    pairs: object
    min_clearance: float
    min_clearance_human: float
    length: float
    connected: bool
    need: np.ndarray
    crowded: np.ndarray
    collision: bool
    any_need: bool
    any_crowded: bool
    n_broken: int
    Q: np.ndarray
    moved: float


class WholeUpdate(NamedTuple):
    """What ``k.update_strip`` returns, by name: a whole strip update (n configurations before
    it, P control points). Q, rest, targets: the strip's next configurations (n', nq), rest
    lengths (n'−1, P) and task targets (None without a task) — new arrays when configurations
    were inserted or removed, else ``rest`` and ``targets`` are the ones given (``rest[0]``
    updated in place); clearance: the configurations' clearance as evaluated
    (:class:`~opspace.strips.clearance.StripClearance`);
    gaps (n−1, P), in_collision (n,), broken (n−1,) the tunnel; seg (n−1,) the segments'
    largest control-point displacements (m); min_clearance, min_clearance_human, length (m);
    n_broken; moved the largest change of a coordinate (m or rad); collision: a configuration
    in collision somewhere; failure 0, 1 ("collision") or 2 ("tunnel_broken"); inserted,
    removed: configurations; chord_checked, chord_free: the shortcut's chord was checked, and
    found free."""

    Q: np.ndarray
    rest: np.ndarray
    targets: np.ndarray | None
    clearance: StripClearance
    gaps: np.ndarray
    in_collision: np.ndarray
    broken: np.ndarray
    seg: np.ndarray
    min_clearance: float
    min_clearance_human: float
    length: float
    n_broken: int
    moved: float
    collision: bool
    failure: int
    inserted: int
    removed: int
    chord_checked: bool
    chord_free: bool


def enabled() -> bool:
    """True when ``opspace._strips`` is built and the default backend is compiled."""
    return backend.strips_kernel() is not None


def strip_kernel(kin: BatchKinematics, params: KernelParams, Winv, max_step,
                 c_posture: float, q_posture, posture_mask):
    """A ``_strips.Strip`` for the kinematics ``kin`` and one strip's constants (``params``: a
    :class:`KernelParams`, or the strip's :class:`~opspace.strips.strip.StripParams`, which has
    the same fields), or None when the kernel is off. ``c_posture = α k_posture``;
    ``q_posture`` (nq,) with NaN entries replaced (the ``posture_mask`` (nq,) bool says which
    coordinates are attracted); None: no posture term. The kernel is on when ``kin``'s model has
    the compiled backend (and ``opspace._strips`` is built)."""
    _strips = backend.strips_kernel(kin.model.backend)
    if _strips is None:
        return None
    groups = kin.point_groups
    k = _strips.Strip(kin.parent.astype(np.int64), kin.R_place, kin.t_place, kin.revolute,
                      kin.axis_local, kin.idx_q.astype(np.int64), kin.nq,
                      kin.point_elem.astype(np.int64), kin.point_local, kin.radii,
                      kin.group_lo.astype(np.int64), kin.group_hi.astype(np.int64),
                      np.array([g[3][:3, -1] for g in groups]).reshape(-1, 3), kin.group_radius)
    k.configure(params.k_c, params.k_r, params.d0, params.d0_human, params.d_min,
                params.d_min_human, params.spacing, params.step, params.move_start,
                np.asarray(Winv, float), np.asarray(max_step, float), float(c_posture),
                q_posture, posture_mask)
    return k


def configure_update(k, straighten: float, shortcut_margin: float, max_configs: int,
                     horizon: float, active) -> None:
    """The constants of :func:`update_strip` (the :class:`~opspace.strips.strip.StripParams`
    fields of these names; ``straighten`` 0 when the strip does not straighten; ``active`` (nv,)
    bool, the coordinates the strip may change)."""
    k.configure_update(float(straighten), float(shortcut_margin), int(max_configs),
                       float(horizon), np.asarray(active, dtype=bool))


def update_strip(k, Q: np.ndarray, rest: np.ndarray, targets, o: Obstacles, task_cols=None,
                 velocity=None, speed: float = 0.0, horizon: float = 0.0,
                 check_chord: bool = True) -> WholeUpdate:
    """``k.update_strip``: a whole :meth:`ElasticStrip.update
    <opspace.strips.strip.ElasticStrip.update>` after its first (:class:`WholeUpdate`) — the
    evaluation of :func:`evaluate` (same arguments), then the straightening towards the chord
    (with the shortcut's chord checked when ``check_chord``), the failures "collision" and
    "tunnel_broken", and the insertion or removal of configurations."""
    try:
        r = k.update_strip(
            Q, rest, targets, o.sphere_centres, o.sphere_radii, o.capsule_a, o.capsule_axis,
            o.capsule_inv_l2, o.capsule_radii, o.capsule_perp, o.box_centres, o.box_rotations,
            o.box_half_sizes, o.human, task_cols, velocity, speed, horizon, o.turn_lo, o.turn_hi,
            check_chord)
    except ValueError as e:  # shapes or non-finite configurations: the reference's error type
        raise StateError(str(e)) from None
    return WholeUpdate(*r[:3], StripClearance(*r[3:9]), *r[9:])


def evaluate(k, Q: np.ndarray, rest: np.ndarray, o: Obstacles, task_cols=None,
             targets=None, velocity=None, speed: float = 0.0, horizon: float = 0.0
             ) -> StripUpdate:
    """``k.update`` (:class:`StripUpdate`); with ``task_cols``
    (int64) and ``targets`` Δq has the :class:`JointTask` projection; with ``velocity`` (N, 3)
    and ``speed`` > 0 the obstacles are met where they will be (``horizon`` s at most; reflected
    at their turning points ``o.turn_lo``/``o.turn_hi``, if learned). Sets
    ``rest[0]`` to the first segment's lengths as the reference does."""
    try:
        return StripUpdate(*k.update(Q, rest, o.sphere_centres, o.sphere_radii, o.capsule_a,
                                     o.capsule_axis, o.capsule_inv_l2, o.capsule_radii,
                                     o.capsule_perp, o.box_centres, o.box_rotations,
                                     o.box_half_sizes, o.human, task_cols, targets, velocity,
                                     speed, horizon, o.turn_lo, o.turn_hi))
    except ValueError as e:  # shapes or non-finite configurations: the reference's error type
        raise StateError(str(e)) from None


def clearance(k, Q: np.ndarray, o: Obstacles, start=None, speed: float = 0.0,
              horizon: float = 0.0, d_cap: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """``k.clearance``: (distance, human_distance) (n, P) of the configurations ``Q`` (n, nq)
    against ``o``, capped at ``d_cap`` (m) — :func:`~opspace.strips.clearance.strip_clearance`'s
    distances without the forces, for :meth:`ElasticStrip.is_free
    <opspace.strips.strip.ElasticStrip.is_free>`. With ``start`` (nq,) and ``speed`` > 0 the
    moving obstacles are met where they will be when the robot, leaving ``start`` now, gets to
    configuration j at the earliest, ``t_j = min(max_i |p_i(q_j) − p_i(start)| / speed,
    horizon)`` (reflected at the learned turning points)."""
    try:
        return k.clearance(Q, start, speed, horizon, d_cap, o.sphere_centres, o.sphere_radii,
                           o.capsule_a, o.capsule_axis, o.capsule_inv_l2, o.capsule_radii,
                           o.capsule_perp, o.box_centres, o.box_rotations, o.box_half_sizes,
                           o.human, o.velocity, o.turn_lo, o.turn_hi)
    except ValueError as e:  # shapes or non-finite configurations: the reference's error type
        raise StateError(str(e)) from None
