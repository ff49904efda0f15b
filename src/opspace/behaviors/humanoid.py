"""Humanoid posture behaviours.

Behaviours (potentials ``V(q)`` in J with gradients ``∇V`` in N·m, like :mod:`.posture`):

- :class:`UprightTorso` — ``V = K (1 − u·e_up)``, ``u`` the torso's long axis: ``≈ ½ K θ²`` for a
  tilt ``θ``;
- :class:`Gaze` — ``V = K (1 − u·d̂)``, ``u`` the head's gaze axis, ``d̂`` the unit line of sight
  from the eyes to a target point;
- :class:`SelfCollisionAvoidance` — ``V = Σ_pairs ½ K_p (d_0 − d_p)²`` for ``d_p < d_0``, ``d_p``
  the surface distance between two link capsules (the pairs MuJoCo checks for self-collision).

Gains are bandwidths² (1/s²) scaled by inertia, as everywhere: ``K = k A_jj`` with ``A_jj`` the
inertia of the coordinate that mainly moves the axis (waist pitch, neck pitch) at the neutral
configuration, and ``K_p = k m_p`` with ``m_p`` the lighter of the two bodies' subtree masses.

The humanoid's tasks are :class:`opspace.tasks.PointingTask` (gaze, upright torso as levels) and
:class:`opspace.tasks.TaskStack` (both hands as one level).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin

from opspace import backend
from opspace._validate import HeldArray, finite_vector, held_entry
from opspace.behaviors.base import Behavior, joint_inertia
from opspace.errors import ConfigError, FrameNotFoundError, ModelLoadError
from opspace.model import RobotData, RobotModel
from opspace.tasks.pointing import axis_index

_TINY = 1e-12


def _gain(model: RobotModel, k: float, joint: str, name: str) -> float:
    k = float(k)
    if not (np.isfinite(k) and k >= 0):
        raise ConfigError(f"{name}: k must be finite and ≥ 0, got {k}")
    return k * float(joint_inertia(model)[model.dof_index(joint)])


# ----------------------------------------------------------------------------- pointing potentials
class UprightTorso(Behavior):
    """Keeps a body axis vertical: ``V = K (1 − u·e_up)`` (J), ``u = R_frame e_axis``.

    ``V ≈ ½ K θ²`` for a small tilt ``θ``; a rotation about the vertical costs nothing.
    ``∇V = −K J_ωᵀ (u × e_up)`` (N·m), ``J_ω`` the frame's angular Jacobian.
    ``K = k A_jj`` (N·m/rad): ``k`` in 1/s², ``A_jj`` the inertia of ``joint`` at the neutral
    configuration.
    """

    name = "upright_torso"
    up = HeldArray((3,))  # unit, world

    def __init__(self, model: RobotModel, frame: str = "chest", axis: str = "z", k: float = 25.0,
                 joint: str = "waist_pitch", up=(0.0, 0.0, 1.0)):
        self.frame = model.frame_id(frame)
        self.axis = axis_index(axis, self.name)
        up = finite_vector(up, 3, "up")
        if np.linalg.norm(up) < _TINY:
            raise ConfigError(f"{self.name}: 'up' must be a non-zero vector")
        self.up = up / np.linalg.norm(up)
        self._K = np.array([_gain(model, k, joint, self.name)])

    K = held_entry("_K", 0, "``K = k A_jj`` (N·m/rad)")

    def tilt(self, data: RobotData) -> float:
        """Angle between the axis and the vertical (rad)."""
        u = data.frame_pose(self.frame)[1][:, self.axis]
        return float(np.arctan2(np.linalg.norm(np.cross(u, self.up)), u @ self.up))

    def potential(self, data: RobotData) -> float:
        u = data.frame_pose(self.frame)[1][:, self.axis]
        return self.K * (1.0 - float(u @ self.up))

    def gradient(self, data: RobotData) -> np.ndarray:
        u = data.frame_pose(self.frame)[1][:, self.axis]
        Jw = data.jacobian(self.frame)[3:]
        return -self.K * (np.cross(u, self.up) @ Jw)

    def compiled(self, data: RobotData):
        return backend.spec.UprightSpec(self.frame, self.axis, self.up, self._K)


class Gaze(Behavior):
    """Turns the head's gaze axis towards a target point: ``V = K (1 − u·d̂)`` (J),

    ``u = R_head e_axis``, ``d̂ = (p_t − p_eye) / ρ``, ``ρ = ‖p_t − p_eye‖``. With the frame's
    Jacobian ``[J_v; J_ω]`` at the eye point,
    ``∇V = −K [J_ωᵀ (u × d̂) − J_vᵀ (I − d̂ d̂ᵀ) u / ρ]`` (N·m): the head turns, and moving the eyes
    sideways also counts. ``K = k A_jj`` (``joint`` = the neck pitch by default).
    ``set_target(p_t)`` in world coordinates (m).
    """

    name = "gaze"
    target = HeldArray((3,))  # m, world

    def __init__(self, model: RobotModel, frame: str = "head", axis: str = "x", k: float = 25.0,
                 joint: str = "neck_pitch", target=(1.0, 0.0, 1.5)):
        self.frame = model.frame_id(frame)
        self.axis = axis_index(axis, self.name)
        self._K = np.array([_gain(model, k, joint, self.name)])
        self.set_target(target)

    K = held_entry("_K", 0, "``K = k A_jj`` (N·m/rad)")

    def set_target(self, target) -> None:
        self.target = target

    def _geometry(self, data: RobotData):
        p, R = data.frame_pose(self.frame)
        r = self.target - p
        rho = float(np.linalg.norm(r))
        if rho < 1e-6:
            raise ConfigError(f"{self.name}: target is at the eye point")
        return R[:, self.axis], r / rho, rho

    def angle(self, data: RobotData) -> float:
        """Angle between the gaze axis and the line of sight (rad)."""
        u, d, _ = self._geometry(data)
        return float(np.arctan2(np.linalg.norm(np.cross(u, d)), u @ d))

    def potential(self, data: RobotData) -> float:
        u, d, _ = self._geometry(data)
        return self.K * (1.0 - float(u @ d))

    def gradient(self, data: RobotData) -> np.ndarray:
        u, d, rho = self._geometry(data)
        J = data.jacobian(self.frame)
        w_lin = (u - d * (d @ u)) / rho
        return -self.K * (np.cross(u, d) @ J[3:] - w_lin @ J[:3])

    def compiled(self, data: RobotData):
        return backend.spec.GazeSpec(self.name, self.frame, self.axis, self.target, self._K)


# ----------------------------------------------------------------------------- self-collision
def segment_closest_points(p1, q1, p2, q2):
    """Closest points of segment pairs ``[p1, q1]`` and ``[p2, q2]`` (each (P, 3), m).

    Returns ``(c1, c2)`` (P, 3). Ericson, *Real-Time Collision Detection* (2005) §5.1.9, vectorised;
    zero-length segments (spheres) are handled.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    a_ok, e_ok = a > _TINY, e > _TINY
    a_safe, e_safe = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > _TINY * np.maximum(a * e, _TINY),
                 np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_safe
    lo, hi = t < 0.0, t > 1.0
    s = np.where(lo, np.clip(-c / a_safe, 0.0, 1.0), np.where(hi, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments
    s = np.where(~a_ok, 0.0, np.where(~e_ok, np.clip(-c / a_safe, 0.0, 1.0), s))
    t = np.where(~e_ok, 0.0, np.where(~a_ok, np.clip(f / e_safe, 0.0, 1.0), t))
    return p1 + d1 * s[:, None], p2 + d2 * t[:, None]


class SelfCollisionAvoidance(Behavior):
    """Repulsion between link capsules: ``V = Σ_p ½ K_p max(0, d_0 − d_p)²`` (J).

    ``d_p = ‖c_1 − c_2‖ − r_1 − r_2`` is the surface distance of the pair's capsules (closest
    axis points ``c_1``, ``c_2``, radii ``r``; a sphere is a capsule of zero length), so
    ``∂d_p/∂q = nᵀ (J_{c_1} − J_{c_2})`` with ``n = (c_1 − c_2)/‖c_1 − c_2‖`` and the point
    Jacobians ``J_c = J_v − [c − o]× J_ω`` of each capsule's body (the closest points may be held
    fixed on their bodies: they minimise the distance). ``∇V = −Σ_p K_p (d_0 − d_p) ∂d_p/∂q``
    (N·m). ``K_p = k m_p`` (N/m): ``k`` in 1/s², ``m_p`` the lighter of the two bodies' subtree
    masses (kg). ``V`` is continuously differentiable (its gradient vanishes at ``d_0``).

    The capsules and spheres are read from the robot's MJCF (its constant geometry, not the
    simulation); ``pairs`` are geom-name pairs, by default
    :func:`opspace.robots.humanoid.self_collision_pairs` — exactly the pairs MuJoCo checks.
    """

    name = "self_collision"
    stiffness = HeldArray()  # (P,) K_p (N/m)

    def __init__(self, model: RobotModel, pairs: list[tuple[str, str]] | None = None,
                 d0: float = 0.05, k: float = 400.0):
        if not (d0 > 0 and np.isfinite(d0)):
            raise ConfigError(f"{self.name}: d0 must be > 0 (m), got {d0}")
        if not (np.isfinite(k) and k >= 0):
            raise ConfigError(f"{self.name}: k must be finite and ≥ 0, got {k}")
        if model.mjcf_path is None:
            raise ModelLoadError(f"{self.name}: needs a robot loaded from MJCF (for its capsules)")
        mj = mujoco.MjModel.from_xml_path(str(model.mjcf_path))
        if pairs is None:
            from opspace.robots.humanoid import self_collision_pairs

            pairs = self_collision_pairs(mj)
        if not pairs:
            raise ConfigError(f"{self.name}: no collision pairs")
        pm = model.pin_model
        pd = pm.createData()
        pin.computeSubtreeMasses(pm, pd)
        geoms, index = [], {}

        def geom(name: str) -> int:
            if name in index:
                return index[name]
            g = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_GEOM, name)
            if g < 0:
                raise FrameNotFoundError(f"{self.name}: geom {name!r} not in {model.name!r}")
            kind = int(mj.geom_type[g])
            if kind not in (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE)):
                raise ConfigError(f"{self.name}: geom {name!r} is not a capsule or sphere")
            body = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_BODY, int(mj.geom_bodyid[g]))
            fid = model.frame_id(body)
            R = np.zeros(9)
            mujoco.mju_quat2Mat(R, mj.geom_quat[g])
            half = float(mj.geom_size[g, 1]) if kind == int(mujoco.mjtGeom.mjGEOM_CAPSULE) else 0.0
            axis = R.reshape(3, 3)[:, 2] * half
            pos = np.array(mj.geom_pos[g], dtype=float)
            geoms.append((fid, pos - axis, pos + axis, float(mj.geom_size[g, 0]),
                          float(pd.mass[pm.frames[fid].parentJoint])))
            index[name] = len(geoms) - 1
            return index[name]

        ij = np.array([(geom(a), geom(b)) for a, b in pairs], dtype=int)
        self.pairs = [tuple(p) for p in pairs]
        self.frames = np.array([g[0] for g in geoms], dtype=int)
        self.a_local = np.array([g[1] for g in geoms])
        self.b_local = np.array([g[2] for g in geoms])
        radius = np.array([g[3] for g in geoms])
        mass = np.array([g[4] for g in geoms])
        self.i, self.j = ij[:, 0], ij[:, 1]
        self.radius_sum = radius[self.i] + radius[self.j]
        self._d0 = np.array([float(d0)])
        self.k = float(k)
        self.stiffness = self.k * np.minimum(mass[self.i], mass[self.j])  # K_p (N/m)
        self.nv = model.nv
        self._frame_list = [int(f) for f in self.frames]
        self._ab_local = np.stack([self.a_local, self.b_local], axis=1)  # (G, 2, 3)
        half = 0.5 * np.linalg.norm(self.b_local - self.a_local, axis=1)
        self._bound_sum = (half + radius)[self.i] + (half + radius)[self.j]
        self._spec = None  # the compiled form, made on first use

    d0 = held_entry("_d0", 0, "influence distance ``d_0`` (m)")

    def _endpoints(self, data: RobotData):
        """Capsule end points A, B (G, 3) and body origins o (G, 3) in the world (m)."""
        poses = [data.frame_pose(f) for f in self._frame_list]
        o = np.array([p for p, _ in poses])
        R = np.array([r for _, r in poses])  # (G, 3, 3)
        AB = np.einsum("kij,kmj->kmi", R, self._ab_local) + o[:, None, :]  # (G, 2, 3)
        return AB[:, 0], AB[:, 1], o

    def closest(self, data: RobotData, within: float | None = None):
        """Closest points of the pairs whose capsules may be nearer than ``within`` (m; default
        all pairs): ``(idx, d, c1, c2, o)`` — those pairs' indices, surface distances (m) and
        closest axis points (·, 3), and the capsules' body origins (G, 3). Pairs are culled with
        bounding spheres (centre = capsule midpoint, radius = half length + radius), whose
        distance is a lower bound of ``d``."""
        A, B, o = self._endpoints(data)
        i, j = self.i, self.j
        if within is None:
            idx = np.arange(i.size)
        else:
            delta = (A + B)[i] - (A + B)[j]  # twice the midpoints' offset
            reach = 2.0 * (self._bound_sum + within)
            idx = np.flatnonzero(np.einsum("ij,ij->i", delta, delta) < reach * reach)
            if idx.size == 0:
                return idx, np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), o
            i, j = i[idx], j[idx]
        c1, c2 = segment_closest_points(A[i], B[i], A[j], B[j])
        e = c1 - c2
        d = np.sqrt(np.einsum("ij,ij->i", e, e)) - self.radius_sum[idx]
        return idx, d, c1, c2, o

    def distances(self, data: RobotData) -> np.ndarray:
        """Surface distance of every pair (P,) (m); negative when the capsules overlap.
        (Computed by the kernel with the compiled backend.)"""
        if data.kernel is not None:
            return data.kernel.capsule_distances(self.compiled(data))
        return self.closest(data)[1]

    def min_distance(self, data: RobotData, horizon: float = 0.3) -> float:
        """Smallest surface distance over all pairs (m): exact when below ``horizon``, else
        ``horizon`` (every pair is farther)."""
        return self.potential_and_min_distance(data, horizon)[1]

    def potential(self, data: RobotData) -> float:
        return self.potential_and_min_distance(data)[0]

    def potential_and_min_distance(self, data: RobotData, horizon: float = 0.3):
        """``(V, d_min)``: the potential (J) and :meth:`min_distance` (m) from one pass over the
        pairs."""
        d = self.distances(data)
        e = np.maximum(0.0, self.d0 - d)
        return 0.5 * float(self.stiffness @ (e * e)), float(min(d.min(), horizon))

    def gradient(self, data: RobotData) -> np.ndarray:
        idx, d, c1, c2, o = self.closest(data, self.d0)
        grad = np.zeros(self.nv)
        act = np.flatnonzero(d < self.d0)
        if act.size == 0:
            return grad
        p = idx[act]
        delta = c1[act] - c2[act]
        dist = np.sqrt(np.einsum("ij,ij->i", delta, delta))
        n = np.where(dist[:, None] > _TINY, delta / np.maximum(dist, _TINY)[:, None],
                     np.array([0.0, 0.0, 1.0]))
        w = (self.stiffness[p] * (self.d0 - d[act]))[:, None]  # K_p (d0 − d_p) (N)
        # ∂d/∂q = Σ_bodies ± [n; (c − o) × n]ᵀ J_body: one wrench per body, one J per body
        gi, gj = self.i[p], self.j[p]
        rows = np.concatenate([np.hstack([w * n, w * np.cross(c1[act] - o[gi], n)]),
                               -np.hstack([w * n, w * np.cross(c2[act] - o[gj], n)])])
        bodies = np.concatenate([gi, gj])
        for g in np.unique(bodies):
            W = rows[bodies == g].sum(axis=0)
            grad -= W @ data.jacobian(self._frame_list[g])
        return grad

    def compiled(self, data: RobotData):  # noqa: ARG002 - the same for every data
        if self._spec is None:
            self._spec = backend.spec.SelfCollisionSpec(
                self.name, self.frames, self.a_local, self.b_local, self.i, self.j,
                self.radius_sum, self._bound_sum, self._d0, self.stiffness)
        return self._spec
