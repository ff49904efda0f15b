"""Cooperative carrying in the plant: the grasp and its sensor, centralized vs decentralized
tracking, a slow lossy link, a robot lost mid-carry, three robots, the person-guided load, the
scenario run folder, determinism."""

import json

import mujoco
import numpy as np
import pytest

from opspace import robots, scenarios
from opspace.cooperation import ChannelModel, Mission, carry_scene
from opspace.cooperation.runner import Brakes, Guidance, Variant, run_variant
from opspace.cooperation.scene import Grippers, object_state
from opspace.errors import ConfigError
from opspace.sim import Plant


@pytest.fixture(scope="module")
def scene2():
    return carry_scene(2)


def short_mission(sc, squeeze=25.0, move=(0.0, 0.12, 0.05)):
    """Lift and move the load in 1.2 s, from the end of the ramp (t = 0.7 s)."""
    p0 = sc.object_pos
    lift = p0 + [0, 0, move[2]]
    path = [(0.0, p0.tolist(), 0.0), (0.5, lift.tolist(), 0.0),
            (1.2, (lift + [move[0], move[1], 0]).tolist(), 0.1)]
    n_t = 1 if sc.n_robots == 2 else 3 * (sc.n_robots - 2)
    return Mission(sc.n_robots, sc.load, sc.grasp_points, p0, sc.object_R, [-squeeze] * n_t,
                   path=path)


def test_weld_grasp_and_wrist_sensor(scene2):
    """Closing the grippers does not move anything; the wrist sensors then read the grasp
    wrenches on the load: they add up to its weight."""
    plant = Plant(scene2.path)
    plant.reset("home")
    model = robots.stanford_platform()
    ports = [plant.port(model, f"platform{k}/") for k in (1, 2)]
    grip = Grippers(plant, 2)
    assert not grip.closed().any() and plant.model.eq_active0.sum() == 0
    for k in range(2):
        grip.close(k)
    mujoco.mj_forward(plant.model, plant.data)
    assert grip.closed().all() and np.abs(plant.data.efc_pos[:12]).max() < 1e-6
    # lift the load off its stand with the robots braked (joints held): sensors carry it
    brakes = [Brakes(plant, p) for p in ports]
    stand = plant.model.geom("stand").id  # take the stand away
    plant.model.geom_contype[stand] = plant.model.geom_conaffinity[stand] = 0
    for _ in range(1500):
        for p, b in zip(ports, brakes, strict=False):
            p.apply(b.torque())
        plant.step()
    W = grip.wrenches()
    np.testing.assert_allclose(W[:, :3].sum(axis=0), [0, 0, scene2.load.mass * 9.81], atol=0.3)
    # the reading is that of the sensor the robot sees (sensor axes → world by the flange)
    _, R_f = model.frame_pose(ports[0].q(), "flange")
    np.testing.assert_allclose(R_f @ ports[0].sensor("ft_force"), W[0, :3], atol=1e-6)


@pytest.fixture(scope="module")
def tracking(scene2):
    mission = short_mission(scene2)
    out = {}
    for v in (Variant("centralized", "centralized"),
              Variant("ideal", channel=ChannelModel(1000, 0.0)),
              Variant("slow", channel=ChannelModel(20, 0.050, jitter=0.010, loss=0.1, seed=2))):
        out[v.name] = run_variant(scene2, mission, v, duration=2.0)
    return out


def test_decentralized_tracks_like_centralized(tracking):
    c, d = tracking["centralized"]["metrics"], tracking["ideal"]["metrics"]
    assert c["object_pos_rms_m"] < 1e-3 and c["object_rot_rms_rad"] < 2e-3
    assert d["object_pos_rms_m"] <= 1.2 * c["object_pos_rms_m"]
    assert d["object_rot_rms_rad"] <= 1.2 * c["object_rot_rms_rad"] + 1e-5
    for m in (c, d):  # the squeeze is what was asked, the load was carried
        assert m["internal_force_rms_err_n"] < 0.5
        assert not m["load_dropped"]
    log = tracking["ideal"]["log"]
    assert log["obj_pos"][-1, 2] > log["obj_pos"][0, 2] + 0.04  # lifted


def test_slow_lossy_link_stays_stable(tracking):
    """20 Hz, 50 ms (+10 ms jitter, 10 % loss): stable, load held, internal force controlled."""
    m = tracking["slow"]["metrics"]
    c = tracking["centralized"]["metrics"]
    assert not m["load_dropped"]
    assert m["messages_lost"] > 0 and m["command_age_ms_max"] >= 50
    assert m["object_pos_max_m"] < 5e-3 and m["object_pos_rms_m"] < 3 * c["object_pos_rms_m"]
    assert m["internal_force_rms_err_n"] < 2.0
    assert m["grasp_force_peak_n"] < 1.5 * c["grasp_force_peak_n"]
    assert m["max_torque_ratio"] < 0.8
    assert tracking["slow"]["log"]["mode"].max() == 1  # no false alarm of the watchdog


@pytest.mark.once
@pytest.mark.parametrize("kind,who", [("process", 1), ("silent", 0)])
def test_robot_lost_mid_carry_others_stop(scene2, kind, who):
    """A robot's controller dies while carrying (its token disappears, or it just falls
    silent): the plant brakes it, the other detects it and brings the load to rest."""
    mission = short_mission(scene2)
    r = run_variant(scene2, mission, Variant("k", channel=ChannelModel(100, 0.010),
                                             kill=(who, 1.2), kill_kind=kind), duration=2.2)
    m = r["metrics"]
    survivor = 1 - who
    assert m["stop_detected_after_s"] is not None
    assert m["stop_detected_after_s"] <= (0.002 if kind == "process" else mission.timeout + 0.01)
    assert m["faults"][survivor]
    assert m["stopped_safely"] and not m["load_dropped"]
    assert m["grasp_force_peak_after_fault_n"] < 120.0


@pytest.mark.once
def test_errors_after_an_ordered_stop_are_those_while_carried(scene2):
    """The leader orders a stop at 1.0 s, mid-path: the load is brought to rest while the path
    goes on. object_pos_rms_m and internal_force_rms_err_n are those of the carried part only —
    recomputed here from the log, from the end of the ramp to the first step a robot's mode is
    STOPPING — far below the errors against the whole path; the stop is reported with its cause
    and time, and as safe."""
    from opspace.cooperation.runner import T_GRASP

    mission = short_mission(scene2)
    mission.stop_at = 1.0
    r = run_variant(scene2, mission, Variant("s", channel=ChannelModel(100, 0.010)),
                    duration=2.2)
    m, log = r["metrics"], r["log"]
    t = log["time"]
    first = int(np.argmax(np.any(log["mode"] >= 2, axis=1)))
    carried = (t >= T_GRASP + mission.ramp_time) & (np.arange(t.size) < first)
    rms = lambda a: float(np.sqrt(np.mean(np.square(a))))  # noqa: E731
    assert m["object_pos_rms_m"] == pytest.approx(rms(log["obj_err"][carried]), rel=1e-12)
    assert m["internal_force_rms_err_n"] == pytest.approx(
        rms((log["tension"] - log["tension_d"])[carried]), rel=1e-12)
    whole = rms(log["obj_err"][t >= T_GRASP + mission.ramp_time])
    assert whole > 10 * m["object_pos_rms_m"]  # the stopped load against the moving path
    assert m["stopped"] and m["stop_cause"] == "stop ordered"
    assert m["stop_time_s"] == pytest.approx(1.0, abs=2e-3) and m["stopped_safely"]
    assert "killed_robot" not in m


@pytest.mark.once
def test_load_mass_off_its_model_by_20_percent():
    """The load 20 % heavier than the mission's model (9.6 kg, the controllers believe 8 kg),
    the carry scenario's path: the leader's integral action (CarryGains.ki_pos) takes out the
    sag — the load's error stays within 3× that of the same team with the right model (without
    it: 32×, 8.9 mm) — and the load is kept."""
    from opspace.scenarios.carry import make_mission

    believed = make_mission(carry_scene(2, mass=8.0))
    assert believed.gains.ki_pos > 0
    runs = {mass: run_variant(carry_scene(2, mass=mass), make_mission(carry_scene(2, mass=8.0)),
                              Variant("d", channel=ChannelModel(100, 0.010)),
                              duration=6.5)["metrics"] for mass in (8.0, 9.6)}
    ratio = runs[9.6]["object_pos_rms_m"] / runs[8.0]["object_pos_rms_m"]
    assert ratio <= 3.0, ratio
    assert not runs[9.6]["load_dropped"] and runs[9.6]["object_pos_max_m"] < 5e-3


def test_three_robots_internal_forces(scene2):
    sc = carry_scene(3, mass=9.0)
    mission = short_mission(sc, squeeze=20.0)
    r = run_variant(sc, mission, Variant("d3", channel=ChannelModel(100, 0.010)), duration=1.6)
    m = r["metrics"]
    assert r["log"]["tension"].shape[1] == 3
    assert m["internal_force_rms_err_n"] < 0.5 and not m["load_dropped"]
    assert m["object_pos_rms_m"] < 1e-3
    np.testing.assert_allclose(r["log"]["tension"][-1], -20.0, atol=0.5)


def test_guided_person_leads_with_little_force():
    from opspace.scenarios import guided as G

    sc = carry_scene(2, handle=G.HANDLE, stem="carry_2_handle")
    mission = Mission(2, sc.load, sc.grasp_points, sc.object_pos, sc.object_R, [-20.0],
                      guided=dict(G.ADMITTANCE))
    h0 = sc.object_pos + np.asarray(G.HANDLE)
    guidance = Guidance([(0.0, h0.tolist(), 0.0), (0.2, h0.tolist(), 0.0),
                         (2.2, (h0 + [0, 0.4, 0]).tolist(), 0.0)], **G.PERSON)
    r = run_variant(sc, mission, Variant("g", channel=ChannelModel(100, 0.010)), duration=3.2,
                    guidance=guidance)
    m = r["metrics"]
    log = r["log"]
    assert m["human_force_limit_respected"] and m["human_force_peak_n"] < 40.0
    assert m["human_force_rms_n"] < 15.0
    assert m["human_force_estimate_rms_err_n"] < 5.0  # the robots' estimate of the person
    assert log["obj_pos"][-1, 1] - log["obj_pos"][0, 1] > 0.3  # the load followed the person
    assert m["internal_force_rms_err_n"] < 1.5 and not m["load_dropped"]
    assert m["human_effort_ns"] > 0


def test_same_seed_same_log(scene2):
    mission = short_mission(scene2)
    ch = ChannelModel(50, 0.020, jitter=0.015, loss=0.2, seed=11)
    a = run_variant(scene2, mission, Variant("a", channel=ch), duration=0.9)["log"]
    b = run_variant(scene2, mission, Variant("b", channel=ch), duration=0.9)["log"]
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


@pytest.mark.once
def test_carry_scenario_run_folder(tmp_path):
    out = tmp_path / "carry"
    cfg = scenarios.RunConfig(out=out, duration=0.9, progress=False, video=False,
                              options={"variants": "centralized,decentralized_20hz_50ms",
                                       "jobs": "1"})
    metrics = scenarios.run("carry", cfg)
    for name in ("scene.xml", "log.npz", "metrics.json", "meta.json", "report.html",
                 "internal_force.png", "object_error_variants.png"):
        assert (out / name).is_file(), name
    saved = json.loads((out / "metrics.json").read_text())
    for key in ("object_pos_rms_m", "object_pos_max_m", "object_rot_rms_rad",
                "internal_force_rms_err_n", "grasp_force_peak_n", "load_dropped",
                "messages_sent", "messages_dropped", "bus_latency_ms_p50", "bus_latency_ms_p99"):
        assert key in saved, key
    assert set(saved["variants"]) == {"centralized", "decentralized_20hz_50ms"}
    assert saved["headline_variant"] == "decentralized_20hz_50ms"
    assert metrics["messages_sent"] > 0
    log = np.load(out / "log.npz")
    assert "err__centralized" in log.files and log["eq_active"][-1].all()
    # the bodies are prefixed by robot and the load is `object`; scene.xml + log.npz re-simulate
    # the run in plain MuJoCo, grasps included (eq_active, eq_data per step)
    m = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    assert m.body("object").id > 0 and m.body("platform1/flange").id > 0
    d = mujoco.MjData(m)
    for i in (100, 600):
        d.qpos[:], d.qvel[:], d.ctrl[:] = log["qpos"][i], log["qvel"][i], log["ctrl"][i]
        d.eq_active[:] = log["eq_active"][i]
        m.eq_data[:] = log["eq_data"][i]
        d.time = log["time"][i]
        mujoco.mj_step(m, d)
        np.testing.assert_allclose(d.qpos, log["qpos"][i + 1], atol=1e-6)
    with pytest.raises(ConfigError):
        scenarios.run("carry", scenarios.RunConfig(out=tmp_path / "x", options={"bus": "udp"}))


def test_object_state_helper(scene2):
    plant = Plant(scene2.path)
    plant.reset("home")
    p, R, tw = object_state(plant)
    np.testing.assert_allclose(p, scene2.object_pos, atol=1e-5)  # MJCF keeps 6 digits
    np.testing.assert_allclose(R, np.eye(3), atol=1e-12)
    assert np.all(tw == 0)


def test_command_buffer_interpolates_and_spans_the_playout(scene2):
    """Samples of a min-jerk path at 20 Hz are interpolated exactly (quintic); the buffer keeps
    every sample a slow link's playout delay needs."""
    from opspace.cooperation import InProcessBus, RobotAgent
    from opspace.cooperation.decentralized import Command, CommandBuffer
    from opspace.cooperation.reference import WaypointPath

    path = WaypointPath([(0.0, (0, 0, 1), 0.0), (2.0, (0.5, 0.2, 1.1), 0.4)])
    buf = CommandBuffer(keep=64)
    for k in range(0, 41):
        t = 0.05 * k
        x, R, v, a, j = path.sample_jerk(t)
        buf.push(Command(t, x, R, v, a, j, np.zeros(1), np.zeros(5)))
    for t in (0.3, 0.777, 1.234):
        x, R, v, a, _ = buf.at(t)
        xe, Re, ve, ae = path.sample(t)
        np.testing.assert_allclose(x, xe, atol=1e-12)
        np.testing.assert_allclose(v, ve, atol=1e-10)
        np.testing.assert_allclose(a, ae, atol=1e-8)
        np.testing.assert_allclose(R, Re, atol=1e-12)
    mission = short_mission(scene2)
    mission.channel = ChannelModel(1000, 0.050)
    agent = RobotAgent(1, mission, InProcessBus(2, mission.channel).endpoint(1))
    assert agent.playout == pytest.approx(0.053)
    assert agent.buffer.keep >= 53


def test_admittance_force_limit_on_the_persons_side():
    """A demand that would take ~60 N of the nominal admittance is met with < 40 N: above half
    the limit the rendered mass and damping shrink (pure model, no plant)."""
    from opspace.cooperation import Admittance

    lim = 40.0
    for limited in (True, False):
        adm = Admittance(mass=20.0, damping=40.0, force_limit=lim if limited else 1e9)
        adm.reset(np.zeros(3), np.eye(3))
        # a person (spring-damper arm, as in `guided`) walking off at 1.2 m/s
        K, D, peak, x_t = 150.0, 30.0, 0.0, 0.0
        for i in range(3000):
            v_t = 1.2 * min(1.0, i / 500)  # reaches walking speed in 0.5 s
            x_t += v_t * 1e-3
            F = K * (x_t - adm.x[0]) + D * (v_t - adm.v[0])
            peak = max(peak, abs(F))
            adm.step(np.array([F, 0, 0, 0, 0, 0]), 1e-3)
        if limited:
            assert peak < lim
        else:
            assert peak > 45.0


def test_waypoint_path_derivatives_by_finite_differences():
    """The path's twist, acceleration and jerk are the derivatives of its pose (central
    differences; rotation through log(R(t+h) R(t−h)ᵀ))."""
    import pinocchio as pin

    from opspace.cooperation.reference import WaypointPath

    path = WaypointPath([(0.0, (0, 0, 1), 0.0), (2.0, (0.5, 0.2, 1.1), 0.4),
                         (3.0, (0.6, 0.2, 1.1), 0.1)])
    h = 1e-5
    for t in (0.3, 1.7, 2.4):
        x, R, v, a, j = path.sample_jerk(t)
        xp, Rp, vp, ap, _ = path.sample_jerk(t + h)
        xm, Rm, vm, am, _ = path.sample_jerk(t - h)
        np.testing.assert_allclose((xp - xm) / (2 * h), v[:3], atol=1e-8)
        np.testing.assert_allclose(pin.log3(Rp @ Rm.T) / (2 * h), v[3:], atol=1e-8)
        np.testing.assert_allclose((vp - vm) / (2 * h), a, atol=1e-7)
        np.testing.assert_allclose((ap - am) / (2 * h), j, atol=1e-6)


def test_rotation_helpers_rotate_vectors_as_their_quaternions_do():
    """_math.quat_of / matrix_of (the bus's pose on the wire) against the quaternion's own
    action on vectors, ``q ⊗ [0; v] ⊗ q̄ = [0; R v]`` (Hamilton product written out here), over
    random rotations and the half-turns (the other branches of matrix → quaternion): unit
    quaternions, ``matrix_of(quat_of(R)) = R``; a quaternion a little off unit is normalised
    first; ``yaw_matrix(ψ) = exp([0, 0, ψ])``."""
    import pinocchio as pin

    from opspace._math import matrix_of, quat_of, yaw_matrix

    def hamilton(p, q):
        w1, v1, w2, v2 = p[0], p[1:], q[0], q[1:]
        return np.concatenate([[w1 * w2 - v1 @ v2], w1 * v2 + w2 * v1 + np.cross(v1, v2)])

    rng = np.random.default_rng(7)
    Rs = [pin.exp3(rng.normal(size=3) * rng.uniform(0, 3.1)) for _ in range(100)]
    Rs += [pin.exp3(np.pi * e) for e in np.eye(3)] + [np.eye(3)]
    for R in Rs:
        q = quat_of(R)
        assert abs(q @ q - 1.0) < 1e-14
        conj = q * [1.0, -1.0, -1.0, -1.0]
        for v in np.eye(3):
            np.testing.assert_allclose(hamilton(hamilton(q, np.r_[0.0, v]), conj),
                                       np.r_[0.0, R @ v], atol=1e-14)
        np.testing.assert_allclose(matrix_of(q), R, atol=1e-14)
        np.testing.assert_allclose(matrix_of(q * (1 + 1e-4)), R, atol=1e-14)
    for psi in (-2.0, 0.3, 3.0):
        np.testing.assert_allclose(yaw_matrix(psi), pin.exp3(np.array([0.0, 0.0, psi])),
                                   atol=1e-15)


def test_quat_of_does_not_leak():
    """200 000 calls of quat_of leave the resident memory within 1 MB (building a
    ``pin.Quaternion`` from the matrix, as before, grew it by ~14 MB: ~70 B a call, pin 4.1.0),
    and its quaternion is Eigen's ``Quaternion(R)``, sign included."""
    import pinocchio as pin

    from opspace._math import quat_of
    from opspace.soak import rss_mb

    R = pin.exp3(np.array([0.1, -0.7, 2.9]))
    q = pin.Quaternion(R)
    np.testing.assert_array_equal(quat_of(R), [q.w, q.x, q.y, q.z])
    before = rss_mb()
    for _ in range(200_000):
        quat_of(R)
    assert rss_mb() - before < 1.0


def test_internal_force_loop_is_the_clipped_pi_law():
    """InternalForceLoop.command against its law written out here: with ``e = [t_d − t; −m]``,
    the integral ``z ← clip(z + k_i dt e, ±limit)`` only once the gain reaches 1 (no wind-up
    while the load is taken up), command ``[t_d; 0] + gain k_f e + z``; the clip is reached."""
    from opspace.cooperation.centralized import InternalForceLoop

    nt, nm, kf, ki, limit = 3, 3, 2.0, 40.0, 3.0
    loop = InternalForceLoop(nt, nm, kf, ki, 0.001, limit=limit)
    rng = np.random.default_rng(31)
    z = np.zeros(nt + nm)
    for gain in (0.3, 0.9, 1.0, 1.0, 1.0, 1.0, 1.0):
        t_d, t, m = rng.normal(size=nt) * 10, rng.normal(size=nt) * 10, rng.normal(size=nm)
        e = np.concatenate([t_d - t, -m])
        if gain >= 1.0:
            z = np.clip(z + ki * 0.01 * e, -limit, limit)
        want = gain * kf * e + z
        want[:nt] += t_d
        t_cmd, m_cmd = loop.command(t_d, t, m, gain=gain, dt=0.01)
        np.testing.assert_allclose(np.concatenate([t_cmd, m_cmd]), want, atol=1e-12)
        np.testing.assert_allclose(loop.integral, z, atol=1e-12)
    assert np.abs(z).max() == limit


def test_centralized_estimate_is_the_mean_of_each_robots_own(scene2):
    """The centralized estimate (plain-float kinematics through each grasp) is the mean of what
    each robot's ObjectTask sees through its own grasp (positions, twists); its rotation is the
    geodesic midpoint of the two robots' (equal and opposite logs)."""
    import pinocchio as pin

    from opspace.cooperation.centralized import CentralizedController

    mission = short_mission(scene2)
    models = [robots.stanford_platform() for _ in range(2)]
    c = CentralizedController(models, mission)
    qs = [np.concatenate([p, robots.PUMA_POSTURES["qn"]]) for p in scene2.poses]
    c.grasp(qs)
    rng = np.random.default_rng(3)
    qs = [q + rng.normal(size=9) * 0.01 for q in qs]  # the grasps now disagree a little
    vs = [rng.normal(size=9) * 0.3 for _ in qs]
    x, R, tw, R_fs = c.estimate(qs, vs)
    own = []
    for m, task, q, v in zip(models, c.tasks, qs, vs, strict=True):
        d = m.create_data().update(q, v)
        own.append(task.estimate(d))
        np.testing.assert_allclose(R_fs[len(own) - 1], d.frame_pose("flange")[1], atol=1e-14)
    np.testing.assert_allclose(x, np.mean([o[0] for o in own], axis=0), atol=1e-14)
    np.testing.assert_allclose(tw, np.mean([o[2] for o in own], axis=0), atol=1e-13)
    w0, w1 = pin.log3(R.T @ own[0][1]), pin.log3(R.T @ own[1][1])
    assert np.linalg.norm(w0) > 1e-3
    np.testing.assert_allclose(w0, -w1, atol=1e-12)
