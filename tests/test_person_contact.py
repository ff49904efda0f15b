"""A person walking at the robot, up to 2.5 m/s from any direction: the robot is at rest or
moving away at every contact (speed and separation monitoring counting her sensed speed, the
reflexes of opspace.safety)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opspace.strips import SpeedSeparation
from opspace.strips.evaluation import APPROACHES, person_approach, trial_spec
from opspace.strips.scenario import V_REST, AvoidanceSession, person_contact_metrics


def _log(base_xy, person_xy, contact):
    n = len(base_xy)
    return {"base_xy": np.asarray(base_xy, float), "contact": np.asarray(contact, float),
            "mocap_pos": np.c_[np.asarray(person_xy, float), np.zeros(n)][:, None, :]}


@pytest.mark.parametrize("speed,expected", [(0.3, 5), (-0.3, 0), (0.0, 0), (0.04, 0)])
def test_contact_at_robot_speed_counts_contacts_driving_into_her(speed, expected):
    """The robot at ``speed`` m/s along +x, a person standing 0.5 m ahead, 5 contact steps:
    counted only when it drives towards her faster than V_REST."""
    dt, n = 1e-3, 50
    x = speed * dt * np.arange(n)
    contact = np.zeros(n)
    contact[20:25] = 1
    m = person_contact_metrics(_log(np.c_[x, np.zeros(n)], np.tile([0.5, 0.0], (n, 1)), contact),
                               dt, [0])
    assert m["contact_at_robot_speed"] == expected
    assert m["robot_speed_to_person_at_contact_mps"] == pytest.approx(max(speed, 0.0))
    assert V_REST == 0.05


def test_contact_at_robot_speed_is_the_closest_points():
    """The base still, its arm (a 0.1 m sphere 0.4 m ahead) swinging at 0.3 m/s towards a
    person 0.6 m ahead of the base: the arm's point is the closest to her, and it drives into
    her — counted (the base alone would say at rest); the arm swinging away: not counted."""
    dt, n = 1e-3, 50
    contact = np.zeros(n)
    contact[20:25] = 1
    log = _log(np.zeros((n, 2)), np.tile([0.6, 0.0], (n, 1)), contact)
    for speed, expected in ((0.3, 5), (-0.3, 0)):
        arm = np.c_[0.4 + speed * dt * np.arange(n), np.zeros(n), np.full(n, 1.0)]
        pts = np.stack([np.zeros((n, 3)), arm], axis=1)  # (n, 2 points, 3): base, arm
        m = person_contact_metrics(log, dt, [0], points=lambda rows, pts=pts: pts[rows],
                                   radii=np.array([0.45, 0.1]))
        assert m["contact_at_robot_speed"] == expected
        assert m["robot_speed_to_person_at_contact_mps"] == pytest.approx(max(speed, 0.0))
    assert person_contact_metrics(log, dt, [0])["contact_at_robot_speed"] == 0  # base only


@given(st.floats(0.0, 6.0), st.floats(1.6, 3.0))
@settings(max_examples=100, deadline=None)
def test_ssm_counts_a_faster_person_at_her_speed(d, v_h):
    """A person sensed at v_h ≥ the ISO 1.6 m/s: the allowed speed is that of a monitor built
    for v_h, no more than for 1.6 m/s, and a robot braking from it at ``a`` stops before she
    covers the separation: S_p(v; v_h) ≤ d. A slower person changes nothing."""
    iso, fast = SpeedSeparation(), SpeedSeparation(v_human=v_h)
    v = float(iso.allowed_speed(d, v_human=v_h))
    assert v == pytest.approx(float(fast.allowed_speed(d)), abs=1e-12)
    assert v <= float(iso.allowed_speed(d)) + 1e-12
    if v > 0:
        assert float(iso.protective_distance(v, v_human=v_h)) <= d + 1e-9
    assert float(iso.allowed_speed(d, v_human=0.5)) == float(iso.allowed_speed(d))


def test_eval_person_approaches():
    """eval avoid-person cycles through the approaches; each walk passes where the robot will be
    at t_meet, along its path (head-on: −x, overtaking: +x) at the drawn speed (≤ 2.5 m/s)."""
    for trial in range(8):
        sp, kw = trial_spec("avoid-person", 0, trial)
        assert kw["approach"] == APPROACHES[trial % 4]
        if kw["approach"] == "cross":
            continue
        p = sp.people[0]
        assert 1.0 <= kw["speed"] <= 2.5
        v = p.velocity(kw["t_meet"])
        assert np.linalg.norm(v) == pytest.approx(kw["speed"], rel=1e-6)
        meet = np.array([sp.start[0] + sp.speed * (kw["t_meet"] - 0.5), kw["offset"]])
        np.testing.assert_allclose(p.at(kw["t_meet"]), meet, atol=1e-9)
        if kw["approach"] == "head-on":
            assert v[0] < 0 and abs(v[1]) < 1e-9
        if kw["approach"] == "overtake":
            assert v[0] > 0 and abs(v[1]) < 1e-9


@pytest.mark.parametrize("approach,speed", [("head-on", 2.5), ("overtake", 2.5),
                                            ("any", 2.5)])
def test_a_fast_person_is_never_hit_by_a_moving_robot(approach, speed):
    """avoid-person with the person at 2.5 m/s straight at the robot — head-on, from behind,
    diagonally (135°): contact_at_robot_speed is 0 (the robot at rest or moving away at every
    contact step) — here no contact at all: the strip dodges, within the reflexes' limits."""
    from opspace.scenarios import avoid_person

    # she meets the robot's path at 3.5 s and is 2.5 m past it 1 s later: 5.5 s cover the encounter
    sp = avoid_person.spec(0, duration=5.5)
    sp.people = [person_approach(sp, approach, speed=speed, offset=0.1, t_meet=3.5,
                                 heading=0.75 * np.pi)]
    s = AvoidanceSession(sp, "strip", seed=0, duration=5.5)
    for _ in range(s.steps):
        s.step()
    m = s.metrics()
    assert m["contact_at_robot_speed"] == 0, m["robot_speed_to_person_at_contact_mps"]
    assert m["contacts"] == 0 and not m["protective_stop"]
