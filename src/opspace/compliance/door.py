"""Opening a door compliantly: grasp the lever, turn it to unlatch, pull the door open along its
circle without knowing the circle.

:class:`DoorOpening` is the behaviour (phases ``tare → reach → grasp → unlatch → open → hold``)
driving a :class:`~opspace.tasks.force.HybridTask` at the gripper. In contact with the handle, the
gripper is *motion*-controlled only where the robot knows what to do and *force*-controlled (zero
force/torque: compliant) where the door decides:

- unlatch: motion = hold along the pull direction + turn about it (the lever's axis) by
  ``unlatch_angle``; compliant in the other two translations (the grip point follows the lever's
  arc) and the other two rotations.
- open: task frame ``x`` = the estimated tangent ``t̂`` of the handle's path, ``z`` = up;
  motion = arc length along ``t̂`` (a smooth speed profile) and the lever angle (turn about
  ``t̂``); compliant: radial and vertical forces, torques about ``y`` and ``z``. ``t̂`` starts as
  the pull direction and is updated from the measured effector velocity (the direction the door
  lets the hand move), so the hand follows the door's circle, whose radius it never gets; the
  robot's estimate ``radius_estimate = s / Δθ_t`` (arc length over tangent rotation) is logged.
  The door's angle is estimated from the hand's heading (the grasp is rigid); the behaviour stops
  at ``target_angle``. If the pull force along ``t̂`` exceeds ``pull_limit`` (still latched, or
  blocked), the arc-length reference waits (it does not pull harder).

The base is never commanded: the posture behaviour in the null space repositions it as the hand
travels and turns with the door.
"""

from __future__ import annotations

import math

import numpy as np

from opspace.tasks.force import HybridTask
from opspace.trajectory import min_jerk

PHASES = ("tare", "reach", "grasp", "unlatch", "open", "hold")
_ZERO3 = (0.0, 0.0, 0.0)


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` (rad) about unit ``axis``."""
    x, y, z = axis
    c, s = math.cos(angle), math.sin(angle)
    C = 1.0 - c
    return np.array([[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]])


def _frame(t) -> np.ndarray:
    """Task frame with x = horizontal ``t``, z = world up, y = z × x."""
    tx, ty = float(t[0]), float(t[1])
    n = math.hypot(tx, ty)
    tx, ty = tx / n, ty / n
    return np.array([[tx, -ty, 0.0], [ty, tx, 0.0], [0.0, 0.0, 1.0]])


def _rot_z(angle: float) -> np.ndarray:
    """Rotation matrix of ``angle`` (rad) about world z."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


class DoorOpening:
    """The door-opening behaviour; call :meth:`update` once per cycle before the controller.

    ``grasp_point``/``grasp_R``: where the robot believes the lever's grip is (world, m) and the
    gripper orientation to grasp it; ``pull_dir``: horizontal direction in which the door opens at
    the handle (the robot knows it is a pull door, not the radius). ``pregrasp_tip``: the start.
    When :attr:`wants_grasp` turns true the world must close the gripper (weld) and call
    :meth:`grasped`.
    """

    def __init__(self, task: HybridTask, *, grasp_point, grasp_R, pull_dir, pregrasp_tip,
                 unlatch_angle: float = 0.6, target_angle: float = math.radians(90.0),
                 speed: float = 0.12, ramp: float = 0.8, reach_time: float = 1.2,
                 unlatch_time: float = 1.0, pull_limit: float = 60.0, dt: float = 0.001):
        self.task, self.dt = task, dt
        self.g = np.asarray(grasp_point, float)
        self.R_g = np.asarray(grasp_R, float)
        self.n0 = np.array([pull_dir[0], pull_dir[1], 0.0]) / np.linalg.norm(pull_dir[:2])
        self.x0 = np.asarray(pregrasp_tip, float)
        self.unlatch_angle, self.target_angle = unlatch_angle, target_angle
        self.speed, self.ramp = speed, ramp
        self.reach_time, self.unlatch_time, self.pull_limit = reach_time, unlatch_time, pull_limit
        self.phase = "tare"
        self.t_phase = 0.0
        self.time = 0.0
        self.wants_grasp = False
        self.is_grasped = False
        self.t_hat = self.n0.copy()  # estimated tangent of the handle's path (world, unit)
        self._t = (float(self.n0[0]), float(self.n0[1]))  # the same, (x, y) floats
        self._t_set = None  # the t̂ of the task frame last set in open/hold
        self._R_unlatched = None
        self.s = 0.0  # arc length travelled along t̂ (m)
        self.s_d, self.sd_d = 0.0, 0.0  # its reference and reference speed
        self.stopping = False
        self.angle_estimate = 0.0  # door angle from the hand's heading (rad)
        self.tangent_turn = 0.0  # rotation of t̂ since the opening began (rad)
        self.radius_estimate = float("nan")
        self.pull_blocked = 0.0  # s spent waiting because the pull force hit the limit
        self.x_grasp = None
        self.h0 = None
        self.events: list[tuple[float, str]] = []

    # -------------------------------------------------------------- world interface
    def grasped(self) -> None:
        """The world closed the gripper on the lever (weld made)."""
        self.is_grasped = True

    # -------------------------------------------------------------- helpers
    def _enter(self, phase: str) -> None:
        self.phase, self.t_phase = phase, 0.0
        self.events.append((round(self.time, 4), phase))

    def _heading(self) -> tuple[float, float]:
        """Horizontal direction (unit, world x/y) of the gripper's z axis."""
        R = self.task.R
        hx, hy = float(R[0, 2]), float(R[1, 2])
        n = max(math.hypot(hx, hy), 1e-9)
        return hx / n, hy / n

    def _door_angle_from_hand(self) -> float:
        (ax, ay), (bx, by) = self.h0, self._heading()
        # the door turns about −z when opening: the angle from h0 to h, clockwise
        return -math.atan2(ax * by - ay * bx, ax * bx + ay * by)

    # -------------------------------------------------------------- the behaviour
    def update(self) -> None:
        task, dt = self.task, self.dt
        self.time += dt
        self.t_phase += dt
        if self.phase == "tare":
            task.set_task_frame(np.eye(3), ())
            task.set_target(self.x0, self.R_g)
            if abs(self.t_phase - 0.05) < 0.5 * dt:
                task.sensor.start_tare(100)
            if self.t_phase >= 0.2 and not task.sensor.taring:
                self._enter("reach")
        elif self.phase == "reach":
            x, v, a = min_jerk(self.x0, self.g, self.reach_time, self.t_phase)
            task.set_target(x, self.R_g, v, None, a)
            close = np.linalg.norm(task.x - self.g) < 0.004
            slow = np.linalg.norm(task.twist[:3]) < 0.01
            if self.t_phase >= self.reach_time and close and slow:
                self.wants_grasp = True
                self._enter("grasp")
        elif self.phase == "grasp":
            task.set_target(self.g, self.R_g)
            if self.is_grasped and self.t_phase >= 0.2:
                self.x_grasp = task.x.copy()
                self.R_grasp = task.R.copy()
                self.h0 = self._heading()
                task.set_task_frame(_frame(self.n0), (1, 2, 4, 5))  # compliant but x, θx
                task.set_force(np.zeros(6))
                task.reset_integral()
                self._enter("unlatch")
        elif self.phase == "unlatch":
            th, w, wd = min_jerk(np.zeros(1), np.array([self.unlatch_angle]),
                                 self.unlatch_time, self.t_phase)
            n = self.n0
            task.set_target(self.x_grasp, _rot(n, float(th[0])) @ self.R_grasp, None,
                            n * float(w[0]), None, n * float(wd[0]))
            if self.t_phase >= self.unlatch_time + 0.2:
                self.s, self.s_d, self.sd_d = 0.0, 0.0, 0.0
                self._R_unlatched = _rot(self.n0, self.unlatch_angle) @ self.R_grasp
                self._enter("open")
        elif self.phase in ("open", "hold"):
            self._open_step()

    def _open_step(self) -> None:
        """One cycle of ``open``/``hold``: tangent, arc length, estimates, targets (3-vectors on
        Python floats: cheaper than numpy for three components at 1 kHz)."""
        task, dt = self.task, self.dt
        vx, vy, vz = task.twist[:3].tolist()
        tx, ty = self._t
        sp = math.hypot(vx, vy)
        if self.phase == "open" and sp > 0.02:  # the door shows the way: follow its velocity
            mx, my = vx / sp, vy / sp
            if mx * tx + my * ty < 0:
                mx, my = -mx, -my
            a = dt / 0.05
            nx, ny = tx + a * (mx - tx), ty + a * (my - ty)
            n = math.hypot(nx, ny)
            nx, ny = nx / n, ny / n
            turn = math.atan2(tx * ny - ty * nx, tx * nx + ty * ny)
            self.tangent_turn += -turn  # opening turns t̂ clockwise (about −z)
            tx, ty = self._t = nx, ny
            self.t_hat = np.array([tx, ty, 0.0])
        self.s += (tx * vx + ty * vy) * dt
        if abs(self.tangent_turn) > math.radians(10):
            self.radius_estimate = self.s / abs(self.tangent_turn)
        self.angle_estimate = self._door_angle_from_hand()
        # arc-length reference: ramp up, cruise, ramp down once the target angle comes near
        f_pull = float(task.wrench[0])  # along the task frame's x (= t̂): the robot's pull
        blocked = self.phase == "open" and f_pull > self.pull_limit
        if blocked:
            self.pull_blocked += dt
        r_guess = self.radius_estimate if math.isfinite(self.radius_estimate) else 0.7
        brake = self.target_angle - self.angle_estimate < (self.speed * self.ramp / 2) / r_guess
        if self.phase == "open" and (brake or self.angle_estimate >= self.target_angle):
            self.stopping = True
        acc = self.speed / self.ramp
        if self.stopping:
            sdd = -acc if self.sd_d > 0 else 0.0
        elif blocked:
            sdd = 0.0
        else:
            sdd = acc if self.sd_d < self.speed else 0.0
        self.sd_d = min(max(self.sd_d + sdd * dt, 0.0), self.speed)
        if blocked:
            self.sd_d = 0.0
            self.s_d = self.s
        self.s_d += self.sd_d * dt
        if self.phase == "open" and self.stopping and self.sd_d == 0.0:
            self._enter("hold")
        if self._t != self._t_set:  # the task frame follows t̂ (unchanged: nothing to redo)
            if self._t_set is None:  # entering open: its compliant directions
                task.set_task_frame(_frame(self._t), (1, 2, 4, 5))
            else:  # x = t̂, z = up: a rotation by construction
                task.assign_task_frame(_frame(self._t))
            self._t_set = self._t
        ds = self.s_d - self.s
        x0, x1, x2 = task.x.tolist()
        # keep the lever turned: the grasp orientation turned about the pull axis by the unlatch
        # angle (constant: self._R_unlatched) and with the door about −z by the hand's heading
        R_d = _rot_z(-self.angle_estimate) @ self._R_unlatched
        # finite by construction (the task's own pose and twist, a product of rotations)
        task.assign_target((x0 + tx * ds, x1 + ty * ds, x2), R_d,
                           (tx * self.sd_d, ty * self.sd_d, 0.0), _ZERO3,
                           (tx * sdd, ty * sdd, 0.0), _ZERO3)
