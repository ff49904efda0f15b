"""Unified motion/force control (opspace.tasks.force) in closed loop with the MuJoCo plant.

The closed-loop tests use the fixed-base PUMA 560 with the iron on a table (6 DOF: cheap), the
wrist sensor with its offset and noise (FTSensorModel), plant-side friction, and measure forces
from the plant (MuJoCo contact forces).

Stated settling time (``SETTLING_S``): from the instant contact is detected, the plant's normal
force is within ±1 N (3.3 %) of the desired 30 N after at most 0.25 s and stays there, on a stiff
(4 ms) and on a soft (30 ms) surface. (The desired force is ramped in over 0.15 s.)
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pinocchio as pin
import pytest
from twins import close

from opspace import WholeBodyController, backend
from opspace.behaviors import JointLimitAvoidance
from opspace.compliance import scenes
from opspace.compliance.behaviors import SurfacePath
from opspace.compliance.contact import SurfaceFriction
from opspace.compliance.sensing import FTSensorModel
from opspace.compliance.tools import IRON
from opspace.dynamics import operational_space
from opspace.errors import ConfigError, StateError
from opspace.model import RobotModel
from opspace.recipes import surface_controller
from opspace.sim import Plant
from opspace.tasks import PostureTask
from opspace.tasks.force import STATES, ContactDetector, ForceTask, HybridTask, WristForceSensor

SETTLING_S = 0.25
PUSH = 30.0


# ----------------------------------------------------------------------------- components
def test_wrist_sensor_removes_tool_weight_bias_and_filters():
    m, com = 1.3, np.array([0.01, -0.02, 0.18])
    s = WristForceSensor(tool_mass=m, tool_com=com, cutoff_hz=40.0, dt=0.001)
    rng = np.random.default_rng(0)
    bias = np.array([1.0, -2.0, 0.5, 0.03, 0.01, -0.02])
    for _ in range(3):  # any orientation: the reading at rest is +m g (up) in sensor axes
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        g_s = R.T @ np.array([0, 0, m * 9.81])
        raw_f, raw_t = g_s + bias[:3], np.cross(com, g_s) + bias[3:]
        s.start_tare(50)
        for _ in range(60):
            out = s.update(raw_f, raw_t, R)
        np.testing.assert_allclose(out, 0.0, atol=1e-9)  # weight and offset removed
        push = np.array([0.0, 0.0, -20.0, 0.0, 0.0, 0.0])  # now a contact adds a wrench
        n_tau = 1.0 / (2 * np.pi * 40.0) / 0.001  # filter time constant in samples (≈ 4)
        for _ in range(int(round(n_tau))):
            out = s.update(raw_f + push[:3], raw_t, R)
        assert out[2] == pytest.approx(-20.0 * (1 - np.exp(-1.0)), rel=0.05)  # first order
        for _ in range(100):
            out = s.update(raw_f + push[:3], raw_t, R)
        assert out[2] == pytest.approx(-20.0, abs=1e-6)
        s.update(raw_f, raw_t, R)
        for _ in range(100):
            s.update(raw_f, raw_t, R)


def test_contact_detector_hysteresis():
    d = ContactDetector(f_on=3.0, f_off=1.0, t_on=0.003, t_off=0.015, dt=0.001)
    assert not any(d.update(5.0) for _ in range(2))  # above f_on, but not for 3 ms yet
    assert d.update(5.0) and d.event == "made"
    assert all(d.update(2.0) for _ in range(100))  # between the thresholds: stays in contact
    assert all(d.update(0.0) for _ in range(14))  # a 14 ms drop is not a loss
    assert d.update(2.0)
    for _ in range(14):
        d.update(0.5)
    assert not d.update(0.5) and d.event == "lost"  # 15 ms below f_off: lost
    assert not d.update(2.5)  # below f_on: still free
    with pytest.raises(ConfigError):
        ContactDetector(f_on=1.0, f_off=2.0)


def test_bad_specification_raises():
    s = WristForceSensor(tool_mass=1.0)
    with pytest.raises(ConfigError):
        HybridTask("ee", s, k_f=-1.0)
    with pytest.raises(ConfigError):
        HybridTask("ee", s, contact_ff=1.0)
    t = HybridTask("ee", s)
    with pytest.raises(ConfigError):
        t.set_task_frame(np.eye(3), [6])
    with pytest.raises(StateError):
        t.set_task_frame(2 * np.eye(3), [2])
    with pytest.raises(StateError):
        t.set_force([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ConfigError):
        ForceTask("ee", s, normal_axis=4)
    t.set_target([0.1, 0.2, 0.3], np.eye(3), [0.0, 0.1, 0.0])
    for bad in ([np.inf, 0, 0], [0, 0], [[0], [0], [0]], [0, np.nan, 1]):
        with pytest.raises(StateError):
            t.set_target([0.5, 0.5, 0.5], None, bad)
    np.testing.assert_array_equal(t.x_d, [0.1, 0.2, 0.3])  # a rejected target changes nothing
    np.testing.assert_array_equal(t.xd_d, [0.0, 0.1, 0.0])
    for f, tq in (([np.nan, 0, 0], [0, 0, 0]), ([0, 0, 0], [0, np.inf, 0]), ([0, 0], [0, 0, 0])):
        with pytest.raises(StateError):
            s.update(np.array(f, float), np.array(tq, float), np.eye(3))
    assert np.all(np.isfinite(s.update(np.zeros(3), np.zeros(3), np.eye(3))))
    with pytest.raises(ConfigError):  # a behaviour assigns the path's samples unchecked
        SurfacePath([[0.0, 0.0], [np.nan, 1.0]])


def test_servo_loop_setters_equal_the_checked_ones_and_the_selection_its_definition():
    r = np.random.default_rng(3)
    R_t = pin.exp3(r.normal(size=3))
    s = WristForceSensor(tool_mass=1.0)
    checked, assigned = HybridTask("ee", s), HybridTask("ee", s)
    values = [r.normal(size=3) for _ in range(5)]  # x_d, ẋ_d, ω_d, ẍ_d, ω̇_d
    R_d = pin.exp3(r.normal(size=3))
    x_d, xd_d, w_d, xdd_d, wd_d = values
    checked.set_target(x_d, R_d, xd_d, w_d, xdd_d, wd_d)
    assigned.assign_target(tuple(x_d), R_d, tuple(xd_d), w_d, tuple(xdd_d), wd_d)
    for name in ("x_d", "xd_d", "w_d", "xdd_d", "wd_d", "R_d"):
        np.testing.assert_array_equal(getattr(assigned, name), getattr(checked, name))
    assigned.assign_target(x_d, None, xd_d, w_d, xdd_d, wd_d)  # None keeps the orientation
    np.testing.assert_array_equal(assigned.R_d, R_d)
    for axes in ((), (2,), (0, 4), (1, 2, 4, 5), tuple(range(6))):
        checked.set_task_frame(R_t, axes)
        T6 = np.kron(np.eye(2), R_t)  # diag(R_t, R_t)
        sigma = np.array([0.0 if i in axes else 1.0 for i in range(6)])
        np.testing.assert_array_equal(checked.T6, T6)
        np.testing.assert_allclose(checked.Omega, T6 @ np.diag(sigma) @ T6.T, atol=1e-15)
        np.testing.assert_allclose(checked.Omega @ checked.Omega, checked.Omega, atol=1e-14)
        assigned.set_task_frame(None, axes)
        assigned.assign_task_frame(R_t)  # the servo-loop setter keeps the force directions
        for name in ("R_t", "T6", "sigma", "Omega"):
            np.testing.assert_array_equal(getattr(assigned, name), getattr(checked, name))


def test_unified_law_maps_onto_the_controller_hook_exactly():
    """Γ = Jᵀ F with F = Λ Ω F*_motion + Ω̄ F*_force + μ + p, computed independently."""
    sc = scenes.table_scene(IRON)
    model = sc.model
    rng = np.random.default_rng(3)
    q = sc.q_home + rng.normal(0, 0.05, model.nv)
    v = rng.normal(0, 0.3, model.nv)
    sensor = WristForceSensor(tool_mass=IRON.mass, tool_com=IRON.com_in_sensor(), cutoff_hz=40.0)
    task = HybridTask(IRON.tip_site, sensor, k_f=1.5, k_i=0.0, k_vf=20.0)
    a = 0.3
    Rt = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    task.set_task_frame(Rt, [2, 3])  # force along task z and torque about task x
    F_d = np.array([0, 0, -25.0, 0.4, 0, 0])
    task.set_force(F_d)
    x, R = model.frame_pose(q, IRON.tip_site)
    task.set_target(x + [0.01, -0.02, 0.005], R, [0.05, 0, 0], None, [0.1, 0.2, 0.3])
    ctl = WholeBodyController(model, [task], tau_limit=np.full(model.nv, 1e9))
    w_s = np.array([0.5, -1.0, 3.0, 0.02, -0.01, 0.03])  # a sensed (compensated) wrench
    R_s = model.frame_pose(q, "ft_site")[1]
    g_s = R_s[2] * IRON.mass * 9.81
    sensors = {"ft_force": w_s[:3] + g_s, "ft_torque": w_s[3:] + np.cross(IRON.com_in_sensor(), g_s)}
    tau = ctl.compute(q, v, sensors)

    os_ = operational_space(model, q, v, IRON.tip_site)
    J = os_.J
    T6 = np.zeros((6, 6))
    T6[:3, :3] = T6[3:, 3:] = Rt
    Om = T6 @ np.diag([1, 1, 0, 0, 1, 1.0]) @ T6.T
    Omb = np.eye(6) - Om
    twist = J @ v
    x_now, R_now = model.frame_pose(q, IRON.tip_site)
    e = np.concatenate([x_now - task.x_d, pin.log3(R_now @ task.R_d.T)])
    F_m = np.concatenate([task.xdd_d, task.wd_d]) - 400 * e - 40 * (
        twist - np.concatenate([task.xd_d, task.w_d]))
    p_s, _ = model.frame_pose(q, "ft_site")
    f_w, t_w = R_s @ w_s[:3], R_s @ w_s[3:] - np.cross(x_now - p_s, R_s @ w_s[:3])
    Fs_t = T6.T @ np.concatenate([f_w, t_w])
    Lam_t = np.diag(T6.T @ os_.Lambda @ T6)
    Ff_t = F_d + 1.5 * (F_d - Fs_t) - 20.0 * Lam_t * (T6.T @ twist)
    Ff_t *= np.array([0, 0, 1, 1, 0, 0.0])
    F = os_.Lambda @ Om @ F_m + T6 @ Ff_t + os_.mu + os_.p
    np.testing.assert_allclose(tau, J.T @ F, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(Omb @ T6 @ Ff_t, T6 @ Ff_t, atol=1e-12)  # force part ⊂ Ω̄


# ----------------------------------------------------------------------------- closed loop
def _rig(contact="stiff", mu=0.15, push=PUSH, table_size=(0.9, 0.9), hover=0.004, **kw):
    sc = scenes.table_scene(IRON, contact=contact, hover=hover, friction=mu, table_size=table_size)
    model = sc.model
    plant = Plant(sc.path)
    port = plant.port(model)
    plant.reset("home")
    friction = SurfaceFriction(plant.model, "iron", ["iron_sole"], ["table"], mu=mu)
    ft = FTSensorModel(port, seed=0)
    sensor = WristForceSensor(tool_mass=IRON.mass, tool_com=IRON.com_in_sensor(), cutoff_hz=40.0)
    task = ForceTask(IRON.tip_site, sensor, push=push, approach_speed=0.006, **kw)
    ctl = WholeBodyController(model, [task, PostureTask([JointLimitAvoidance(model)], kv=5.0)])
    x0, R0 = model.frame_pose(port.q(), IRON.tip_site)
    task.set_target(x0, R0)

    def step():
        tau = ctl.compute(port.q(), port.v(), ft.read())
        assert np.all(np.isfinite(tau))
        port.apply(tau)
        friction.apply(plant.data)
        plant.step()
        return friction.set.normal_force(plant.data)

    return task, step, x0, R0, plant


@pytest.mark.parametrize("contact", ["stiff", "soft"])
def test_force_tracking_converges_on_a_flat_surface(contact):
    task, step, x0, R0, _ = _rig(contact)
    fn, t_made = [], None
    for i in range(1600):
        fn.append(step())
        if t_made is None and task.in_contact:
            t_made = i
        if t_made is not None and i > t_made + 700:
            break
    assert t_made is not None, "contact never detected"
    fn = np.array(fn)
    after = fn[t_made + int(SETTLING_S * 1000):]
    assert np.abs(after - PUSH).max() < 1.0, (contact, np.abs(after - PUSH).max())
    assert abs(fn[-200:].mean() - PUSH) < 0.1  # converges (integral term); the rest is the
    assert np.abs(fn[-200:] - PUSH).max() < 0.5  # sensor noise (0.25 N/sample) through k_f
    assert fn.max() < 50.0  # touchdown at 6 mm/s: a bounded impact (stiff: ~40 N for ~2 ms)


def test_motion_directions_are_unaffected_by_the_force_loop():
    """Same tangential motion (0.32 m at 0.25 m/s, with turns), desired normal force 10 N vs
    40 N (frictionless surface): the motion errors agree to within 2 µm (position; the errors
    themselves are ~60 µm) and 10 µrad (orientation) — the force loop does not leak into the
    motion directions; and the normal force is held within 1 N while the tool slides."""
    path = SurfacePath([[0, 0], [0.0, 0.12], [0.08, 0.12], [0.0, 0.0]], speed=0.25, t_acc=0.25)
    errs, fns = [], []
    for push in (10.0, 40.0):
        task, step, x0, R0, _ = _rig("stiff", mu=0.0, push=push)
        e, fn, t0 = [], [], None
        for i in range(3000):
            if task.in_contact and t0 is None:
                t0 = i
            if t0 is not None and i > t0 + 300:
                tt = (i - t0 - 300) * 0.001
                xy, vxy, axy = path.sample(tt)
                task.set_target(x0 + [xy[0], xy[1], 0], R0, [vxy[0], vxy[1], 0], None,
                                [axy[0], axy[1], 0])
                if tt > path.duration:
                    break
            f = step()
            if t0 is not None and i > t0 + 300:
                e.append(np.concatenate([(task.x - task.x_d)[:2], task.error[3:]]))
                fn.append(f)
        errs.append(np.array(e))
        fns.append(np.array(fn) - push)
    n = min(len(errs[0]), len(errs[1]))
    assert n > 1000
    print("max motion error (m, rad):", np.abs(errs[0][:n]).max(0),
          "max difference 10 N vs 40 N:", np.abs(errs[0][:n] - errs[1][:n]).max(0))
    np.testing.assert_allclose(errs[0][:n, :2], errs[1][:n, :2], atol=2e-6)  # position (m)
    np.testing.assert_allclose(errs[0][:n, 2:], errs[1][:n, 2:], atol=1e-5)  # orientation
    for df in fns:
        assert np.abs(df).max() < 1.0  # the normal force is held while sliding


def test_contact_loss_is_detected_and_the_tool_stops_pushing():
    """Slide the iron off the table's edge: contact is lost, detected within 40 ms of the plant
    force vanishing, the normal direction returns to motion control (no more pushing), the tool
    drops by no more than the bounded search travel (+ 5 mm) and then holds."""
    search = 0.012
    task, step, x0, R0, plant = _rig("stiff", table_size=(0.9, 0.5), search_travel=search)
    edge = -0.15 + 0.25  # table's +y edge (m)
    t_made, t_zero, t_lost, zs = None, None, None, []
    for i in range(6000):
        if task.in_contact and t_made is None:
            t_made = i
        if t_made is not None:
            tt = (i - t_made) * 0.001
            y = x0[1] + min(0.2 * max(tt - 0.3, 0.0), 0.40)
            task.set_target([x0[0], y, x0[2]], R0, [0, 0.2 if 0.3 < tt < 2.3 else 0, 0])
        f = step()
        zs.append(task.x[2])
        if t_made is not None and t_zero is None and f == 0.0 and task.x[1] > edge - 0.2:
            t_zero = i
        if t_zero is not None and t_lost is None and task.n_lost:
            t_lost = i
        if t_lost is not None and i > t_lost + 2300:
            break
    assert t_lost is not None, "contact loss not detected"
    assert (t_lost - t_zero) * 0.001 < 0.04
    assert task.state in ("approach", "hold") and task.force_axes == []
    assert task.force_command[2] == 0.0  # not pushing into the air any more
    drop = 0.80 - min(zs[t_lost:])  # below the table plane
    print(f"loss detected {t_lost - t_zero} ms after the plant force vanished; "
          f"lowest point {1e3 * drop:.1f} mm below the table top (search travel {1e3 * search} mm)")
    assert drop < search + 0.005, drop
    assert STATES.index(task.state) >= 1
    assert ("search_end" in [e for _, e in task.contact_events]) and task.state == "hold"


def test_approach_without_a_surface_ends_in_hold_not_pushing():
    task, step, x0, R0, _ = _rig("stiff", hover=0.10, search_travel=0.01)
    for _ in range(3000):
        step()
    assert task.state == "hold" and task.n_lost == 0
    assert task.x[2] > 0.80 + 0.10 - 0.01 - 0.003  # stopped after the search travel


@pytest.mark.compiled
def test_hybrid_task_kernel_path_equals_the_numpy_reference():
    """HybridTask's compiled form and the numpy reference (kernel off) give the same torques,
    errors and force law on random states; so does a controller subclass with its own
    ``blend_force`` (then the task's Python hook runs on what the compiled form filled)."""
    sc = scenes.table_scene(IRON)
    if not backend.available():
        pytest.skip("compiled kernel not built")
    ref_model = RobotModel.from_mjcf(sc.model.mjcf_path, backend="reference")
    fast_model = RobotModel.from_mjcf(sc.model.mjcf_path, backend="compiled")
    a = 0.4
    Rt = np.array([[np.cos(a), 0, np.sin(a)], [0, 1.0, 0], [-np.sin(a), 0, np.cos(a)]])
    class Mixing(WholeBodyController):  # a controller's own force mixing: its Python hook runs
        def blend_force(self, task, F, Lambda, sensors):
            return 0.9 * WholeBodyController.blend_force(task, F, Lambda, sensors)

    out = []
    for model, cls in ((fast_model, WholeBodyController), (ref_model, WholeBodyController),
                       (fast_model, Mixing), (ref_model, Mixing)):
        sensor = WristForceSensor(tool_mass=IRON.mass, tool_com=IRON.com_in_sensor())
        task = HybridTask(IRON.tip_site, sensor, k_f=1.2, k_i=5.0, k_vf=25.0, contact_ff=0.5)
        task.set_task_frame(Rt, [2, 3])
        task.set_force([0, 0, -20.0, 0.3, 0, 0])
        ctl = cls(model, [task, PostureTask([JointLimitAvoidance(model)], kv=5.0)])
        r = np.random.default_rng(7)
        taus = []
        for _ in range(5):
            q = sc.q_home + r.normal(0, 0.05, model.nv)
            v = r.normal(0, 0.3, model.nv)
            x, R = model.frame_pose(q, IRON.tip_site)
            task.set_target(x + r.normal(0, 0.01, 3), R, r.normal(0, 0.05, 3), r.normal(0, 0.1, 3),
                            r.normal(0, 0.2, 3), r.normal(0, 0.2, 3))
            sensors = {"ft_force": r.normal(0, 5, 3), "ft_torque": r.normal(0, 0.3, 3)}
            taus.append(np.concatenate([ctl.compute(q, v, sensors), task.error, task.wrench,
                                        task.force_command, task.twist]))
        out.append(np.array(taus))
    np.testing.assert_allclose(out[0], out[1], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out[2], out[3], rtol=1e-9, atol=1e-9)
    assert np.abs(out[2] - out[0]).max() > 1e-3  # the subclass's mixing did change the torques


def _replay_on_both_backends(sc, build, steps, drive=None):
    """``build(scene)`` → ``(controller, task)`` on the scene's robot loaded with the reference
    backend drives the plant for ``steps`` cycles (``drive(task, i)`` sets targets first); the
    same controller on the compiled backend gets the same ``(q, v, sensors)`` every cycle. Returns
    both per-step records ``[τ, error, wrench, force_command, integral, x_d, ẋ_d, twist,
    cycle_force, time]``, the compiled controller, the ForceTask states visited and the number of
    cycles in which the compiled controller called the state machine back (the others it ran
    itself: steady contact cycles)."""
    path = sc.model.mjcf_path
    built = [build(dataclasses.replace(sc, model=RobotModel.from_mjcf(path, backend=b)))
             for b in ("reference", "compiled")]
    compiled_task, callbacks = built[1][1], [0]
    force_step = compiled_task.force_step

    def counted(F_s):
        callbacks[0] += 1
        return force_step(F_s)
    compiled_task.force_step = counted  # before the first cycle: the plan binds this one
    plant = Plant(sc.path)
    port = plant.port(built[0][0].model, sc.prefix)
    plant.reset("home")
    ft = FTSensorModel(port, seed=0)
    for _, task in built:
        task.set_target(*built[0][0].model.frame_pose(port.q(), task.frame))
    out, states = ([], []), set()
    for i in range(steps):
        q, v, sensors = port.q(), port.v(), ft.read()
        taus = []
        for (ctl, task), rec in zip(built, out, strict=True):
            if drive is not None:
                drive(task, i)
            taus.append(ctl.compute(q, v, sensors))
            rec.append(np.concatenate([taus[-1], task.error, task.wrench, task.force_command,
                                       task.integral, task.x_d, task.xd_d, task.twist,
                                       task.cycle_force, [getattr(task, "time", 0.0)]]))
        states.add(getattr(built[0][1], "state", None))
        port.apply(taus[0])  # the reference drives the plant
        plant.step()
    return np.array(out[0]), np.array(out[1]), built[1][0], states, callbacks[0]


@pytest.mark.compiled
@pytest.mark.parametrize("case", ["iron", "vacuum", "door"])
def test_force_tasks_compiled_form_equals_the_numpy_reference(case):
    """The hybrid/force task's compiled form (motion law, wrist sensor, force law, the ForceTask
    state machine called back, its steady contact cycles run in the kernel) gives the numpy
    reference's torques, errors, sensed wrench, force command, integral, shaped targets, desired
    force and clock to round-off, cycle after cycle: an iron pushed on a
    table (tare → approach → contact), a vacuum wand on the platform moving along a lane, a
    door-like grip (rotated task frame, force along four directions, friction feed-forward)."""
    if not backend.available():
        pytest.skip("compiled kernel not built")
    drive = None
    if case == "iron":
        sc = scenes.table_scene(IRON, hover=0.002)

        def build(s):
            sensor = WristForceSensor(tool_mass=IRON.mass, tool_com=IRON.com_in_sensor())
            task = ForceTask(IRON.tip_site, sensor, push=PUSH, approach_speed=0.02,
                             contact_ff=0.5, extra_force_axes=[3])
            return WholeBodyController(s.model, [task, PostureTask([JointLimitAvoidance(
                s.model)], kv=5.0)]), task
        steps, want = 450, {"tare", "approach", "contact"}
    elif case == "vacuum":
        sc = scenes.vacuum_scene(hover=0.002)

        def build(s):
            return surface_controller(s, 20.0, 0.001, approach_speed=0.02)

        def drive(task, i):  # along a lane once in contact (set_target every cycle, as the path)
            if task.state == "contact":
                task.set_target(task.x_d + [2e-5, 0, 0], None, [0.02, 0, 0])
        steps, want = 450, {"tare", "approach", "contact"}
    else:
        sc = scenes.table_scene(IRON, hover=0.05)
        a = 0.5
        Rt = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])

        def build(s):
            sensor = WristForceSensor(tool_mass=IRON.mass, tool_com=IRON.com_in_sensor())
            task = HybridTask(IRON.tip_site, sensor, contact_ff=0.5, name="door_grip")
            return WholeBodyController(s.model, [task, PostureTask([JointLimitAvoidance(
                s.model)], kv=5.0)]), task

        def drive(task, i):
            if i == 50:
                task.sensor.start_tare(40)
            if i == 120:
                task.set_task_frame(Rt, (1, 2, 4, 5))
                task.set_force([0, 3.0, -2.0, 0, 0.1, 0])
                task.reset_integral()
        steps, want = 300, {None}
    ref, fast, ctl, states, callbacks = _replay_on_both_backends(sc, build, steps, drive)
    assert isinstance(ctl.compiled_forms[0][0], backend.spec.HybridSpec)  # it ran compiled
    assert want <= states, states
    if case != "door":  # the steady contact cycles ran in the kernel, the others called back
        assert 50 < steps - callbacks < steps - 100, callbacks
    for i in range(steps):
        close(fast[i], ref[i], rtol=1e-9, what=f"{case}, cycle {i}")
    with pytest.raises(StateError):  # no readings: the reference's typed error
        ctl.compute(ctl.data.q, ctl.data.v, None)


def test_active_damping_along_a_force_direction_decays_the_velocity_at_its_bandwidth():
    """In free air, along a force direction with F_d = 0 and no force feedback (k_f = k_i = 0)
    only the active damping −k_vf Λ_zz ż acts, so the closed loop is z̈ = −k_vf Λ_zz (Λ⁻¹)_zz ż
    (Λ from the controller's model, independently): the tool moving down at 5 cm/s is braked
    exponentially at that rate in the plant; with k_vf = 0 it keeps moving."""
    rates = {}
    for k_vf in (30.0, 0.0):
        sc = scenes.table_scene(IRON, hover=0.15)
        model = sc.model
        plant = Plant(sc.path)
        port = plant.port(model)
        plant.reset("home")
        sensor = WristForceSensor(tool_mass=IRON.mass, tool_com=IRON.com_in_sensor())
        task = HybridTask(IRON.tip_site, sensor, k_f=0.0, k_i=0.0, k_vf=k_vf)
        ctl = WholeBodyController(model, [task, PostureTask([JointLimitAvoidance(model)], kv=5.0)])
        x0, R0 = model.frame_pose(port.q(), IRON.tip_site)
        ft = FTSensorModel(port, seed=0)
        vz, c = [], None
        for i in range(400):
            t = i * 0.001
            if i < 250:  # motion control: accelerate smoothly to 5 cm/s downwards (speed only:
                s = min(t / 0.2, 1.0)  # the height target is where the tool is)
                z = task.x[2] if i else x0[2]
                task.set_target([x0[0], x0[1], z], R0, [0, 0, -0.05 * s * s * (3 - 2 * s)])
            elif i == 250:
                task.set_task_frame(np.eye(3), [2])  # z becomes a force direction, F_d = 0
                os_ = operational_space(model, port.q(), port.v(), IRON.tip_site)
                c = os_.Lambda[2, 2] * os_.Lambda_inv[2, 2]
            port.apply(ctl.compute(port.q(), port.v(), ft.read()))
            plant.step()
            if i >= 250:
                vz.append(task.twist[2])
        vz = np.array(vz)
        assert vz[0] < -0.04  # it was moving down at ~5 cm/s when the force direction took over
        if k_vf > 0:
            k = slice(5, 80)  # fit log|ż| over 75 ms (a decay of ≈ e⁻³)
            rate = -np.polyfit(np.arange(len(vz))[k] * 0.001, np.log(np.abs(vz[k])), 1)[0]
            rates[k_vf] = (rate, k_vf * c)
            assert rate == pytest.approx(k_vf * c, rel=0.1), (rate, k_vf * c, c)
            assert np.all(vz[:100] < 0)  # no overshoot: a first-order decay
        else:
            assert abs(vz[-1] - vz[0]) < 0.2 * abs(vz[0])  # no damping: it keeps moving
    print("measured vs predicted decay rate (1/s):", rates)
