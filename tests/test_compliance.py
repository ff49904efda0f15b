"""Plant side of compliant tasks (opspace.compliance): tools in the controller's model, contact
friction, coverage, the door's latch, and the three scenarios (vacuum, iron, door) end to end."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from opspace import scenarios
from opspace.compliance import scenes
from opspace.compliance.behaviors import SurfacePath, _ramp_profile
from opspace.compliance.contact import SurfaceFriction
from opspace.compliance.coverage import CoverageGrid, boustrophedon
from opspace.compliance.tools import GRIPPER, IRON, VACUUM, robot_with_tool
from opspace.errors import ConfigError
from opspace.sim import Plant


@pytest.mark.parametrize("robot,tool", [("platform", VACUUM), ("platform", IRON),
                                        ("platform", GRIPPER), ("puma", IRON)])
def test_tool_is_in_the_controllers_model_exactly(robot, tool):
    """Pinocchio's model of robot + tool = MuJoCo's (A, b + g, tip pose), also with a mount."""
    mount = (0.3, -0.2, 0.52) if robot == "puma" else None
    model = robot_with_tool(robot, tool, mount=mount)
    mj = mujoco.MjModel.from_xml_path(str(model.mjcf_path))
    d = mujoco.MjData(mj)
    rng = np.random.default_rng(1)
    q, v = rng.normal(0, 0.6, model.nq), rng.normal(0, 0.5, model.nv)
    d.qpos[:], d.qvel[:] = q, v
    mujoco.mj_forward(mj, d)
    M = np.zeros((mj.nv, mj.nv))
    mujoco.mj_fullM(mj, d, M)
    np.testing.assert_allclose(model.mass_matrix(q), M, atol=1e-8)
    np.testing.assert_allclose(model.bias(q, v), d.qfrc_bias, atol=1e-8)
    p, R = model.frame_pose(q, tool.tip_site)
    np.testing.assert_allclose(p, d.site(tool.tip_site).xpos, atol=1e-9)
    np.testing.assert_allclose(R, d.site(tool.tip_site).xmat.reshape(3, 3), atol=1e-9)


def test_sensor_sees_the_tool_weight_with_the_documented_sign():
    sc = scenes.table_scene(IRON)
    plant = Plant(sc.path)
    port = plant.port(sc.model)
    plant.reset("home")
    plant.data.qvel[:] = 0
    port.apply(sc.model.gravity(port.q()))  # hold still: gravity compensation incl. the tool
    plant.step()
    R_s = plant.data.site("ft_site").xmat.reshape(3, 3)
    np.testing.assert_allclose(port.sensor("ft_force"), R_s.T @ [0, 0, IRON.mass * 9.81],
                               atol=1e-3)


def test_plant_friction_opposes_sliding_and_keeps_the_normal_force_smooth():
    """A pressed, sliding tool: friction ≈ μ f_n against the motion, normal force steady (the
    reason the plant adds friction itself: see opspace.compliance.contact)."""
    xml = """<mujoco><option timestep="0.001"/><worldbody>
      <geom name="table" type="box" size="0.5 0.5 0.02" pos="0 0 0.78" contype="0" conaffinity="0"/>
      <body name="tool" pos="0 0 0.826"><joint type="slide" axis="1 0 0"/><joint type="slide" axis="0 1 0"/>
        <joint type="slide" axis="0 0 1"/><inertial pos="0 0 0" mass="1.3" diaginertia="1 1 1"/>
        <geom name="sole" type="box" size="0.06 0.11 0.025" contype="0" conaffinity="0"/></body>
      </worldbody><contact><pair geom1="table" geom2="sole" condim="1" solref="0.004 1"
      solimp="0.5 0.9 0.002"/></contact></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    fr = SurfaceFriction(m, "tool", ["sole"], ["table"], mu=0.3)
    fn, ff = [], []
    for i in range(1500):
        d.qfrc_applied[:] = [0.0, 2000 * (0.05 * (i > 500) - d.qvel[1]), -30.0]
        fr.apply(d)
        mujoco.mj_step(m, d)
        fn.append(fr.set.normal_force(d))
        ff.append(fr.last_force.copy())
    fn, ff = np.array(fn[1000:]), np.array(ff[1000:])
    assert fn.std() < 0.01 * fn.mean() and fn.mean() == pytest.approx(30 + 1.3 * 9.81, rel=0.01)
    assert ff[:, 1].mean() == pytest.approx(-0.3 * fn.mean(), rel=0.05)  # opposes +y sliding
    with pytest.raises(ConfigError):
        SurfaceFriction(m, "tool", ["sole"], ["table"], mu=-1.0)


def test_coverage_of_a_boustrophedon_is_complete_and_of_half_of_it_about_half():
    area = (0.0, 0.0, 2.0, 1.5)
    pts = boustrophedon(area, 0.32, 0.10)
    assert len(pts) % 2 == 0 and pts[:, 1].min() == pytest.approx(0.16)
    path = SurfacePath(pts, speed=0.3, t_acc=0.5)
    t = np.arange(0.0, path.duration, 0.01)
    xy = np.array([path.sample(tt)[0] for tt in t])
    full = CoverageGrid(area, 0.01)
    full.mark_path(xy, np.zeros(len(t)), 0.05, 0.16)
    assert full.coverage == pytest.approx(1.0)
    half = CoverageGrid(area, 0.01)
    half.mark_path(xy, np.zeros(len(t)), 0.05, 0.16, active=xy[:, 1] < 0.75)
    assert 0.45 < half.coverage < 0.6
    s, sv, _ = _ramp_profile(1.0, 0.3, 0.5, 1e9)
    assert s == pytest.approx(1.0) and sv == 0.0


def test_the_latch_holds_until_the_lever_is_turned():
    sc = scenes.door_scene()
    m = mujoco.MjModel.from_xml_path(str(sc.path))
    d = mujoco.MjData(m)
    mujoco.mj_resetDataKeyframe(m, d, m.key("home").id)
    hinge, lever = m.joint("door_hinge").dofadr[0], m.joint("door_lever_hinge").dofadr[0]
    for _ in range(800):  # pull the door with 10 N·m, lever untouched
        d.qfrc_applied[:] = 0
        d.qfrc_applied[hinge] = 10.0
        mujoco.mj_step(m, d)
    assert d.qpos[m.joint("door_hinge").qposadr[0]] < 0.02  # latched
    for _ in range(1200):  # and now with the lever pressed down
        d.qfrc_applied[hinge], d.qfrc_applied[lever] = 10.0, 1.0
        mujoco.mj_step(m, d)
    assert d.qpos[m.joint("door_hinge").qposadr[0]] > 0.3  # unlatched and opening
    door = sc.info["door"]
    np.testing.assert_allclose(door.grasp_point(0.0), d.site("door_grasp").xpos * 0 +
                               sc.info["grasp_point"], atol=1e-12)


# ------------------------------------------------------------------------------ scenarios
def _cfg(tmp_path, duration, seed=0):
    return scenarios.RunConfig(out=tmp_path, duration=duration, progress=False, video=False,
                               seed=seed)


@pytest.mark.once  # a whole scenario run (the backends agree step by step: test_force, test_strips_kernel)
def test_door_scenario_opens_the_door(tmp_path):
    m = scenarios.run("door", _cfg(tmp_path, 13.5))
    assert m["door_angle_deg"] >= 80.0 and m["door_opened"]
    assert m["time_to_80deg_s"] < 13.5
    assert m["interaction_force_peak_n"] < 40.0
    assert abs(m["door_radius_est_m"] - m["door_radius_true_m"]) < 0.05
    assert m["base_travel_m"] > 0.5  # the base repositioned itself (posture behaviour only)
    assert (tmp_path / "door_angle.png").is_file() and (tmp_path / "report.html").is_file()


@pytest.mark.once  # a whole scenario run (the backends agree step by step: test_force, test_strips_kernel)
def test_vacuum_and_iron_runs_write_metrics_and_are_deterministic(tmp_path):
    a = scenarios.run("vacuum", _cfg(tmp_path / "a", 4.0))
    for k in ("coverage", "normal_force_rms_err_n", "normal_force_peak_n", "duration_s",
              "realtime_factor"):
        assert k in a and a[k] is not None
    assert a["normal_force_rms_err_n"] < 1.0 and 0.0 < a["coverage"] < 0.3
    assert (tmp_path / "a" / "coverage_map.png").is_file()
    scenarios.run("vacuum", _cfg(tmp_path / "b", 4.0))
    la, lb = np.load(tmp_path / "a" / "log.npz"), np.load(tmp_path / "b" / "log.npz")
    for k in la.files:  # same seed → same log
        np.testing.assert_array_equal(la[k], lb[k])
    i = scenarios.run("iron", _cfg(tmp_path / "i", 3.5))
    for k in ("normal_force_rms_err_n", "normal_force_peak_n", "stroke_path_rms_m",
              "normal_force_rms_err_n_locked", "stroke_path_rms_m_locked"):
        assert k in i and i[k] is not None and math.isfinite(i[k])
    assert (tmp_path / "i" / "locked" / "log.npz").is_file()
