"""Operational-space dynamic quantities (Khatib 1987), singularity-robust.

For a task with Jacobian ``J`` (m × nv) and the joint-space model ``A q̈ + b + g = Γ``:

- ``Λ = (J A⁻¹ Jᵀ)⁻¹``            operational-space kinetic energy matrix (kg, kg·m²),
- ``J̄ = A⁻¹ Jᵀ Λ``                dynamically consistent generalized inverse of ``J``,
- ``N = I − J̄ J``                 dynamically consistent null-space projector (torques use ``Nᵀ``),
- ``μ = J̄ᵀ b − Λ J̇ q̇``            Coriolis/centrifugal forces in task space (N, N·m),
- ``p = J̄ᵀ g``                    gravity forces in task space (N, N·m).

Near a singularity ``J A⁻¹ Jᵀ`` loses rank. :func:`inverse_inertia_robust` inverts it only on its
well-conditioned eigen-directions (after a diagonal scaling that makes the test independent of
units: linear rows are 1/kg, angular rows 1/(kg·m²)); the dropped directions are reported and are
left to the lower priority levels (the posture). ``Λ`` is then bounded by ``1 / (rcond · s)``
in scaled coordinates and every output stays finite.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from opspace._validate import all_finite
from opspace.errors import ConfigError, StateError
from opspace.model import RobotData, RobotModel

#: Relative eigenvalue threshold below which a task direction is treated as singular.
DEFAULT_RCOND = 1e-3


@dataclass
class OperationalSpace:
    """Operational-space quantities of one task at one state (see module docstring)."""

    J: np.ndarray  # (m, nv)
    Lambda: np.ndarray  # (m, m)
    Lambda_inv: np.ndarray  # (m, m) = J A⁻¹ Jᵀ
    Jbar: np.ndarray  # (nv, m)
    N: np.ndarray  # (nv, nv)
    mu: np.ndarray  # (m,)
    p: np.ndarray  # (m,)
    rank: int  # number of well-conditioned task directions kept
    dropped: np.ndarray  # (m, m - rank) task-space directions handed to the posture

    @property
    def singular(self) -> bool:
        """True when at least one task direction was dropped."""
        return self.rank < self.J.shape[0]


def inverse_inertia_robust(Lambda_inv: np.ndarray, rcond: float = DEFAULT_RCOND,
                           scale: np.ndarray | None = None
                           ) -> tuple[np.ndarray, int, np.ndarray]:
    """Singularity-robust ``Λ = (J A⁻¹ Jᵀ)⁺`` of a symmetric PSD ``Λ⁻¹`` (m × m).

    With ``D = diag(s_ref)^(-1/2)`` and ``D Λ⁻¹ D = U diag(s) Uᵀ``, keep the eigen-directions with
    ``s_i ≥ rcond`` and return ``Λ = D U_k diag(1/s_k) U_kᵀ D``, the rank ``k`` and the dropped
    directions ``D U_dropped`` (task coordinates, unit columns: ``Λ⁻¹ D U_dropped ≈ 0``).
    In these unit-free coordinates a fully controllable direction has ``s ≈ 1`` (the scaled
    matrix has unit diagonal when ``s_ref = diag(Λ⁻¹)``), so the threshold is absolute: a level
    whose projected ``Λ⁻¹`` is zero up to round-off (an empty null space) keeps nothing.
    ``s_ref`` is ``scale`` (the diagonal of the task's *unprojected* ``J A⁻¹ Jᵀ``, for a lower
    priority level whose ``Λ⁻¹`` has been projected through a null space) or, by default,
    ``diag(Λ⁻¹)``.

    ``Λ`` is symmetric PSD and a {1,2}-generalized inverse (``Λ Λ⁻¹ Λ = Λ``), so ``N = I − J̄ J`` is
    still an idempotent projector and dynamic consistency holds exactly on the kept directions.
    """
    d = np.sqrt(np.diagonal(Lambda_inv) if scale is None else scale)
    dmax = d.max() if d.size else 0.0
    if not np.isfinite(dmax) or dmax <= 0.0:
        m = Lambda_inv.shape[0]
        return np.zeros((m, m)), 0, np.eye(m)
    d = np.maximum(d, 1e-12 * dmax)
    Dinv = 1.0 / d
    S = Lambda_inv * np.outer(Dinv, Dinv)
    s, U = np.linalg.eigh(S)
    keep = s >= rcond
    Uk = U[:, keep] * Dinv[:, None]
    Lambda = (Uk / s[keep]) @ Uk.T
    dropped = U[:, ~keep] * Dinv[:, None]
    if dropped.size:
        dropped /= np.linalg.norm(dropped, axis=0)
    return Lambda, int(keep.sum()), dropped


def task_space(data: RobotData, J: np.ndarray, Jdot_v: np.ndarray,
               rcond: float = DEFAULT_RCOND) -> OperationalSpace:
    """Operational-space quantities for an arbitrary task Jacobian at ``data``'s state.

    ``J`` (m × nv) and ``J̇ q̇`` (m,) in the task's coordinates; ``data`` must be updated.
    """
    _check_rcond(rcond)
    if data.kernel is not None:  # the compiled backend: the same formulas
        return OperationalSpace(*data.kernel.task_space(J, Jdot_v, rcond))
    Minv = data.Minv
    JMinv = J @ Minv
    Lambda_inv = JMinv @ J.T
    Lambda_inv = 0.5 * (Lambda_inv + Lambda_inv.T)
    Lambda, rank, dropped = inverse_inertia_robust(Lambda_inv, rcond)
    JbarT = Lambda @ JMinv  # (m, nv) = Λ J A⁻¹ = J̄ᵀ
    N = np.eye(J.shape[1]) - JbarT.T @ J
    g = data.g
    b = data.nle - g
    mu = JbarT @ b - Lambda @ Jdot_v
    p = JbarT @ g
    return OperationalSpace(J=J, Lambda=Lambda, Lambda_inv=Lambda_inv, Jbar=JbarT.T, N=N, mu=mu,
                            p=p, rank=rank, dropped=dropped)


def operational_space(model: RobotModel | RobotData, q, v, frame: str,
                      rows: slice | list[int] | None = None,
                      rcond: float = DEFAULT_RCOND) -> OperationalSpace:
    """Λ, J̄, N, μ, p of the frame ``frame`` at state ``(q, v)`` (see module docstring).

    ``rows`` selects task coordinates of the 6-D frame task ``[linear; angular]`` (e.g.
    ``slice(0, 3)`` for position only). ``model`` may be a :class:`RobotModel` (its own
    :attr:`~opspace.model.RobotModel.data` is updated: as fast as a RobotData of one's own, not for
    concurrent use) or a :class:`RobotData` that is updated in place.
    """
    _check_rcond(rcond)
    data = model.data if isinstance(model, RobotModel) else model
    data.update(q, v)
    if data.kernel is not None:  # the compiled backend: the same formulas
        fid = data.model.frame_id(frame)
        out = OperationalSpace(*data.kernel.operational_space(fid, _rows(rows), rcond))
    else:
        J = data.jacobian(frame)
        Jdot_v = data.frame_Jdot_v(frame)
        if rows is not None:
            idx = _rows(rows)
            J, Jdot_v = J[idx], Jdot_v[idx]
        out = task_space(data, np.ascontiguousarray(J), np.ascontiguousarray(Jdot_v), rcond)
    if not (all_finite(out.mu) and all_finite(out.p)):  # finite state, overflowing dynamics
        raise StateError(f"state beyond physical plausibility (max |v| = "
                         f"{np.abs(data.v).max():.3g}): non-finite μ or p")
    return out


_ALL_ROWS = [0, 1, 2, 3, 4, 5]


def _rows(rows) -> list[int]:
    """Row selection of a 6-D frame task (None, a slice, indices or a mask) as a list of indices."""
    if rows is None:
        return _ALL_ROWS
    if isinstance(rows, slice):
        idx = list(range(6)[rows])
    else:
        try:
            idx = [int(r) for r in np.arange(6)[rows]]
        except (IndexError, TypeError, ValueError):
            raise ConfigError(f"rows must select rows of a 6-D frame task (indices in [0, 6) or "
                              f"a 6-mask), got {rows!r}") from None
    return idx


def _check_rcond(rcond) -> None:
    """rcond is a threshold on unit-free eigenvalues: in (0, 1) (NaN would drop every task)."""
    if not 0.0 < rcond < 1.0:
        raise ConfigError(f"rcond must be a number with 0 < rcond < 1, got {rcond!r}")
