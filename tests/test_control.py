"""Whole-body controller in closed loop with the MuJoCo plant."""

import mujoco
import numpy as np
import pytest

from opspace import WholeBodyController, robots
from opspace.behaviors import BaseArmCoordination, JointLimitAvoidance, NominalPosture
from opspace.errors import ConfigError
from opspace.sim import Plant
from opspace.tasks import PoseTask, PositionTask, PostureTask

ARM = [f"joint{i}" for i in range(1, 7)]
Q_ARM = robots.PUMA_POSTURES["qn"]  # the PUMA's nominal posture (Corke), rad


@pytest.fixture(scope="module")
def platform():
    return robots.stanford_platform()


@pytest.fixture(scope="module")
def puma():
    return robots.puma560()


def q_home(model):
    q = model.neutral()
    q[[model.dof_index(j) for j in ARM]] = Q_ARM
    return q


def controller(model, kp=100.0, mode="priority"):
    task = PoseTask("ee", kp_pos=kp, kp_rot=kp)
    if "base_x" in model.dof_names:
        behaviours = [BaseArmCoordination(model, ARM, Q_ARM, k_base=16.0, k_arm=16.0),
                      JointLimitAvoidance(model)]
    else:
        behaviours = [NominalPosture(model, q_home(model), k=16.0), JointLimitAvoidance(model)]
    return WholeBodyController(model, [task, PostureTask(behaviours, kv=8.0)], posture_mode=mode), task


def step_response(model, dx, seconds=1.5):
    """Effector position error norm over time after a step of the target by ``dx`` (m)."""
    plant = Plant(model.mjcf_path)
    port = plant.port(model)
    port.set_state(q_home(model))
    plant.forward()
    ctl, task = controller(model)
    x0, R0 = model.frame_pose(q_home(model), "ee")
    task.set_target(x0 + dx, R0)
    err = []
    for _ in range(int(seconds / plant.dt)):
        tau = ctl.compute(port.q(), port.v())
        assert np.all(np.isfinite(tau)) and np.all(np.abs(tau) <= ctl.tau_limit + 1e-12)
        port.apply(tau)
        plant.step()
        x, _ = model.frame_pose(port.q(), "ee")
        err.append(np.linalg.norm(x - (x0 + dx)))
    return np.array(err), plant.dt


@pytest.mark.parametrize("mode", ["priority", "projected"])
def test_effector_converges(platform, mode):
    plant = Plant(platform.mjcf_path)
    port = plant.port(platform)
    port.set_state(q_home(platform))
    plant.forward()
    ctl, task = controller(platform, mode=mode)
    x0, R0 = platform.frame_pose(q_home(platform), "ee")
    target = x0 + np.array([0.1, -0.08, 0.05])
    task.set_target(target, R0)
    for _ in range(2000):
        port.apply(ctl.compute(port.q(), port.v()))
        plant.step()
    x, R = platform.frame_pose(port.q(), "ee")
    assert np.linalg.norm(x - target) < 1e-3
    assert np.linalg.norm(R.T @ R0 - np.eye(3)) < 1e-3


def test_platform_step_response_no_slower_than_fixed_puma(platform, puma):
    dx = np.array([0.08, 0.05, -0.05])
    e_plat, dt = step_response(platform, dx)
    e_arm, _ = step_response(puma, dx)
    def rise(e):  # time to 10 % of the initial error
        return np.argmax(e < 0.1 * np.linalg.norm(dx)) * dt
    assert rise(e_plat) > 0 and rise(e_arm) > 0
    assert rise(e_plat) <= 1.02 * rise(e_arm)
    # with an exact model both follow ẍ = F*: e + 2√kp ė + kp e = 0 → 10 % at ≈ 0.39 s for kp = 100
    assert abs(rise(e_arm) - 0.389) < 0.03


def test_posture_level_does_not_disturb_effector_in_plant(platform):
    """Two different postures, same effector task: MuJoCo's effector accelerations are identical."""
    m = mujoco.MjModel.from_xml_path(str(platform.mjcf_path))
    d = mujoco.MjData(m)
    sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ee")
    rng = np.random.default_rng(7)
    q = q_home(platform) + rng.uniform(-0.2, 0.2, platform.nv)
    v = rng.normal(size=platform.nv) * 0.1
    accs = []
    for mode in ("priority", "projected"):
        for k in (0.0, 8.0, 24.0):
            task = PositionTask("ee", kp=50.0)
            x, _ = platform.frame_pose(q, "ee")
            task.set_target(x + 0.02)
            beh = BaseArmCoordination(platform, ARM, Q_ARM + 0.3, k_base=0.05 * k, k_arm=k)
            ctl = WholeBodyController(platform, [task, PostureTask([beh], kv=5.0)], posture_mode=mode)
            d.qpos[:], d.qvel[:] = q, v
            d.ctrl[:] = ctl.compute(q, v)
            assert not ctl.saturated  # the plant's motors would clip, which is not the null space
            mujoco.mj_forward(m, d)
            mujoco.mj_rnePostConstraint(m, d)  # fills cacc for mj_objectAcceleration
            acc = np.zeros(6)
            mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, sid, acc, 0)
            accs.append((acc[3:], d.qacc.copy()))
    lin = np.array([a for a, _ in accs])
    qacc = np.array([b for _, b in accs])
    assert np.abs(qacc - qacc[0]).max() > 1.0  # the postures really differ in the joints
    assert np.abs(lin - lin[0]).max() < 1e-6  # but not at the effector


def test_torques_finite_and_within_limits_at_singularities(puma):
    ctl, task = controller(puma, kp=2500.0)
    for q in ([0.3, -0.6, 0.4, 0.5, 0.0, 0.2],  # wrist: q5 = 0
              [0.0, 0.3, -1.52371, 0.0, 0.7, 0.0],  # elbow stretched
              [0.0, 1.30897, -1.0, 0.0, 0.7, 0.0],  # shoulder: wrist centre on the d3-cylinder
              [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]):  # the PUMA's zero pose (wrist singular too)
        q = np.array(q)
        sigma = np.linalg.svd(puma.jacobian(q, "ee"), compute_uv=False)
        assert sigma[-1] < 2e-4 * sigma[0]  # really singular (found by scanning σ_min)
        x, R = puma.frame_pose(q, "ee")
        task.set_target(x + np.array([0.5, -0.5, 0.5]), R)  # far away: huge demand
        tau = ctl.compute(q, np.ones(6) * 3.0)
        assert np.all(np.isfinite(tau))
        assert np.all(np.abs(tau) <= puma.limits.tau + 1e-12)
        assert ctl.saturated


def test_posture_gradients_match_finite_differences(platform):
    rng = np.random.default_rng(8)
    data = platform.create_data()
    behaviours = [BaseArmCoordination(platform, ARM, Q_ARM, k_base=9.0, k_arm=16.0),
                  JointLimitAvoidance(platform, margin=0.5, k=100.0),
                  NominalPosture(platform, q_home(platform), k=rng.uniform(0, 10, platform.nv))]
    for _ in range(5):
        q = q_home(platform) + rng.uniform(-2.0, 2.0, platform.nv)
        for b in behaviours:
            grad = b.gradient(data.update(q))
            fd = np.zeros(platform.nv)
            for i in range(platform.nv):
                e = np.zeros(platform.nv)
                e[i] = 1e-6
                fd[i] = (b.potential(data.update(q + e)) - b.potential(data.update(q - e))) / 2e-6
            np.testing.assert_allclose(grad, fd, atol=1e-4)
    assert np.abs(behaviours[1].gradient(data.update(q_home(platform)))).max() == 0.0


def test_bad_configuration(platform):
    with pytest.raises(ConfigError):
        WholeBodyController(platform, [])
    with pytest.raises(ConfigError):
        PositionTask("ee", kp=-1.0)
    with pytest.raises(ConfigError, match="posture_mode"):
        WholeBodyController(platform, [PositionTask("ee")], posture_mode="magic")


@pytest.mark.parametrize("mode", ["priority", "projected"])
def test_posture_torques_owned_by_the_task_do_not_leak_into_the_arm(platform, mode):
    """Base cruising at 0.5 m/s under a base task, arm at rest at its nominal posture: the posture
    level (whose damping also acts on the base coordinates, which the task above owns) must not
    accelerate the arm. Before N_{k−1}(F* − a) the priority mode gave ≈ 9 rad/s² here."""
    q = q_home(platform)
    v = np.zeros(platform.nv)
    v[0] = 0.5
    base = PositionTask("base_center", kp=100.0)
    x, _ = platform.frame_pose(q, "base_center")
    base.set_target(x, xd_d=platform.jacobian(q, "base_center")[:3] @ v)
    k = np.zeros(platform.nv)
    k[3:] = 25.0
    ctl = WholeBodyController(platform, [base, PostureTask([NominalPosture(platform, q, k)], kv=14.0)],
                              posture_mode=mode)
    tau = ctl.compute(q, v)
    qdd = np.linalg.solve(platform.mass_matrix(q), tau - platform.bias(q, v))
    assert np.abs(qdd[3:]).max() < 1e-9


@pytest.mark.parametrize("robot", ["platform", "humanoid"])
def test_joint_space_level_torque_is_the_pseudo_inverse_form(robot):
    """A joint-space level's torque ``N_{k−1}ᵀ A N_{k−1} x`` (control.py) equals the general
    ``N_{k−1}ᵀ Λ_{k|p} N_{k−1} x`` with ``Λ_{k|p} = (N A⁻¹ Nᵀ)⁺`` (numpy pinv), and the
    eigenvalue bound that makes the singularity-robust inverse keep every direction holds: the
    smallest eigenvalue of the unit-free ``A⁻¹`` is far above rcond."""
    from opspace.dynamics import DEFAULT_RCOND
    from opspace.recipes import humanoid_controller as make_controller

    model = robots.stanford_platform() if robot == "platform" else robots.humanoid24()
    ctl = controller(model)[0] if robot == "platform" else make_controller(model)[0]
    rng = np.random.default_rng(21)
    data = model.create_data()
    for _ in range(4):
        q = model.neutral() + rng.uniform(-0.4, 0.4, model.nq)
        data.update(q, rng.normal(size=model.nv))
        Minv, A = data.Minv, data.M
        d = 1.0 / np.sqrt(np.diag(Minv))
        assert np.linalg.eigvalsh(d[:, None] * Minv * d[None, :]).min() > 10 * DEFAULT_RCOND
        N = np.eye(model.nv)  # the null space of the operational-space levels, as control.py
        for task in ctl.tasks[:-1]:
            J = task.compute(data)[0]
            Jp = J @ N
            Jbar = Minv @ Jp.T @ np.linalg.pinv(Jp @ Minv @ Jp.T, rcond=1e-10, hermitian=True)
            N = N - Jbar @ Jp
        x = rng.normal(size=model.nv)
        general = N.T @ np.linalg.pinv(N @ Minv @ N.T, rcond=1e-9, hermitian=True) @ N @ x
        np.testing.assert_allclose(N.T @ A @ N @ x, general,
                                   atol=1e-8 * np.abs(general).max())
        np.testing.assert_allclose(Minv @ (N.T @ A @ N @ x), N @ x, atol=1e-9)
