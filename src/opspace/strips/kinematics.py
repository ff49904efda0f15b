"""Batched kinematics of an elastic strip: K configurations at once, in whole-array numpy.

The strip needs, for each of its K configurations ``q^j``, the world positions of the protective
hull's control points ``p_i(q^j)`` and the map of point forces to joint-space forces
``Q^j = Σ_i J_i(q^j)ᵀ F_i^j``. Pinocchio does one configuration per call; here the kinematic tree
(read from the controller's Pinocchio model, so both agree exactly) is walked once per *joint* and
each step is vectorised over the K configurations:

``R_j = R_parent(j) · R_placement,j · exp([a_j]× q_j)``,  ``o_j = o_parent(j) + R_parent(j) t_placement,j``
(revolute about the unit axis ``a_j``; prismatic: ``o_j += R_j a_j q_j``).

``Jᵀ F`` never forms a Jacobian: with ``ω_j = R_j a_j`` the world axis of joint j and
``D[j, i] = 1`` when point i rides on a body that joint j moves,

- revolute: ``Q_j = ω_j · Σ_i D[j,i] (p_i − o_j) × F_i = ω_j · (M_j − o_j × F_j)``,
- prismatic: ``Q_j = ω_j · F_j``,

with ``F_j = Σ_i D[j,i] F_i`` and ``M_j = Σ_i D[j,i] p_i × F_i`` (a wrench accumulation, O(K·P)).
Explicit point Jacobians (``∂p_i/∂q = ω_j × (p_i − o_j)`` or ``ω_j``) are available for tests
and for task frames.

Supports trees of one-degree-of-freedom joints (revolute/prismatic, axis-aligned or not,
Pinocchio composite joints of those — MJCF bodies with several joints). Units: m, rad, N, N·m.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from opspace._math import skew
from opspace.errors import ConfigError, FrameNotFoundError, StateError
from opspace.model import RobotModel
from opspace.strips.hull import ProtectiveHull

__all__ = ["BatchKinematics", "KinematicState"]

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _elementary(jm) -> tuple[str, np.ndarray]:
    """("revolute"|"prismatic", unit axis in the joint frame) of a one-DOF Pinocchio joint."""
    name = jm.shortname()
    for prefix, kind in (("JointModelR", "revolute"), ("JointModelP", "prismatic")):
        if name.startswith(prefix):
            rest = name[len(prefix):]
            if rest in _AXES:
                return kind, np.array(_AXES[rest])
            if rest in ("evoluteUnaligned", "rismaticUnaligned"):
                a = np.asarray(jm.axis, dtype=float)
                return kind, a / np.linalg.norm(a)
    raise ConfigError(f"batched strip kinematics supports revolute/prismatic joints only, got {name}")


@dataclass
class KinematicState:
    """Kinematics of K configurations (all arrays have the batch dimension K first).

    q: (K, nq). R: (K, nj+1, 3, 3), o: (K, nj+1, 3): world rotation and origin of every elementary
    joint frame (index 0 = the world). axis: (K, nj, 3) world joint axes ω_j. points: (K, P, 3)
    control-point centres (m). group_centres: (K, G, 3) centres of the bounding spheres of the
    groups of points that ride on one joint (radii ``BatchKinematics.group_radius``).
    """

    q: np.ndarray
    R: np.ndarray
    o: np.ndarray
    axis: np.ndarray
    points: np.ndarray
    group_centres: np.ndarray | None = None  # (K, G, 3) bounding-sphere centres of point groups

    @property
    def K(self) -> int:
        return self.q.shape[0]


class BatchKinematics:
    """Forward kinematics, control points and ``Jᵀ F`` of a robot for K configurations at once.

    Args:
        model: the controller's :class:`RobotModel` (its Pinocchio tree is used).
        hull: a :class:`ProtectiveHull` built from the same robot's MJCF; its ``body_names`` (an
            optional ``prefix`` such as ``"platform1/"`` is stripped) must be body frames of
            ``model``.
        prefix: name prefix of the hull's bodies in a scene, removed to find the model frames.
    """

    def __init__(self, model: RobotModel, hull: ProtectiveHull, *, prefix: str = ""):
        pm = model.pin_model
        self.model, self.hull = model, hull
        self.nq, self.nv = model.nq, model.nv
        if self.nq != self.nv:
            raise ConfigError("batched strip kinematics needs nq == nv (no free/ball joints)")
        # elementary joints: (parent elem, R_place, t_place, kind, axis, idx_q)
        parent, Rp, tp, kinds, axes, iq = [], [], [], [], [], []
        last_elem = {0: 0}  # pinocchio joint id → index (1-based, 0 = world) of its last element
        for j in range(1, pm.njoints):
            jm = pm.joints[j]
            place = pm.jointPlacements[j]
            par = last_elem[pm.parents[j]]
            if jm.shortname() == "JointModelComposite":
                c = jm.extract()
                subs = list(c.joints)
                places = list(c.jointPlacements)
                q0 = jm.idx_q
                for k, (sj, sp) in enumerate(zip(subs, places, strict=True)):
                    M = place * sp if k == 0 else sp
                    kind, a = _elementary(sj)
                    parent.append(par)
                    Rp.append(M.rotation.copy())
                    tp.append(M.translation.copy())
                    kinds.append(kind)
                    axes.append(a)
                    iq.append(q0 + k)
                    par = len(parent)
            else:
                if jm.nq != 1 or jm.nv != 1:
                    raise ConfigError(f"joint {pm.names[j]!r} ({jm.shortname()}) is not one-DOF")
                kind, a = _elementary(jm)
                parent.append(par)
                Rp.append(place.rotation.copy())
                tp.append(place.translation.copy())
                kinds.append(kind)
                axes.append(a)
                iq.append(jm.idx_q)
                par = len(parent)
            last_elem[j] = par
        self.nj = len(parent)
        self.parent = np.array(parent, dtype=np.intp)
        self.R_place = np.array(Rp)
        self.t_place = np.array(tp)
        self.revolute = np.array([k == "revolute" for k in kinds])
        self.axis_local = np.array(axes)
        self.idx_q = np.array(iq, dtype=np.intp)
        self._K1 = np.array([skew(a) for a in axes])
        self._K2 = np.einsum("jab,jbc->jac", self._K1, self._K1)
        self._last_elem = last_elem

        # ancestry: anc[e, f] = True if elementary joint f moves frame e (f == e included)
        anc = np.zeros((self.nj + 1, self.nj), dtype=bool)
        for e in range(1, self.nj + 1):
            anc[e] = anc[self.parent[e - 1]]
            anc[e, e - 1] = True
        self._anc = anc

        # control points in their joint frames
        names = [n[len(prefix):] if prefix and n.startswith(prefix) else n for n in hull.body_names]
        body_elem, body_R, body_t = [], [], []
        for n in names:
            try:
                fid = model.frame_id(n)
            except FrameNotFoundError:
                raise FrameNotFoundError(f"hull body {n!r} is not a frame of {model.name!r}") from None
            f = pm.frames[fid]
            body_elem.append(last_elem[f.parentJoint])
            body_R.append(f.placement.rotation.copy())
            body_t.append(f.placement.translation.copy())
        body_elem = np.array(body_elem, dtype=np.intp)
        bi = hull.body_index
        self.point_elem = body_elem[bi]  # (P,) 1-based elementary joint (0: world-fixed)
        self.point_local = (np.einsum("pij,pj->pi", np.array(body_R)[bi], hull.local_centres)
                            + np.array(body_t)[bi])
        self.radii = np.asarray(hull.radii, dtype=float)
        self.P = self.radii.shape[0]
        # D[j, i]: joint j moves point i  (nj, P)
        self.D = self._anc[self.point_elem].T.astype(float)
        self.dof_of_elem = self.idx_q  # nq == nv: same index
        # constant factors of the local transforms (nj, 4, 4)
        rv = self.revolute[:, None, None]
        H0 = np.zeros((self.nj, 4, 4))
        H0[:, :3, :3] = self.R_place
        H0[:, :3, 3] = self.t_place
        H0[:, 3, 3] = 1.0
        self._H0 = H0
        self._H1 = np.zeros_like(H0)
        self._H2 = np.zeros_like(H0)
        self._H3 = np.zeros_like(H0)
        self._H1[:, :3, :3] = np.where(rv, self.R_place @ self._K1, 0.0)
        self._H2[:, :3, :3] = np.where(rv, self.R_place @ self._K2, 0.0)
        self._H3[:, :3, 3] = np.where(self.revolute[:, None], 0.0,
                                      np.einsum("jab,jb->ja", self.R_place, self.axis_local))
        ph = np.concatenate([self.point_local, np.ones((self.P, 1))], axis=1)
        self.point_groups = []  # (elem, lo, hi, homogeneous local points (4, n)) per joint
        lo = 0
        while lo < self.P:
            hi = lo
            while hi < self.P and self.point_elem[hi] == self.point_elem[lo]:
                hi += 1
            c = self.point_local[lo:hi]
            mid = 0.5 * (c.min(axis=0) + c.max(axis=0))
            self.point_groups.append((int(self.point_elem[lo]), lo, hi,
                                       np.concatenate([ph[lo:hi], [[*mid, 1.0]]]).T.copy()))
            lo = hi
        #: per group of points riding on one joint: index range, bounding sphere radius (m)
        self.group_lo = np.array([g[1] for g in self.point_groups], dtype=np.intp)
        self.group_hi = np.array([g[2] for g in self.point_groups], dtype=np.intp)
        self.group_radius = np.array([
            float(np.max(np.linalg.norm(self.point_local[lo:hi] - C[:3, -1], axis=1)
                         + self.radii[lo:hi])) for _, lo, hi, C in self.point_groups])
        self.G = len(self.point_groups)

    # ------------------------------------------------------------------ forward kinematics
    def forward(self, q) -> KinematicState:
        """Kinematics of the configurations ``q`` (K, nq) or (nq,) → :class:`KinematicState`."""
        Q = np.asarray(q, dtype=np.float64)
        if Q.ndim == 1:
            Q = Q[None]
        if Q.ndim != 2 or Q.shape[1] != self.nq:
            raise StateError(f"q must have shape (K, {self.nq}), got {np.shape(q)}")
        if not np.all(np.isfinite(Q)):
            raise StateError("q has non-finite entries")
        K = Q.shape[0]
        nj = self.nj
        qs = Q[:, self.idx_q].T  # (nj, K): joint-major, so that each joint's block is contiguous
        # every joint's local transform at once:  L = H0 + sin q H1 + (1 − cos q) H2 + q H3
        # (= [R_place exp([a]× q) | t_place] revolute, [R_place | t_place + R_place a q] prismatic)
        L = np.sin(qs)[..., None, None] * self._H1[:, None]
        L += (1.0 - np.cos(qs))[..., None, None] * self._H2[:, None]
        L += qs[..., None, None] * self._H3[:, None]
        L += self._H0[:, None]
        T = np.empty((nj + 1, K, 4, 4))
        T[0] = np.eye(4)
        par = self.parent
        for e in range(nj):
            np.matmul(T[par[e]], L[e], out=T[e + 1])
        T = T.transpose(1, 0, 2, 3)  # (K, nj+1, 4, 4)
        R = T[:, :, :3, :3]
        o = T[:, :, :3, 3]
        axis = np.einsum("keab,eb->kea", R[:, 1:], self.axis_local)
        pts = np.empty((K, self.P, 3))
        gc = np.empty((K, self.G, 3))
        for g, (e, lo, hi, C) in enumerate(self.point_groups):
            x = (T[:, e, :3, :] @ C).transpose(0, 2, 1)
            pts[:, lo:hi] = x[:, :-1]
            gc[:, g] = x[:, -1]
        return KinematicState(Q, R, o, axis, pts, gc)

    # ------------------------------------------------------------------ forces → joint space
    def generalized_force(self, st: KinematicState, F) -> np.ndarray:
        """``Q = Σ_i J_i(q)ᵀ F_i`` (K, nv) for point forces F (K, P, 3) in N → N (prismatic) and
        N·m (revolute), by wrench accumulation (see the module doc)."""
        F = np.asarray(F, dtype=np.float64)
        if F.shape != st.points.shape:
            raise StateError(f"F must have shape {st.points.shape}, got {F.shape}")
        W = np.empty(F.shape[:2] + (6,))
        W[..., :3] = F
        p = st.points
        W[..., 3] = p[..., 1] * F[..., 2] - p[..., 2] * F[..., 1]  # p × F: moment about the origin
        W[..., 4] = p[..., 2] * F[..., 0] - p[..., 0] * F[..., 2]
        W[..., 5] = p[..., 0] * F[..., 1] - p[..., 1] * F[..., 0]
        Wj = self.D @ W  # (K, nj, 6): wrench at the world origin of the points each joint moves
        tau = np.einsum("kjc,kjc->kj", self.spatial_axes(st), Wj)
        out = np.zeros((st.K, self.nv))
        out[:, self.dof_of_elem] = tau
        return out

    def spatial_axes(self, st: KinematicState) -> np.ndarray:
        """(K, nj, 6) joint motion axes at the world origin, ``[v0; ω]``: the columns of the
        world-frame Jacobian (``v0 = o × ω`` revolute, ``v0 = ω``, ``ω = 0`` prismatic)."""
        w = st.axis
        o = st.o[:, 1:]
        S = np.zeros(w.shape[:2] + (6,))
        rv = self.revolute
        S[:, rv, 3:] = w[:, rv]
        a, b = o[:, rv], w[:, rv]
        S[:, rv, 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
        S[:, rv, 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
        S[:, rv, 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
        S[:, ~rv, :3] = w[:, ~rv]
        return S

    def point_jacobians(self, st: KinematicState) -> np.ndarray:
        """Explicit ``∂p_i/∂q`` (K, P, 3, nv) (for tests and small P; the strip never forms it)."""
        K = st.K
        J = np.zeros((K, self.P, 3, self.nv))
        for e in range(self.nj):
            m = self.D[e] > 0
            if not np.any(m):
                continue
            w = st.axis[:, e]  # (K,3)
            if self.revolute[e]:
                col = np.cross(w[:, None, :], st.points[:, m] - st.o[:, e + 1, None, :])
            else:
                col = np.broadcast_to(w[:, None, :], (K, int(m.sum()), 3))
            Jd = J[..., self.dof_of_elem[e]]  # a view (K, P, 3)
            Jd[:, m] = col
        return J

    # ------------------------------------------------------------------ frames
    def frame_poses(self, st: KinematicState, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """World position (K, 3) and rotation (K, 3, 3) of a model frame at each configuration."""
        e, Rf, tf = self._frame(frame)
        Rj, oj = st.R[:, e], st.o[:, e]
        return oj + Rj @ tf, Rj @ Rf

    def frame_jacobians(self, st: KinematicState, frame: str) -> np.ndarray:
        """Frame Jacobians (K, 6, nv), rows [linear; angular], world axes, at the frame origin."""
        e, _, _ = self._frame(frame)
        x, _ = self.frame_poses(st, frame)
        J = np.zeros((st.K, 6, self.nv))
        for f in np.flatnonzero(self._anc[e]):
            w = st.axis[:, f]
            d = self.dof_of_elem[f]
            if self.revolute[f]:
                J[:, :3, d] = np.cross(w, x - st.o[:, f + 1])
                J[:, 3:, d] = w
            else:
                J[:, :3, d] = w
        return J

    def _frame(self, frame: str):
        pm = self.model.pin_model
        f = pm.frames[self.model.frame_id(frame)]
        return self._last_elem[f.parentJoint], f.placement.rotation, f.placement.translation

    # ------------------------------------------------------------------ convenience
    def points(self, q) -> np.ndarray:
        """Control-point centres (K, P, 3) of configurations q (K, nq)."""
        return self.forward(q).points

    def floor_time_reference(self):
        """A callable running Pinocchio's ``computeJointJacobians`` on one configuration: the
        kinematics floor the strip update is benchmarked against (one call per configuration)."""
        pm = self.model.pin_model
        pd = pm.createData()

        def one(q):
            pin.computeJointJacobians(pm, pd, q)
            return pd

        return one
