"""Carry faults: model error in the plant (links heavier than the controller's model) and the
disturbance observer that cancels it (MuJoCo's mass matrix and bias forces against
Pinocchio's), and a carrying robot's protective stop (its reflexes, opspace.safety)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from opspace import backend, robots
from opspace.cooperation.observer import DisturbanceObserver
from opspace.errors import ConfigError
from opspace.sim import Plant

F = 1.2


@pytest.fixture(scope="module")
def heavy():
    """One platform whose links are F × the model's, the model, its port, the nominal q."""
    model = robots.stanford_platform()
    spec = robots.platform_room_spec(poses=[(0.0, 0.0, 0.0)])
    assert robots.scale_link_masses(spec, "platform1/", F) == 8  # base, pedestal, link1…6
    plant = Plant(robots.write_spec(spec, "test_heavy_links"))
    plant.reset("home")
    return plant, model, plant.port(model, "platform1/")


def _full_M(plant):
    M = np.zeros((plant.model.nv, plant.model.nv))
    mujoco.mj_fullM(plant.model, plant.data, M)
    return M


def test_scaled_links_plant_is_F_times_the_model(heavy):
    """A' = F (A − diag(armature)) + diag(armature) and g' = F g, at random arm postures:
    MuJoCo's mj_fullM and qfrc_bias of the scaled MJCF against Pinocchio's crba and gravity of
    the nominal one."""
    plant, model, port = heavy
    arm = np.diag(model.pin_model.armature)
    rng = np.random.default_rng(0)
    for _ in range(3):
        q = np.r_[rng.uniform(-1, 1, 3), rng.uniform(-1.0, 1.0, 6)]
        port.set_state(q, np.zeros(model.nv))
        mujoco.mj_forward(plant.model, plant.data)
        Mp = _full_M(plant)[np.ix_(port.vadr, port.vadr)]
        A = model.mass_matrix(q)
        np.testing.assert_allclose(Mp, F * (A - arm) + arm, atol=1e-9 * np.abs(A).max())
        np.testing.assert_allclose(plant.data.qfrc_bias[port.vadr], F * model.gravity(q),
                                   atol=1e-9 * np.abs(model.gravity(q)).max())


def test_observer_residual_is_the_model_error(heavy):
    """With ω dt = 1 the observer's estimate is the last period's residual; in the heavier plant
    (moving, arbitrary torques) it equals Γ_d = (A − A') q̈ + (b + g) − (b' + g'), from MuJoCo's
    q̈, mass matrix and bias forces and Pinocchio's."""
    plant, model, port = heavy
    plant.reset("home")
    data = model.create_data()
    obs = DisturbanceObserver(model.nv, 1.0 / plant.dt, plant.dt, limit=1e6)
    rng = np.random.default_rng(1)
    expected = None  # the last period's model error
    for _ in range(40):
        q, v = port.q().copy(), port.v().copy()
        data.update(q, v)
        tau = data.g + rng.normal(0.0, 5.0, model.nv)
        out = obs.torque(data, v, tau, np.zeros(6), "flange")
        if expected is not None:
            np.testing.assert_allclose(obs.d, expected, atol=1e-6 * np.abs(expected).max())
        obs.remember(data, v, out, "flange")
        port.apply(out)
        mujoco.mj_forward(plant.model, plant.data)
        a = plant.data.qacc[port.vadr]
        Mp = _full_M(plant)[np.ix_(port.vadr, port.vadr)]
        expected = (data.M - Mp) @ a + data.nle - plant.data.qfrc_bias[port.vadr]
        plant.step()
    assert np.abs(expected).max() > 1.0  # a real model error, not a zero


@pytest.mark.compiled
@pytest.mark.skipif(not backend.available(), reason="the compiled kernel is not built")
def test_compiled_observer_agrees_with_the_reference(heavy):
    """The kernel's period (backend.spec.ObserverSpec, :meth:`observe`) and the numpy reference
    (:meth:`observe_reference`) on the same states of the heavier plant, moving under arbitrary
    torques, with a wrist wrench: the same torques and estimates to round-off, every period run
    by the kernel; an observer of another bandwidth differs (the comparison can fail)."""
    plant, _, port = heavy
    plant.reset("home")
    model = robots.stanford_platform(backend="compiled")
    data = model.create_data()
    lim = 0.3 * model.limits.tau
    fast = DisturbanceObserver(model.nv, 40.0, plant.dt, lim, model=model)
    ref = DisturbanceObserver(model.nv, 40.0, plant.dt, lim)
    off = DisturbanceObserver(model.nv, 40.4, plant.dt, lim)
    assert fast._compiled is not None and ref._compiled is None
    calls = {"n": 0}
    spec = fast._compiled

    class Counting:  # the kernel's step, counted
        def step(self, *a):
            out = spec.step(*a)
            calls["n"] += out is not None
            return out

    fast._compiled = Counting()
    rng = np.random.default_rng(2)
    worst_off = 0.0
    for _ in range(60):
        q, v = port.q(), port.v()
        data.update(q, v)
        tau = data.g + rng.normal(0.0, 5.0, model.nv)
        W = rng.normal(0.0, 20.0, 6)
        out = fast.observe(data, v, tau, W, "flange", model.limits.tau)
        exp = ref.observe_reference(data, v, tau, W, "flange", model.limits.tau)
        worst_off = max(worst_off, float(np.abs(off.observe(data, v, tau, W, "flange",
                                                             model.limits.tau) - exp).max()))
        np.testing.assert_allclose(out, exp, rtol=0, atol=1e-10 * np.abs(exp).max())
        np.testing.assert_allclose(fast.d, ref.d, rtol=0, atol=1e-10 * max(np.abs(ref.d).max(), 1))
        port.apply(out)
        plant.step()
    assert calls["n"] == 60
    assert np.abs(ref.d).max() > 1.0  # the model error is estimated, not a zero
    assert worst_off > 1e-4


def test_observer_and_scaling_bad_input():
    with pytest.raises(ConfigError, match="observer bandwidth"):
        DisturbanceObserver(3, float("nan"), 0.001, 1.0)
    spec = robots.platform_room_spec(poses=[(0.0, 0.0, 0.0)])
    with pytest.raises(ConfigError, match="link mass factor"):
        robots.scale_link_masses(spec, "platform1/", 0.0)
    with pytest.raises(ConfigError, match="no body"):
        robots.scale_link_masses(spec, "nobody/", 1.2)


def test_carry_with_heavier_links_observer_keeps_the_error():
    """The carry's lift (the load raised 10 cm in 1 s) with the plant's platforms 20 % heavier
    than the controllers' model: with each robot's disturbance observer the load's error stays
    that of the right model (×1.5 at most); without it (k_observer = 0, the integral action
    alone) it is several times larger. The centralized controller likewise."""
    from dataclasses import replace

    from opspace.cooperation import ChannelModel, carry_scene
    from opspace.cooperation.runner import Variant, run_variant
    from opspace.scenarios.carry import make_mission

    def err(scale, k_observer=None, variant=None):
        mission = make_mission(carry_scene(2))
        if k_observer is not None:
            mission.gains = replace(mission.gains, k_observer=k_observer)
        m = run_variant(carry_scene(2, link_mass_scale=scale), mission,
                        variant or Variant("d", channel=ChannelModel(100, 0.010)),
                        duration=1.6)["metrics"]
        assert not m["load_dropped"]
        return m["object_pos_rms_m"]

    assert make_mission(carry_scene(2)).gains.k_observer > 0  # on by default
    nominal, heavy, heavy_off = err(1.0), err(F), err(F, 0.0)
    assert heavy <= 1.5 * nominal, (heavy, nominal)
    assert heavy_off > 3.0 * heavy, (heavy_off, heavy)
    # the centralized controller, the same observer on each robot's torques: within 1.5× of
    # the decentralized nominal too (the two controllers' nominal errors differ by ~3 %;
    # without its observer it was 5.7× its own nominal over the whole carry)
    c_heavy = err(F, variant=Variant("c", "centralized"))
    assert c_heavy <= 1.5 * nominal, (c_heavy, nominal)


def test_wrist_tare_removes_a_constant_bias_not_a_drift():
    """A wrist sensor reading ``true + bias``: the tare (mean of the readings while nothing is
    held) gives back the true reading once the gripper holds, exactly for a constant bias; a
    bias that grows after the tare stays, by what it grew."""
    from opspace.cooperation.observer import WristTare

    rng = np.random.default_rng(3)
    b = np.array([0.4, -1.1, 5.0, 0.02, 0.0, -0.03])
    tare = WristTare(20)
    for _ in range(50):  # nothing held: the reading is the bias (passed on as is)
        f, m = tare.reading(b[:3].copy(), b[3:].copy(), False)
        np.testing.assert_array_equal(np.concatenate((f, m)), b)
    for _ in range(5):
        w = rng.normal(size=6) * 20.0
        f, m = tare.reading(w[:3] + b[:3], w[3:] + b[3:], True)
        np.testing.assert_allclose(np.concatenate((f, m)), w, atol=1e-12)
    np.testing.assert_allclose(tare.bias, b, atol=1e-15)
    drift = WristTare(10)  # bias 5 + 2 t N along z (the fault campaign's), readings at 1 kHz
    for i in range(200):
        drift.reading(np.array([0.0, 0.0, 5.0 + 2e-3 * i]), np.zeros(3), False)
    f, _ = drift.reading(np.array([0.0, 0.0, 5.0 + 2e-3 * 1200]), np.zeros(3), True)
    assert f[2] == pytest.approx(2e-3 * (1200 - 194.5), abs=1e-9)  # grown since the tare's mean


def test_a_carrying_robots_protective_stop_stops_the_team_safely():
    """Robot 2's velocity limits made tiny mid-lift (1.2 s): its reflexes stop it (the stop law
    holds it where it stopped) and its agent raises a fault, so the team brings the load to rest
    — kept, stopped safely, the cause in the metrics; the limits restored, it resumes once at
    rest (a ``resumed`` event), holding the load where the stop left it. Robot 1's reflexes
    never act."""
    from opspace.cooperation import ChannelModel, carry_scene
    from opspace.cooperation.runner import TeamSession, Variant
    from opspace.scenarios.carry import make_mission

    scene = carry_scene(2)
    s = TeamSession(scene, make_mission(scene), Variant("d", channel=ChannelModel(100, 0.010)),
                    duration=2.8)
    rf = s.team.agents[1].reflexes
    v_max = rf.v_max.copy()
    for i in range(s.steps):
        if i == 1200:
            rf.v_max[:] = 1e-3
        if i == 1400:
            rf.v_max[:] = v_max
        s.step()
    m = s.metrics()
    assert m["stopped"] and m["stop_cause"] == "protective stop (velocity_limit)"
    assert m["stop_time_s"] == pytest.approx(1.2, abs=2e-3)
    assert m["stopped_safely"] and not m["load_dropped"]
    assert m["protective_stops"] == 1 and s.team.agents[0].reflexes.events == []
    kinds = [e.kind for e in rf.events if e.kind != "torque_rate_limited"]
    assert kinds == ["velocity_limit", "resumed"]
    assert any("robot 1:" in e and "velocity_limit" in e for e in m["reflex_events"])
