"""Augmented object: additivity against the closed-chain (KKT) dynamics, Jacobian terms, errors."""

import numpy as np
import pytest

from opspace import robots
from opspace.cooperation import AugmentedObject, RigidLoad
from opspace.cooperation.augmented import object_point_jacobian, transport, wrench_at
from opspace.errors import ConfigError, StateError


@pytest.fixture(scope="module")
def puma():
    return robots.puma560()


@pytest.fixture(scope="module")
def platform():
    return robots.stanford_platform()


def _random_team(model, n, rng, p_obj):
    """n copies of ``model`` at random states whose effectors all move one rigid object point."""
    # around the nominal posture qn (q5 = π/4: away from the wrist singularity at q5 = 0)
    q_nom = np.zeros(model.nq)
    q_nom[-6:] = robots.PUMA_POSTURES["qn"]
    qs = [q_nom + rng.uniform(-0.4, 0.4, model.nq) for _ in range(n)]
    datas = [model.create_data().update(q) for q in qs]
    fid = model.frame_id("flange")
    V = rng.normal(size=6) * 0.5  # the object's twist [v_O; ω] (m/s, rad/s)
    vs = []
    for d in datas:
        p, _ = d.frame_pose(fid)
        Jo, _ = object_point_jacobian(d.jacobian(fid), np.zeros(6), p_obj - p, np.zeros(3))
        v = np.linalg.lstsq(Jo, V, rcond=None)[0]
        if model.nv > 6:  # add a null-space velocity: the redundant robot moves internally too
            Nn = np.eye(model.nv) - np.linalg.pinv(Jo) @ Jo
            v = v + Nn @ rng.normal(size=model.nv)
        vs.append(v)
    datas = [model.create_data().update(q, v) for q, v in zip(qs, vs, strict=False)]
    return datas, fid, V


def _closed_chain_acceleration(datas, fid, p_obj, load, R_obj, omega, taus):
    """Solve the constrained dynamics of robots + rigidly held load directly (KKT system):

    A_i q̈_i + b_i + g_i = Γ_i − J_o,iᵀ W_i,   Λ_L a + μ_L + p_L = Σ W_i,   J_o,i q̈_i + J̇_o,i q̇_i = a.
    """
    n = len(datas)
    nvs = [d.model.nv for d in datas]
    nq = sum(nvs)
    size = nq + 6 + 6 * n
    K = np.zeros((size, size))
    rhs = np.zeros(size)
    ld = load.dynamics(R_obj, omega)
    off = 0
    for i, d in enumerate(datas):
        nv = nvs[i]
        p, _ = d.frame_pose(fid)
        J = d.jacobian(fid)
        Jo, a_bias = object_point_jacobian(J, d.frame_Jdot_v(fid), p_obj - p, J[3:] @ d.v)
        w = nq + 6 + 6 * i
        K[off:off + nv, off:off + nv] = d.M
        K[off:off + nv, w:w + 6] = Jo.T
        rhs[off:off + nv] = taus[i] - d.nle
        K[w:w + 6, off:off + nv] = Jo  # constraint rows
        K[w:w + 6, nq:nq + 6] = -np.eye(6)
        rhs[w:w + 6] = -a_bias
        K[nq:nq + 6, w:w + 6] = -np.eye(6)  # load: Λ_L a − Σ W_i = −μ_L − p_L
        off += nv
    K[nq:nq + 6, nq:nq + 6] = ld.Lambda
    rhs[nq:nq + 6] = -ld.mu - ld.p
    x = np.linalg.solve(K, rhs)
    return x[nq:nq + 6]


@pytest.mark.parametrize("which,n", [("puma", 2), ("puma", 3), ("platform", 2), ("platform", 3)])
def test_additivity_matches_closed_chain(request, which, n):
    model = request.getfixturevalue(which)
    rng = np.random.default_rng(7 + n)
    load = RigidLoad.box(6.0, (0.4, 0.2, 0.05))
    aug = AugmentedObject(load, n)
    for _ in range(3):
        p_obj = np.array([0.3, 0.1, 0.9]) + rng.normal(size=3) * 0.05
        datas, fid, V = _random_team(model, n, rng, p_obj)
        R_obj = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        R_obj *= np.sign(np.linalg.det(R_obj))
        effs = [aug.effector(d, fid, p_obj - d.frame_pose(fid)[0]) for d in datas]
        assert all(e.rank == 6 for e in effs)  # full rank: Λ_i is the exact inverse
        ad = aug.combine(R_obj, V[3:], effs)
        # random operational forces at O, each robot applying its own through Γ_i = J_o,iᵀ F_i
        Fs = [rng.normal(size=6) * 30 for _ in range(n)]
        taus = [e.J.T @ F for e, F in zip(effs, Fs, strict=False)]
        a_direct = _closed_chain_acceleration(datas, fid, p_obj, load, R_obj, V[3:], taus)
        a_model = ad.acceleration(np.sum(Fs, axis=0))
        np.testing.assert_allclose(a_model, a_direct, rtol=1e-7, atol=1e-7 * np.abs(a_direct).max())
        # and a null-space torque of any robot changes nothing at O (dynamic consistency)
        taus2 = [t + e.N.T @ rng.normal(size=len(t)) * 20 for t, e in zip(taus, effs, strict=False)]
        a2 = _closed_chain_acceleration(datas, fid, p_obj, load, R_obj, V[3:], taus2)
        np.testing.assert_allclose(a2, a_direct, rtol=1e-7, atol=1e-7 * np.abs(a_direct).max())
        # F_⊕ = Λ_⊕ F* + μ_⊕ + p_⊕ produces exactly F*
        F_star = rng.normal(size=6)
        np.testing.assert_allclose(ad.acceleration(ad.force(F_star)), F_star, atol=1e-9)


def test_from_tasks_reuses_the_robots_own_cycles(platform):
    """Λ_⊕ and μ_⊕ + p_⊕ taken from the robots' carrying controllers (what their own servo
    cycles computed at O) equal the direct computation of :meth:`AugmentedObject.effector`."""
    from opspace.cooperation.grasp import GraspFrame
    from opspace.cooperation.mission import CarryGains
    from opspace.recipes import carry_controller

    rng = np.random.default_rng(21)
    load = RigidLoad.box(8.0, (0.4, 0.2, 0.02))
    aug = AugmentedObject(load, 2)
    p_obj = np.array([0.3, 0.1, 0.9])
    datas, fid, V = _random_team(platform, 2, rng, p_obj)
    R_obj = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R_obj *= np.sign(np.linalg.det(R_obj))
    tasks = []
    for d in datas:
        ctl, task = carry_controller(platform, CarryGains())
        p_f, R_f = d.frame_pose(fid)
        task.set_grasp(GraspFrame.from_poses(p_f, R_f, p_obj, R_obj))
        task.set_target(p_obj + rng.normal(size=3) * 0.01, R_obj, rng.normal(size=6) * 0.1)
        ctl.compute(d.q, d.v)
        tasks.append(task)
    Lam, h = aug.from_tasks(R_obj, V[3:], tasks)
    ad = aug.combine(R_obj, V[3:], [aug.effector(d, fid, p_obj - d.frame_pose(fid)[0])
                                    for d in datas])
    np.testing.assert_allclose(Lam, ad.Lambda, rtol=1e-8, atol=1e-8 * np.abs(ad.Lambda).max())
    np.testing.assert_allclose(h, ad.mu + ad.p, rtol=1e-8, atol=1e-8 * np.abs(ad.p).max())


def test_non_redundant_lambda_is_kinetic_energy(puma):
    """Fixed PUMAs (6 × 6 J_o): Λ_⊕ = Λ_L + Σ J_o,i⁻ᵀ A_i J_o,i⁻¹ (kinetic energy of the chain)."""
    rng = np.random.default_rng(3)
    load = RigidLoad(4.0, np.diag([0.1, 0.2, 0.25]))
    p_obj = np.array([0.4, 0.0, 0.8])
    datas, fid, V = _random_team(puma, 2, rng, p_obj)
    aug = AugmentedObject(load, 2)
    effs = [aug.effector(d, fid, p_obj - d.frame_pose(fid)[0]) for d in datas]
    R = np.eye(3)
    ad = aug.combine(R, V[3:], effs)
    direct = load.dynamics(R, V[3:]).Lambda.copy()
    for e, d in zip(effs, datas, strict=False):
        Ji = np.linalg.inv(e.J)
        direct += Ji.T @ d.M @ Ji
    np.testing.assert_allclose(ad.Lambda, direct, rtol=1e-8)
    # kinetic energy of the chain for the twist V equals ½ Vᵀ Λ_⊕ V
    T = 0.5 * V @ load.dynamics(R, V[3:]).Lambda @ V + sum(0.5 * d.v @ d.M @ d.v for d in datas)
    assert T == pytest.approx(0.5 * V @ ad.Lambda @ V, rel=1e-8)


def test_object_point_jdot_by_finite_difference(platform):
    rng = np.random.default_rng(11)
    q = platform.neutral() + rng.uniform(-0.5, 0.5, platform.nq)
    v = rng.normal(size=platform.nv)
    fid = platform.frame_id("flange")
    r_local = np.array([0.1, -0.05, 0.3])

    def point_twist(qq):
        d = platform.create_data().update(qq, v)
        _, R = d.frame_pose(fid)
        Jo, _ = object_point_jacobian(d.jacobian(fid), np.zeros(6), R @ r_local, np.zeros(3))
        return Jo @ v

    d = platform.create_data().update(q, v)
    _, R = d.frame_pose(fid)
    J = d.jacobian(fid)
    _, a = object_point_jacobian(J, d.frame_Jdot_v(fid), R @ r_local, J[3:] @ v)
    eps = 1e-6
    fd = (point_twist(q + eps * v) - point_twist(q - eps * v)) / (2 * eps)
    np.testing.assert_allclose(a, fd, atol=1e-5)


def test_transport_and_wrench_at_agree():
    rng = np.random.default_rng(0)
    r, f, m = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
    # a wrench at O = p + r, expressed at p, is Tᵀ [f; m]
    np.testing.assert_allclose(wrench_at(f, m, r, np.zeros(3)), transport(r).T @ np.r_[f, m])


def test_errors():
    with pytest.raises(ConfigError):
        RigidLoad(-1.0, np.eye(3))
    with pytest.raises(ConfigError):
        RigidLoad(1.0, -np.eye(3))
    with pytest.raises(StateError):
        RigidLoad(1.0, np.full((3, 3), np.nan))
    aug = AugmentedObject(RigidLoad.box(1.0, (0.1, 0.1, 0.1)), 2)
    with pytest.raises(StateError):
        aug.combine(np.eye(3), np.zeros(3), [])
    with pytest.raises(ConfigError):
        AugmentedObject("box", 2)
