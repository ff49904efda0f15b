"""Unified motion/force control (Khatib 1987): hybrid tasks with selection matrices Ω / Ω̄.

A hybrid task controls the 6-D pose of an operational point (e.g. a tool tip). In a *task frame*
``T`` (rotation ``R_t``, columns = task axes in the world; ``T6 = diag(R_t, R_t)``) each of the six
directions ``[x, y, z, θx, θy, θz]`` is either a motion direction or a force direction:
``Ω = T6 diag(σ) T6ᵀ`` (σ_i = 1 for motion) and ``Ω̄ = I − Ω``. The unified control law is

    F = Λ Ω F*_motion + Ω̄ F*_force + μ + p                                   (1)
    F*_motion = ẍ_d − k_p (x − x_d) − k_v (ẋ − ẋ_d)                         (2)
    F*_force  = F_d + k_f (F_d − F_s) + k_i ∫(F_d − F_s) dt − k_vf Λ_ff ẋ   (3)

(the last two in the task frame; ``F_s`` the sensed wrench the robot applies to the environment,
``Λ_ff`` the diagonal of ``Λ`` in the task frame along the force directions, so that ``k_vf`` is
a bandwidth in 1/s and ``k_vf Λ_ff`` the active damping in N·s/m / N·m·s/rad; (3) is the design's
``F_d − k_f (F_s − F_d) − k_vf ẋ`` with an optional integral term). An optional term
``γ Ω F_s`` (``contact_ff``, default 0) feeds the sensed contact wrench along the motion
directions (sliding friction) forward; with γ = 0 the law is exactly (1).

Mapping onto :class:`~opspace.control.WholeBodyController`: :meth:`HybridTask.compute` returns
``(J, J̇q̇, Ω F*_motion)``; the controller forms ``F = Λ (Ω F*_motion − J a − J̇ q̇)``, which at the
first priority level is exactly ``Λ Ω F*_motion + μ + p``; the controller then calls
:meth:`HybridTask.blend_force` ``(F, Λ, sensors)``, which adds ``Ω̄ F*_force`` — eq. (1) exactly.
The tool's weight is part of ``p`` when the controller's model includes the tool (see
:func:`opspace.compliance.tools.robot_with_tool`).

Force feedback comes only from the wrist force/torque sensor (``sensors["ft_force"]``,
``sensors["ft_torque"]``, sensor axes; sign convention of ``assets/puma560.xml``: the wrench the
arm exerts on the flange and everything beyond it). :class:`WristForceSensor` removes the
tool's weight (known mass and centre of mass), removes a bias measured by taring before contact,
and low-pass filters the result; the task rotates it into the task frame and moves its moment to
the operational point. :class:`ContactDetector` decides contact with hysteresis (two thresholds,
two dwell times). :class:`ForceTask` adds the contact life cycle along one normal axis:
tare → approach (motion control, slow) → contact (force control, desired force ramped in) →
contact lost (normal back to motion control: hold the position, search slowly over a bounded
distance, never keep pushing into air).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from opspace import backend
from opspace._math import cross3
from opspace._validate import HeldArray, all_finite, finite_vector, rotation_matrix
from opspace.errors import ConfigError, StateError
from opspace.model import RobotData
from opspace.tasks.base import Task, gain, gains

GRAVITY = 9.81  # m/s²

_ZERO3 = np.zeros(3)
_ZERO3.setflags(write=False)

#: ForceTask states (logged as their index in this tuple).
STATES = ("tare", "approach", "contact", "hold", "free")


def _positive(x, name: str, allow_zero: bool = False) -> float:
    x = float(x)
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise ConfigError(f"{name} must be a finite {'non-negative' if allow_zero else 'positive'}"
                          f" number, got {x}")
    return x


class WristForceSensor:
    """Wrist force/torque processing: tool gravity removed, bias removed (tare), low-pass filtered.

    ``update(f_raw, t_raw, R_s)`` takes the raw reading (N, N·m, sensor axes, torque about the
    sensor origin) and the sensor frame's rotation ``R_s`` (world ← sensor) from the controller's
    model, and returns the estimated wrench ``[f; τ]`` (sensor axes) that the robot applies to the
    environment through the tool:

        w_c = w_raw − [R_sᵀ m g ẑ ;  c × (R_sᵀ m g ẑ)] − w_bias,   w ← w + α (w_c − w)

    (``m``, ``c``: tool mass, kg, and centre of mass in sensor axes, m; ``ẑ`` world up; at rest and
    out of contact the raw reading is ``+m g ẑ``.) ``α = 1 − exp(−2π f_c dt)``: a first-order
    low-pass filter of cut-off ``cutoff_hz``. :meth:`start_tare` averages ``w_c`` over the next
    ``n`` readings (tool still, out of contact) and makes that the bias. A reading that is not
    finite (or of the wrong shape) raises StateError and leaves the filter as it was.

    Its state is arrays it keeps for good (bias, filter state, tare sums, the counters
    ``[initialised, tare readings left, tare readings]``), which its compiled form
    (:meth:`compiled`, part of a hybrid task's) views.
    """

    def __init__(self, *, tool_mass: float = 0.0, tool_com=(0.0, 0.0, 0.0),
                 cutoff_hz: float = 40.0, dt: float = 0.001, gravity: float = GRAVITY):
        self.tool_mass = _positive(tool_mass, "tool_mass", allow_zero=True)
        self.tool_com = finite_vector(tool_com, 3, "tool_com").copy()
        self.cutoff_hz = _positive(cutoff_hz, "cutoff_hz")
        self.dt = _positive(dt, "dt")
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * self.cutoff_hz * self.dt)
        self.weight = self.tool_mass * _positive(gravity, "gravity", allow_zero=True)
        self._bias = np.zeros(6)
        self._w = np.zeros(6)  # the filtered estimate w
        self._raw = np.zeros(6)  # w_c: gravity- and bias-compensated, unfiltered
        self._tare_sum = np.zeros(6)
        self._counts = np.zeros(3)  # [initialised (0/1), tare readings left, tare readings]

    @property
    def bias(self) -> np.ndarray:
        """The bias removed from every reading (sensor axes, N, N·m), measured by taring."""
        return self._bias.copy()

    @property
    def wrench(self) -> np.ndarray:
        """The filtered estimate ``w`` (6,), sensor axes (N, N·m)."""
        return self._w.copy()

    @property
    def raw(self) -> np.ndarray:
        """The last compensated reading ``w_c`` before the filter (6,), sensor axes."""
        return self._raw.copy()

    @property
    def taring(self) -> bool:
        return self._counts[1] > 0

    def start_tare(self, n: int) -> None:
        """Average the next ``n`` compensated readings into the bias (call with the tool still)."""
        if int(n) < 1:
            raise ConfigError(f"tare needs at least one sample, got {n}")
        self._counts[1:] = int(n)
        self._tare_sum[:] = 0.0

    def update(self, f_raw, t_raw, R_s: np.ndarray) -> np.ndarray:
        """One reading (per servo cycle): the filtered wrench ``w`` (6,), sensor axes (N, N·m).

        ``f_raw`` (N), ``t_raw`` (N·m): the raw reading; ``R_s`` (3 × 3): world ← sensor."""
        f = finite_vector(f_raw, 3, "ft_force")
        t = finite_vector(t_raw, 3, "ft_torque")
        weight = self.weight * np.asarray(R_s)[2]  # R_sᵀ (m g ẑ): the tool's weight, sensor axes
        w_c = np.concatenate((f - weight, t - cross3(self.tool_com, weight)))
        counts = self._counts  # [initialised, tare left, tare n]
        if counts[1] > 0:
            self._tare_sum += w_c
            counts[1] -= 1
            if counts[1] == 0:
                bias = self._tare_sum / counts[2]
                self._w += self._bias - bias  # the filter state follows the new bias
                self._bias[:] = bias
        w_c -= self._bias
        self._raw[:] = w_c
        if counts[0]:
            self._w[:] = self._w + self.alpha * (w_c - self._w)  # w ← w + α (w_c − w)
        else:
            self._w[:], counts[0] = w_c, 1.0
        return self.wrench

    def compiled(self):
        """The kernel's form of :meth:`update` (constants copied, state arrays viewed), or None
        when a subclass redefined ``update``."""
        if type(self).update is not WristForceSensor.update or "update" in vars(self):
            return None
        return backend.spec.WristSensorSpec(self.weight, self.alpha, self.tool_com, self._bias,
                                            self._w, self._raw, self._tare_sum, self._counts)


class ContactDetector:
    """Contact decision with hysteresis on a pushing force ``f_n`` (N, > 0 into the surface).

    Contact is *made* when ``f_n > f_on`` for ``t_on`` s, *lost* when ``f_n < f_off`` for ``t_off``
    s (``f_off < f_on``). ``update(f_n)`` returns the current decision; ``event`` is ``"made"``,
    ``"lost"`` or ``None`` for the last update.
    """

    def __init__(self, f_on: float = 3.0, f_off: float = 1.0, t_on: float = 0.003,
                 t_off: float = 0.015, dt: float = 0.001):
        self.f_on, self.f_off = _positive(f_on, "f_on"), _positive(f_off, "f_off", True)
        if not self.f_off < self.f_on:
            raise ConfigError(f"need f_off < f_on, got f_off={f_off}, f_on={f_on}")
        dt = _positive(dt, "dt")
        self.n_on = max(1, int(round(_positive(t_on, "t_on", True) / dt)))
        self.n_off = max(1, int(round(_positive(t_off, "t_off", True) / dt)))
        self.in_contact = False
        self.event: str | None = None
        self._count = 0

    def reset(self, in_contact: bool = False) -> None:
        self.in_contact, self.event, self._count = bool(in_contact), None, 0

    @property
    def counting(self) -> bool:
        """True while a change of the decision is being timed (its dwell count is running)."""
        return self._count > 0

    def update(self, f_n: float) -> bool:
        self.event = None
        if self.in_contact:
            self._count = self._count + 1 if f_n < self.f_off else 0
            if self._count >= self.n_off:
                self.in_contact, self._count, self.event = False, 0, "lost"
        else:
            self._count = self._count + 1 if f_n > self.f_on else 0
            if self._count >= self.n_on:
                self.in_contact, self._count, self.event = True, 0, "made"
        return self.in_contact


class HybridTask(Task):
    """6-D hybrid motion/force task of ``frame`` (eqs. 1–3 of the module docstring).

    Parameters
    ----------
    frame: operational point (a frame of the controller's model, e.g. the tool tip site).
    sensor: the :class:`WristForceSensor` (tool mass/centre of mass, filter) of the wrist sensor.
    sensor_frame: the sensor's frame in the model (``ft_site``).
    kp_pos, kp_rot (1/s²), kv_pos, kv_rot (1/s): motion gains (``kv`` default: critical damping).
    k_f: proportional force gain (1), k_i: integral force gain (1/s), k_vf: active damping
        bandwidth along the force directions (1/s).
    f_max: bound on each component of ``F*_force`` (N, N·m): never command more than this.
    i_max: anti-windup bound on the integral term (N, N·m).
    contact_ff: ``γ`` in [0, 1): adds ``γ Ω F_s`` — the sensed contact wrench along the *motion*
        directions (sliding friction), fed forward so that the motion servo only sees
        ``(1 − γ)`` of it. 0 (default) is the plain unified law (1).
    force_keys: the names of the force and torque readings in the ``sensors`` dict.

    Use: :meth:`set_task_frame` (``R_t``, force directions), :meth:`set_force` (desired wrench in
    the task frame, the wrench the robot applies to the environment), :meth:`set_target` (motion
    targets in the world; their components along force directions are ignored).
    """

    dim = 6
    R_d = HeldArray((3, 3))  # orientation target (world)
    F_d = HeldArray((6,))  # desired wrench, task frame (N, N·m)
    kp_pos = gain(0, "position stiffness (1/s²)")
    kv_pos = gain(1, "position damping (1/s)")
    kp_rot = gain(2, "orientation stiffness (1/s²)")
    kv_rot = gain(3, "orientation damping (1/s)")
    k_f = gain(4, "proportional force gain (1)")
    k_i = gain(5, "integral force gain (1/s)")
    k_vf = gain(6, "active damping bandwidth along the force directions (1/s)")
    f_max = gain(7, "bound on each component of F*_force (N, N·m)")
    i_max = gain(8, "anti-windup bound of the integral term (N, N·m)")
    contact_ff = gain(9, "friction feed-forward γ along the motion directions, in [0, 1)")

    def __init__(self, frame: str, sensor: WristForceSensor, *, sensor_frame: str = "ft_site",
                 kp_pos: float = 400.0, kp_rot: float = 400.0, kv_pos: float | None = None,
                 kv_rot: float | None = None, k_f: float = 1.0, k_i: float = 10.0,
                 k_vf: float = 30.0, f_max: float = 150.0, i_max: float = 20.0,
                 contact_ff: float = 0.0,
                 force_keys: tuple[str, str] = ("ft_force", "ft_torque"), name: str = "hybrid"):
        if not isinstance(sensor, WristForceSensor):
            raise ConfigError(f"{name}: sensor must be a WristForceSensor, got {type(sensor)}")
        self.frame, self.sensor_frame, self.sensor, self.name = frame, sensor_frame, sensor, name
        if not 0.0 <= float(contact_ff) < 1.0:
            raise ConfigError(f"{name}: contact_ff must be in [0, 1), got {contact_ff}")
        #: [kp_pos, kv_pos, kp_rot, kv_rot, k_f, k_i, k_vf, f_max, i_max, contact_ff] (the
        #: properties of those names are its entries)
        self.gains = np.array([*gains(kp_pos, kv_pos, f"{name}.position"),
                               *gains(kp_rot, kv_rot, f"{name}.orientation"),
                               _positive(k_f, "k_f", True), _positive(k_i, "k_i", True),
                               _positive(k_vf, "k_vf", True), _positive(f_max, "f_max"),
                               _positive(i_max, "i_max", True), float(contact_ff)])
        self.force_keys = tuple(force_keys)
        self.dt = sensor.dt
        # targets (world): [x_d, ẋ_d, ω_d, ẍ_d, ω̇_d] (see the properties below)
        self._tgt = np.zeros(15)
        self._target_names = tuple(f"{name}.{s}" for s in ("x_d", "xd_d", "w_d", "xdd_d", "wd_d"))
        self.R_d = np.eye(3)
        # task frame and selection (arrays kept for good: set_task_frame writes into them)
        self.R_t = np.eye(3)
        self.T6 = np.eye(6)  # diag(R_t, R_t): task frame → world
        self.sigma = np.ones(6)  # 1 = motion direction, 0 = force direction (task frame)
        self.Omega = np.eye(6)  # Ω = T6 diag(σ) T6ᵀ (world)
        self.F_d = np.zeros(6)  # desired wrench, task frame
        self.integral = np.zeros(6)  # k_i ∫(F_d − F_s) dt along the force directions (N, N·m)
        # per-cycle state shared between compute() and blend_force()
        self.error = np.zeros(6)
        self.x = np.zeros(3)
        self.R = np.eye(3)
        self.twist = np.zeros(6)
        self.wrench = np.zeros(6)  # sensed wrench (filtered), task frame, moment at the op point
        self.force_command = np.zeros(6)  # F*_force, task frame (0 along motion directions)
        self._axes: tuple = ()  # force_axes as last given to set_task_frame
        #: the desired wrench (6,) of the last cycle (task frame, N, N·m) as
        #: :meth:`ForceTask.desired_force` gave it to the force law (read it, do not write it)
        self.cycle_force = np.zeros(6)
        self._p_s, self._R_s = np.zeros(3), np.eye(3)  # the sensor frame's pose (world)
        self._fid: int | None = None
        self._sid: int | None = None

    # targets: views of one buffer [x_d, ẋ_d, ω_d, ẍ_d, ω̇_d] (set_target writes it in place)
    x_d = property(lambda self: self._tgt[0:3],
                   lambda self, v: self._tgt.__setitem__(slice(0, 3), v))
    xd_d = property(lambda self: self._tgt[3:6],
                    lambda self, v: self._tgt.__setitem__(slice(3, 6), v))
    w_d = property(lambda self: self._tgt[6:9],
                   lambda self, v: self._tgt.__setitem__(slice(6, 9), v))
    xdd_d = property(lambda self: self._tgt[9:12],
                     lambda self, v: self._tgt.__setitem__(slice(9, 12), v))
    wd_d = property(lambda self: self._tgt[12:15],
                    lambda self, v: self._tgt.__setitem__(slice(12, 15), v))

    # ------------------------------------------------------------------ specification
    def set_task_frame(self, R_t=None, force_axes: Sequence[int] = ()) -> None:
        """Task frame rotation ``R_t`` (world ← task; None keeps it) and its force directions
        (indices into ``[x, y, z, θx, θy, θz]`` of the task frame); the others are motion:
        ``T6 = diag(R_t, R_t)``, ``Ω = T6 diag(σ) T6ᵀ``. The integral term of a direction that
        changes from force to motion or back starts from 0."""
        if R_t is not None:
            self.R_t[:] = rotation_matrix(R_t, f"{self.name}.R_t")
        axes = tuple(force_axes)
        if axes != self._axes:
            sigma = np.ones(6)
            for a in axes:
                if int(a) not in range(6):
                    raise ConfigError(f"{self.name}: force axis {a} not in 0..5")
                sigma[int(a)] = 0.0
            self.integral[sigma != self.sigma] = 0.0
            self.sigma[:], self._axes = sigma, axes
        self._select()

    def assign_task_frame(self, R_t) -> None:
        """Servo-loop setter: the task frame's rotation ``R_t`` (world ← task) copied in as it
        is, without :meth:`set_task_frame`'s check, the force directions kept. For a behaviour
        whose ``R_t`` is a rotation by construction (a task frame that follows a direction)."""
        self.R_t[:] = R_t
        self._select()

    def _select(self) -> None:
        """``T6 = diag(R_t, R_t)`` and ``Ω = T6 diag(σ) T6ᵀ`` from ``R_t`` and ``σ``, in place."""
        T6 = self.T6
        T6[:3, :3] = T6[3:, 3:] = self.R_t  # off-diagonal blocks: 0
        np.matmul(T6 * self.sigma, T6.T, out=self.Omega)

    @property
    def force_axes(self) -> list[int]:
        """The force directions (task-frame indices, ascending)."""
        return [int(i) for i in np.flatnonzero(self.sigma == 0.0)]

    def set_force(self, F_d) -> None:
        """Desired wrench (6,) in the task frame (N, N·m), applied by the robot on the environment."""
        self.F_d = finite_vector(F_d, 6, f"{self.name}.F_d")

    def set_target(self, x_d, R_d=None, xd_d=None, w_d=None, xdd_d=None, wd_d=None) -> None:
        """Motion targets in the world (m, rotation, m/s, rad/s, m/s², rad/s²); ``R_d=None`` keeps
        the orientation target, the other ``None`` are zero."""
        if R_d is not None:
            self.R_d = rotation_matrix(R_d, f"{self.name}.R_d")
        # all checked before any is written (a bad one leaves the targets as they were): the
        # five as one (5, 3) array of numbers, finite (one whole-array test); anything else (a
        # wrong shape, not numbers, non-finite) is checked one by one, naming the bad one
        values = (x_d, xd_d, w_d, xdd_d, wd_d)
        try:
            tgt = np.array([_ZERO3 if v is None else v for v in values])
        except (TypeError, ValueError):  # ragged
            tgt = None
        if tgt is None or tgt.shape != (5, 3) or tgt.dtype.kind not in "biuf" or \
                not all_finite(tgt):
            tgt = np.concatenate([_ZERO3 if v is None else finite_vector(v, 3, name)
                                  for v, name in zip(values, self._target_names, strict=True)])
        self._tgt[:] = tgt.ravel()

    def assign_target(self, x_d, R_d, xd_d, w_d, xdd_d, wd_d) -> None:
        """Servo-loop setter: the motion targets (world: m, rotation, m/s, rad/s, m/s², rad/s²)
        copied in as they are, without :meth:`set_target`'s checks (``R_d`` None keeps the
        orientation target). For a behaviour whose targets are finite by construction (3-vectors
        of floats, ``R_d`` a rotation matrix), from inputs it validated once."""
        tgt = self._tgt
        tgt[0:3], tgt[3:6], tgt[6:9], tgt[9:12], tgt[12:15] = x_d, xd_d, w_d, xdd_d, wd_d
        if R_d is not None:
            self.R_d[...] = R_d  # the held array, in place (the kernel views it)

    def reset_integral(self) -> None:
        self.integral[:] = 0.0

    # ------------------------------------------------------------------ controller interface
    def frame_ids(self, data: RobotData) -> tuple[int, int]:
        """(operational point, sensor frame) ids in the controller's model."""
        if self._sid is None:
            self._fid = data.model.frame_id(self.frame)
            self._sid = data.model.frame_id(self.sensor_frame)
        return self._fid, self._sid

    def compute(self, data: RobotData):
        """``(J, J̇q̇, Ω F*_motion)`` at the operational point; stores what blend_force needs
        (``x``, ``R``, ``twist``, ``error``, the sensor frame's pose)."""
        fid, sid = self.frame_ids(data)
        tgt = self._tgt  # [x_d, ẋ_d, ω_d, ẍ_d, ω̇_d]
        J, Jdv = data.jacobian(fid), data.frame_Jdot_v(fid)
        x, R = data.frame_pose(fid)
        self.twist[:] = J @ data.v  # [ẋ; ω] (m/s, rad/s)
        self.error[:3] = x - self.x_d  # e = [x − x_d; log(R R_dᵀ)] (m, rad)
        self.error[3:] = pin.log3(R @ self.R_d.T)
        # F*_motion = [ẍ_d; ω̇_d] − k_p e − k_v ([ẋ; ω] − [ẋ_d; ω_d])  (eq. 2; m/s², rad/s²)
        kp, kv = self.gains[[0, 0, 0, 2, 2, 2]], self.gains[[1, 1, 1, 3, 3, 3]]
        F = tgt[9:15] - kp * self.error - kv * (self.twist - tgt[3:9])
        self.x[:], self.R[:] = x, R
        self._p_s[:], self._R_s[:] = data.frame_pose(sid)
        return J, Jdv, self.Omega @ F  # Ω F*_motion

    def compiled(self, data: RobotData):
        """The kernel's form of :meth:`compute`, :meth:`sense` and :meth:`blend_force` (its
        sensor's too), viewing the task's arrays; the state machine of a subclass
        (:meth:`force_step`) is called back from it. None when a subclass redefined ``sense`` or
        ``blend_force``, or the sensor has no compiled form: then its own code runs."""
        cls = type(self)
        sensor = self.sensor.compiled()
        if sensor is None or cls.sense is not HybridTask.sense or \
                cls.blend_force is not HybridTask.blend_force:
            return None
        fid, sid = self.frame_ids(data)
        step = None if cls is HybridTask else self.force_step
        normal = self.normal_reference()
        return backend.spec.HybridSpec(
            self.name, fid, sid, self.force_keys[0], self.force_keys[1], self._tgt, self.R_d,
            self.gains, self.dt, self.T6, self.Omega, self.sigma, self.F_d, self.integral,
            sensor, self.sense, step, normal, self.normal_axis if normal is not None else 0,
            self.error, self.x, self.R, self.twist, self._p_s, self._R_s, self.wrench,
            self.force_command, self.steady_cycle(), self.cycle_force)

    def normal_reference(self) -> np.ndarray | None:
        """A subclass's array ``[mode, x_n, ẋ_n]`` that shapes the targets along its normal each
        cycle before the motion law (:class:`ForceTask`); None here."""
        return None

    def steady_cycle(self) -> np.ndarray | None:
        """A subclass's array through which the compiled cycle runs its state machine's steady
        cycles itself (:meth:`ForceTask.steady_cycle`); None here."""
        return None

    def sense(self, sensors) -> np.ndarray:
        """The filtered, compensated wrench ``F_s`` (6,) the robot applies, in the task frame with
        its moment about the operational point ``x`` (N, N·m); from the sensor's ``w = [f_s; τ_s]``
        (sensor axes, moment about the sensor origin ``p_s``):
        ``f = R_s f_s``, ``τ = R_s τ_s − (x − p_s) × f`` (world), ``F_s = T6ᵀ [f; τ]``."""
        if sensors is None:
            raise StateError(f"{self.name}: a force task needs the wrist sensor readings "
                             f"(controller.compute(q, v, sensors={{{self.force_keys}: ...}}))")
        try:
            f_raw, t_raw = sensors[self.force_keys[0]], sensors[self.force_keys[1]]
        except KeyError as e:
            raise StateError(f"{self.name}: sensor reading {e} missing") from None
        R_s = self._R_s
        w = self.sensor.update(f_raw, t_raw, R_s)
        f = R_s @ w[:3]
        tau = R_s @ w[3:] - cross3(self.x - self._p_s, f)
        self.wrench[:] = self.T6.T @ np.concatenate((f, tau))
        return self.wrench

    def sensed_force(self, sensors) -> np.ndarray | None:
        return self.wrench

    def desired_force(self) -> np.ndarray:
        """Desired wrench used this cycle (task frame); subclasses may shape it (ramps)."""
        return self.F_d

    def blend_force(self, F: np.ndarray, Lambda: np.ndarray, sensors) -> np.ndarray:
        """``F + T6 (Ω̄' F*_force + γ Ω' F_s)``: the controller's ``F = Λ Ω F*_motion + μ + p``
        becomes eq. (1) (``Ω' = diag(σ)``, ``Ω̄' = I − Ω'``: the selection in the task frame).

        In the task frame, with ``Λ_t = T6ᵀ Λ T6`` and ``ẋ_t = T6ᵀ ẋ``, along each force
        direction i: ``e_i = F_d,i − F_s,i`` (N, N·m), the integral
        ``I_i ← clip(I_i + k_i e_i dt, ±i_max)`` and ``F*_i = clip(F_d,i + k_f e_i + I_i −
        k_vf Λ_t,ii ẋ_t,i, ±f_max)`` (eq. 3); ``force_command`` is ``Ω̄' F*_force``."""
        F_s = self.sense(sensors)
        F_d, integrating, gamma = self.force_step(F_s)
        T6, force = self.T6, self.sigma == 0.0
        k_f, k_i, k_vf, f_max, i_max = self.gains[4:9]
        e = F_d - F_s
        if integrating:
            step = (self.integral + k_i * self.dt * e).clip(-i_max, i_max)
            self.integral[:] = np.where(force, step, self.integral)
        Lambda_t = (T6.T @ Lambda @ T6).diagonal()  # Λ_t,ii (kg, kg·m²)
        xdot_t = T6.T @ self.twist
        F_star = F_d + k_f * e + self.integral - k_vf * Lambda_t * xdot_t
        self.force_command[:] = np.where(force, F_star.clip(-f_max, f_max), 0.0)
        return F + T6 @ (self.force_command + gamma * self.sigma * F_s)

    def force_step(self, F_s: np.ndarray) -> tuple[np.ndarray, bool, float]:
        """One step of the force law's state with the sensed wrench ``F_s`` (a subclass's state
        machine: :meth:`_update_mode`), then this cycle's ``(F_d, integrating, γ)``: desired
        wrench (task frame), whether the integral term integrates, the friction feed-forward."""
        self._update_mode(F_s)
        return self.desired_force(), self._integrating(), self._contact_ff_gain()

    def _contact_ff_gain(self) -> float:
        return self.contact_ff

    def _integrating(self) -> bool:
        return True

    def _update_mode(self, Fs: np.ndarray) -> None:  # noqa: ARG002 - ForceTask's hook
        """Called once per cycle with the sensed wrench, before the force law (state machines)."""


class ForceTask(HybridTask):
    """A hybrid task that pushes on a surface along one task axis, with a contact life cycle.

    ``normal_axis`` (0, 1 or 2: a linear axis of the task frame) is the force direction when in
    contact; ``push`` (N, > 0) the force to apply along ``approach_dir`` (±1: the sign, along the
    normal axis, of the direction *into* the surface). Further force directions (e.g. torques that
    let a soleplate align) can be given with ``extra_force_axes`` (desired value from
    :meth:`set_force`). States (:data:`STATES`):

    - ``tare``: every direction motion-controlled (hold the target); after ``tare_delay`` s the
      sensor bias is measured over ``tare_time`` s; then ``approach``.
    - ``approach``: motion control; along the normal the target moves into the surface at
      ``approach_speed`` (m/s) from where the approach began, for at most ``search_travel`` m
      (then ``hold``). Contact made (:class:`ContactDetector`) → ``contact``.
    - ``contact``: the normal is force-controlled; the desired force ramps from the force sensed at
      contact (at most ``push``) to ``push`` in ``ramp_time`` s (the integral term starts after
      the ramp). Contact lost — the detector says so, or the tool moves into the surface faster
      than ``v_loss`` m/s for ``t_on`` (the tool's inertia beyond the sensor can keep the sensed
      push above ``f_off`` while it falls) → ``approach`` again from where it was lost (a
      bounded, slow search: the normal is motion-controlled, it no longer pushes).
    - ``hold``: motion control everywhere, normal held where the search ended.
    - ``free`` (after :meth:`release`): plain motion control of the whole target (e.g. to lift
      the tool away); :meth:`start_approach` goes back to ``approach``.

    ``contact_events`` lists ``(time_s, "made"|"lost"|"search_end"|"released")``; ``n_lost``
    counts the losses of contact (not the releases).

    Stated performance (the defaults, k_f = 1, k_i = 10/s, k_vf = 30/s, 40 Hz sensor filter; PUMA
    560 + iron, 30 N; asserted in ``tests/test_force.py``): **settling time 0.25 s** — from the
    instant contact is detected, the plant's normal force is within ±1 N of the desired force
    after at most 0.25 s and stays there, on a stiff (4 ms) and on a soft (30 ms) surface;
    contact loss is detected within 40 ms of the contact force vanishing.
    """

    def __init__(self, frame: str, sensor: WristForceSensor, *, push: float = 20.0,
                 normal_axis: int = 2, approach_dir: int = -1, approach_speed: float = 0.02,
                 search_travel: float = 0.05, ramp_time: float = 0.15, tare_time: float = 0.1,
                 tare_delay: float = 0.05, v_loss: float = 0.03,
                 detector: ContactDetector | None = None, extra_force_axes: Sequence[int] = (),
                 **kwargs):
        kwargs.setdefault("name", "force")
        super().__init__(frame, sensor, **kwargs)
        #: what the compiled cycle reads and advances in a steady contact cycle (see
        #: :meth:`steady_cycle`): [steady (1/0), time (s), time in the state (s), f_start (N),
        #: push (N), ramp_time (s), the detector's f_off (N), v_loss (m/s), approach_dir]; the
        #: parameters are copied in at each cycle the Python state machine runs (and by set_push)
        self._life = np.zeros(9)
        if int(normal_axis) not in (0, 1, 2):
            raise ConfigError(f"{self.name}: normal_axis must be 0, 1 or 2, got {normal_axis}")
        if approach_dir not in (-1, 1):
            raise ConfigError(f"{self.name}: approach_dir must be ±1, got {approach_dir}")
        self.normal_axis, self.approach_dir = int(normal_axis), int(approach_dir)
        self.push = _positive(push, "push")
        self._life[4] = self.push
        self.approach_speed = _positive(approach_speed, "approach_speed")
        self.search_travel = _positive(search_travel, "search_travel")
        self.ramp_time = _positive(ramp_time, "ramp_time", True)
        self.tare_steps = max(1, int(round(_positive(tare_time, "tare_time") / self.dt)))
        self.tare_delay = _positive(tare_delay, "tare_delay", True)
        self.v_loss = _positive(v_loss, "v_loss")
        self._n_fast = 0
        self.detector = detector or ContactDetector(f_on=min(3.0, 0.3 * self.push),
                                                    f_off=min(1.0, 0.1 * self.push), dt=self.dt)
        self.extra_force_axes = [int(a) for a in extra_force_axes]
        self.state = "tare"
        self.time = 0.0
        self.contact_events: list[tuple[float, str]] = []
        self.n_lost = 0
        self._t_state = 0.0
        self._n_start = 0.0  # normal coordinate where the approach/search started (task frame)
        self._f_start = 0.0  # sensed push when contact was made
        self._started = False
        self._normal_ref = np.zeros(3)  # [mode, x_n (m), ẋ_n (m/s)]: see normal_reference
        self.set_task_frame(None, ())
        self._plan_normal()

    time = property(lambda self: float(self._life[1]),
                    lambda self, t: self._life.__setitem__(1, t), doc="the task's clock (s)")
    _t_state = property(lambda self: float(self._life[2]),
                        lambda self, t: self._life.__setitem__(2, t), doc="time in the state (s)")

    @property
    def in_contact(self) -> bool:
        return self.state == "contact"

    @property
    def state_index(self) -> int:
        return STATES.index(self.state)


    def set_push(self, push: float) -> None:
        """Change the normal force to apply (N > 0); takes effect immediately."""
        self.push = self._life[4] = _positive(push, "push")

    def start_approach(self) -> None:
        """Leave ``hold``/``free`` and approach the surface again from here."""
        self.detector.reset(False)
        self._enter("approach")

    def release(self) -> None:
        """Stop pushing: every direction motion-controlled on the scenario's targets (``free``)."""
        if self.state == "contact":
            self.contact_events.append((self.time, "released"))
        self._enter("free")

    def _normal_coordinate(self) -> float:
        return float(self.R_t[:, self.normal_axis] @ self.x)

    def _enter(self, state: str) -> None:
        self.state, self._t_state = state, 0.0
        self._life[0] = 0.0  # the next cycle is the state machine's own
        self._enter_state(state)
        self._plan_normal()

    def _enter_state(self, state: str) -> None:
        if state in ("approach", "hold", "free"):
            self._n_start = self._normal_coordinate()
            self.set_task_frame(None, ())
        elif state == "contact":
            # ramp from the force felt at contact (never from an impact spike above the target)
            f = self.approach_dir * float(self.wrench[self.normal_axis])
            self._f_start = min(max(f, 0.0), self.push)
            self.reset_integral()
            self.set_task_frame(None, [self.normal_axis, *self.extra_force_axes])

    def _normal(self) -> np.ndarray:
        """The normal axis ``n`` (world, unit): column ``normal_axis`` of ``R_t``."""
        return self.R_t[:, self.normal_axis]

    def normal_reference(self) -> np.ndarray:
        """``[mode, x_n, ẋ_n]``, planned by the state machine for the next cycle: in ``approach``
        and ``hold`` (mode 2) the targets' normal components are set to the search's reference
        ``x_d·n = x_n`` (m), ``ẋ_d·n = ẋ_n`` (m/s), ``ẍ_d·n = 0``; in ``tare`` (mode 1) only
        ``ẋ_d·n = 0``; otherwise (mode 0) the targets are the scenario's."""
        return self._normal_ref

    def _plan_normal(self) -> None:
        """:meth:`normal_reference` from the state and its time: along the normal the approach
        moves ``approach_speed`` from where it began, for at most ``search_travel``; ``hold``
        stays where the search ended."""
        state, ref = self.state, self._normal_ref
        if state not in ("approach", "hold", "tare"):
            ref[:] = 0.0, 0.0, 0.0
            return
        speed, x_n = 0.0, 0.0
        if state != "tare":
            travel = min(self.approach_speed * self._t_state, self.search_travel)
            if state == "approach" and travel < self.search_travel:
                speed = self.approach_speed
            if state == "hold":
                travel = 0.0
            x_n = self._n_start + self.approach_dir * travel
        ref[:] = 1.0 if state == "tare" else 2.0, x_n, self.approach_dir * speed

    def compute(self, data: RobotData):
        """The motion targets' normal components follow :meth:`normal_reference`, then
        :meth:`HybridTask.compute`."""
        mode, x_n, xd_n = self._normal_ref.tolist()
        if mode:
            n = self._normal()
            if mode == 2.0:
                self.x_d += (x_n - n @ self.x_d) * n
                self.xdd_d -= (n @ self.xdd_d) * n
            self.xd_d += (xd_n - n @ self.xd_d) * n
        return super().compute(data)

    def compiled(self, data: RobotData):
        """:meth:`HybridTask.compiled`: it covers this class's :meth:`compute` too (the spec applies
        :meth:`normal_reference`; the state machine is called back through :meth:`force_step`), so
        this class says so by defining ``compiled`` (see ``tasks.base.compiled_form``)."""
        return super().compiled(data)

    def _update_mode(self, Fs: np.ndarray) -> None:
        self._step_state(Fs)
        # only the approach's reference moves with time (each state entered plans its own: _enter)
        if self.state == "approach":
            self._plan_normal()
        det, life = self.detector, self._life
        life[3:] = self._f_start, self.push, self.ramp_time, det.f_off, self.v_loss, \
            self.approach_dir
        life[0] = self.state == "contact" and not det.counting and det.event is None and \
            self._n_fast == 0

    def steady_cycle(self) -> np.ndarray:
        """The array through which the compiled cycle runs a *steady contact cycle* itself: one
        in contact, no dwell count running, none starting — the sensed push along the normal
        ``f_n ≥ f_off`` and the speed into the surface ``v_n ≤ v_loss``. Such a cycle of
        :meth:`_step_state` only advances ``time`` and the time in the state, and
        :meth:`force_step` gives ``(desired_force(), t_state ≥ ramp_time, contact_ff)``; any other
        cycle (``steady`` = 0, set after each cycle the state machine ran, cleared by ``_enter``,
        or a count that would start) is the state machine's own (the callback). None when a
        subclass redefined a part of that cycle (or the detector its ``update``)."""
        cls = type(self)
        own = all(getattr(cls, m) is getattr(ForceTask, m) for m in (
            "force_step", "_update_mode", "_step_state", "desired_force", "_integrating",
            "_contact_ff_gain")) and type(self.detector).update is ContactDetector.update
        return self._life if own else None

    def _step_state(self, Fs: np.ndarray) -> None:
        self.time += self.dt
        self._t_state += self.dt
        f_n = self.approach_dir * float(Fs[self.normal_axis])  # the push into the surface (N)
        if self.state == "tare":
            if not self._started:
                if self._t_state >= self.tare_delay:  # let the start-up transient pass first
                    self._started = True
                    self.sensor.start_tare(self.tare_steps)
            elif not self.sensor.taring:
                self.detector.reset(False)
                self._enter("approach")
            return
        if self.state == "free":
            return
        contact = self.detector.update(f_n)
        ev = self.detector.event
        if self.state == "contact":
            # kinematic cue: force-controlled and moving *into* the surface faster than v_loss —
            # the surface is gone (the tool's own inertia can keep the sensed push above f_off)
            v_n = self.approach_dir * float(self._normal() @ self.twist[:3])  # m/s
            self._n_fast = self._n_fast + 1 if v_n > self.v_loss else 0
            if self._n_fast >= self.detector.n_on and ev is None:
                ev = "lost"
                self.detector.reset(False)
        else:
            self._n_fast = 0
        if ev == "made" and self.state in ("approach", "hold"):
            self.contact_events.append((self.time, "made"))
            self._enter("contact")
        elif ev == "lost" and self.state == "contact":
            self.contact_events.append((self.time, "lost"))
            self.n_lost += 1
            self._enter("approach")
        elif (self.state == "approach" and not contact and
              self.approach_speed * self._t_state >= self.search_travel):
            self.contact_events.append((self.time, "search_end"))
            self._enter("hold")

    def _contact_ff_gain(self) -> float:
        return self.contact_ff if self.state == "contact" else 0.0  # never while approaching

    def _integrating(self) -> bool:  # no wind-up while the desired force ramps in
        return self.state == "contact" and self._t_state >= self.ramp_time

    def desired_force(self) -> np.ndarray:
        Fd = self.cycle_force
        Fd[:] = self.F_d
        if self.state == "contact":
            a = self.normal_axis
            s = 1.0 if self.ramp_time == 0 else min(1.0, self._t_state / self.ramp_time)
            Fd[a] = self.approach_dir * (self._f_start + s * (self.push - self._f_start))
        return Fd
