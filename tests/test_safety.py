"""The reflexes of opspace.safety: a torque-rate limit, velocity limits and a tracking-error
threshold, each recorded as an event; a violation triggers a protective stop whose torques are
the stop law and bring the robot to rest."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opspace import robots
from opspace.errors import ConfigError
from opspace.safety import Reflexes, ReflexLimits
from opspace.sim import Plant


@pytest.fixture(scope="module")
def model():
    return robots.stanford_platform()


@given(st.floats(-300.0, 300.0).filter(lambda x: abs(x + 5.0) > 1.0), st.floats(1e3, 1e5))
@settings(max_examples=40, deadline=None)
def test_a_step_torque_is_rate_limited_to_the_bound(model, step, rate):
    """A step of base_x's command from Γ_0 to ``step`` N: the output ramps at exactly the bound,
    Γ_k = Γ_0 + sign(Δ) min(|Δ|, k Γ̇_max dt), reaching the step after ⌈|Δ| / (Γ̇_max dt)⌉
    cycles; the other coordinates (constant commands) pass unchanged; one event."""
    dt = 1e-3
    r = Reflexes(model, ReflexLimits(tau_rate=rate), dt)
    q, v = model.neutral(), np.zeros(model.nv)
    base = np.linspace(-5.0, 5.0, model.nv)
    r.apply(0.0, q, v, base)
    jump = step - base[0]
    n = math.ceil(abs(jump) / (rate * dt) - 1e-9)
    cmd = base.copy()
    cmd[0] = step
    out = np.array([r.apply(k * dt, q, v, cmd) for k in range(1, n + 3)])
    k = np.arange(1, n + 3)
    expected = base[0] + np.sign(jump) * np.minimum(abs(jump), k * rate * dt)
    np.testing.assert_allclose(out[:, 0], expected, rtol=0, atol=1e-9 * abs(jump))
    assert out[n - 1, 0] == pytest.approx(step) and (n == 1 or abs(out[n - 2, 0] - step) > 0)
    assert np.all(np.abs(np.diff(np.r_[base[0], out[:, 0]])) <= rate * dt * (1 + 1e-12))
    np.testing.assert_array_equal(out[:, 1:], np.broadcast_to(base[1:], out[:, 1:].shape))
    assert [(e.kind, e.message) for e in r.events] == \
        ([("torque_rate_limited", "base_x")] if n > 1 else [])
    assert n - 1 <= r.limited_steps <= n and not r.stopped  # (n: the last one lands on the bound)


def test_off_by_default(model):
    r = Reflexes(model)
    rng = np.random.default_rng(0)
    q = model.neutral()
    for k in range(20):
        tau, v = rng.normal(size=(2, model.nv)) * 1e3
        np.testing.assert_array_equal(r.apply(k * 1e-3, q, v, tau, tracking_error=1e3), tau)
    assert r.events == [] and not r.stopped


def _plant(model):
    plant = Plant(robots.platform_room(poses=[(0.0, 0.0, 0.0)]))
    port = plant.port(model, "platform1/")
    plant.reset("home")
    return plant, port


def test_over_speed_triggers_a_protective_stop_that_brings_the_robot_to_rest(model):
    """The base pushed at 300 N along x (arm gravity-compensated) passes 0.3 m/s: the velocity
    limit stops it in the cycle it is exceeded (an event naming base_x); from then on the torques
    are the stop law g(q) + A(q)(−k_p (q − q_stop) − k_v q̇) within the torque limits (computed
    here from the model independently of the class), rate-limited; the robot comes to rest
    within 1 s near where it stopped."""
    lim = ReflexLimits(tau_rate=2e5, v_max=(0.3, 0.3, 1.0) + (3.0,) * 6, stop_kp=100.0)
    plant, port = _plant(model)
    r = Reflexes(model, lim, plant.dt)
    push = np.zeros(model.nv)
    push[0] = 300.0
    t_over, tau_prev = None, None
    for _ in range(3000):
        q, v = port.q().copy(), port.v().copy()
        cmd = model.gravity(q) + push
        tau = r.apply(plant.time, q, v, cmd)
        if t_over is None and abs(v[0]) > 0.3:
            t_over = plant.time
        if r.stopped:
            e = q - r.q_stop
            law = np.clip(model.gravity(q) + model.mass_matrix(q) @ (-100.0 * e - 20.0 * v),
                          -model.limits.tau, model.limits.tau)
            prev = tau_prev
            np.testing.assert_allclose(tau, np.clip(law, prev - 2e5 * plant.dt,
                                                    prev + 2e5 * plant.dt), atol=1e-9)
        tau_prev = tau.copy()
        port.apply(tau)
        plant.step()
        if r.stopped and plant.time > r.stop_time + 1.0:
            break
    assert r.stopped and r.stop_cause == "velocity_limit"
    assert r.stop_time == pytest.approx(t_over)
    stops = [e for e in r.events if e.kind != "torque_rate_limited"]
    assert [e.kind for e in stops] == ["velocity_limit"] and "base_x" in stops[0].message
    assert np.abs(port.v()).max() < 0.01
    assert np.linalg.norm(port.q()[:2] - r.q_stop[:2]) < 0.1  # stopping distance v²/2a ≈ 3 cm
    m = r.metrics()
    assert m["protective_stop"] and m["stop_cause"] == "velocity_limit"


def test_tracking_error_threshold_stops(model):
    r = Reflexes(model, ReflexLimits(tracking_error=0.05))
    q, v = model.neutral(), np.zeros(model.nv)
    tau = np.full(model.nv, 3.0)
    for k, err in enumerate([0.0, 0.01, 0.049, 0.05]):
        np.testing.assert_array_equal(r.apply(k * 1e-3, q, v, tau, err), tau)
    out = r.apply(0.004, q, v, tau, 0.051)
    assert r.stopped and r.stop_cause == "tracking_error" and r.stop_time == 0.004
    np.testing.assert_allclose(out, np.clip(model.gravity(q), -model.limits.tau,
                                            model.limits.tau), atol=1e-9)
    r.reset()
    assert not r.stopped
    with pytest.raises(Exception, match="tau"):
        r.apply(0.0, q, v, np.full(model.nv, np.nan))


def test_a_protective_stop_resumes_once_cleared_and_at_rest(model):
    """The over-speed stop of the test above, the push then gone: the stop resumes at the first
    time the robot has had every |q̇_i| ≤ REST_SPEED, and its task error within the threshold,
    for REST_TIME s (tracked here from the plant's velocities) — not before;
    a ``resumed`` event; the torques after it stay rate-limited from the stop law's (no jump)."""
    from opspace.safety import REST_SPEED, REST_TIME

    lim = ReflexLimits(tau_rate=2e5, v_max=(0.3, 0.3, 1.0) + (3.0,) * 6, stop_kp=100.0,
                       tracking_error=0.5)
    plant, port = _plant(model)
    r = Reflexes(model, lim, plant.dt)
    push = np.zeros(model.nv)
    push[0] = 300.0
    rest_since, resumed_at, tau_prev, err = None, None, None, 0.0
    for _ in range(3000):
        q, v, t = port.q().copy(), port.v().copy(), plant.time
        if r.stopped:
            err = 0.6 if t < r.stop_time + 0.5 else 0.0  # the task error clears 0.5 s later
            clear = np.abs(v).max() <= REST_SPEED and err <= 0.5  # at rest, cause cleared
            rest_since = (rest_since if rest_since is not None else t) if clear else None
            expect = rest_since is not None and t - rest_since >= REST_TIME
            assert r.resume_when_clear(t, v, err) == expect
            if expect:
                resumed_at = t
                rest_since = None
        cmd = model.gravity(q) + (push if r.stop_time is None else 0.0)
        tau = r.apply(t, q, v, cmd, err)
        if tau_prev is not None:
            assert np.all(np.abs(tau - tau_prev) <= 2e5 * plant.dt + 1e-9)
        tau_prev = tau.copy()
        port.apply(tau)
        plant.step()
        if resumed_at is not None and t > resumed_at + 0.1:
            break
    assert resumed_at is not None
    assert resumed_at >= r.stop_time + 0.5 + REST_TIME - 1e-9  # the error cleared, then rest
    assert not r.stopped and r.stop_cause == "velocity_limit"
    assert [e.kind for e in r.events if e.kind != "torque_rate_limited"] == \
        ["velocity_limit", "resumed"]
    m = r.metrics()
    assert m["protective_stops"] == 1 and m["protective_stop_resumes"] == 1


@pytest.mark.parametrize("kw", [dict(tau_rate=0.0), dict(tau_rate=float("nan")),
                                dict(v_max=-1.0), dict(v_max=(1.0, float("inf"))),
                                dict(tracking_error=0.0), dict(stop_kv=0.0),
                                dict(stop_kp=float("nan"))])
def test_bad_limits(kw):
    with pytest.raises(ConfigError, match=next(iter(kw))):
        ReflexLimits(**kw)

