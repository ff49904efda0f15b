"""``humanoid``: the paper's Fig. 2 — a 24-DOF humanoid moves a box with both hands while posture
behaviours shape the rest of its body, in a dynamic simulation.

Priority levels (each controlled in the dynamically consistent null space of those above):

1. ``hands`` — both hands' poses (12-D): they hold the sides of a box and carry it along a path
   (lift, turn left, turn right and tilt);
2. ``gaze`` — the head's gaze axis points at the top of the box (2-D);
3. ``torso`` — the chest stays upright (2-D);
4. ``posture`` — nominal posture + joint-limit avoidance + self-collision avoidance (potentials).

With ``-o hierarchy=paper`` the hierarchy is the paper's own two levels: the hands, then one
posture whose potential also holds the upright torso and the gaze (:class:`UprightTorso`,
:class:`Gaze`).

The box is a mocap body moved along the planned path (a visual reference for the hands'
targets, not a load in the hands). During the run the dynamic consistency of every level is
measured in the plant: every 0.25 s the targets of the lower levels are changed on a scratch copy
of the MuJoCo state and the accelerations of the higher levels' task points (MuJoCo's
``mj_objectAcceleration`` / ``qacc``) are compared with the unperturbed command.

Logged every step (1 kHz): hand, gaze and torso errors, torques, plant contacts/constraints, the
levels' ranks; at 100 Hz (held in between): the posture potential and the closest
self-collision distance; every 0.25 s: the dynamic-consistency residuals (``dc_*``).
The loop records only what it alone knows (torques, both hands' 6-D pose errors
``left_pose_err``/``right_pose_err`` = ``[x − x_d; log(R R_dᵀ)]``, ranks, the scalar
diagnostics); the targets, positions, error norms and torque ratios are derived from the plan and
those records after the run. The plan is sampled and checked once before the loop, which assigns
its rows to the tasks unchecked (:meth:`PoseTask.assign_target`, :meth:`PointingTask.assign_point`).
The consistency measurement (4 commands + 4 plant evaluations, ~0.5 ms of thread CPU time) adds
~2 µs per step on average at its rate of one per 250 steps.
"""

from __future__ import annotations

import math
import time

import mujoco
import numpy as np
import pinocchio as pin

from opspace import WholeBodyController
from opspace._validate import OneOf, finite_array
from opspace.behaviors.humanoid import Gaze, UprightTorso
from opspace.errors import StateError
from opspace.model import RobotModel
from opspace.recipes import HUMANOID, humanoid_controller
from opspace.robots import humanoid as hm
from opspace.safety import Reflexes, model_limits
from opspace.scenarios._run import RunConfig, finish_run
from opspace.session import servo_loop
from opspace.sim import Plant, Recorder
from opspace.trajectory import min_jerk_phase

NAME = "humanoid"
DESCRIPTION = (
    "A 24-DOF humanoid (de Leva anthropometry, pelvis fixed to a stand) picks up a box with both "
    "hands and carries it — lift, turn left, turn right and tilt — in a dynamic simulation. Four "
    "priority levels, each in the dynamically consistent null space of those above: both hand "
    "poses (12-D), the gaze on the box (2-D), an upright torso (2-D), and a posture of potentials "
    "(nominal posture, joint limits, self-collision avoidance between the link capsules). "
    "The hands' task comes only from the manipulation, the rest of the body only from the "
    "posture behaviours; dynamic consistency of every level is measured in the plant during "
    "the run.")
DURATION = 10.0
KEY_METRICS = ("hands_carry_rms_err_m", "gaze_carry_rms_err_rad", "torso_tilt_max_rad", "self_contact_steps")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {"hierarchy": OneOf("levels", "paper")}

#: The box's path: (time [s], centre [m], yaw [rad], roll [rad]) waypoints after the grasp;
#: minimum-jerk between consecutive waypoints.
BOX_PATH = [
    (2.6, hm.BOX_START, 0.0, 0.0),
    (4.6, np.array([0.40, 0.0, 1.32]), 0.0, 0.0),     # lift 0.2 m
    (6.8, np.array([0.42, 0.16, 1.25]), 0.45, 0.0),   # to the left, turned
    (9.0, np.array([0.45, -0.14, 1.18]), -0.35, 0.2),  # to the right, turned and tilted
]
PREGRASP_TIME, GRASP_TIME = 1.5, 2.3  # s: hands at the pre-grasp / on the box
PREGRASP_CLEARANCE = 0.07  # m beyond the box faces
FINGER_ELEVATION = 0.18
"""rad: the fingers point forward and this much up (keeps the wrists mid-range while lifting)."""
R_GRASP = pin.rpy.rpyToMatrix(0.0, -np.pi / 2 - FINGER_ELEVATION, 0.0)
"""Hand orientation in the box frame: fingers forward (box +x) and up by
:data:`FINGER_ELEVATION`, palm towards the box centre."""
DC_EVERY = 250  # steps between the in-run dynamic-consistency measurements
DIAG_EVERY = 10  # steps between evaluations of the logged posture potential and self-distance


def _rz(a) -> np.ndarray:
    """Rotations about z by the angles ``a`` (rad): (…, 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.moveaxis(np.array([[c, -s, z], [s, c, z], [z, z, o]]), (0, 1), (-2, -1))


def _rx(a) -> np.ndarray:
    """Rotations about x by the angles ``a`` (rad): (…, 3, 3)."""
    c, s = np.cos(a), np.sin(a)
    o, z = np.ones_like(c), np.zeros_like(c)
    return np.moveaxis(np.array([[o, z, z], [z, c, -s], [z, s, c]]), (0, 1), (-2, -1))


def _exp3(phi: np.ndarray) -> np.ndarray:
    """Rotation matrices (T, 3, 3) of the rotation vectors ``phi`` (T, 3) (Rodrigues)."""
    theta = np.linalg.norm(phi, axis=1)
    small = theta < 1e-9
    th = np.where(small, 1.0, theta)
    a = np.where(small, 1.0, np.sin(th) / th)
    b = np.where(small, 0.5, (1.0 - np.cos(th)) / (th * th))
    K = np.zeros((phi.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


class BoxPlan:
    """The planned motion of the box and of both hands (world frame, SI units), evaluated at an
    array of times ``t`` (T,) at once (the scenario samples every servo step before its loop).

    ``box(t)`` → ``(c, ċ, c̈, R, ω, ω̇)`` ((T, 3) and (T, 3, 3) arrays); ``hands(t)`` → for each
    hand ``(x, ẋ, ẍ, R, ω, ω̇)``; ``gaze_target(t)`` → the top centre of the box and its velocity.
    Before :data:`GRASP_TIME` the hands move from their start poses to the pre-grasp poses (by
    :data:`PREGRASP_TIME`), then onto the box's faces; afterwards they move with the box, whose
    centre, yaw and roll follow minimum-jerk segments through :data:`BOX_PATH` (each waypoint
    after the first jittered by up to ±1.5 cm from ``seed``).
    """

    def __init__(self, start_poses, seed: int = 0, path=BOX_PATH):
        rng = np.random.default_rng(seed)
        self.path = [(path[0][0], np.asarray(path[0][1], float), path[0][2], path[0][3])]
        for t, c, yaw, roll in path[1:]:
            self.path.append((t, np.asarray(c, float) + rng.uniform(-0.015, 0.015, 3), yaw, roll))
        self._times = np.array([p[0] for p in self.path])
        self._x = np.array([np.concatenate([c, [yaw, roll]]) for _, c, yaw, roll in self.path])
        half = 0.5 * hm.BOX_SIZE[1]
        self.grip = [np.array([0.0, half, 0.0]), np.array([0.0, -half, 0.0])]  # left, right
        self.start = [(np.asarray(p, float), np.asarray(R, float)) for p, R in start_poses]
        c0, R0 = self.path[0][1], _rz(self.path[0][2]) @ _rx(self.path[0][3])
        self.pregrasp = [(c0 + R0 @ (g + np.sign(g[1]) * np.array([0, PREGRASP_CLEARANCE, 0])),
                          R0 @ R_GRASP) for g in self.grip]
        self.grasp = [(c0 + R0 @ g, R0 @ R_GRASP) for g in self.grip]

    def box(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        times, X = self._times, self._x
        if len(times) == 1:
            k, tau, T = np.zeros(t.size, dtype=int), np.zeros(t.size), np.ones(t.size)
        else:  # the segment [t_k, t_k+1] holding t (the first/last one outside the path)
            k = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
            T = np.maximum(times[k + 1] - times[k], 1e-9)
            tau = np.clip((t - times[k]) / T, 0.0, 1.0)
        s, ds, dds = min_jerk_phase(tau, 1.0)
        d = X[np.minimum(k + 1, len(times) - 1)] - X[k]
        x = X[k] + s[:, None] * d
        xd, xdd = (ds / T)[:, None] * d, (dds / T**2)[:, None] * d
        Rz = _rz(x[:, 3])
        R = Rz @ _rx(x[:, 4])
        ez, ex = np.array([0.0, 0.0, 1.0]), Rz[:, :, 0]
        w = xd[:, 3:4] * ez + xd[:, 4:5] * ex
        wd = xdd[:, 3:4] * ez + xdd[:, 4:5] * ex + (xd[:, 3] * xd[:, 4])[:, None] * np.cross(ez, ex)
        return x[:, :3], xd[:, :3], xdd[:, :3], R, w, wd

    def hands(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        c, cd, cdd, R, w, wd = self.box(t)
        phases = ((t < PREGRASP_TIME, self.start, self.pregrasp, 0.0, PREGRASP_TIME),
                  ((t >= PREGRASP_TIME) & (t < GRASP_TIME), self.pregrasp, self.grasp,
                   PREGRASP_TIME, GRASP_TIME - PREGRASP_TIME))
        out = []
        for h, g in enumerate(self.grip):
            r = R @ g
            x, xd = c + r, cd + np.cross(w, r)
            xdd = cdd + np.cross(wd, r) + np.cross(w, np.cross(w, r))
            Rh, wh, wdh = R @ R_GRASP, w.copy(), wd.copy()
            for sel, a, b, t0, T in phases:  # before the grasp: start → pre-grasp → grasp
                if not sel.any():
                    continue
                (pa, Ra), (pb, Rb) = a[h], b[h]
                s, ds, dds = min_jerk_phase(np.clip((t[sel] - t0) / T, 0.0, 1.0), T)
                x[sel] = pa + s[:, None] * (pb - pa)
                xd[sel], xdd[sel] = ds[:, None] * (pb - pa), dds[:, None] * (pb - pa)
                xi = pin.log3(Ra.T @ Rb)
                Rh[sel] = Ra @ _exp3(s[:, None] * xi)
                wh[sel], wdh[sel] = ds[:, None] * (Ra @ xi), dds[:, None] * (Ra @ xi)
            out.append((x, xd, xdd, Rh, wh, wdh))
        return out

    def gaze_target(self, t):
        """The top centre of the box and its velocity (m, m/s)."""
        c, cd, _, R, w, _ = self.box(t)
        top = R @ np.array([0.0, 0.0, 0.5 * hm.BOX_SIZE[2]])
        return c + top, cd + np.cross(w, top)


def _check_plan(hand_plan, gaze_p, gaze_v, box_c, box_R, tol: float = 1e-6) -> None:
    """The sampled plan, checked once before the loop (which assigns its rows to the tasks
    unchecked): every array finite with ``T`` rows of 3-vectors / 3 × 3 matrices and every
    rotation orthonormal (``max |RᵀR − I| ≤ tol``) with ``det R = +1``; StateError otherwise."""
    T = box_c.shape[0]
    vectors = {"gaze_point": gaze_p, "gaze_velocity": gaze_v, "box_centre": box_c}
    rotations = {"box_R": box_R}
    for side, (x, xd, xdd, R, w, wd) in zip(("left", "right"), hand_plan, strict=True):
        vectors.update({f"{side}.x": x, f"{side}.xd": xd, f"{side}.xdd": xdd, f"{side}.w": w,
                        f"{side}.wd": wd})
        rotations[f"{side}.R"] = R
    for name, a in vectors.items():
        finite_array(a, (T, 3), name)
    for name, R in rotations.items():
        finite_array(R, (T, 3, 3), name)
        orth = np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(initial=0.0)
        if orth > tol or (np.linalg.det(R) <= 0.0).any():
            raise StateError(f"{name} holds a matrix that is not a rotation (|RᵀR − I| {orth:.3g})")


# ------------------------------------------------------------------ measured in the plant
class PlantTaskAccelerations:
    """Task-point accelerations in a MuJoCo model (scratch data), for dynamic-consistency checks.

    ``measure(q, v, tau)`` sets the state and the motor commands, runs ``mj_forward`` +
    ``mj_rnePostConstraint`` and returns a dict: ``hands`` (12,: each hand's
    ``[linear; angular]`` acceleration from ``mj_objectAcceleration``, m/s², rad/s²),
    ``gaze`` (2,: the head's angular acceleration about its y, z axes), ``torso`` (2,: the
    chest's about its x, y axes), ``posture`` (qacc, 24) and ``nefc`` (active constraints:
    contacts and joint limits — with any, the plant is not the free dynamics the controller
    decouples).
    """

    def __init__(self, mjcf_path, model: RobotModel):
        self.m = mujoco.MjModel.from_xml_path(str(mjcf_path))
        self.d = mujoco.MjData(self.m)
        self.port_q = np.array([self.m.jnt_qposadr[mujoco.mj_name2id(
            self.m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in model.dof_names])
        self.port_v = np.array([self.m.jnt_dofadr[mujoco.mj_name2id(
            self.m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in model.dof_names])
        self.act = np.array([mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_ACTUATOR, n)
                             for n in model.dof_names])
        sid = lambda n: mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, n)  # noqa: E731
        self.hand_sites = [sid(hm.LEFT_HAND), sid(hm.RIGHT_HAND)]
        self.head_site = sid(hm.HEAD)
        self.chest = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, hm.TORSO)
        self._acc = np.zeros(6)

    def _obj(self, kind, i) -> np.ndarray:
        mujoco.mj_objectAcceleration(self.m, self.d, kind, i, self._acc, 0)
        return np.concatenate([self._acc[3:], self._acc[:3]])  # [linear; angular]

    def measure(self, q, v, tau) -> dict:
        m, d = self.m, self.d
        d.qpos[self.port_q], d.qvel[self.port_v], d.ctrl[self.act] = q, v, tau
        mujoco.mj_forward(m, d)
        mujoco.mj_rnePostConstraint(m, d)
        hands = np.concatenate([self._obj(mujoco.mjtObj.mjOBJ_SITE, s) for s in self.hand_sites])
        head = self._obj(mujoco.mjtObj.mjOBJ_SITE, self.head_site)[3:]
        chest = self._obj(mujoco.mjtObj.mjOBJ_BODY, self.chest)[3:]
        Rh = d.site_xmat[self.head_site].reshape(3, 3)
        Rc = d.xmat[self.chest].reshape(3, 3)
        return {"hands": hands, "gaze": Rh[:, 1:].T @ head, "torso": Rc[:, :2].T @ chest,
                "posture": d.qacc[self.port_v].copy(), "nefc": int(d.nefc)}


LEVELS = ("hands", "gaze", "torso", "posture")


def consistency_residuals(ctl: WholeBodyController, parts: dict, acc: PlantTaskAccelerations,
                          q, v, *, dx=0.1, dtilt=0.1, dq=0.2) -> dict:
    """Dynamic consistency at every level of the ``levels`` hierarchy, measured in the plant.

    For each level k = 2, 3, 4 its target is changed (gaze point moved by ``dx`` m sideways,
    torso direction tilted by ``dtilt`` rad, nominal posture shifted by ``dq`` rad) and the
    command recomputed; the accelerations are those of :class:`PlantTaskAccelerations`.
    Returns ``residual[k]`` — the largest change of any HIGHER level's task acceleration when a
    level ≥ k+1 is changed (k = 1, 2, 3; m/s², rad/s²) — ``effect[k]`` — the change of level k's
    own acceleration when its target is changed (k = 2, 3, 4) — ``saturated`` (any command
    clipped) and ``contacts`` (max active constraints — contacts, joint limits — in the scratch
    plant). The targets are restored.
    """
    gaze, torso, nominal = parts["gaze"], parts["torso"], parts["nominal"]
    g_point, g_vel = gaze.point.copy(), gaze.velocity.copy()
    t_dir = torso.direction.copy()
    q_nom = nominal.q_nominal.copy()
    saturated, contacts = False, 0

    def run():
        nonlocal saturated, contacts
        tau = ctl.compute(q, v)
        saturated |= ctl.saturated
        a = acc.measure(q, v, tau)
        contacts = max(contacts, a["nefc"])
        return a

    try:
        base = run()
        gaze.set_target(point=g_point + np.array([0.0, dx, 0.0]), velocity=g_vel)
        a_gaze = run()
        gaze.set_target(point=g_point, velocity=g_vel)
        torso.set_target(direction=pin.rpy.rpyToMatrix(dtilt, 0.0, 0.0) @ t_dir)
        a_torso = run()
        torso.set_target(direction=t_dir)
        nominal.q_nominal = q_nom + dq
        a_post = run()
    finally:
        gaze.set_target(point=g_point, velocity=g_vel)
        torso.set_target(direction=t_dir)
        nominal.q_nominal = q_nom
    perturbed = {2: a_gaze, 3: a_torso, 4: a_post}

    def diff(a, level):
        return float(np.abs(a[level] - base[level]).max())

    residual = {k: max(diff(perturbed[j], LEVELS[i]) for j in perturbed if j > k
                       for i in range(k)) for k in (1, 2, 3)}
    effect = {j: diff(perturbed[j], LEVELS[j - 1]) for j in perturbed}
    return {"residual": residual, "effect": effect, "saturated": saturated, "contacts": contacts}


# ------------------------------------------------------------------ the run
class HumanoidSession:
    """``humanoid`` one servo period at a time (a :class:`~opspace.session.Session`; the module
    docstring says what each step does and logs). ``hierarchy``: ``"levels"`` or ``"paper"``."""

    SCALARS = ("gaze_err", "torso_tilt", "posture_cost", "self_min_dist", "self_contacts",
               "plant_constraints", "saturated")

    def __init__(self, seed: int = 0, duration: float | None = None, hierarchy: str = "levels"):
        self.hierarchy = hierarchy
        self.model = model = hm.humanoid24()
        scene = hm.humanoid_scene(tuple(hm.BOX_START))
        self.ctl, self.parts = ctl, parts = humanoid_controller(model, hierarchy)
        self.acc = acc = PlantTaskAccelerations(scene, model) if hierarchy == "levels" else None
        # the plant last: Plant.save_xml writes MuJoCo's *last loaded* XML (the behaviours and the
        # checker load MJCFs too)
        self.plant = plant = Plant(scene)
        self.dt = plant.dt
        port = plant.port(model)
        plant.reset("home")
        q0 = port.q().copy()
        gaze, torso = parts["gaze"], parts["torso"]
        left, right, sca = parts["left"], parts["right"], parts["self_collision"]
        self.plan = plan = BoxPlan([model.frame_pose(q0, f) for f in (hm.LEFT_HAND, hm.RIGHT_HAND)],
                                   seed=seed)
        box_mocap, gaze_mocap = plant.mocap_id("box"), plant.mocap_id("gaze_target")
        # the logged gaze error and torso tilt: the pointing tasks' own angles (levels), or
        # measured with the potentials' geometry (paper: gaze and torso are potentials there)
        upright, gaze_meter = (None, None) if hierarchy == "levels" else (UprightTorso(model),
                                                                          Gaze(model))
        robot_geom = np.isin(plant.model.geom_bodyid, list(_robot_bodies(plant.model)))
        self.inv_tau_limit = 1.0 / model.limits.tau
        self.reflexes = reflexes = Reflexes(model, model_limits(model), plant.dt)

        self.steps = steps = int(round((duration or DURATION) / plant.dt))
        self.rec = rec = Recorder(plant, steps)  # what only the loop knows; the rest after it
        for name, shape in [("tau", (model.nv,)), ("left_pose_err", (6,)),
                            ("right_pose_err", (6,)), ("ranks", (len(ctl.tasks),))]:
            rec.channel(name, shape)
        self.scalars = scalars = np.zeros((steps, len(self.SCALARS)))  # one row write per step
        self.n_dc = n_dc = (steps + DC_EVERY - 1) // DC_EVERY if acc is not None else 0
        self.dc_time, self.dc_res = dc_time, dc_res = np.zeros(n_dc), np.zeros((n_dc, 3))
        self.dc_eff = dc_eff = np.zeros((n_dc, 3))
        self.dc_flags = dc_flags = np.zeros((n_dc, 2))
        self.cycle_s = cycle_s = np.zeros(steps)  # controller CPU time per step (s)
        behaviours = parts["posture"].behaviors
        held = [0.0, 0.0]  # posture potential (J), closest self-collision pair (m)

        # the plan at every servo step, sampled before the loop (whole arrays: a few ms)
        t_plan = time.thread_time()
        times = plant.time + plant.dt * np.arange(steps)
        self.hand_plan = hand_plan = plan.hands(times)
        gaze_p, gaze_v = plan.gaze_target(times)
        self.box_c, box_R = box_c, box_R = plan.box(times)[::3]
        _check_plan(hand_plan, gaze_p, gaze_v, box_c, box_R)  # once: the loop assigns unchecked
        mocap_pos = np.stack([box_c, gaze_p], axis=1)  # (steps, 2, 3): the box, the gaze target
        box_quat = np.zeros((steps, 4))
        for quat, R in zip(box_quat, box_R.reshape(steps, 9), strict=True):
            mujoco.mju_mat2Quat(quat, R)
        self.plan_cpu_s = time.thread_time() - t_plan
        mocap_rows = [box_mocap, gaze_mocap]
        data_pos, data_quat = plant.data.mocap_pos, plant.data.mocap_quat
        (lx, lxd, lxdd, lR, lw, lwd), (rx, rxd, rxdd, rR, rw, rwd) = hand_plan
        levels = hierarchy == "levels"

        def cycle(i: int) -> None:
            left.assign_target(lx[i], lR[i], lxd[i], lw[i], lxdd[i], lwd[i])
            right.assign_target(rx[i], rR[i], rxd[i], rw[i], rxdd[i], rwd[i])
            g_p = gaze_p[i]
            if levels:
                gaze.assign_point(g_p, gaze_v[i])
            else:
                gaze.set_target(g_p)
            data_pos[mocap_rows] = mocap_pos[i]
            data_quat[box_mocap] = box_quat[i]
            q, v = port.q(), port.v()
            t0 = time.thread_time()
            tau = ctl.compute(q, v)
            cycle_s[i] = time.thread_time() - t0
            t = times[i]
            le, re = left.error, right.error  # the hands' position errors (m): the largest
            err = max(math.hypot(le[0], le[1], le[2]), math.hypot(re[0], re[1], re[2]))
            reflexes.resume_when_clear(t, v, err)
            tau = reflexes.apply(t, q, v, tau, err)
            port.apply(tau)
            data = ctl.data  # updated at (q, v) by the controller
            if gaze_meter is None:
                gaze_err, tilt = gaze.angle, torso.angle
            else:
                gaze_meter.set_target(g_p)
                gaze_err, tilt = gaze_meter.angle(data), upright.tilt(data)
            if i % DIAG_EVERY == 0:  # the costlier diagnostics at 100 Hz, held in between
                V_self, held[1] = sca.potential_and_min_distance(data)
                held[0] = V_self + sum(b.potential(data) for b in behaviours if b is not sca)
            pd = plant.data
            self_contacts = 0
            if pd.ncon:
                con = pd.contact
                self_contacts = int(np.count_nonzero(robot_geom[con.geom1] & robot_geom[con.geom2]))
            scalars[i] = (gaze_err, tilt, held[0], held[1], self_contacts, pd.nefc, ctl.saturated)
            rec.record(tau=tau, left_pose_err=left.error, right_pose_err=right.error,
                       ranks=[lv.rank for lv in ctl.levels])
            if acc is not None and i % DC_EVERY == 0:
                r = consistency_residuals(ctl, parts, acc, q, v)
                k = i // DC_EVERY
                dc_time[k] = times[i]
                dc_res[k] = [r["residual"][j] for j in (1, 2, 3)]
                dc_eff[k] = [r["effect"][j] for j in (2, 3, 4)]
                dc_flags[k] = [r["saturated"], r["contacts"]]
                port.apply(tau)  # the command of this cycle (the check recomputed others)

        self._cycle, self.i = cycle, 0

    def step(self) -> None:
        self._cycle(self.i)
        self.plant.step()
        self.i += 1

    def record(self) -> dict:
        out = self.rec.sample(("tau", "left_pose_err", "right_pose_err", "ranks"))
        if out:
            out.update(zip(self.SCALARS, self.scalars[self.rec.n - 1], strict=True))
        return out

    def metrics(self) -> dict:
        """The run's metrics; adds the channels derived from the plan and the loop's records
        (targets, positions, error norms, torque ratios, the scalars, ``dc_*``) to the log."""
        rec, plant, n = self.rec, self.plant, self.rec.n
        log = rec.log()
        e_l, e_r = log["left_pose_err"], log["right_pose_err"]
        (lx, *_), (rx, *_) = self.hand_plan

        def norm(e):  # |e| per row, as the dot product ``e @ e`` of one vector rounds it
            e = np.ascontiguousarray(e)
            return np.sqrt((e[:, None, :] @ e[:, :, None])[:, 0, 0])

        rec.arrays.update(  # the channels derived from the plan and the loop's records
            tau_ratio=log["tau"] * self.inv_tau_limit, left_target=lx[:n], right_target=rx[:n],
            left_pos=e_l[:, :3] + lx[:n], right_pos=e_r[:, :3] + rx[:n], box_pos=self.box_c[:n],
            left_err=norm(e_l[:, :3]), right_err=norm(e_r[:, :3]), left_rot_err=norm(e_l[:, 3:]),
            right_rot_err=norm(e_r[:, 3:]),
            **dict(zip(self.SCALARS, self.scalars[:n].T, strict=True)))
        log = rec.log()
        dc_res, dc_eff, dc_flags = self.dc_res, self.dc_eff, self.dc_flags
        if self.acc is not None:
            rec.arrays.update(dc_time=self.dc_time, dc_residual=dc_res, dc_effect=dc_eff,
                              dc_flags=dc_flags)
        t = log["time"]
        carry = t >= self.plan.path[0][0]  # while carrying the box (after the grasp)
        rms = lambda x: float(np.sqrt(np.mean(np.asarray(x) ** 2))) if np.size(x) else 0.0  # noqa: E731
        metrics = {
            "hierarchy": self.hierarchy,
            **self.reflexes.metrics(),
            "left_hand_rms_err_m": rms(log["left_err"]),
            "right_hand_rms_err_m": rms(log["right_err"]),
            "hands_max_err_m": float(max(log["left_err"].max(), log["right_err"].max())),
            "hands_carry_rms_err_m": rms(np.concatenate([log["left_err"][carry],
                                                         log["right_err"][carry]])),
            "hands_rot_rms_err_rad": rms(np.concatenate([log["left_rot_err"],
                                                         log["right_rot_err"]])),
            "hands_final_err_m": float(max(log["left_err"][-1], log["right_err"][-1])),
            "gaze_rms_err_rad": rms(log["gaze_err"]),
            "gaze_carry_rms_err_rad": rms(log["gaze_err"][carry]),
            "torso_tilt_rms_rad": rms(log["torso_tilt"]),
            "torso_tilt_max_rad": float(log["torso_tilt"].max()),
            "posture_cost_mean_J": float(log["posture_cost"].mean()),
            "posture_cost_final_J": float(log["posture_cost"][-1]),
            "self_collision_min_distance_m": float(log["self_min_dist"].min()),
            "self_contact_steps": int((log["self_contacts"] > 0).sum()),
            "plant_constraint_steps": int((log["plant_constraints"] > 0).sum()),
            "hands_rank_min": int(log["ranks"][:, 0].min()),
            "max_torque_ratio": float(np.abs(log["tau_ratio"]).max()),
            "saturated_steps": int(log["saturated"].sum()),
            "controller_cycle_mean_us": float(np.mean(self.cycle_s[:n]) * 1e6),  # thread CPU
            "plan_sampling_cpu_s": float(self.plan_cpu_s),
            "duration_s": float(n * plant.dt),
        }
        if self.acc is not None:
            for k in (1, 2, 3):
                metrics[f"dc_residual_level{k}_max"] = float(dc_res[:, k - 1].max())
            for j in (2, 3, 4):
                metrics[f"dc_effect_level{j}_min"] = float(dc_eff[:, j - 2].min())
            metrics["dc_samples"] = int(self.n_dc)
            metrics["dc_saturated_samples"] = int(dc_flags[:, 0].sum())
            metrics["dc_constrained_samples"] = int((dc_flags[:, 1] > 0).sum())
        return metrics


def session(cfg: RunConfig) -> HumanoidSession:
    return HumanoidSession(cfg.seed, cfg.duration, str(cfg.options.get("hierarchy", "levels")))


def run(cfg: RunConfig) -> dict:
    s = session(cfg)
    loop = servo_loop(s, s.steps, progress=cfg.progress, label=NAME)
    metrics = s.metrics()
    h, model, hierarchy = HUMANOID, s.model, s.hierarchy
    plots = _plots(model, hierarchy)
    finish_run(cfg, plant=s.plant, recorder=s.rec, metrics=metrics, name=NAME,
               description=DESCRIPTION,
               params={"hierarchy": hierarchy, "kp_hands": h["kp_hands"], "kp_gaze": h["kp_gaze"],
                       "kp_torso": h["kp_torso"], "k_nominal": h["k_nominal"],
                       "kv_posture": h["kv_posture"], "k_limits": h["k_limits"],
                       "limit_margin_rad": h["limit_margin"], "k_self_collision": h["k_self"],
                       "d0_self_collision_m": h["d0_self"],
                       "box_size_m": list(hm.BOX_SIZE), "base": "pelvis fixed to the world",
                       "dof": model.nv},
               plots=plots, loops={"": loop})
    return metrics


def _robot_bodies(m: mujoco.MjModel) -> set[int]:
    root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "stand")
    return {b for b in range(m.nbody) if m.body_rootid[b] == root}


def _plots(model: RobotModel, hierarchy: str) -> list[dict]:
    plots = [
        {"file": "hand_errors.png", "title": "Hand pose errors (level 1)",
         "ylabel": "error (mm, mrad)", "logy": True,
         "series": [{"key": "left_err", "label": "left position (mm)", "scale": 1e3},
                    {"key": "right_err", "label": "right position (mm)", "scale": 1e3},
                    {"key": "left_rot_err", "label": "left orientation (mrad)", "scale": 1e3,
                     "style": "--"},
                    {"key": "right_rot_err", "label": "right orientation (mrad)", "scale": 1e3,
                     "style": "--"}]},
        {"file": "gaze_torso.png", "title": "Gaze error and torso tilt",
         "ylabel": "angle (deg)",
         "series": [{"key": "gaze_err", "label": "gaze axis to the box top", "scale": 57.29578},
                    {"key": "torso_tilt", "label": "torso tilt", "scale": 57.29578}]},
        {"file": "self_collision.png", "title": "Closest self-collision pair distance",
         "ylabel": "distance (mm)",
         "series": [{"key": "self_min_dist", "label": "min over capsule pairs", "scale": 1e3}],
         "hline": {"y": HUMANOID["d0_self"] * 1e3, "label": "potential active below"}},
        {"file": "posture_cost.png", "title": "Posture potential (lowest level)",
         "ylabel": "V (J)", "series": [{"key": "posture_cost", "label": "V_posture"}]},
        {"type": "xy", "file": "paths.png", "title": "Hands and box (top view)",
         "paths": [{"key": "left_target", "label": "left target", "style": "--"},
                   {"key": "left_pos", "label": "left hand"},
                   {"key": "right_target", "label": "right target", "style": "--"},
                   {"key": "right_pos", "label": "right hand"},
                   {"key": "box_pos", "label": "box centre", "style": ":"}]},
        {"file": "torques.png", "title": "Joint torques / actuator limits", "ylabel": "τ / τ_max",
         "series": [{"key": "tau_ratio", "column": i, "label": n}
                    for i, n in enumerate(model.dof_names)], "hline": [1.0, -1.0]},
    ]
    if hierarchy == "levels":
        plots.append(
            {"file": "consistency.png", "x": "dc_time", "logy": True,
             "title": "Dynamic consistency measured in the plant",
             "ylabel": "acceleration change (m/s², rad/s²)",
             "series": [{"key": "dc_residual", "column": 0, "label": "level 1 (hands) | lower changed"},
                        {"key": "dc_residual", "column": 1, "label": "levels ≤ 2 | lower changed"},
                        {"key": "dc_residual", "column": 2, "label": "levels ≤ 3 | posture changed"},
                        {"key": "dc_effect", "column": 0, "label": "gaze itself (changed)", "style": "--"},
                        {"key": "dc_effect", "column": 1, "label": "torso itself (changed)", "style": "--"},
                        {"key": "dc_effect", "column": 2, "label": "posture qacc (changed)", "style": "--"}]})
    return plots
