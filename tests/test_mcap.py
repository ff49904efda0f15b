"""log.mcap: written by every run, read back with the ``mcap`` reader and checked against the
run's log.npz (channels, schemas, message counts, log times, values), and replayable."""

from __future__ import annotations

import json
import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from opspace import scenarios  # noqa: E402
from opspace.errors import ConfigError, StateError  # noqa: E402
from opspace.report import Replayer, load_run  # noqa: E402
from opspace.report.mcap import decoded_messages, read_state, write_mcap  # noqa: E402
from opspace.report.video import load_log, load_model  # noqa: E402

DURATION = 0.25  # s of the reach scenario: 250 logged steps at 1 kHz


@pytest.fixture(scope="module")
def reach_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reach")
    scenarios.run("reach", scenarios.RunConfig(out=out, duration=DURATION, progress=False,
                                               report=False))
    written = (out / "log.mcap").read_bytes()  # by the run (finish_run)
    # the same bytes again from the run folder's log.npz: log.mcap holds what log.npz holds
    assert write_mcap(out, load_log(out), load_model(out)).read_bytes() == written
    events = [{"time_s": 0.05, "kind": "stop", "message": "a person is close"},
              {"time_s": 0.1234, "kind": "replan", "message": "tunnel broken: replanned"}]
    (out / "events.json").write_text(json.dumps(events))
    write_mcap(out, load_log(out), load_model(out))
    return out


def _summary(path):
    with open(path, "rb") as f:
        return make_reader(f).get_summary()


def _log_times(path, topic):
    with open(path, "rb") as f:
        return [m.log_time for _, _, m in make_reader(f).iter_messages(topics=[topic])]


def test_run_folder_holds_mcap_with_foxglove_schemas(reach_run):
    s = _summary(reach_run / "log.mcap")
    topics = {c.topic: c for c in s.channels.values()}
    schema_of = {t: s.schemas[c.schema_id] for t, c in topics.items()}
    want = {"/joint_states": "foxglove.JointStates", "/tf": "foxglove.FrameTransforms",
            "/scene/robots": "foxglove.SceneUpdate", "/scene/obstacles": "foxglove.SceneUpdate",
            "/scene/targets": "foxglove.SceneUpdate"}
    for topic, name in want.items():
        assert schema_of[topic].name == name and schema_of[topic].encoding == "protobuf"
        assert topics[topic].message_encoding == "protobuf"
    assert topics["/signals"].message_encoding == "json"
    assert schema_of["/signals"].encoding == "jsonschema"


def test_counts_times_and_values_match_log_npz(reach_run):
    """Message counts and log times of every topic, and the values, against log.npz."""
    path = reach_run / "log.mcap"
    with np.load(reach_run / "log.npz") as z:
        log = {k: z[k] for k in z.files}
    T = len(log["time"])
    assert T == round(DURATION * 1000)
    stamps = [int(round(t * 1e9)) for t in log["time"]]
    counts = _summary(path).statistics.channel_message_counts
    by_topic = {c.topic: counts[c.id] for c in _summary(path).channels.values()}
    assert by_topic["/joint_states"] == T and by_topic["/signals"] == T
    assert _log_times(path, "/joint_states") == stamps
    assert _log_times(path, "/signals") == stamps
    # geometry at 100 Hz: every 10th step of the 1 kHz log
    assert _log_times(path, "/tf") == stamps[::10]
    assert _log_times(path, "/scene/targets") == stamps[::10]
    assert by_topic["/scene/robots"] == 1

    model = mujoco.MjModel.from_xml_path(str(reach_run / "scene.xml"))
    d = mujoco.MjData(model)
    jnt = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j): j for j in range(model.njnt)}
    body = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b): b for b in range(model.nbody)}
    n_js = n_sig = n_tf = 0
    for topic, t, m in decoded_messages(path, ["/joint_states", "/signals", "/tf"]):
        i = stamps.index(t)
        if topic == "/joint_states":
            for js in m.joints:
                j = jnt[js.name]
                assert js.position == log["qpos"][i, model.jnt_qposadr[j]]
                assert js.velocity == log["qvel"][i, model.jnt_dofadr[j]]
            n_js += 1
        elif topic == "/signals":
            assert m["ee_err"] == log["ee_err"][i]
            np.testing.assert_array_equal(m["ee_target"], log["ee_target"][i])
            np.testing.assert_array_equal(m["tau"], log["tau"][i])
            n_sig += 1
        else:  # body poses: MuJoCo's forward kinematics of the logged qpos
            d.qpos[:] = log["qpos"][i]
            mujoco.mj_kinematics(model, d)
            for x in m.transforms:
                if x.child_frame_id in body:
                    b = body[x.child_frame_id]
                    np.testing.assert_allclose(
                        [x.translation.x, x.translation.y, x.translation.z], d.xpos[b],
                        atol=1e-12)
            n_tf += 1
    assert (n_js, n_sig, n_tf) == (T, T, len(stamps[::10]))


def test_events_are_logs_at_their_times(reach_run):
    path = reach_run / "log.mcap"
    ev = list(decoded_messages(path, ["/events"]))
    assert [t for _, t, _ in ev] == [50_000_000, 123_400_000]
    assert [m.name for _, _, m in ev] == ["stop", "replan"]
    assert ev[1][2].message == "tunnel broken: replanned"


def test_strip_and_obstacles_as_scene_entities(tmp_path):
    """A scene with a mocap person and a logged strip: entities with their geometry."""
    xml = """<mujoco><worldbody>
      <body name="arm"><joint name="slide" type="slide" axis="1 0 0"/>
        <geom type="box" size="0.1 0.2 0.3"/></body>
      <body name="person1" mocap="true" pos="1 0 0.875">
        <geom type="capsule" size="0.2 0.675" rgba="0.9 0.75 0.6 0.8"/></body>
    </worldbody></mujoco>"""
    (tmp_path / "scene.xml").write_text(xml)
    model = mujoco.MjModel.from_xml_string(xml)
    T = 40
    log = {"time": np.arange(T) * 0.001, "qpos": np.linspace(0, 1, T)[:, None],
           "qvel": np.ones((T, 1)), "ctrl": np.zeros((T, 0)),
           "mocap_pos": np.tile([1.0, 0.0, 0.875], (T, 1, 1)) + np.arange(T)[:, None, None] * 0.01,
           "mocap_quat": np.tile([1.0, 0, 0, 0], (T, 1, 1)),
           "strip_xy_0": np.array([[0.0, 0.0], [0.5, 0.1], [1.0, 0.0]]),
           "plan_xy": np.array([[0.0, 0.0], [1.0, 0.0]]),
           "clearance": np.where(np.arange(T) < 5, np.nan, 0.3)}
    path = write_mcap(tmp_path, log, model)
    msgs = {topic: m for topic, _, m in decoded_messages(path, ["/scene/obstacles", "/scene/strip",
                                                                "/scene/robots"])}
    (person,) = msgs["/scene/obstacles"].entities
    assert person.frame_id == "person1" and person.frame_locked
    assert {kv.key: kv.value for kv in person.metadata} == {"kind": "person"}
    assert len(person.cylinders) == 1 and len(person.spheres) == 2  # capsule = cylinder + caps
    assert person.cylinders[0].size.z == pytest.approx(2 * 0.675)
    (arm,) = msgs["/scene/robots"].entities
    assert [arm.cubes[0].size.x, arm.cubes[0].size.y, arm.cubes[0].size.z] == pytest.approx(
        [0.2, 0.4, 0.6])
    strip = {e.id: e for e in msgs["/scene/strip"].entities}
    assert [(p.x, p.y) for p in strip["strip_xy_0"].lines[0].points] == [(0, 0), (0.5, 0.1),
                                                                         (1.0, 0.0)]
    sig = [m for _, _, m in decoded_messages(path, ["/signals"])]
    assert sig[0]["clearance"] is None and sig[-1]["clearance"] == 0.3  # NaN → null
    # the mocap person is read back from /tf (10 ms rate, held in between)
    st = read_state(path, model)
    np.testing.assert_array_equal(st["qpos"], log["qpos"])
    np.testing.assert_array_equal(st["mocap_pos"][::10], log["mocap_pos"][::10])
    np.testing.assert_array_equal(st["mocap_pos"][15], log["mocap_pos"][10])


def test_protective_hull_at_the_robot_and_along_the_strip(tmp_path):
    """The hull's spheres: locked to their body's frame (local centres, diameters 2 r), and at
    each configuration of a logged strip, where a rotation about z by the configuration's angle
    puts them (``p = x_b + R_z(θ) c``, computed here by hand)."""
    xml = """<mujoco><worldbody>
      <body name="link" pos="0.5 0 0.1"><joint name="yaw" type="hinge" axis="0 0 1"/>
        <geom type="box" size="0.3 0.05 0.05" pos="0.3 0 0"/></body>
    </worldbody></mujoco>"""
    (tmp_path / "scene.xml").write_text(xml)
    model = mujoco.MjModel.from_xml_string(xml)
    T, link = 10, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "link")
    centres, radii = np.array([[0.1, 0.0, 0.0], [0.5, 0.0, 0.02]]), np.array([0.07, 0.09])
    thetas = np.array([0.0, np.pi / 2, np.pi])
    log = {"time": np.arange(T) * 0.001, "qpos": np.zeros((T, 1)), "qvel": np.zeros((T, 1)),
           "ctrl": np.zeros((T, 0)), "hull_body": np.array([link, link]),
           "hull_centres": centres, "hull_radii": radii, "strip_qpos_adr": np.array([0]),
           "strip_q_0": thetas[:, None], "strip_xy_0": np.zeros((3, 2))}
    path = write_mcap(tmp_path, log, model)
    msgs = {t: m for t, _, m in decoded_messages(path, ["/scene/hull", "/scene/strip"])}
    (locked,) = msgs["/scene/hull"].entities
    assert locked.frame_id == "link" and locked.frame_locked
    got = [(s.pose.position.x, s.pose.position.y, s.pose.position.z, s.size.x)
           for s in locked.spheres]
    np.testing.assert_allclose(got, np.c_[centres, 2 * radii])
    strip = {e.id: e for e in msgs["/scene/strip"].entities}
    spheres = strip["strip_hull_0"].spheres
    assert len(spheres) == len(thetas) * len(radii)
    want = []
    for th in thetas:
        R = np.array([[np.cos(th), -np.sin(th), 0], [np.sin(th), np.cos(th), 0], [0, 0, 1]])
        want += [np.array([0.5, 0.0, 0.1]) + R @ c for c in centres]
    np.testing.assert_allclose([(s.pose.position.x, s.pose.position.y, s.pose.position.z)
                                for s in spheres], want, atol=1e-12)


def test_replay_renders_the_same_frames_from_mcap_and_npz(reach_run):
    a, b = load_run(reach_run, source="npz"), load_run(reach_run, source="mcap")
    np.testing.assert_allclose(b.time, a.time, rtol=0, atol=0.5e-9)  # MCAP times are integer ns
    np.testing.assert_array_equal(a.qpos, b.qpos)
    with Replayer(a, 96, 72) as ra, Replayer(b, 96, 72) as rb:
        for k in (0, 120, len(a.time) - 1):
            np.testing.assert_array_equal(ra.frame(k), rb.frame(k))
    with pytest.raises(ConfigError, match="source"):
        load_run(reach_run, source="csv")


def test_bad_inputs(tmp_path, reach_run):
    with pytest.raises(ConfigError):
        read_state(tmp_path / "log.mcap", mujoco.MjModel.from_xml_path(
            str(reach_run / "scene.xml")))
    other = mujoco.MjModel.from_xml_string("<mujoco><worldbody><body><joint/><geom size='1'/>"
                                           "</body><body><joint/><geom size='1'/></body>"
                                           "</worldbody></mujoco>")
    with pytest.raises(StateError, match="qpos"):
        write_mcap(tmp_path, {"time": np.zeros(3), "qpos": np.zeros((3, 1))}, other)
