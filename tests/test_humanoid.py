"""The 24-DOF humanoid: model (de Leva, Pinocchio = MuJoCo), behaviours, and the hierarchy's
dynamic consistency at every priority level, measured in the MuJoCo plant."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from opspace import robots
from opspace.behaviors import Gaze, SelfCollisionAvoidance, UprightTorso
from opspace.behaviors.humanoid import segment_closest_points
from opspace.errors import ConfigError, FrameNotFoundError
from opspace.recipes import HUMANOID, humanoid_controller
from opspace.robots import humanoid as hm
from opspace.scenarios import humanoid as scen
from opspace.sim import Plant
from opspace.tasks import PointingTask, TaskStack

HOME = np.array(hm.POSTURES["home"])


@pytest.fixture(scope="module")
def model():
    return robots.humanoid24()


@pytest.fixture(scope="module")
def mj():
    return mujoco.MjModel.from_xml_path(str(hm.humanoid24_path()))


def random_q(model, rng, spread=0.5):
    return np.clip(HOME + rng.uniform(-spread, spread, model.nq),
                   model.limits.q_lower, model.limits.q_upper)


# ------------------------------------------------------------------------------- the model
def test_24_hinge_dof_with_named_motors_and_sites(model, mj):
    assert model.nq == model.nv == 24 and mj.nq == mj.nv == mj.nu == 24
    assert model.dof_names == list(hm.JOINT_NAMES)
    assert all(int(t) == int(mujoco.mjtJoint.mjJNT_HINGE) for t in mj.jnt_type)
    assert mj.opt.timestep == 0.001
    for a in range(mj.nu):
        name = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_ACTUATOR, a)
        j = mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, int(mj.actuator_trnid[a, 0]))
        assert name == j and mj.actuator_gear[a, 0] == 1.0
        np.testing.assert_allclose(mj.actuator_ctrlrange[a], [-hm.JOINTS[j][3], hm.JOINTS[j][3]])
    for j, (_, lo, hi, tau) in hm.JOINTS.items():
        i = model.dof_index(j)
        assert (model.limits.q_lower[i], model.limits.q_upper[i], model.limits.tau[i]) == (lo, hi, tau)
    for site in (hm.LEFT_HAND, hm.RIGHT_HAND, hm.HEAD):
        model.frame_id(site)
        assert mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, site) >= 0
    pelvis = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, "pelvis")
    assert mj.body_weldid[pelvis] == 0  # fixed to the world
    assert mj.body_subtreemass[pelvis] == pytest.approx(hm.BODY_MASS + 11 * hm.HUB_MASS)


def test_mass_properties_are_de_levas(mj):
    for body, seg in hm.BODY_SEGMENTS.items():
        b = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, body)
        m, com, inertia = hm.segment_inertial(seg)
        assert mj.body_mass[b] == pytest.approx(m, rel=1e-5), body
        np.testing.assert_allclose(np.sort(mj.body_inertia[b]), np.sort(inertia), rtol=1e-5)
        if seg in ("upper_arm", "forearm", "hand", "thigh", "shank"):  # hanging from the joint
            np.testing.assert_allclose(mj.body_ipos[b], [0, 0, -com], atol=1e-6)
    for hub in hm.HUB_BODIES:
        b = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, hub)
        assert mj.body_mass[b] == pytest.approx(hm.HUB_MASS)
    # the segments stack to de Leva's stature, the soles 1 cm above the floor
    assert hm.VERT_HEIGHT - hm.SOLE_GAP == pytest.approx(hm.STATURE, abs=2e-3)


def test_pinocchio_and_mujoco_agree(model, mj):
    d = mujoco.MjData(mj)
    data = model.create_data()
    rng = np.random.default_rng(3)
    M = np.zeros((24, 24))
    jp, jr = np.zeros((3, 24)), np.zeros((3, 24))
    chest = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_BODY, hm.TORSO)
    for _ in range(5):
        q = rng.uniform(model.limits.q_lower, model.limits.q_upper)
        v = rng.normal(size=24)
        d.qpos[:], d.qvel[:] = q, v
        mujoco.mj_forward(mj, d)
        mujoco.mj_fullM(mj, d, M)
        data.update(q, v)
        np.testing.assert_allclose(data.M, M, atol=1e-12)
        np.testing.assert_allclose(data.nle, d.qfrc_bias, atol=1e-10)
        d.qvel[:] = 0
        mujoco.mj_forward(mj, d)
        np.testing.assert_allclose(data.g, d.qfrc_bias, atol=1e-10)
        for site in (hm.LEFT_HAND, hm.RIGHT_HAND, hm.HEAD):
            sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, site)
            mujoco.mj_jacSite(mj, d, jp, jr, sid)
            J = data.jacobian(site)
            np.testing.assert_allclose(J[:3], jp, atol=1e-12)
            np.testing.assert_allclose(J[3:], jr, atol=1e-12)
            p, R = data.frame_pose(site)
            np.testing.assert_allclose(p, d.site_xpos[sid], atol=1e-12)
            np.testing.assert_allclose(R, d.site_xmat[sid].reshape(3, 3), atol=1e-12)
        mujoco.mj_jacBody(mj, d, jp, jr, chest)
        np.testing.assert_allclose(data.jacobian(hm.TORSO)[3:], jr, atol=1e-12)


def test_self_collision_pairs_are_the_plants(model, mj):
    """Every robot-robot contact MuJoCo finds is a listed pair, at the distance we compute."""
    pairs = hm.self_collision_pairs(mj)
    listed = {frozenset(p) for p in pairs}
    sca = SelfCollisionAvoidance(model)
    index = {frozenset(p): k for k, p in enumerate(sca.pairs)}
    d = mujoco.MjData(mj)
    data = model.create_data()
    rng = np.random.default_rng(4)
    found = 0
    for _ in range(1500):
        q = rng.uniform(model.limits.q_lower, model.limits.q_upper)
        d.qpos[:] = q
        mujoco.mj_forward(mj, d)
        if d.ncon == 0:
            continue
        dist = sca.distances(data.update(q))
        for c in d.contact[:d.ncon]:
            key = frozenset((mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, c.geom1),
                             mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_GEOM, c.geom2)))
            assert key in listed, key
            if c.dist > -0.02:  # shallow: MuJoCo's capsule distance is exact
                assert dist[index[key]] == pytest.approx(c.dist, abs=1e-6)
            found += 1
    assert found > 50
    assert ("pelvis", "abdomen") not in pairs and ("chest", "l_upper_arm") not in pairs


def test_home_posture_is_collision_free(model, mj):
    d = mujoco.MjData(mj)
    mujoco.mj_resetDataKeyframe(mj, d, mj.key("home").id)
    np.testing.assert_allclose(d.qpos, HOME)
    mujoco.mj_forward(mj, d)
    assert d.ncon == 0
    sca = SelfCollisionAvoidance(model)
    assert sca.min_distance(model.create_data().update(HOME)) > sca.d0


# ------------------------------------------------------------------------------- behaviours
def test_segment_closest_points_against_brute_force():
    rng = np.random.default_rng(5)
    p1, q1, p2, q2 = (rng.normal(size=(120, 3)) for _ in range(4))
    q1[:15] = p1[:15]  # spheres
    q2[10:30] = p2[10:30]
    q2[30:45] = p2[30:45] + 0.7 * (q1[30:45] - p1[30:45])  # parallel
    c1, c2 = segment_closest_points(p1, q1, p2, q2)
    s = np.linspace(0.0, 1.0, 301)
    for k in range(120):
        A = p1[k] + np.outer(s, q1[k] - p1[k])
        B = p2[k] + np.outer(s, q2[k] - p2[k])
        brute = np.linalg.norm(A[:, None] - B[None], axis=2).min()
        got = np.linalg.norm(c1[k] - c2[k])
        assert brute - 1e-2 <= got <= brute + 1e-12


def test_behaviour_gradients_match_finite_differences(model):
    rng = np.random.default_rng(6)
    data = model.create_data()
    behaviours = [UprightTorso(model, k=25.0), Gaze(model, k=25.0, target=(0.5, 0.2, 1.1)),
                  SelfCollisionAvoidance(model, d0=0.08, k=400.0)]
    active = 0
    for _ in range(5):
        q = random_q(model, rng, 0.7)
        active += int(np.sum(behaviours[2].distances(data.update(q)) < 0.08))
        for b in behaviours:
            grad = b.gradient(data.update(q))
            fd = np.zeros(model.nv)
            for i in range(model.nv):
                e = np.zeros(model.nv)
                e[i] = 1e-6
                fd[i] = (b.potential(data.update(q + e)) - b.potential(data.update(q - e))) / 2e-6
            np.testing.assert_allclose(grad, fd, atol=1e-6 * (1.0 + np.abs(fd).max()), err_msg=b.name)
    assert active > 0  # the self-collision potential was exercised
    # units: K = k · A_jj (N·m/rad); a small tilt costs ½ K θ²
    up = behaviours[0]
    q = HOME.copy()
    q[model.dof_index("waist_pitch")] = 0.01
    assert up.potential(data.update(q)) == pytest.approx(0.5 * up.K * 0.01**2, rel=1e-4)


def test_pointing_task_jacobian_is_the_error_rate(model):
    """At the target, ė = J q̇ (finite differences along q̇), and the error is the angle."""
    rng = np.random.default_rng(7)
    data = model.create_data()
    q = random_q(model, rng, 0.3)
    v = rng.normal(size=model.nv)
    task = PointingTask(hm.HEAD, "x", kp=100.0)
    R = data.update(q).frame_pose(hm.HEAD)[1].copy()  # (else a view into the data)
    task.set_target(direction=R[:, 0])
    J, _, _ = task.compute(data.update(q, v))
    assert np.abs(task.error).max() < 1e-12
    h = 1e-6
    task.compute(data.update(q + h * v))
    e_plus = task.error.copy()
    task.compute(data.update(q - h * v))
    np.testing.assert_allclose((e_plus - task.error) / (2 * h), J @ v, atol=1e-5)
    task.set_target(direction=pin.exp3(0.2 * R[:, 1]) @ R[:, 0])
    task.compute(data.update(q))
    assert np.linalg.norm(task.error) == pytest.approx(0.2, abs=1e-9)
    with pytest.raises(ConfigError):
        task.set_target(point=(1, 0, 1), direction=(1, 0, 0))
    with pytest.raises(ConfigError):
        TaskStack([])
    with pytest.raises(FrameNotFoundError):
        SelfCollisionAvoidance(model, pairs=[("l_hand", "no_such_geom")])
    with pytest.raises(ConfigError):
        SelfCollisionAvoidance(model, d0=0.0)


# ------------------------------------------------------------------------------- dynamics in the plant
class PlantAcc:
    """Independent plant-side measurement (MuJoCo only) of each level's task acceleration."""

    def __init__(self, model):
        self.m = mujoco.MjModel.from_xml_path(str(model.mjcf_path))
        self.d = mujoco.MjData(self.m)
        self.sites = [mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, s)
                      for s in (hm.LEFT_HAND, hm.RIGHT_HAND, hm.HEAD)]
        self.chest = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_BODY, hm.TORSO)

    def __call__(self, q, v, tau):
        m, d = self.m, self.d
        d.qpos[:], d.qvel[:], d.ctrl[:] = q, v, tau  # model order = MuJoCo order (tested above)
        mujoco.mj_forward(m, d)
        mujoco.mj_rnePostConstraint(m, d)  # cacc for mj_objectAcceleration
        assert d.nefc == 0  # no contact, no joint at its limit: the plant's dynamics are free
        a = np.zeros((4, 6))
        for k, s in enumerate(self.sites):
            mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_SITE, s, a[k], 0)
        mujoco.mj_objectAcceleration(m, d, mujoco.mjtObj.mjOBJ_BODY, self.chest, a[3], 0)
        Rh = d.site_xmat[self.sites[2]].reshape(3, 3)
        Rc = d.xmat[self.chest].reshape(3, 3)
        return {"hands": a[:2].ravel(), "gaze": Rh[:, 1:].T @ a[2, :3],
                "torso": Rc[:, :2].T @ a[3, :3], "posture": d.qacc.copy()}


def states(model, n, seed):
    rng = np.random.default_rng(seed)
    sca = SelfCollisionAvoidance(model)
    data = model.create_data()
    out = []
    while len(out) < n:
        q = random_q(model, rng, 0.3)
        if sca.min_distance(data.update(q)) > 0.01:
            out.append((q, rng.normal(size=model.nv) * 0.3))
    return out


def test_dynamic_consistency_at_every_level_in_the_plant(model):
    """Change a lower level's target: the higher levels' task accelerations, measured by MuJoCo,
    stay the same to round-off while the changed level's really changes."""
    acc = PlantAcc(model)
    for q, v in states(model, 3, seed=8):
        ctl, parts = humanoid_controller(model)
        for task, site in ((parts["left"], hm.LEFT_HAND), (parts["right"], hm.RIGHT_HAND)):
            x, R = model.frame_pose(q, site)
            task.set_target(x + np.array([0.02, -0.01, 0.03]), R @ pin.exp3(np.array([0.05, 0, 0])))
        x_head, _ = model.frame_pose(q, hm.HEAD)
        gaze, torso, nominal = parts["gaze"], parts["torso"], parts["nominal"]
        gaze.set_target(point=x_head + np.array([0.4, 0.05, -0.4]))
        torso.set_target(direction=(0.0, 0.05, 1.0))

        def measure(ctl=ctl, q=q, v=v):
            tau = ctl.compute(q, v)
            assert not ctl.saturated  # the plant's motors would clip: that is not the null space
            assert [lv.rank for lv in ctl.levels[:3]] == [12, 2, 2]
            return acc(q, v, tau)

        base = measure()
        gaze.set_target(point=x_head + np.array([0.4, -0.15, -0.3]))        # level 2 changed
        a2 = measure()
        gaze.set_target(point=x_head + np.array([0.4, 0.05, -0.4]))
        torso.set_target(direction=(0.1, -0.05, 1.0))                       # level 3 changed
        a3 = measure()
        torso.set_target(direction=(0.0, 0.05, 1.0))
        nominal.q_nominal = HOME + 0.25                                     # level 4 changed
        a4 = measure()
        for changed, above, level in ((a2, ("hands",), "gaze"), (a3, ("hands", "gaze"), "torso"),
                                      (a4, ("hands", "gaze", "torso"), "posture")):
            for key in above:
                scale = 1.0 + np.abs(base[key]).max()
                assert np.abs(changed[key] - base[key]).max() < 1e-9 * scale, (level, key)
            assert np.abs(changed[level] - base[level]).max() > 0.5, level  # really changed


def test_paper_hierarchy_posture_does_not_disturb_the_hands(model):
    """Two levels (the paper's eq. 8 structure): gaze/upright/self-collision potentials change,
    the hands' accelerations in the plant do not."""
    acc = PlantAcc(model)
    (q, v), = states(model, 1, seed=9)
    accs = []
    for target, k in (((0.6, 0.3, 1.0), 9.0), ((0.4, -0.3, 1.4), 36.0), ((0.5, 0.0, 1.2), 64.0)):
        ctl, parts = humanoid_controller(model, "paper")
        for task, site in ((parts["left"], hm.LEFT_HAND), (parts["right"], hm.RIGHT_HAND)):
            x, R = model.frame_pose(q, site)
            task.set_target(x + 0.02, R)
        parts["gaze"].set_target(target)
        parts["gaze"].K *= k / HUMANOID["k_gaze"]  # bandwidths² k (1/s²)
        parts["torso"].K *= k / HUMANOID["k_upright"]
        tau = ctl.compute(q, v)
        assert not ctl.saturated
        accs.append(acc(q, v, tau))
    for a in accs[1:]:
        assert np.abs(a["hands"] - accs[0]["hands"]).max() < 1e-9 * (1 + np.abs(accs[0]["hands"]).max())
        assert np.abs(a["posture"] - accs[0]["posture"]).max() > 0.5


def test_hands_converge_in_closed_loop(model):
    plant = Plant(hm.humanoid_scene(tuple(hm.BOX_START)))
    port = plant.port(model)
    plant.reset("home")
    ctl, parts = humanoid_controller(model)
    goals = []
    for task, site, dx in ((parts["left"], hm.LEFT_HAND, [0.05, -0.08, -0.06]),
                           (parts["right"], hm.RIGHT_HAND, [0.04, 0.08, 0.05])):
        x, R = model.frame_pose(HOME, site)
        goals.append((site, x + dx, R @ pin.exp3(np.array([0.0, 0.0, 0.2]))))
        task.set_target(*goals[-1][1:])
    target = np.array([0.6, 0.1, 1.2])
    parts["gaze"].set_target(point=target)
    for _ in range(1500):
        tau = ctl.compute(port.q(), port.v())
        assert not ctl.saturated
        port.apply(tau)
        plant.step()
        assert plant.data.ncon == 0
    q = port.q()
    for site, x_d, R_d in goals:
        x, R = model.frame_pose(q, site)
        assert np.linalg.norm(x - x_d) < 1e-3
        assert np.linalg.norm(pin.log3(R @ R_d.T)) < 2e-3
    gaze = Gaze(model, target=target)
    assert gaze.angle(model.create_data().update(q)) < 2e-3
    assert UprightTorso(model).tilt(model.create_data().update(q)) < 2e-3


# ------------------------------------------------------------------------------- scenario, bench
def test_scenario_runs_and_is_deterministic(tmp_path):
    from opspace.scenarios import RunConfig

    logs, metrics = [], []
    for k, duration in enumerate((0.5, 0.3)):  # same seed: the shorter log is the longer's start
        cfg = RunConfig(out=tmp_path / f"run{k}", seed=3, duration=duration, progress=False,
                        video=False, report=k == 0)
        metrics.append(scen.run(cfg))
        logs.append(dict(np.load(tmp_path / f"run{k}" / "log.npz")))
    n = len(logs[1]["time"])
    assert n == 300
    for key in ("time", "qpos", "qvel", "ctrl", "mocap_pos", "left_err", "gaze_err"):
        np.testing.assert_array_equal(logs[0][key][:n], logs[1][key])
    np.testing.assert_array_equal(logs[0]["dc_residual"][:2], logs[1]["dc_residual"])
    m = metrics[0]
    assert m["saturated_steps"] == 0 and m["self_contact_steps"] == 0
    assert m["dc_samples"] == 2 and m["dc_saturated_samples"] == 0 and m["dc_constrained_samples"] == 0
    for k in (1, 2, 3):
        assert m[f"dc_residual_level{k}_max"] < 1e-8
    for k in (2, 3, 4):
        assert m[f"dc_effect_level{k}_min"] > 0.5
    assert m["hands_max_err_m"] < 2e-3
    assert (tmp_path / "run0" / "consistency.png").is_file()
    # the channels derived after the loop, against the hands' poses at the logged joint positions
    log, model = logs[0], robots.humanoid24()
    qadr = Plant(hm.humanoid_scene(tuple(hm.BOX_START))).port(model).qadr
    for i in (0, 137, len(log["time"]) - 1):
        for side, frame in (("left", hm.LEFT_HAND), ("right", hm.RIGHT_HAND)):
            x, _ = model.frame_pose(log["qpos"][i, qadr], frame)
            np.testing.assert_allclose(log[f"{side}_pos"][i], x, atol=1e-12)
            assert log[f"{side}_err"][i] == pytest.approx(
                np.linalg.norm(x - log[f"{side}_target"][i]), abs=1e-12)
    for key in ("realtime_factor", "duration_s", "posture_cost_mean_J",
                "self_collision_min_distance_m"):
        assert key in m


def test_fast_setters_equal_the_checked_ones_and_the_plan_is_checked(model):
    """``assign_target`` (pose, position) / ``assign_point`` (unchecked, for plans checked once)
    give the same command terms as ``set_target``; the plan check rejects non-finite entries and
    non-rotations."""
    from opspace.errors import StateError
    from opspace.tasks import PoseTask, PositionTask

    rng = np.random.default_rng(5)
    data = model.create_data().update(random_q(model, rng), rng.uniform(-1, 1, model.nv))
    plan = scen.BoxPlan([model.frame_pose(HOME, f) for f in (hm.LEFT_HAND, hm.RIGHT_HAND)])
    t = np.array([0.7, 3.1])
    (x, xd, xdd, R, w, wd), _ = plan.hands(t)
    g_p, g_v = plan.gaze_target(t)
    checked, fast = PoseTask(hm.LEFT_HAND), PoseTask(hm.LEFT_HAND)
    checked.set_target(x[1], R[1], xd[1], w[1], xdd[1], wd[1])
    fast.assign_target(x[1], R[1], xd[1], w[1], xdd[1], wd[1])
    pos_checked, pos_fast = PositionTask(hm.LEFT_HAND), PositionTask(hm.LEFT_HAND)
    pos_checked.set_target(x[1], xd[1], xdd[1])
    pos_fast.assign_target(x[1], xd[1], xdd[1])
    gaze_checked, gaze_fast = PointingTask(hm.HEAD), PointingTask(hm.HEAD)
    gaze_checked.set_target(point=g_p[1], velocity=g_v[1])
    gaze_fast.assign_point(g_p[1], g_v[1])
    for a, b in ((checked, fast), (pos_checked, pos_fast), (gaze_checked, gaze_fast)):
        for u, v in zip(a.compute(data), b.compute(data), strict=True):
            np.testing.assert_array_equal(u, v)
    c, _, _, Rb, _, _ = plan.box(t)
    hands = plan.hands(t)
    scen._check_plan(hands, g_p, g_v, c, Rb)  # the scenario's own plan passes
    bad_v = g_v.copy()
    bad_v[0, 1] = np.nan
    with pytest.raises(StateError):
        scen._check_plan(hands, g_p, bad_v, c, Rb)
    bad_R = Rb.copy()
    bad_R[1] *= 1.01
    with pytest.raises(StateError):
        scen._check_plan(hands, g_p, g_v, c, bad_R)


def test_bench_measures_cycle_and_floor():
    from opspace.bench.humanoid import suite

    res = suite(number=20, repeat=2)
    assert res["dof"] == 24 and res["levels"] == 4 and res["self_collision_active_pairs"] > 0
    assert all(res[k] > 0 for k in ("floor", "cycle", "cycle_reference", "plant_step", "loop"))
    assert res["ratio_cycle_to_floor"] == pytest.approx(res["cycle"] / res["floor"])
    assert res["ratio_reference_to_floor"] == pytest.approx(res["cycle_reference"] / res["floor"])


def test_scenario_paper_hierarchy_runs(tmp_path):
    from opspace.scenarios import RunConfig

    cfg = RunConfig(out=tmp_path, duration=0.2, progress=False, video=False,
                    options={"hierarchy": "paper"})
    m = scen.run(cfg)
    assert m["hierarchy"] == "paper" and m["saturated_steps"] == 0
    assert (tmp_path / "scene.xml").is_file() and "dc_samples" not in m
    with pytest.raises(ConfigError):
        humanoid_controller(robots.humanoid24(), "flat")


def test_self_collision_avoidance_keeps_the_forearms_apart_in_the_plant(model):
    """A nominal posture with the forearms crossed (7.6 cm interpenetration): without the
    self-collision potential they collide in MuJoCo, with it they stay apart."""
    from opspace import WholeBodyController
    from opspace.behaviors import JointLimitAvoidance, NominalPosture
    from opspace.tasks import PostureTask

    crossed = HOME.copy()
    for j, val in (("shoulder_roll", -0.3), ("shoulder_pitch", -0.9), ("elbow", -1.2),
                   ("shoulder_yaw", -0.5)):
        mirror = -1.0 if j in ("shoulder_roll", "shoulder_yaw") else 1.0
        crossed[model.dof_index(f"l_{j}")], crossed[model.dof_index(f"r_{j}")] = val, mirror * val
    sca = SelfCollisionAvoidance(model, d0=0.05, k=400.0)
    data = model.create_data()
    assert sca.min_distance(data.update(crossed)) < -0.05
    result = {}
    for with_sca in (False, True):
        behaviours = [NominalPosture(model, crossed, k=25.0), JointLimitAvoidance(model)]
        ctl = WholeBodyController(model, [PostureTask(behaviours + [sca] * with_sca, kv=10.0)])
        plant = Plant(hm.humanoid_scene(tuple(hm.BOX_START)))
        port = plant.port(model)
        plant.reset("home")
        dmin, contacts = np.inf, 0
        for i in range(1200):
            port.apply(ctl.compute(port.q(), port.v()))
            assert not ctl.saturated
            plant.step()
            contacts = max(contacts, plant.data.ncon)
            if i % 10 == 0:
                dmin = min(dmin, sca.min_distance(data.update(port.q())))
        result[with_sca] = (dmin, contacts)
    assert result[False][0] < 0 and result[False][1] > 0  # they touch without the potential
    assert result[True][0] > 0.005 and result[True][1] == 0  # and stay apart with it


def test_box_plan_derivatives_are_the_time_derivatives(model):
    """The vectorised plan: ẋ, ẍ of both hands and the gaze target are the central finite
    differences of x, ẋ, and ω is the rate of R (log(R(t+h) R(t−h)ᵀ) / 2h), in every phase."""
    plan = scen.BoxPlan([model.frame_pose(HOME, f) for f in (hm.LEFT_HAND, hm.RIGHT_HAND)])
    t = np.array([0.7, 1.9, 3.1, 5.5, 7.7, 8.6])  # approach, pre-grasp → grasp, carrying
    h = 1e-5
    now, plus, minus = plan.hands(t), plan.hands(t + h), plan.hands(t - h)
    for (_, xd, xdd, R, w, _wd), p, m in zip(now, plus, minus, strict=True):
        np.testing.assert_allclose((p[0] - m[0]) / (2 * h), xd, atol=1e-7)
        np.testing.assert_allclose((p[1] - m[1]) / (2 * h), xdd, atol=1e-5)
        rate = [pin.log3(Rp @ Rm.T) / (2 * h) for Rp, Rm in zip(p[3], m[3], strict=True)]
        np.testing.assert_allclose(rate, w, atol=1e-6)
        np.testing.assert_allclose(np.einsum("tji,tjk->tik", R, R), np.broadcast_to(
            np.eye(3), R.shape), atol=1e-12)
    g, gp, gm = plan.gaze_target(t), plan.gaze_target(t + h), plan.gaze_target(t - h)
    np.testing.assert_allclose((gp[0] - gm[0]) / (2 * h), g[1], atol=1e-7)
