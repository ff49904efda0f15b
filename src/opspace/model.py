"""Robot model: the constant description (``RobotModel``) and its per-state cache (``RobotData``).

One MJCF (or URDF) file is the single source: Pinocchio builds the controller's model from it, and
the MuJoCo plant simulates the same file. As in Pinocchio and MuJoCo, the model never changes
after loading; everything that depends on ``(q, v)`` lives in ``RobotData``.

Each model has a backend (:mod:`opspace.backend`): ``"reference"``, the numpy code below, or
``"compiled"``, the kernel's copy of the model, built from the same file; its ``RobotData`` then
reads every quantity from the kernel (``RobotData.kernel``).

Conventions: Jacobians are 6 × nv with rows ``[linear; angular]``, expressed in
world axes at the frame's origin (Pinocchio's ``LOCAL_WORLD_ALIGNED``). SI units throughout:
metres, radians, kilograms, newtons, newton-metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from opspace import backend as _backend
from opspace._validate import finite_vector, index
from opspace.errors import BackendError, FrameNotFoundError, ModelLoadError, StateError

_WORLD = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class Limits:
    """Joint limits, one entry per configuration (q) or velocity (v/torque) coordinate."""

    q_lower: np.ndarray  # (nq,) rad or m; -inf where unlimited
    q_upper: np.ndarray  # (nq,)
    tau: np.ndarray  # (nv,) N·m or N; +inf where unlimited


class RobotModel:
    """Constant description of a robot: kinematic tree, inertias, armature, limits, names.

    Build with :meth:`from_mjcf` or :meth:`from_urdf`. The convenience methods
    (:meth:`mass_matrix`, :meth:`gravity`, …) and :func:`opspace.dynamics.operational_space`
    given a model use its own :attr:`data`; a controller keeps its own ``RobotData`` (see
    :meth:`create_data`) and calls :meth:`RobotData.update`.

    ``backend``: ``"compiled"``, ``"reference"`` or None (:func:`opspace.backend.default`).
    The compiled backend needs the robot's file (``mjcf_path`` or ``urdf_path``); None falls back
    to the reference (with a warning) where the kernel cannot represent the model, an explicit
    ``"compiled"`` raises BackendError.
    """

    def __init__(self, pin_model: pin.Model, *, name: str, source: Path, dof_names: list[str],
                 limits: Limits, mjcf_path: Path | None = None, urdf_path: Path | None = None,
                 floating_base: bool = False, backend: str | None = None):
        self.pin_model = pin_model
        self.name = name
        self.source = source
        _check_mass_matrix(pin_model, name)
        self.mjcf_path = mjcf_path
        self.urdf_path = urdf_path
        self.nq = int(pin_model.nq)
        self.nv = int(pin_model.nv)
        self.dof_names = list(dof_names)
        self.limits = limits
        self.frame_names = [f.name for f in pin_model.frames]
        self._frame_ids = {}
        self._nframes = len(self.frame_names)
        for i, f in enumerate(pin_model.frames):  # first occurrence wins (names may repeat)
            self._frame_ids.setdefault(f.name, i)
        explicit = backend is not None
        self.backend = _backend.resolve(backend)
        #: The compiled kernel's copy of this model (``_kernel.Model``), or None: numpy reference.
        self.kernel_model = None
        if self.backend == "compiled":
            try:
                self.kernel_model = _backend.compile_model(
                    pin_model, mjcf=mjcf_path, urdf=urdf_path, floating_base=floating_base)
            except BackendError as e:
                if explicit:
                    raise
                import warnings

                warnings.warn(f"{name}: {e}; using the reference backend", RuntimeWarning,
                              stacklevel=3)
                self.backend = "reference"
        self._data = self.create_data()

    @property
    def data(self) -> RobotData:
        """The model's own :class:`RobotData`, shared by its one-shot methods and by
        :func:`opspace.dynamics.operational_space` given the model (one per model: not for
        concurrent use; a controller keeps its own, :meth:`create_data`)."""
        return self._data

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_mjcf(cls, path: str | Path, *, backend: str | None = None) -> RobotModel:
        """Load a robot from an MJCF file (the same file the MuJoCo plant simulates).

        Joint names, armature, position limits and actuator torque limits are read with MuJoCo
        from the same file, so the controller's model and the plant cannot disagree.
        ``backend``: ``"compiled"``, ``"reference"`` or None (:func:`opspace.backend.default`).
        """
        import mujoco

        path = _existing(path)
        try:
            mj = mujoco.MjModel.from_xml_path(str(path))
        except Exception as e:  # mujoco raises ValueError with the parser's message
            raise ModelLoadError(f"cannot load MJCF {path}: {e}") from e
        try:
            pm = pin.buildModelFromMJCF(str(path))
        except Exception as e:
            raise ModelLoadError(f"Pinocchio cannot parse MJCF {path}: {e}") from e
        if pm.nv != mj.nv or pm.nq != mj.nq:
            raise ModelLoadError(
                f"{path}: Pinocchio (nq={pm.nq}, nv={pm.nv}) and MuJoCo (nq={mj.nq}, nv={mj.nv}) "
                "disagree on the number of coordinates")
        dof_names = [mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, int(mj.dof_jntid[i])) or
                     f"dof{i}" for i in range(mj.nv)]
        q_lo = np.full(mj.nq, -np.inf)
        q_hi = np.full(mj.nq, np.inf)
        for j in range(mj.njnt):
            if mj.jnt_limited[j]:
                a = mj.jnt_qposadr[j]
                q_lo[a], q_hi[a] = mj.jnt_range[j]
        tau = np.full(mj.nv, np.inf)
        for a in range(mj.nu):
            if int(mj.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
                continue
            dof = mj.jnt_dofadr[mj.actuator_trnid[a, 0]]
            gear = abs(mj.actuator_gear[a, 0])
            if mj.actuator_ctrllimited[a]:
                tau[dof] = gear * np.max(np.abs(mj.actuator_ctrlrange[a]))
            if mj.actuator_forcelimited[a]:
                tau[dof] = min(tau[dof], np.max(np.abs(mj.actuator_forcerange[a])))
        for j in range(mj.njnt):  # joint-level actuator force range (MuJoCo >= 3)
            if mj.jnt_actfrclimited[j]:
                tau[mj.jnt_dofadr[j]] = min(tau[mj.jnt_dofadr[j]],
                                            np.max(np.abs(mj.jnt_actfrcrange[j])))
        pm.armature = np.asarray(mj.dof_armature, dtype=float).copy()
        return cls(pm, name=mj.names[:mj.names.find(b"\0")].decode() or path.stem, source=path,
                   dof_names=dof_names, limits=Limits(q_lo, q_hi, tau), mjcf_path=path,
                   backend=backend)

    @classmethod
    def from_urdf(cls, path: str | Path, *, floating_base: bool = False,
                  backend: str | None = None) -> RobotModel:
        """Load a robot from a URDF file (e.g. those of ``example-robot-data``).

        ``floating_base=True`` adds a free-flyer root joint (nq = nv + 1 for its quaternion).
        Torque limits come from the URDF ``effort`` attributes. ``backend`` as :meth:`from_mjcf`:
        the kernel parses the same file with the same Pinocchio parser.
        """
        path = _existing(path)
        try:
            if floating_base:
                pm = pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
            else:
                pm = pin.buildModelFromUrdf(str(path))
        except Exception as e:
            raise ModelLoadError(f"Pinocchio cannot parse URDF {path}: {e}") from e
        dof_names = []
        for j in range(1, pm.njoints):
            nvj = pm.joints[j].nv
            dof_names += [pm.names[j]] if nvj == 1 else [f"{pm.names[j]}:{k}" for k in range(nvj)]
        q_lo = np.where(np.abs(pm.lowerPositionLimit) > 1e10, -np.inf, pm.lowerPositionLimit)
        q_hi = np.where(np.abs(pm.upperPositionLimit) > 1e10, np.inf, pm.upperPositionLimit)
        tau = np.where(pm.effortLimit > 0, pm.effortLimit, np.inf)
        return cls(pm, name=pm.name or path.stem, source=path, dof_names=dof_names,
                   limits=Limits(np.array(q_lo, float), np.array(q_hi, float),
                                 np.array(tau, float)),
                   urdf_path=path, floating_base=floating_base, backend=backend)

    def create_data(self) -> RobotData:
        """A fresh per-state cache for this model (one per controller / thread)."""
        return RobotData(self)

    # ------------------------------------------------------------------ names
    def frame_id(self, frame: str | int) -> int:
        """Pinocchio frame index of ``frame`` (an MJCF site/body or URDF link name; an integer
        index is checked to be one of the model's frames: ConfigError otherwise)."""
        if type(frame) is int and 0 <= frame < self._nframes:  # the servo loop's case: cheap
            return frame
        try:
            return self._frame_ids[frame]
        except (KeyError, TypeError):
            if isinstance(frame, (int, np.integer)) and not isinstance(frame, bool):
                return index(frame, self.pin_model.nframes, f"frame index of robot {self.name!r}")
            raise FrameNotFoundError(
                f"frame {frame!r} not in robot {self.name!r}; known frames: "
                f"{sorted(set(self.frame_names))}") from None

    def dof_index(self, name: str) -> int:
        """Index in v (and, for hinge/slide joints, in q) of the joint called ``name``."""
        try:
            return self.dof_names.index(name)
        except ValueError:
            raise FrameNotFoundError(
                f"joint {name!r} not in robot {self.name!r}; joints: {self.dof_names}") from None

    def neutral(self) -> np.ndarray:
        """The neutral configuration (zeros; unit quaternions for free/ball joints)."""
        return pin.neutral(self.pin_model)

    # ------------------------------------------------------------------ one-shot quantities
    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space kinetic energy matrix ``A(q)`` (nv × nv, kg / kg·m²), armature included."""
        return self._data.update(q).M.copy()

    def gravity(self, q) -> np.ndarray:
        """Gravity torques ``g(q)`` (nv,), so that ``A q̈ + b + g = Γ``."""
        return self._data.update(q).g.copy()

    def bias(self, q, v) -> np.ndarray:
        """Coriolis, centrifugal and gravity torques ``b(q, q̇) + g(q)`` (nv,)."""
        return self._data.update(q, v).nle.copy()

    def jacobian(self, q, frame: str) -> np.ndarray:
        """Frame Jacobian (6 × nv), rows [linear; angular], world axes, at the frame origin."""
        return self._data.update(q).jacobian(frame).copy()

    def frame_pose(self, q, frame: str) -> tuple[np.ndarray, np.ndarray]:
        """Frame position (3,) in m and rotation matrix (3 × 3), both in the world frame."""
        p, R = self._data.update(q).frame_pose(frame)
        return p.copy(), R.copy()

    def __repr__(self) -> str:
        return f"RobotModel({self.name!r}, nq={self.nq}, nv={self.nv}, source={self.source.name})"


@dataclass
class RobotData:
    """Per-state cache of a :class:`RobotModel`: everything that depends on ``(q, v)``.

    :meth:`update` runs Pinocchio's ``computeAllTerms`` once (A, b + g, joint Jacobians, frame
    placements) plus the gravity vector and, on request, ``A⁻¹``; the accessors then only read.
    With the compiled backend (``backend == "compiled"``) the same quantities come from
    :attr:`kernel`, the kernel's per-state data (``_kernel.Kernel``), and ``pin_data`` is unused.
    """

    model: RobotModel
    pin_data: pin.Data = field(init=False)
    q: np.ndarray = field(init=False)
    v: np.ndarray = field(init=False)

    def __post_init__(self):
        m = self.model
        self.pin_data = m.pin_model.createData()
        self.q = m.neutral()
        self.v = np.zeros(m.nv)
        self._zero_v = np.zeros(m.nv)
        self._lower = np.tril_indices(m.nv, -1)  # M and A⁻¹ come upper-triangular from Pinocchio
        self._upper_T = (self._lower[1], self._lower[0])
        self._Minv_valid = False
        self._acc_valid = False
        self.backend = m.backend
        #: The compiled kernel's per-state data, or None (reference backend).
        self.kernel = None if m.kernel_model is None else _backend.new_kernel(m.kernel_model)
        self._kernel = self.kernel
        self._unit = _unit_slices(m.pin_model)  # quaternions (cos, sin pairs) in q

    def update(self, q, v=None) -> RobotData:
        """Set the state and compute A, b + g, g, Jacobians and placements at it."""
        m = self.model
        if self._unit:
            _check_units(finite_vector(q, m.nq, "q"), self._unit, m)
        if self._kernel is not None:
            self.q, self.v = _backend.update(self._kernel, q, self._zero_v if v is None else v,
                                             m.nq, m.nv)
            return self
        self.q = finite_vector(q, m.nq, "q")
        self.v = self._zero_v if v is None else finite_vector(v, m.nv, "v")
        pm, pd = m.pin_model, self.pin_data
        pin.computeAllTerms(pm, pd, self.q, self.v)
        pin.updateFramePlacements(pm, pd)
        pin.computeGeneralizedGravity(pm, pd, self.q)
        pd.M[self._lower] = pd.M[self._upper_T]
        self._Minv_valid = False
        self._acc_valid = False
        return self

    # quantities -------------------------------------------------------------
    @property
    def M(self) -> np.ndarray:
        """``A(q)``, the joint-space kinetic energy matrix (nv × nv)."""
        return self.pin_data.M if self._kernel is None else self._kernel.M

    @property
    def nle(self) -> np.ndarray:
        """``b(q, q̇) + g(q)`` (nv,)."""
        return self.pin_data.nle if self._kernel is None else self._kernel.nle

    @property
    def g(self) -> np.ndarray:
        """``g(q)`` (nv,)."""
        return self.pin_data.g if self._kernel is None else self._kernel.g

    @property
    def Minv(self) -> np.ndarray:
        """``A(q)⁻¹`` (nv × nv), computed on first use after each update."""
        if self._kernel is not None:
            return self._kernel.Minv
        if not self._Minv_valid:
            pm, pd = self.model.pin_model, self.pin_data
            pin.computeMinverse(pm, pd, self.q)
            pd.Minv[self._lower] = pd.Minv[self._upper_T]
            self._Minv_valid = True
        return self.pin_data.Minv

    def jacobian(self, frame: str | int) -> np.ndarray:
        """Frame Jacobian at the current state (6 × nv): [linear; angular], world axes."""
        fid = self.model.frame_id(frame)
        if self._kernel is not None:
            return self._kernel.frame_jacobian(fid)
        J = pin.getFrameJacobian(self.model.pin_model, self.pin_data, fid, _WORLD)
        return J if J.ndim == 2 else J.reshape(6, -1)  # Pinocchio gives (6,) for nv = 1

    def frame_pose(self, frame: str | int) -> tuple[np.ndarray, np.ndarray]:
        """(position (3,), rotation (3 × 3)) of the frame in the world at the current state."""
        fid = self.model.frame_id(frame)
        if self._kernel is not None:
            return self._kernel.frame_pose(fid)
        oMf = self.pin_data.oMf[fid]
        return oMf.translation, oMf.rotation

    def frame_velocity(self, frame: str | int) -> np.ndarray:
        """Frame twist (6,) [linear; angular] in world axes at the frame origin, = J q̇."""
        return self.jacobian(frame) @ self.v

    def frame_Jdot_v(self, frame: str | int) -> np.ndarray:
        """``J̇ q̇`` (6,) of the frame: its classical acceleration when ``q̈ = 0`` (m/s², rad/s²)."""
        if self._kernel is not None:
            return self._kernel.frame_Jdot_v(
                self.model.frame_id(frame))
        pm, pd = self.model.pin_model, self.pin_data
        if not self._acc_valid:
            pin.forwardKinematics(pm, pd, self.q, self.v, self._zero_v)
            self._acc_valid = True
        fid = self.model.frame_id(frame)
        return pin.getFrameClassicalAcceleration(pm, pd, fid, _WORLD).vector


def _existing(path: str | Path) -> Path:
    p = Path(path)
    if not p.is_file():
        raise ModelLoadError(f"robot description not found: {p}")
    return p


def _check_mass_matrix(pm: pin.Model, name: str) -> None:
    """ModelLoadError when the joint-space mass matrix ``A`` (with armature) is singular or badly
    conditioned at the neutral configuration (smallest / largest eigenvalue < 1e-12): a moving
    link with no mass and no inertia — Λ, J̄, N, μ, p would all be non-finite. Names the
    joints of the directions without inertia and the links they move."""
    if pm.nv == 0:
        return
    d = pm.createData()
    M = pin.crba(pm, d, pin.neutral(pm))
    M = np.triu(M) + np.triu(M, 1).T
    w, U = np.linalg.eigh(M)
    if np.all(np.isfinite(w)) and w[0] > 1e-12 * max(w[-1], 1e-300):
        return
    bad = np.flatnonzero(np.abs(U[:, 0]) > 0.3) if np.all(np.isfinite(U)) else np.arange(pm.nv)
    joints = sorted({j for j in range(1, pm.njoints) for i in bad.tolist()
                     if pm.joints[j].idx_v <= i < pm.joints[j].idx_v + pm.joints[j].nv})
    links = [f.name for f in pm.frames if f.type == pin.FrameType.BODY and f.parentJoint in joints]
    raise ModelLoadError(
        f"robot {name!r}: the mass matrix is singular (smallest eigenvalue {w[0]:.3g}, largest "
        f"{w[-1]:.3g}): joint(s) {[pm.names[j] for j in joints]} move link(s) {links} with no "
        f"mass or inertia; give the link(s) an <inertial> (or the joint an armature)")


#: tolerance on the norm of a quaternion (or a (cos, sin) pair) in q
UNIT_TOL = 1e-3


def _unit_slices(pm: pin.Model) -> list[tuple[str, int, int]]:
    """(joint name, start, stop) of the entries of q that must form a unit vector: a free or
    spherical joint's quaternion, a planar or unbounded revolute joint's (cos, sin)."""
    out = []
    for j in range(1, pm.njoints):
        jm = pm.joints[j]
        short, iq = jm.shortname(), jm.idx_q
        if short == "JointModelFreeFlyer":
            out.append((pm.names[j], iq + 3, iq + 7))
        elif short == "JointModelSpherical":
            out.append((pm.names[j], iq, iq + 4))
        elif short == "JointModelPlanar":
            out.append((pm.names[j], iq + 2, iq + 4))
        elif jm.nq == 2 and jm.nv == 1:  # revolute unbounded: (cos θ, sin θ)
            out.append((pm.names[j], iq, iq + 2))
    return out


def _check_units(q: np.ndarray, slices, model) -> None:
    for joint, a, b in slices:
        n = float(np.linalg.norm(q[a:b]))
        if abs(n - 1.0) > UNIT_TOL:
            raise StateError(f"q[{a}:{b}] (joint {joint!r} of {model.name!r}) must be a unit "
                             f"quaternion / (cos, sin) pair (norm 1 ± {UNIT_TOL}), norm {n:.3g}")
