"""Avoidance scenarios end to end (short runs, no video): run folder, metrics, scene naming,
determinism, and the randomised evaluation's outputs."""

from __future__ import annotations

import json
from argparse import Namespace

import mujoco
import numpy as np
import pytest

from opspace.errors import ConfigError
from opspace.scenarios import RunConfig, get
from opspace.strips import evaluation

KEYS = {"min_clearance_m", "contacts", "path_length_ratio", "final_deviation_m",
        "strip_update_ms_p50", "strip_update_ms_p99", "tunnel_broken_events", "goal_reached"}


@pytest.fixture(scope="module")
def avoid_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("avoid")
    m = get("avoid").run(RunConfig(out=out, duration=2.5, video=False, progress=False))
    return out, m


def test_avoid_writes_the_standard_run_folder(avoid_run):
    out, m = avoid_run
    for f in ("scene.xml", "log.npz", "metrics.json", "meta.json", "report.html", "paths.png",
              "clearance.png", "events.json"):
        assert (out / f).is_file(), f
    metrics = json.loads((out / "metrics.json").read_text())
    assert KEYS <= set(metrics)
    assert metrics["contacts"] == 0 and metrics["min_clearance_m"] > 0
    assert metrics["arm_posture_dev_max_rad"] < 0.1  # the transport task keeps the arm posture


def test_scene_names_robots_and_obstacles(avoid_run):
    out, _ = avoid_run
    m = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or "" for i in range(m.nbody)]
    assert any(n.startswith("platform1/") for n in names)
    assert any(n.startswith("platform2/") for n in names)
    log = np.load(out / "log.npz")
    assert log["qpos"].shape[1] == m.nq and log["time"].shape[0] == log["qpos"].shape[0]


def test_same_seed_same_log(avoid_run, tmp_path):
    out, _ = avoid_run
    get("avoid").run(RunConfig(out=tmp_path, duration=2.5, video=False, progress=False))
    a, b = np.load(out / "log.npz"), np.load(tmp_path / "log.npz")
    assert set(a.files) == set(b.files)
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_person_is_tagged_and_slows_the_robot(tmp_path):
    from opspace.scenarios import avoid_person
    from opspace.strips.scenario import run_avoidance

    sp = avoid_person.spec(0, crossing_x=-1.4, speed=0.8, t_cross=1.8, duration=2.5)
    m = run_avoidance(RunConfig(out=tmp_path, video=False, progress=False), sp, report=False)
    assert m["speed_scale_min"] < 1.0
    assert m["contacts"] == 0


@pytest.mark.once
def test_eval_writes_summary_for_three_methods(tmp_path):
    args = Namespace(scenario="avoid", trials=1, seed=0, out=str(tmp_path), duration=0.5)
    assert evaluation.main(args) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert set(s) == {"strip", "plan", "potential"}
    assert (tmp_path / "comparison.png").is_file()


def test_eval_runs_only_the_methods_asked(tmp_path):
    args = Namespace(scenario="avoid", trials=1, seed=0, out=str(tmp_path), duration=0.3,
                     methods="strip")
    assert evaluation.main(args) == 0
    rows = json.loads((tmp_path / "trials.json").read_text())
    assert [r["method"] for r in rows] == ["strip"]
    with pytest.raises(ConfigError, match="methods"):
        evaluation.main(Namespace(**{**vars(args), "methods": "strip,rrt"}))


@pytest.mark.once  # a whole scenario run (the backends agree step by step: test_force, test_strips_kernel)
def test_the_strip_bends_around_platform_2_and_straightens_after(tmp_path):
    """The whole ``avoid`` run, checked from scene.xml + log.npz alone: platform 2 crosses the
    straight plan y = 0, platform 1 bends away from it without contact, and once platform 2 is
    of reach (bases 1.5 m apart: each platform's base and arm reach about 0.55 m from its base,
    plus the strip's influence distance d0 = 0.45 m) platform 1 drives a straight line to the
    goal: the strip has straightened."""
    m = get("avoid").run(RunConfig(out=tmp_path, video=False, progress=False))
    log = np.load(tmp_path / "log.npz")
    xy1, xy2 = log["qpos"][:, 0:2], log["qpos"][:, 9:11]  # platform1/, platform2/ base x, y
    assert xy2[0, 1] < -1.0 and xy2[-1, 1] > 1.0  # platform 2 crossed the plan
    assert np.abs(xy1[:, 1]).max() > 0.5 and m["contacts"] == 0
    near = np.flatnonzero(np.linalg.norm(xy1 - xy2, axis=1) < 1.5)
    k = near[-1] + 1
    goal = np.array([2.6, 0.0])
    assert np.linalg.norm(xy1[-1] - goal) < 0.05
    a, ab = xy1[k], goal - xy1[k]
    u = ab / np.linalg.norm(ab)
    r = xy1[k:] - a
    assert np.abs(r[:, 0] * u[1] - r[:, 1] * u[0]).max() < 0.1  # distance from the line a → goal


def test_the_loop_runs_at_its_declared_rates(avoid_run):
    """Strip, perception and clearance measurement run every servo/rate periods: over 2.5 s at
    1 kHz the strip updated 2.5 × its rate times, perception ran at its rate (the velocity
    estimator's samples), and metrics.json states the rates as run."""
    from opspace.scenarios import avoid
    from opspace.strips.scenario import AvoidanceSession

    out, m = avoid_run
    metrics = json.loads((out / "metrics.json").read_text())
    sp = avoid.spec(0)
    assert metrics["servo_rate_hz"] == pytest.approx(1000.0)
    for k in ("reference", "strip", "perception", "platform2", "clearance"):
        assert metrics[f"{k}_rate_hz"] == pytest.approx(getattr(sp.rates, k))
    s = AvoidanceSession(sp, duration=0.5)
    sensed = []
    s._perceive = (lambda f: lambda: sensed.append(s.plant.time) or f())(s._perceive)
    for _ in range(s.steps):
        s.step()
    assert len(s.executor.log.update_s) == pytest.approx(0.5 * sp.rates.strip, abs=1)
    np.testing.assert_allclose(np.diff(sensed), 1.0 / sp.rates.perception, atol=1e-9)


def test_a_protective_stop_resumes_once_clear():
    """A kick of the wrist past its velocity limit (10 rad/s > 8) makes the reflexes stop the robot;
    the executor holds (its reference follows the robot, the strip keeps updating) and, once the
    robot has been at rest 0.2 s with the tracking error cleared, the stop resumes by itself and
    the robot drives on along the strip — each step an event (reflexes and executor)."""
    from opspace.safety import REST_SPEED, REST_TIME
    from opspace.scenarios import avoid
    from opspace.strips.scenario import AvoidanceSession

    s = AvoidanceSession(avoid.spec(0), duration=2.6)
    kick = int(round(1.0 / s.dt))
    for i in range(s.steps):
        if i == kick:
            s.plant.data.qvel[s.port.vadr[8]] = 10.0  # joint6
        s.step()
    ev = {e.kind: e.time for e in s.reflexes.events if e.kind != "torque_rate_limited"}
    assert list(ev) == ["velocity_limit", "resumed"]
    assert [e.kind for e in s.executor.log.events] == ["protective_stop", "resumed"]
    log = s.log()  # (with the channels derived from the plant states)
    t, qvel = log["time"], log["qvel"][:, s.port.vadr]
    rest = (t > ev["resumed"] - REST_TIME + 1e-9) & (t < ev["resumed"] - 1e-9)
    assert np.abs(qvel[rest]).max() <= REST_SPEED  # it resumed from rest
    at = np.flatnonzero(t >= ev["resumed"])[0]
    assert log["base_err"][at] < 0.01  # the reference was at the robot: no jump
    assert log["base_xy"][-1, 0] - log["base_xy"][at, 0] > 0.1  # and it drove on
    assert s.metrics()["protective_stop"] is False and log["contact"].max() == 0


def test_the_log_is_the_live_sample_step_by_step():
    """The per-step sample a live session (no log) computes from the robot it sees is, step by
    step, the row of the recorded log — its derived channels (base position, arm posture
    deviation) filled in afterwards from the logged plant states, in whole arrays."""
    from opspace.recipes import Q_ARM
    from opspace.scenarios import avoid
    from opspace.strips.scenario import CHANNELS, AvoidanceSession

    spec = avoid.spec(0)
    rec, live = (AvoidanceSession(spec, duration=0.06, record=r) for r in (True, False))
    rows = []
    for _ in range(rec.steps):
        q = live.port.q()
        rec.step()
        live.step()
        rows.append((live.last, q))
    log = rec.log()
    assert sorted(live.last) == sorted(name for name, _ in CHANNELS)
    for i, (sample, q) in enumerate(rows):
        assert sample["arm_dev"] == np.abs(q[3:9] - Q_ARM).max()  # the robot it saw then
        np.testing.assert_array_equal(sample["base_xy"], q[:2])
        for k, v in sample.items():
            np.testing.assert_array_equal(log[k][i], v, err_msg=f"{k} at step {i}")


def test_rates_must_divide_the_servo_rate():
    from opspace.strips.scenario import Rates

    assert Rates(reference=500.0, strip=250.0).periods(0.001)["strip"] == 4
    for bad in (300.0, 2000.0, 0.0, float("nan")):
        with pytest.raises(ConfigError, match="Rates.strip"):
            Rates(reference=1000.0, strip=bad).periods(0.001)
    with pytest.raises(ConfigError, match="reference rate"):  # an update between two references
        Rates(reference=100.0, strip=250.0).periods(0.001)


def test_the_interpolated_reference_follows_the_executors_path():
    """The executor at 100 Hz, the servo interpolating its reference in between, drives the robot
    along the path the executor stepped at the servo rate (1 kHz) drives it on: the same strip
    update rate, bases within 1 cm of each other throughout (platform 2 passes 0.45 m from
    platform 1; 1 cm is 20 ms at 0.5 m/s: the executor integrates its speed profile per 10 ms
    instead of per 1 ms), and the servo's reference is continuous: its largest change from one
    servo period to the next, where a new executor period begins, is within 20 % of the largest
    change inside a period (the reference's own motion at up to 0.5 m/s)."""
    from dataclasses import replace

    from opspace.scenarios import avoid
    from opspace.strips.scenario import AvoidanceSession

    sp = replace(avoid.spec(0), duration=12.0)
    runs = {}
    for hz in (1000.0, 100.0):
        s = AvoidanceSession(replace(sp, rates=replace(sp.rates, reference=hz)), duration=12.0)
        ref = []
        for _ in range(s.steps):
            s.step()
            ref.append(s.base_task.q_d[:2].copy())
        runs[hz] = s.log()["base_xy"], np.array(ref), s
    xy_fast, _, fast = runs[1000.0]
    xy, ref, slow = runs[100.0]
    assert len(slow.executor.log.update_s) == len(fast.executor.log.update_s)
    assert np.abs(xy[:, 1]).max() > 0.5  # it did bend around platform 2
    assert np.linalg.norm(xy - xy_fast, axis=1).max() < 0.01
    n = slow.every["reference"]
    step = np.linalg.norm(np.diff(ref, axis=0), axis=1)  # step[i]: from servo period i to i + 1
    new_period = np.arange(step.size) % n == n - 1
    assert step[new_period].max() < 1.2 * step[~new_period].max()


def test_mover_is_the_piecewise_linear_interpolation_and_its_slope():
    from opspace.strips.scenario import Mover

    mv = Mover("m", [0.0, 1.0, 3.0], [[0.0, 1.0, 2.0], [2.0, 1.0, 0.0], [2.0, 5.0, 1.0]])
    ts = np.linspace(-1.0, 4.0, 1001)
    got = np.array([mv.at(t) for t in ts])
    want = np.stack([np.interp(ts, mv.times, mv.points[:, k]) for k in range(3)], axis=1)
    np.testing.assert_allclose(got, want, atol=1e-14)
    h = 1e-6  # central differences away from the breakpoints
    for t in ts[(np.abs(ts[:, None] - mv.times).min(axis=1) > 1e-3)]:
        np.testing.assert_allclose(mv.velocity(t), (mv.at(t + h) - mv.at(t - h)) / (2 * h),
                                   atol=1e-7)
    with pytest.raises(ConfigError, match="times must increase"):
        Mover("m", [0.0, 0.0], [[0.0], [1.0]])


def test_scripted_movers_at_once_are_each_movers_own_position():
    """The session moves all scripted obstacles in one array expression per servo period; at
    every time (forwards, across breakpoints, and back after a reset) each row is its Mover's
    own piecewise-linear position (z of a planar mover: its height)."""
    from opspace.scenarios import avoid_many
    from opspace.strips.scenario import _Scripted

    movers = [(mv, o.pos[2]) for o, mv in avoid_many.spec(3).obstacles]
    sc = _Scripted(movers)
    ts = np.r_[np.arange(0.0, 30.0, 0.0137), np.arange(5.0, 0.0, -0.71)]
    for t in ts:
        want = np.array([np.r_[mv.at(t), z] for mv, z in movers])
        np.testing.assert_allclose(sc.at(t), want, atol=1e-12, err_msg=f"t = {t}")


def test_is_free_is_the_clearance_against_the_margin():
    """is_free caps its distances at the margin (fewer broad-phase pairs): on 400 random base
    poses among the moving obstacles of a busy layout, with the prediction on, it says free
    exactly where the full clearance (capped at 2 m) is at least the margin."""
    from opspace.scenarios import avoid_many
    from opspace.strips.clearance import strip_clearance
    from opspace.strips.scenario import AvoidanceSession

    s = AvoidanceSession(avoid_many.spec(0), duration=3.0, record=False)
    for _ in range(s.steps):
        s.step()
    strip, obs, kin = s.strip, s._perceive(), s.kin
    assert obs.moving and strip._predicting(obs)
    rng = np.random.default_rng(1)
    Q = np.repeat(strip.Q[:1], 400, axis=0)
    Q[:, :2] = rng.uniform([-3.0, -2.5], [3.0, 2.5], (400, 2))
    Q[:, 2] = rng.uniform(-np.pi, np.pi, 400)
    start = strip.Q[0]
    st = kin.forward(Q)
    far = np.linalg.norm(st.points - kin.points(start)[0], axis=2).max(axis=1)
    t = np.minimum(far / strip.speed, strip.params.predict)
    p = strip.params
    full = strip_clearance(st.points, st.group_centres, kin.group_lo, kin.group_hi,
                           kin.group_radius, kin.radii, obs, d_cap=2.0, d0=p.d0, k_r=p.k_r, t=t)
    for margin in (0.03, 0.2, 0.4):
        want = full.distance.min(axis=1) >= margin
        assert 0 < want.sum() < want.size
        np.testing.assert_array_equal(strip.is_free(Q, obs, margin=margin, start=start), want)


def test_free_straightening_is_measured_from_when_the_strip_is_free():
    """``straightened_free_deviation_m``: from the first step after the closest approach with
    every later strip clearance at ``d0`` (the cap), the base's largest distance from the segment
    from where it is then to the goal. A base on a square's two sides (0, 0) → (1, 0) → (1, 1),
    the strip free at (1, 0) → 0; free at (0.5, 0) instead → the corner's distance from the
    segment (0.5, 0) → (1, 1), 0.5 / √1.25 = 1/√5 m (by hand: |(0.5, 0) × (0.5, 1)| / ‖(0.5, 1)‖)."""
    from opspace.strips.scenario import STATES, _free_straightening

    s = np.linspace(0.0, 1.0, 101)
    xy = np.r_[np.c_[s, 0 * s], np.c_[1 + 0 * s[1:], s[1:]]]  # 201 samples, corner at 100
    t = np.arange(len(xy)) * 0.01
    for free_at, want in ((100, 0.0), (50, 1.0 / np.sqrt(5.0))):
        c = np.full(len(xy), 0.45)
        c[:free_at] = np.linspace(0.2, 0.44, free_at)  # the strip within d0 until then
        c[10] = 0.1  # the closest approach
        state = np.zeros(len(xy))
        got = _free_straightening({"strip_clearance": c, "time": t, "state": state}, xy,
                                  np.array([1.0, 1.0]), 0.45)
        assert got["strip_free_s"] == pytest.approx(t[free_at])
        assert got["straightened_free_deviation_m"] == pytest.approx(want, abs=1e-12)
        state[free_at:] = STATES["done"]  # arrived when it would have been free: never free
        late = _free_straightening({"strip_clearance": c, "time": t, "state": state}, xy,
                                   np.array([1.0, 1.0]), 0.45)
        assert np.isnan(late["straightened_free_deviation_m"]) and np.isnan(late["strip_free_s"])
    nan = _free_straightening({"strip_clearance": np.full(len(xy), np.nan), "time": t,
                               "state": np.zeros(len(xy))}, xy, np.array([1.0, 1.0]), 0.45)
    assert np.isnan(nan["straightened_free_deviation_m"])  # a baseline: no strip
