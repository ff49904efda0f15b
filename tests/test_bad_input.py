"""Bad input gets a typed error (opspace.errors) naming what was wrong — never a traceback of an
untyped exception, never a silent NaN — and a controller whose targets were never set holds still.

CLI cases run ``opspace.cli.main`` in-process and expect exit 2 with one line on stderr, before
anything is simulated; API cases run on both backends where the backend matters.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from opspace import WholeBodyController, backend, cli, operational_space, robots, scenarios
from opspace._validate import Num, OneOf, number, options
from opspace.behaviors import JointLimitAvoidance, NominalPosture
from opspace.errors import ConfigError, ModelLoadError, OpspaceError, StateError
from opspace.model import RobotModel
from opspace.tasks import PoseTask, PositionTask, PostureTask

BACKENDS = ["reference"] + (["compiled"] if backend.available() else [])
ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------ the validation helper
@given(st.floats(allow_nan=True, allow_infinity=True), st.floats(-10, 10), st.floats(0, 10))
@settings(max_examples=200, deadline=None)
def test_number_accepts_exactly_the_finite_values_in_range(x, lo, width):
    hi = lo + width
    ok = math.isfinite(x) and lo <= x <= hi
    if ok:
        assert number(x, "p", lo, hi) == x
    else:
        with pytest.raises(ConfigError, match=r"^p must be a number"):
            number(x, "p", lo, hi)


@pytest.mark.parametrize("text", ["abc", "", " ", "1e", "nan", "inf", "-inf", "0x10"])
def test_number_rejects_strings_that_are_not_finite_numbers(text):
    with pytest.raises(ConfigError, match="speed"):
        number(text, "speed", 0.0, 5.0)


def test_number_open_bounds_and_integers():
    with pytest.raises(ConfigError, match="0.0 < x"):
        number(0.0, "a", 0.0, lo_open=True)
    assert number("3", "jobs", 1, 8, integer=True) == 3
    for bad in ("2.5", 2.5, True, "nan"):
        with pytest.raises(ConfigError, match="an integer"):
            number(bad, "jobs", 1, 8, integer=True)


def test_options_rejects_unknown_keys_and_bad_values():
    schema = {"speed": Num(0.0, 5.0, lo_open=True), "method": OneOf("a", "b"), "name": str}
    assert options({"speed": "0.5", "method": "a", "name": "x"}, schema, "s") == \
        {"speed": 0.5, "method": "a", "name": "x"}
    with pytest.raises(ConfigError, match=r"unknown option\(s\) foo; known: method, name, speed"):
        options({"foo": "1"}, schema, "s")
    with pytest.raises(ConfigError, match="option method must be one of a, b"):
        options({"method": "c"}, schema, "s")


# ------------------------------------------------------------------------ the command line
def _cli_fails(capsys, argv, *words):
    """``opspace ARGV`` exits 2 with one line on stderr naming ``words``, no traceback."""
    rc = cli.main(argv)
    err = capsys.readouterr().err
    assert rc == 2, (argv, err)
    lines = err.strip().splitlines()
    assert len(lines) == 1, (argv, err)
    assert "Traceback" not in err
    for w in words:
        assert w in lines[0], (argv, lines[0], w)
    return lines[0]


def _never_simulate(monkeypatch):
    """Any scenario run or session started by a CLI case is a failure (errors come first)."""
    def boom(*a, **k):
        raise AssertionError("a scenario ran before its options were checked")
    for name in scenarios.names():
        mod = scenarios.get(name)
        monkeypatch.setattr(mod, "run", boom)
        monkeypatch.setattr(mod, "session", boom)


@pytest.mark.parametrize("value,word", [("-1", "--duration"), ("nan", "--duration"),
                                        ("0", "--duration"), ("inf", "--duration"),
                                        ("abc", "--duration")])
@pytest.mark.parametrize("command", [["run", "reach"], ["eval", "avoid"], ["view", "reach"]])
def test_cli_duration(capsys, monkeypatch, command, value, word):
    _never_simulate(monkeypatch)
    _cli_fails(capsys, [*command, "--duration", value], word, "0.0 < x")


@pytest.mark.parametrize("value", ["-5", "1.5", "abc", str(2**32)])
@pytest.mark.parametrize("command", [["run", "avoid"], ["run", "vacuum"], ["demo"],
                                     ["eval", "avoid"], ["view", "reach"]])
def test_cli_seed(capsys, monkeypatch, command, value):
    _never_simulate(monkeypatch)
    _cli_fails(capsys, [*command, "--seed", value], "--seed", "0 ≤ x")


@pytest.mark.parametrize("argv,words", [
    (["eval", "avoid", "--trials", "0"], ["--trials", "1 ≤ x"]),
    (["eval", "avoid", "--workers", "-1"], ["--workers"]),
    (["view", "reach", "--port", "70000"], ["--port", "65535"]),
    (["run", "nosuch"], ["unknown scenario"]),
    (["demo", "nosuch"], ["unknown scenario"]),
    (["run", "door", "--bus", "zenoh"], ["bus", "known: none"]),
    (["run", "reach", "-o", "robot=kinova"], ["robot", "panda"]),
])
def test_cli_other_arguments(capsys, monkeypatch, argv, words):
    _never_simulate(monkeypatch)
    _cli_fails(capsys, argv, *words)


#: per scenario: (option, bad value, words the message must hold)
BAD_OPTIONS = {
    "avoid": [("speed2", "abc", "0.0 < x ≤ 5.0"), ("speed2", "0", "0.0 < x"),
              ("angle", "nan", "angle"), ("crossing_x", "inf", "crossing_x"),
              ("t_cross", "-1", "t_cross"), ("method", "magic", "strip, plan, potential"),
              ("task", "dance", "transport, manipulation")],
    "avoid-person": [("speed", "0", "0.0 < x"), ("speed", "-0.8", "speed"),
                     ("crossing_x", "nan", "crossing_x"), ("t_cross", "abc", "t_cross"),
                     ("method", "x", "method")],
    "avoid-many": [("method", "x", "method")],
    "iron": [("surface", "glass", "cloth, board")],
    "humanoid": [("hierarchy", "flat", "levels, paper")],
    **{s: [("jobs", "nan", "jobs"), ("jobs", "0", "1 ≤ x"), ("jobs", "1.5", "an integer"),
           ("loss", "1", "x < 1.0"), ("loss", "-0.1", "loss"), ("rate", "0", "rate"),
           ("latency", "-1", "latency"), ("jitter", "nan", "jitter"), ("squeeze", "nan", "squeeze"),
           ("mass", "0", "mass"), ("bus", "carrier-pigeon", "inprocess, zenoh")]
       for s in ("carry", "carry-3", "guided")},
}


def _bad_option_cases():
    for name in scenarios.names():
        yield name, "foo", "1", "unknown option"  # every scenario rejects unknown keys
        for key, value, word in BAD_OPTIONS.get(name, []):
            yield name, key, value, word


@pytest.mark.parametrize("name,key,value,word", list(_bad_option_cases()))
def test_cli_scenario_options(capsys, monkeypatch, name, key, value, word):
    _never_simulate(monkeypatch)
    line = _cli_fails(capsys, ["run", name, "-o", f"{key}={value}"], key, word)
    assert line.startswith("opspace: error: ConfigError")


def test_every_scenario_declares_its_options():
    for name in scenarios.names():
        schema = scenarios.get(name).OPTIONS
        assert isinstance(schema, dict)
        for key in BAD_OPTIONS.get(name, []):
            assert key[0] in schema, (name, key)


@pytest.mark.parametrize("opt", ["foo", "=1", ""])
@pytest.mark.parametrize("command", [["run", "carry"], ["view", "avoid"]])
def test_cli_option_without_equals(capsys, monkeypatch, command, opt):
    _never_simulate(monkeypatch)
    _cli_fails(capsys, [*command, "-o", opt], "KEY=VALUE")


@pytest.mark.parametrize("name", ["reach", "avoid", "avoid-person", "avoid-many"])
def test_cli_view_checks_options_before_starting(capsys, monkeypatch, name):
    import opspace.viewer

    monkeypatch.setattr(opspace.viewer, "main", lambda args: pytest.fail("viewer started"))
    _cli_fails(capsys, ["view", name, "-o", "foo=1"], "unknown option", "foo")


def test_cli_out_under_a_regular_file_fails_before_simulating(capsys, monkeypatch, tmp_path):
    _never_simulate(monkeypatch)
    f = tmp_path / "file"
    f.write_text("x")
    _cli_fails(capsys, ["run", "reach", "--out", str(f / "run")], "--out", "is a file")
    _cli_fails(capsys, ["run", "reach", "--out", str(f)], "--out", "not a directory")
    _cli_fails(capsys, ["demo", "--out", str(f / "x")], "--out")
    _cli_fails(capsys, ["eval", "avoid", "--out", str(f / "x")], "--out")
    _cli_fails(capsys, ["bench", "--out", str(f / "x.json")], "--out")


def test_cli_replay_bad_paths(capsys, tmp_path):
    _cli_fails(capsys, ["replay", str(tmp_path / "missing")], "not a run folder")
    run = tmp_path / "run"
    run.mkdir()
    (run / "scene.xml").write_text("<mujoco/>")
    f = tmp_path / "file"
    f.write_text("x")
    _cli_fails(capsys, ["replay", str(run), "--out", str(f / "v.mp4")], "--out", "is a file")
    _cli_fails(capsys, ["replay", str(run), "--out", str(tmp_path)], "--out", "is a directory")


def test_run_config_checks_seed_and_duration():
    for seed in (-5, 1.5, "x", float("nan")):
        with pytest.raises(ConfigError, match="seed"):
            scenarios.RunConfig(out=Path("x"), seed=seed)
    for d in (0, -1, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="duration"):
            scenarios.RunConfig(out=Path("x"), duration=d)
    assert scenarios.RunConfig(out=Path("x"), seed=3, duration=2).duration == 2.0
    for name in ("progress", "video", "report"):
        for bad in ("no", 0, None):
            with pytest.raises(ConfigError, match=f"RunConfig.{name}"):
                scenarios.RunConfig(out=Path("x"), **{name: bad})


def test_person_speed_zero_is_a_config_error_in_the_api_too():
    from opspace.scenarios import avoid, avoid_person

    with pytest.raises(ConfigError, match="speed"):
        avoid_person.spec(speed=0.0)
    with pytest.raises(ConfigError, match="speed"):
        avoid.spec(speed2=float("nan"))


# ------------------------------------------------------------------------ API parameters
@pytest.fixture(scope="module", params=BACKENDS)
def platform(request):
    path = robots.stanford_platform().mjcf_path
    return RobotModel.from_mjcf(path, backend=request.param)


@pytest.mark.parametrize("rcond", [float("nan"), 0.0, -1e-3, 1.0, float("inf")])
def test_rcond_out_of_range(platform, rcond):
    q, v = platform.neutral(), np.zeros(platform.nv)
    with pytest.raises(ConfigError, match="rcond"):
        operational_space(platform, q, v, "ee", rcond=rcond)
    with pytest.raises(ConfigError, match="rcond"):
        WholeBodyController(platform, [PositionTask("ee")], rcond=rcond)


@pytest.mark.parametrize("margin,k", [(float("nan"), 200.0), (0.0, 200.0), (-0.1, 200.0),
                                      (0.15, float("nan")), (0.15, -1.0), (float("inf"), 1.0)])
def test_joint_limit_avoidance_parameters(platform, margin, k):
    with pytest.raises(ConfigError, match="joint_limit|margin|k"):
        JointLimitAvoidance(platform, margin=margin, k=k)


@pytest.mark.parametrize("frame", [10**6, -1, 2**40, True])
def test_integer_frame_out_of_range(platform, frame):
    data = platform.create_data().update(platform.neutral())
    with pytest.raises(OpspaceError, match="frame"):
        data.jacobian(frame)
    with pytest.raises(OpspaceError, match="frame"):
        data.frame_pose(frame)
    with pytest.raises(OpspaceError, match="frame"):
        operational_space(platform, platform.neutral(), np.zeros(platform.nv), frame)


def test_integer_frame_in_range_is_the_named_frame(platform):
    fid = platform.frame_id("ee")
    d = platform.create_data().update(platform.neutral())
    np.testing.assert_array_equal(d.jacobian(np.int64(fid)), d.jacobian("ee"))


@pytest.mark.parametrize("q", [["a"] * 9, "abcdefghi", [None] * 9, [[1, 2]] * 9, {"q": 1},
                               np.array(["1"] * 9)])
def test_q_not_numbers(platform, q):
    with pytest.raises(StateError, match="q must be an array of numbers|q must have shape"):
        platform.create_data().update(q)
    with pytest.raises(StateError):
        operational_space(platform, q, np.zeros(platform.nv), "ee")


@pytest.mark.parametrize("rows", [[6], [-7], [0, 9], "xyz", [0.5], [[0, 1], [2, 3]]])
def test_rows_out_of_range(platform, rows):
    with pytest.raises(ConfigError, match="rows"):
        operational_space(platform, platform.neutral(), np.zeros(platform.nv), "ee", rows=rows)


def test_rows_select_the_same_rows_on_both_paths(platform):
    """A row selection is the rows of the full task: J and Λ⁻¹ = J A⁻¹ Jᵀ restricted to them."""
    q, v = platform.neutral(), np.zeros(platform.nv)
    full = operational_space(platform, q, v, "ee")
    part = operational_space(platform, q, v, "ee", rows=[0, 2, 4])
    np.testing.assert_allclose(part.J, full.J[[0, 2, 4]], atol=1e-12)
    np.testing.assert_allclose(part.Lambda_inv, full.Lambda_inv[np.ix_([0, 2, 4], [0, 2, 4])],
                               atol=1e-10)


@given(st.lists(st.sampled_from([float("nan"), float("inf"), -float("inf")]), min_size=1,
                max_size=3), st.integers(0, 2))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
def test_non_finite_targets_rejected(platform, bad, where):
    task = PoseTask("ee")
    x = np.zeros(3)
    x[where] = bad[0]
    with pytest.raises(StateError, match="x_d"):
        task.set_target(x, np.eye(3))
    with pytest.raises(StateError):
        NominalPosture(platform, np.where(np.arange(platform.nq) == where, bad[0], 0.0))


def test_gains_rejected(platform):
    for kp in (float("nan"), -1.0, float("inf")):
        with pytest.raises(ConfigError):
            PoseTask("ee", kp_pos=kp)
    with pytest.raises(ConfigError):
        PostureTask([NominalPosture(platform, platform.neutral())], kv=float("nan"))


def test_configuration_task_targets(platform):
    """A ConfigurationTask's target is checked (shape, finite); until one is set the task holds
    the coordinates it starts at: at rest its F* is exactly 0."""
    from opspace.strips import ConfigurationTask

    task = ConfigurationTask(platform, ["base_x", "base_y"])
    for bad in ([float("nan"), 0.0], [0.0, float("inf")], [0.0], "ab", [[0.0, 0.0]]):
        with pytest.raises(StateError, match="q_d"):
            task.set_target(bad)
    with pytest.raises(StateError, match="qd_d"):
        task.set_target([0.0, 0.0], [float("nan"), 0.0])
    q = platform.neutral()
    q[task.index] = [0.4, -0.3]
    data = platform.create_data().update(q, np.zeros(platform.nv))
    task.hold(data)
    _, _, F = task.compute(data)
    np.testing.assert_array_equal(F, 0.0)
    task.set_target([0.5, -0.3])  # then it follows the target: F* = −kp (q − q_d)
    _, _, F = task.compute(data)
    np.testing.assert_allclose(F, [task.kp * 0.1, 0.0], atol=1e-12)


@pytest.mark.parametrize("field,value", [("a", 0.0), ("a", -1.0), ("a", float("nan")),
                                         ("v_human", -0.1), ("T_r", float("inf")),
                                         ("C", float("nan")), ("Z", -1e-3), ("T_r", "x")])
def test_speed_separation_parameters(field, value):
    from opspace.strips import SpeedSeparation

    with pytest.raises(ConfigError, match=f"SpeedSeparation.{field}"):
        SpeedSeparation(**{field: value})


@given(st.floats(0.0, 3.0), st.floats(0.1, 5.0), st.floats(0.0, 0.5), st.floats(0.0, 2.5))
@settings(max_examples=100, deadline=None)
def test_speed_separation_allowed_speed_inverts_the_protective_distance(v, a, T_r, v_human):
    """``allowed_speed(S_p(v)) = v`` for every valid parameter set (S_p increasing in v)."""
    from opspace.strips import SpeedSeparation

    ssm = SpeedSeparation(v_human=v_human, T_r=T_r, a=a)
    assert float(ssm.allowed_speed(ssm.protective_distance(v))) == pytest.approx(v, abs=1e-9)


def _other_parameter_cases():
    from opspace.cooperation import CarryGains, ChannelModel
    from opspace.strips import StripParams

    nan = float("nan")
    yield from ((StripParams, k, v) for k, v in (
        ("d_min_human", 0.0), ("max_step", nan), ("max_step", -0.01), ("max_configs", 2.5),
        ("k_posture", -1.0), ("max_length_ratio", 0.5), ("stall_updates", 0),
        ("d_stall", nan), ("horizon", -1.0), ("predict", nan)))
    yield from ((ChannelModel, k, v) for k, v in (("dt", 0.0), ("seed", -1), ("seed", nan),
                                                  ("loss", nan), ("latency", -1.0)))
    yield from ((CarryGains, k, v) for k, v in (("kp_pos", nan), ("ki", -1.0), ("kf", nan),
                                                ("kv_pos", -2.0), ("k_base", float("inf"))))


@pytest.mark.parametrize("cls,field,value", list(_other_parameter_cases()))
def test_dataclass_parameters(cls, field, value):
    with pytest.raises(ConfigError, match=field.split("_")[0]):
        cls(**{field: value})


@pytest.mark.parametrize("kw", [{"step": 0.0}, {"resolution": float("nan")},
                                {"max_iterations": 0}, {"seed": -1}])
def test_planner_parameters(kw):
    from opspace.strips import RRTConnect

    with pytest.raises(ConfigError, match=next(iter(kw))):
        RRTConnect(np.zeros(2), np.ones(2), **kw)


# ------------------------------------------------------------------------ robots
def _urdf(links: str) -> str:
    return ('<?xml version="1.0"?><robot name="bad"><link name="base"><inertial><mass value="5"/>'
            '<inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>'
            f'{links}</robot>')


def _link(name, parent, mass=True, axis="0 0 1", z=0.2):
    inertial = ('<inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="0.01" '
                'iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>') if mass else ""
    return (f'<link name="{name}">{inertial}</link><joint name="{name}_joint" type="revolute">'
            f'<parent link="{parent}"/><child link="{name}"/><origin xyz="0 0 {z}"/>'
            f'<axis xyz="{axis}"/><limit lower="-2" upper="2" effort="20" velocity="2"/></joint>')


def _tip(parent):
    return (f'<link name="tip"/><joint name="tip_joint" type="fixed"><parent link="{parent}"/>'
            f'<child link="tip"/><origin xyz="0.3 0 0"/></joint>')


@pytest.mark.parametrize("be", BACKENDS)
def test_one_dof_urdf_operational_space(tmp_path, be):
    """A 1-DOF arm: J is (6, 1); a position row along the tangent has Λ = 1 / (J A⁻¹ Jᵀ)."""
    p = tmp_path / "one.urdf"
    p.write_text(_urdf(_link("a", "base") + _tip("a")))
    m = RobotModel.from_urdf(p, backend=be)
    os_ = operational_space(m, [0.0], [0.3], "tip")
    assert os_.J.shape == (6, 1) and os_.Jbar.shape == (1, 6) and os_.N.shape == (1, 1)
    y = operational_space(m, [0.0], [0.0], "tip", rows=[1])  # the tip moves along +y
    A = m.create_data().update([0.0]).M
    np.testing.assert_allclose(y.Lambda, 1.0 / (y.J @ np.linalg.inv(A) @ y.J.T), rtol=1e-9)


@pytest.mark.parametrize("be", BACKENDS)
def test_massless_moving_link_is_a_load_error_naming_it(tmp_path, be):
    p = tmp_path / "massless.urdf"
    p.write_text(_urdf(_link("a", "base") + _link("ghost", "a", mass=False) + _tip("ghost")))
    with pytest.raises(ModelLoadError, match="ghost"):
        RobotModel.from_urdf(p, backend=be)


@pytest.mark.parametrize("be", BACKENDS)
def test_free_joint_quaternion_must_be_unit(tmp_path, be):
    p = tmp_path / "float.urdf"
    p.write_text(_urdf(_link("a", "base") + _tip("a")))
    m = RobotModel.from_urdf(p, floating_base=True, backend=be)
    q = m.neutral()
    for quat in ([0, 0, 0, 0], [2, 0, 0, 0], [0.5, 0, 0, 0]):
        q[3:7] = quat
        with pytest.raises(StateError, match="quaternion"):
            m.create_data().update(q)
    q[3:7] = [0, 0, 0, 1]  # any unit quaternion is fine
    assert np.isfinite(m.create_data().update(q).M).all()


@pytest.mark.parametrize("scale", [1e200, 1e150, 1e30, -1e300])
def test_huge_finite_states_give_finite_torques_or_a_state_error(platform, scale):
    ctl = WholeBodyController(platform, [PoseTask("ee"), PostureTask(
        [JointLimitAvoidance(platform)], kv=10)])
    q = platform.neutral()
    v = np.full(platform.nv, scale)
    try:
        os_ = operational_space(platform, q, v, "ee")
        assert np.isfinite(os_.mu).all() and np.isfinite(os_.p).all()
    except StateError as e:
        assert "plausibility" in str(e)
    try:
        tau = ctl.compute(q, v)
    except StateError as e:
        assert "plausibility" in str(e)
        return
    assert np.isfinite(tau).all() and np.all(np.abs(tau) <= ctl.tau_limit)


# ------------------------------------------------------------------------ safe defaults
def test_task_without_target_holds_the_first_pose(platform):
    """No set_target: at the first cycle the pose error is zero (not the distance to the origin),
    and at rest the command is gravity compensation, g (the static equilibrium)."""
    task = PoseTask("ee")
    ctl = WholeBodyController(platform, [task])
    q = platform.neutral()
    q[3:] = robots.PUMA_POSTURES["qn"]
    tau = ctl.compute(q, np.zeros(platform.nv))
    np.testing.assert_allclose(task.error, 0.0, atol=1e-12)
    x, R = platform.frame_pose(q, "ee")
    np.testing.assert_allclose(task.position.x_d, x, atol=1e-12)
    np.testing.assert_allclose(task.orientation.R_d, R, atol=1e-9)
    g = platform.create_data().update(q).g
    np.testing.assert_allclose(tau, np.clip(g, -ctl.tau_limit, ctl.tau_limit), atol=1e-6)


def test_set_target_before_the_first_cycle_is_kept(platform):
    task = PositionTask("ee")
    task.set_target([0.1, 0.2, 0.3])
    WholeBodyController(platform, [task]).compute(platform.neutral(), np.zeros(platform.nv))
    np.testing.assert_array_equal(task.x_d, [0.1, 0.2, 0.3])


def _readme_python_blocks() -> list[str]:
    text = (ROOT / "README.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_code_runs_as_is_and_gives_unsaturated_torques(monkeypatch):
    """Every python block of the README runs as it is written (a scenario session it opens is cut
    to 0.2 s of simulated time: the full runs are test_scenarios'); the "Use it" block's first
    command is finite and well inside the actuator limits (its task holds the current pose)."""
    blocks = _readme_python_blocks()
    assert blocks, "README has no python block"
    session = scenarios.session

    def short(name, cfg):
        cfg.duration = 0.2
        return session(name, cfg)

    monkeypatch.setattr(scenarios, "session", short)
    for code in blocks:
        ns: dict = {}
        exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the README's own code
        if "ctl" in ns and "tau" in ns:
            ctl, tau = ns["ctl"], ns["tau"]
            assert np.isfinite(tau).all()
            assert not ctl.saturated, f"README example saturates: {tau} vs {ctl.tau_limit}"
            assert np.all(np.abs(tau) < 0.5 * ctl.tau_limit), (tau, ctl.tau_limit)


@pytest.mark.parametrize("kwargs", [dict(dt=0.0), dict(dt=float("nan")), dict(dt="x")])
def test_plant_from_urdf_rejects_a_bad_timestep(kwargs):
    from opspace.errors import ConfigError
    from opspace.robots import catalog
    from opspace.sim import Plant

    with pytest.raises(ConfigError, match="dt"):
        Plant.from_urdf(catalog.urdf_path("ur5"), **kwargs)


def test_plant_from_urdf_missing_file(tmp_path):
    from opspace.errors import ModelLoadError
    from opspace.sim import Plant

    with pytest.raises(ModelLoadError, match="not found"):
        Plant.from_urdf(tmp_path / "none.urdf")
