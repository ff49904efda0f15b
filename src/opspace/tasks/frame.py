"""Frame motion tasks: position, orientation and full pose of a frame, PD servo with feedforward.

``F* = ẍ_d − k_p (x − x_d) − k_v (ẋ − ẋ_d)``. The orientation error is the rotation vector of
``R R_dᵀ`` (world axes): ``e_o = log(R R_dᵀ)`` in rad, never Euler angles.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from opspace._validate import finite_vector, rotation_matrix
from opspace.model import RobotData
from opspace.tasks.base import Task, gains


class PositionTask(Task):
    """Position of ``frame`` (3-D, m). ``set_target(x_d, xd_d, xdd_d)`` in world coordinates."""

    dim = 3

    def __init__(self, frame: str, kp: float = 400.0, kv: float | None = None,
                 name: str = "position"):
        self.frame, self.name = frame, name
        self.kp, self.kv = gains(kp, kv, name)
        self.x_d = np.zeros(3)
        self.xd_d = np.zeros(3)
        self.xdd_d = np.zeros(3)
        self.error = np.zeros(3)
        self._fid: int | None = None

    def set_target(self, x_d, xd_d=None, xdd_d=None) -> None:
        self.x_d = finite_vector(x_d, 3, f"{self.name}.x_d")
        self.xd_d = np.zeros(3) if xd_d is None else finite_vector(xd_d, 3, f"{self.name}.xd_d")
        self.xdd_d = np.zeros(3) if xdd_d is None else finite_vector(xdd_d, 3, f"{self.name}.xdd")

    def compute(self, data: RobotData):
        if self._fid is None:
            self._fid = data.model.frame_id(self.frame)
        J6 = data.jacobian(self._fid)
        J = J6[:3]
        x, _ = data.frame_pose(self._fid)
        self.error = x - self.x_d
        xd = J @ data.v
        F = self.xdd_d - self.kp * self.error - self.kv * (xd - self.xd_d)
        return J, data.frame_Jdot_v(self._fid)[:3], F


class OrientationTask(Task):
    """Orientation of ``frame`` (3-D, rad). ``set_target(R_d, w_d, wd_d)``, world axes."""

    dim = 3

    def __init__(self, frame: str, kp: float = 400.0, kv: float | None = None,
                 name: str = "orientation"):
        self.frame, self.name = frame, name
        self.kp, self.kv = gains(kp, kv, name)
        self.R_d = np.eye(3)
        self.w_d = np.zeros(3)
        self.wd_d = np.zeros(3)
        self.error = np.zeros(3)
        self._fid: int | None = None

    def set_target(self, R_d, w_d=None, wd_d=None) -> None:
        self.R_d = rotation_matrix(R_d, f"{self.name}.R_d")
        self.w_d = np.zeros(3) if w_d is None else finite_vector(w_d, 3, f"{self.name}.w_d")
        self.wd_d = np.zeros(3) if wd_d is None else finite_vector(wd_d, 3, f"{self.name}.wd_d")

    def compute(self, data: RobotData):
        if self._fid is None:
            self._fid = data.model.frame_id(self.frame)
        J = data.jacobian(self._fid)[3:]
        _, R = data.frame_pose(self._fid)
        self.error = pin.log3(R @ self.R_d.T)
        w = J @ data.v
        F = self.wd_d - self.kp * self.error - self.kv * (w - self.w_d)
        return J, data.frame_Jdot_v(self._fid)[3:], F


class PoseTask(Task):
    """Position and orientation of ``frame`` (6-D: [linear; angular])."""

    dim = 6

    def __init__(self, frame: str, kp_pos: float = 400.0, kp_rot: float = 400.0,
                 kv_pos: float | None = None, kv_rot: float | None = None, name: str = "pose"):
        self.name = name
        self.position = PositionTask(frame, kp_pos, kv_pos, name=f"{name}.position")
        self.orientation = OrientationTask(frame, kp_rot, kv_rot, name=f"{name}.orientation")
        self.error = np.zeros(6)

    def set_target(self, x_d, R_d, xd_d=None, w_d=None, xdd_d=None, wd_d=None) -> None:
        self.position.set_target(x_d, xd_d, xdd_d)
        self.orientation.set_target(R_d, w_d, wd_d)

    def assign_target(self, x_d, R_d, xd_d, w_d, xdd_d, wd_d) -> None:
        """Servo-loop setter: the target (m, rad; world axes) and its velocities and accelerations
        (m/s, rad/s; m/s², rad/s²) taken as they are, without :meth:`set_target`'s checks
        (~8 µs per call). For trajectories validated once before the loop (float64 arrays of
        the right shapes, finite, ``R_d`` rotation matrices); the task keeps references to them.
        """
        pos, ori = self.position, self.orientation
        pos.x_d, pos.xd_d, pos.xdd_d = x_d, xd_d, xdd_d
        ori.R_d, ori.w_d, ori.wd_d = R_d, w_d, wd_d

    def compute(self, data: RobotData):
        pos, ori = self.position, self.orientation
        if pos._fid is None:
            pos._fid = ori._fid = data.model.frame_id(pos.frame)
        J = data.jacobian(pos._fid)
        x, R = data.frame_pose(pos._fid)
        twist = J @ data.v
        pos.error = x - pos.x_d
        ori.error = pin.log3(R @ ori.R_d.T)
        self.error = np.concatenate([pos.error, ori.error])
        F = np.empty(6)
        F[:3] = pos.xdd_d - pos.kp * pos.error - pos.kv * (twist[:3] - pos.xd_d)
        F[3:] = ori.wd_d - ori.kp * ori.error - ori.kv * (twist[3:] - ori.w_d)
        return J, data.frame_Jdot_v(pos._fid), F
