"""Frame motion tasks: position, orientation and full pose of a frame, PD servo with feedforward.

``F* = ẍ_d − k_p (x − x_d) − k_v (ẋ − ẋ_d)``. The orientation error is the rotation vector of
``R R_dᵀ`` (world axes): ``e_o = log(R R_dᵀ)`` in rad, never Euler angles.

Targets, gains and errors are arrays each task keeps for good (assigning a target copies it in):
the compiled form (``compiled``) hands the kernel views of them.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from opspace import backend
from opspace._validate import HeldArray, rotation_matrix
from opspace.model import RobotData
from opspace.tasks.base import Task, gain, gains

_POSITION, _ORIENTATION, _POSE = 0, 1, 2  # FrameTaskSpec.which


class PositionTask(Task):
    """Position of ``frame`` (3-D, m). ``set_target(x_d, xd_d, xdd_d)`` in world coordinates;
    until it is called the task holds the position the frame has at the controller's first
    cycle (:meth:`hold`)."""

    dim = 3
    x_d = HeldArray((3,))  # m
    xd_d = HeldArray((3,))  # m/s
    xdd_d = HeldArray((3,))  # m/s²
    kp = gain(0, "stiffness (1/s²)")
    kv = gain(1, "damping (1/s)")

    def __init__(self, frame: str, kp: float = 400.0, kv: float | None = None,
                 name: str = "position"):
        self.frame, self.name = frame, name
        self.gains = np.array(gains(kp, kv, name))
        self.x_d = self.xd_d = self.xdd_d = np.zeros(3)
        self.error = np.zeros(3)  # x − x_d (m), filled by compute
        self._fid: int | None = None
        self.target_set = False  # set_target called (else hold() takes the current position)

    def set_target(self, x_d, xd_d=None, xdd_d=None) -> None:
        self.x_d = x_d
        self.xd_d = np.zeros(3) if xd_d is None else xd_d
        self.xdd_d = np.zeros(3) if xdd_d is None else xdd_d
        self.target_set = True

    def assign_target(self, x_d, xd_d, xdd_d) -> None:
        """Servo-loop setter: the target (m, m/s, m/s²; world) copied in as it is, without
        :meth:`set_target`'s checks (float64 3-vectors validated once before the loop)."""
        self.x_d[...], self.xd_d[...], self.xdd_d[...] = x_d, xd_d, xdd_d
        self.target_set = True

    def hold(self, data: RobotData) -> None:
        if not self.target_set:
            self.set_target(data.frame_pose(self.frame_id(data))[0].copy())

    def frame_id(self, data: RobotData) -> int:
        if self._fid is None:
            self._fid = data.model.frame_id(self.frame)
        return self._fid

    def compute(self, data: RobotData):
        fid = self.frame_id(data)
        J = data.jacobian(fid)[:3]
        x, _ = data.frame_pose(fid)
        self.error[:] = x - self.x_d
        xd = J @ data.v
        F = self.xdd_d - self.kp * self.error - self.kv * (xd - self.xd_d)
        return J, data.frame_Jdot_v(fid)[:3], F

    def compiled(self, data: RobotData):
        return backend.spec.FrameTaskSpec(self.name, self.frame_id(data), _POSITION, self.x_d,
                                          self.xd_d, self.xdd_d, self.gains, None, None, None,
                                          None, self.error)


class OrientationTask(Task):
    """Orientation of ``frame`` (3-D, rad). ``set_target(R_d, w_d, wd_d)``, world axes; until it
    is called the task holds the orientation of the controller's first cycle (:meth:`hold`)."""

    dim = 3
    R_d = HeldArray((3, 3))
    w_d = HeldArray((3,))  # rad/s
    wd_d = HeldArray((3,))  # rad/s²
    kp = gain(0, "stiffness (1/s²)")
    kv = gain(1, "damping (1/s)")

    def __init__(self, frame: str, kp: float = 400.0, kv: float | None = None,
                 name: str = "orientation"):
        self.frame, self.name = frame, name
        self.gains = np.array(gains(kp, kv, name))
        self.R_d = np.eye(3)
        self.w_d = self.wd_d = np.zeros(3)
        self.error = np.zeros(3)  # log(R R_dᵀ) (rad), filled by compute
        self._fid: int | None = None
        self.target_set = False  # set_target called (else hold() takes the current orientation)

    def set_target(self, R_d, w_d=None, wd_d=None) -> None:
        self.R_d = rotation_matrix(R_d, f"{self.name}.R_d")
        self.w_d = np.zeros(3) if w_d is None else w_d
        self.wd_d = np.zeros(3) if wd_d is None else wd_d
        self.target_set = True

    def hold(self, data: RobotData) -> None:
        if not self.target_set:
            R = data.frame_pose(self.frame_id(data))[1]
            U, _, Vt = np.linalg.svd(R)  # the nearest rotation: exact up to round-off
            self.set_target(U @ Vt)

    def frame_id(self, data: RobotData) -> int:
        if self._fid is None:
            self._fid = data.model.frame_id(self.frame)
        return self._fid

    def compute(self, data: RobotData):
        fid = self.frame_id(data)
        J = data.jacobian(fid)[3:]
        _, R = data.frame_pose(fid)
        self.error[:] = pin.log3(R @ self.R_d.T)
        w = J @ data.v
        F = self.wd_d - self.kp * self.error - self.kv * (w - self.w_d)
        return J, data.frame_Jdot_v(fid)[3:], F

    def compiled(self, data: RobotData):
        return backend.spec.FrameTaskSpec(self.name, self.frame_id(data), _ORIENTATION, None,
                                          None, None, None, self.R_d, self.w_d, self.wd_d,
                                          self.gains, self.error)


class PoseTask(Task):
    """Position and orientation of ``frame`` (6-D: [linear; angular]).

    ``error`` (6,) = ``[position.error; orientation.error]`` (the two are views of it). Until a
    target is set, it holds the pose of the controller's first cycle (:meth:`hold`)."""

    dim = 6

    def __init__(self, frame: str, kp_pos: float = 400.0, kp_rot: float = 400.0,
                 kv_pos: float | None = None, kv_rot: float | None = None, name: str = "pose"):
        self.name = name
        self.position = PositionTask(frame, kp_pos, kv_pos, name=f"{name}.position")
        self.orientation = OrientationTask(frame, kp_rot, kv_rot, name=f"{name}.orientation")
        self.error = np.zeros(6)
        self.position.error, self.orientation.error = self.error[:3], self.error[3:]

    def set_target(self, x_d, R_d, xd_d=None, w_d=None, xdd_d=None, wd_d=None) -> None:
        self.position.set_target(x_d, xd_d, xdd_d)
        self.orientation.set_target(R_d, w_d, wd_d)

    def hold(self, data: RobotData) -> None:
        self.position.hold(data)
        self.orientation.hold(data)

    def assign_target(self, x_d, R_d, xd_d, w_d, xdd_d, wd_d) -> None:
        """Servo-loop setter: the target (m, rad; world axes) and its velocities and accelerations
        (m/s, rad/s; m/s², rad/s²) copied in as they are, without :meth:`set_target`'s checks.
        For trajectories validated once before the loop (float64 arrays of the right shapes,
        finite, ``R_d`` rotation matrices)."""
        self.position.assign_target(x_d, xd_d, xdd_d)
        ori = self.orientation
        ori.R_d[...], ori.w_d[...], ori.wd_d[...] = R_d, w_d, wd_d
        ori.target_set = True

    def compute(self, data: RobotData):
        pos, ori = self.position, self.orientation
        fid = pos.frame_id(data)
        J = data.jacobian(fid)
        x, R = data.frame_pose(fid)
        twist = J @ data.v
        pos.error[:] = x - pos.x_d
        ori.error[:] = pin.log3(R @ ori.R_d.T)
        F = np.empty(6)
        F[:3] = pos.xdd_d - pos.kp * pos.error - pos.kv * (twist[:3] - pos.xd_d)
        F[3:] = ori.wd_d - ori.kp * ori.error - ori.kv * (twist[3:] - ori.w_d)
        return J, data.frame_Jdot_v(fid), F

    def compiled(self, data: RobotData):
        pos, ori = self.position, self.orientation
        return backend.spec.FrameTaskSpec(self.name, pos.frame_id(data), _POSE, pos.x_d, pos.xd_d,
                                          pos.xdd_d, pos.gains, ori.R_d, ori.w_d, ori.wd_d,
                                          ori.gains, self.error)
