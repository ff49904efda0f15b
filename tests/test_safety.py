"""The reflexes of opspace.safety: a torque-rate limit, velocity limits and a tracking-error
threshold, each recorded as an event; a violation triggers a protective stop whose torques are
the stop law and bring the robot to rest."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opspace import backend, robots
from opspace.errors import ConfigError
from opspace.robots import humanoid as hm
from opspace.safety import Reflexes, ReflexLimits, model_limits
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


def test_a_long_run_keeps_its_events_bounded_and_counts_them_all(model):
    """Every 4th cycle base_x's command jumps 5 N above the last output (the bound is 1 N a
    cycle), then holds the output: each jump is one limiting episode. 600 episodes are all
    counted, in the metrics too, but only the first MAX_KEPT_EPISODES are kept as events, so a
    soak's memory does not grow with the episodes."""
    from opspace.safety import MAX_KEPT_EPISODES

    dt, rate = 1e-3, 1e3  # 1 N a cycle
    r = Reflexes(model, ReflexLimits(tau_rate=rate), dt)
    q, v = model.neutral(), np.zeros(model.nv)
    out = r.apply(0.0, q, v, np.zeros(model.nv)).copy()
    episodes = 600
    for k in range(1, 4 * episodes + 1):
        cmd = out.copy()
        if k % 4 == 1:
            cmd[0] += 5.0
        out = r.apply(k * dt, q, v, cmd).copy()
        assert out[0] == pytest.approx(cmd[0] - (4.0 if k % 4 == 1 else 0.0))
    assert r.limiting_episodes == episodes and r.limited_steps == episodes
    kept = [e for e in r.events if e.kind == "torque_rate_limited"]
    assert len(kept) == MAX_KEPT_EPISODES < episodes
    assert r.metrics()["reflex_event_count"] == episodes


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



@pytest.mark.skipif(not backend.available(), reason="opspace._kernel is not built")
def test_compiled_reflexes_agree_with_the_reference_bit_for_bit(monkeypatch):
    """The kernel's cycle (backend.spec.ReflexSpec) and the numpy reference (apply_reference) on
    one model, fed the same random commands — jumps that start, continue and end
    torque-rate-limiting episodes, a velocity violation, a stop held then resumed, a tracking
    error over the threshold, a NaN error — give the same torques bit for bit, the same events,
    counts and state; the reference runs only where the kernel declines (a violation, an
    episode's first cycle, a stopped robot)."""
    model = robots.stanford_platform(backend="compiled")  # one model: the same stop law
    lim = ReflexLimits(tau_rate=2e4, v_max=(0.5,) * 3 + (2.0,) * 6, tracking_error=0.3)
    refl = {b: Reflexes(model, lim, 1e-3) for b in ("compiled", "reference")}
    calls = {"n": 0}
    reference = Reflexes.apply_reference

    def counted(self, *a, **k):
        calls["n"] += self is refl["compiled"]
        return reference(self, *a, **k)

    monkeypatch.setattr(Reflexes, "apply_reference", counted)
    rng = np.random.default_rng(3)
    q = model.neutral()
    nv, tau = q.size, np.zeros(q.size)
    out = {b: [] for b in refl}
    steps = 800
    for k in range(steps):
        tau = tau + rng.normal(0.0, 5.0, nv) + (rng.normal(0.0, 200.0, nv) if k % 37 == 0 else 0)
        v = rng.uniform(-0.4, 0.4, nv)
        if 400 <= k < 403:
            v[4] = 2.5  # over the arm's 2 rad/s: a protective stop
        err = {100: 0.5, 700: float("nan")}.get(k, 0.1)  # over the 0.3 m threshold; NaN
        rest = 110 <= k < 140 or 410 <= k < 440  # at rest after each stop: it resumes
        t = k * 1e-3
        for b, r in refl.items():
            r.resume_when_clear(t, np.zeros(nv) if rest else v, min(err, 0.1), rest_time=0.02)
            apply = r.apply if b == "compiled" else r.apply_reference
            out[b].append(apply(t, q, v, tau, err).copy())
    for b in refl:
        out[b] = np.array(out[b])
    np.testing.assert_array_equal(out["compiled"], out["reference"])
    c, r = refl["compiled"], refl["reference"]
    assert c.events == r.events and c.metrics() == r.metrics()
    kinds = [e.kind for e in r.events]
    assert {"torque_rate_limited", "tracking_error", "velocity_limit", "resumed"} <= set(kinds)
    assert r.limited_steps > 20 and r.stopped == c.stopped
    # the reference ran the declined cycles only: far fewer than all, at least one per event
    assert len(r.events) - kinds.count("resumed") <= calls["n"] < 0.3 * steps


def test_the_humanoid_stops_above_its_joint_velocity_limit():
    """The humanoid's reflexes (model_limits) have joint velocity limits (the MJCF has none):
    one joint just above VELOCITY_LIMIT triggers a protective stop naming it; just below, none;
    the stop law then brakes that joint (its torque opposes its velocity)."""
    model = hm.humanoid24()
    q = np.array(hm.POSTURES["home"])
    tau = np.zeros(model.nv)
    j = model.dof_index("l_elbow")
    for speed, stops in ((0.99 * hm.VELOCITY_LIMIT, False), (1.01 * hm.VELOCITY_LIMIT, True)):
        r = Reflexes(model, model_limits(model), 1e-3)
        v = np.zeros(model.nv)
        v[j] = speed
        r.apply(0.0, q, np.zeros(model.nv), tau)
        out = r.apply(1e-3, q, v, model.gravity(q))
        assert r.stopped is stops
        if stops:
            assert r.stop_cause == "velocity_limit" and "l_elbow" in r.events[-1].message
            braking = out - model.gravity(q)  # A (−k_v q̇), within the rate band
            assert braking[j] < 0.0
