"""Virtual linkage (Williams & Khatib 1993): every check is against an independent computation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from opspace.cooperation import VirtualLinkage
from opspace.errors import ConfigError, StateError

CONTACTS = ("point", "surface")


def random_points(n: int, seed: int, offset=(3.0, -2.0, 1.0)) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 3)) + np.asarray(offset)


def resultant(points, f, m=None):
    """Σ f_i and Σ (p_i − c) × f_i + Σ m_i, written out grasp by grasp."""
    c = sum(points) / len(points)
    F, M = np.zeros(3), np.zeros(3)
    for i, p in enumerate(points):
        F += f[i]
        M += np.cross(p - c, f[i])
        if m is not None:
            M += m[i]
    return F, M


def well_spread(p: np.ndarray) -> bool:
    """Grasp sets far from every degeneracy (so that 1e-9 tolerances are meaningful)."""
    n = len(p)
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(n, 1)]
    if d.max() < 0.1 or d.min() < 0.1 * d.max():
        return False
    s = np.linalg.svd(p - p.mean(0), compute_uv=False)
    return n == 2 or (s[1] > 0.2 * s[0] and (n == 3 or s[2] > 0.2 * s[0]))


# -- G G⁻¹ = I --------------------------------------------------------------------------------


@pytest.mark.parametrize("contact", CONTACTS)
@pytest.mark.parametrize("n", [2, 3, 4, 5, 6])
@pytest.mark.parametrize("seed", range(5))
def test_G_times_G_inv_is_identity(n, contact, seed):
    vl = VirtualLinkage(random_points(n, seed), contact)
    k = 3 * n * (2 if contact == "surface" else 1)
    assert vl.G.shape == vl.G_inv.shape == (k, k)
    assert vl.n_members == (1 if n == 2 else 3 * (n - 2))
    np.testing.assert_allclose(vl.G @ vl.G_inv, np.eye(k), atol=1e-10)
    np.testing.assert_allclose(vl.G_inv @ vl.G, np.eye(k), atol=1e-10)


point_sets = st.integers(2, 5).flatmap(
    lambda n: arrays(np.float64, (n, 3), elements=st.floats(-2.0, 2.0)))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(p=point_sets, contact=st.sampled_from(CONTACTS),
       offset=arrays(np.float64, 3, elements=st.floats(-50.0, 50.0)))
def test_G_times_G_inv_is_identity_hypothesis(p, contact, offset):
    assume(well_spread(p))
    vl = VirtualLinkage(p + offset, contact)
    k = vl.G.shape[0]
    np.testing.assert_allclose(vl.G @ vl.G_inv, np.eye(k), atol=1e-9)


# -- rows of G are what they claim ------------------------------------------------------------


@pytest.mark.parametrize("contact", CONTACTS)
@pytest.mark.parametrize("n", [3, 4, 5])
def test_resultant_rows_of_G(n, contact):
    """The first six rows of G give Σf and the moment about the centroid."""
    p = random_points(n, 11)
    vl = VirtualLinkage(p, contact)
    rng = np.random.default_rng(1)
    f = rng.normal(size=(n, 3))
    m = rng.normal(size=(n, 3)) if contact == "surface" else None
    x = vl.G @ (np.concatenate([f.ravel(), m.ravel()]) if m is not None else f.ravel())
    F, M = resultant(p, f, m)
    np.testing.assert_allclose(x[:3], F, atol=1e-12)
    np.testing.assert_allclose(x[3:6], M, atol=1e-12)
    np.testing.assert_allclose(vl.resultant(f, m), (F, M), atol=1e-12)


# -- internal forces produce no resultant ------------------------------------------------------


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(p=point_sets, contact=st.sampled_from(CONTACTS), seed=st.integers(0, 2**32 - 1))
def test_internal_forces_have_zero_resultant(p, contact, seed):
    assume(well_spread(p))
    p = p + np.array([1.0, 2.0, 0.5])
    vl = VirtualLinkage(p, contact)
    rng = np.random.default_rng(seed)
    t = rng.normal(scale=10.0, size=vl.n_members)
    mi = rng.normal(scale=5.0, size=vl.n_internal_moments) if contact == "surface" else None
    f, m = vl.grasp_forces(np.zeros(3), np.zeros(3), t, mi)
    F, M = resultant(p, f, m)
    np.testing.assert_allclose(F, 0.0, atol=1e-9)
    np.testing.assert_allclose(M, 0.0, atol=1e-9)
    back = vl.internal_forces(f, m if contact == "surface" else None)
    np.testing.assert_allclose(back.tensions, t, atol=1e-9)
    if contact == "surface":
        np.testing.assert_allclose(back.moments, mi, atol=1e-9)


@pytest.mark.parametrize("contact", CONTACTS)
@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_grasp_forces_realise_the_requested_resultant(n, contact):
    p = random_points(n, 7)
    vl = VirtualLinkage(p, contact)
    F_d, M_d = np.array([1.0, -2.0, 9.81]), np.array([0.3, -0.1, 0.2])
    if n == 2 and contact == "point":  # two point contacts cannot twist about their line
        x = vl.frame[:, 0]
        M_d = M_d - (M_d @ x) * x
    t = np.arange(1.0, vl.n_members + 1)
    f, m = vl.grasp_forces(F_d, M_d, t)
    F, M = resultant(p, f, m)
    np.testing.assert_allclose(F, F_d, atol=1e-10)
    np.testing.assert_allclose(M, M_d, atol=1e-10)
    np.testing.assert_allclose(vl.internal_forces(f, m if contact == "surface" else None)
                               .tensions, t, atol=1e-10)


def test_two_point_contacts_discard_moment_about_the_line():
    p = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]])
    vl = VirtualLinkage(p, "point")
    f, _ = vl.grasp_forces(np.zeros(3), np.array([5.0, 0.0, 0.0]), [0.0])
    np.testing.assert_allclose(f, 0.0, atol=1e-15)


# -- tensions against hand statics -------------------------------------------------------------


@pytest.mark.parametrize("contact", CONTACTS)
@pytest.mark.parametrize("s", [1.0, 37.5])
def test_pure_squeeze_and_pull_along_the_line(contact, s):
    p = np.array([[0.2, -0.4, 0.9], [1.1, 0.3, 1.4]])
    e = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    vl = VirtualLinkage(p, contact)
    pull = np.array([-s * e, s * e])  # points pulled apart: tension +s
    squeeze = -pull  # points pushed together: compression, tension −s
    for f, t in ((pull, s), (squeeze, -s)):
        F, M = resultant(p, f)
        np.testing.assert_allclose(F, 0.0, atol=1e-12)
        np.testing.assert_allclose(M, 0.0, atol=1e-12)
        out = vl.internal_forces(f)
        np.testing.assert_allclose(out.tensions, [t], atol=1e-12)
        np.testing.assert_allclose(out.moments, 0.0, atol=1e-12)


@pytest.mark.parametrize("contact", CONTACTS)
def test_squeeze_between_two_grasps_of_a_triangle(contact):
    """Equal and opposite forces along member (0, 2) load that member only."""
    p = random_points(3, 5)
    vl = VirtualLinkage(p, contact)
    e = (p[2] - p[0]) / np.linalg.norm(p[2] - p[0])
    f = np.array([4.0 * e, np.zeros(3), -4.0 * e])  # squeeze of 4 N
    t = vl.internal_forces(f).tensions
    expected = {(0, 1): 0.0, (0, 2): -4.0, (1, 2): 0.0}
    np.testing.assert_allclose(t, [expected[mb] for mb in vl.members], atol=1e-12)


def test_equilateral_triangle_radial_pull():
    """Outward radial force F at each vertex: two members at 30° balance it, T = F/√3."""
    a = np.deg2rad([90.0, 210.0, 330.0])
    c = np.array([0.5, 0.5, 1.0])
    u = np.column_stack([np.cos(a), np.sin(a), np.zeros(3)])
    F = 12.0
    vl = VirtualLinkage(c + 0.4 * u, "point")
    np.testing.assert_allclose(vl.internal_forces(F * u).tensions, F / np.sqrt(3.0), rtol=1e-12)


def test_regular_tetrahedron_radial_pull():
    """Outward radial force F: three members at arccos√(2/3) from the radius, T = F/√6."""
    u = np.array([[1, 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]]) / np.sqrt(3.0)
    F = 6.0
    vl = VirtualLinkage(2.0 + 0.3 * u, "surface")
    out = vl.internal_forces(F * u)
    assert vl.members == [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)]
    np.testing.assert_allclose(out.tensions, F / np.sqrt(6.0), rtol=1e-12)
    np.testing.assert_allclose(out.moments, 0.0, atol=1e-12)


def test_tension_row_is_the_joint_equilibrium():
    """At every joint, the applied internal force is balanced by its members:
    f_i = Σ_j t_ij e_ji (statics of the linkage, written member by member)."""
    p = random_points(5, 3)
    vl = VirtualLinkage(p, "point")
    t = np.random.default_rng(2).normal(size=vl.n_members)
    f = np.zeros((5, 3))
    for tij, (i, j) in zip(t, vl.members, strict=True):
        e = (p[j] - p[i]) / np.linalg.norm(p[j] - p[i])
        f[i] -= tij * e
        f[j] += tij * e
    np.testing.assert_allclose(vl.internal_forces(f).tensions, t, atol=1e-12)
    np.testing.assert_allclose(vl.grasp_forces(np.zeros(3), np.zeros(3), t).forces, f, atol=1e-12)


# -- two-grasp closed forms --------------------------------------------------------------------


@pytest.mark.parametrize("contact", CONTACTS)
@pytest.mark.parametrize("seed", range(4))
def test_two_grasp_closed_form_matches_pseudo_inverse(contact, seed):
    vl = VirtualLinkage(random_points(2, seed), contact)
    np.testing.assert_allclose(vl.G_inv, np.linalg.pinv(vl.G), atol=1e-12)


def test_two_grasp_surface_internal_moments():
    """τ = ½ (m_1 − m_0)·x and the bending moments m_i·y, m_i·z in the line frame."""
    p = random_points(2, 9)
    vl = VirtualLinkage(p, "surface")
    R = vl.frame
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-15)
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(R[:, 0], (p[1] - p[0]) / np.linalg.norm(p[1] - p[0]))
    x, y, z = R.T
    m = np.random.default_rng(4).normal(size=(2, 3))
    out = vl.internal_forces(np.zeros((2, 3)), m)
    np.testing.assert_allclose(out.moments,
                               [0.5 * (m[1] - m[0]) @ x, m[0] @ y, m[0] @ z, m[1] @ y, m[1] @ z],
                               atol=1e-12)


def test_erroneous_two_point_contact_inverse_fails():
    """Guard against the erroneous two-point-contact G⁻¹ in circulation: moment columns scaled by
    l instead of 1/l and the tension column [x; x] instead of [−x; x]."""
    p = np.array([[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]])
    vl = VirtualLinkage(p, "point")
    length = 0.8
    x, y, z = vl.frame.T
    wrong = vl.G_inv.copy()
    wrong[:, 3] = np.concatenate([length * z, -length * z])
    wrong[:, 4] = np.concatenate([-length * y, length * y])
    wrong[:, 5] = np.concatenate([x, x])
    assert not np.allclose(vl.G @ wrong, np.eye(6))
    np.testing.assert_allclose(vl.G @ vl.G_inv, np.eye(6), atol=1e-15)


# -- validation --------------------------------------------------------------------------------


@pytest.mark.parametrize(("points", "match"), [
    (np.zeros((1, 3)), "at least 2"),
    (np.zeros((3, 2)), "shape"),
    (np.zeros(6), "shape"),
    ([[0, 0, 0], [np.nan, 0, 0]], "non-finite"),
    ([[1, 2, 3], [1, 2, 3]], "coincide"),
    ([[0, 0, 0], [1, 0, 0], [1, 0, 0]], "grasp points 1 and 2 coincide"),
    ([[0, 0, 0], [1, 1, 1], [2, 2, 2]], "collinear"),
    ([[0, 0, 0], [1, 1, 1], [2, 2, 2 + 1e-9]], "collinear"),
    ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "coplanar"),
    ([[0, 0, 1], [1, 0, 1], [0, 1, 1], [1, 1, 1], [2, 3, 1]], "coplanar"),
])
def test_degenerate_points_raise_config_error(points, match):
    with pytest.raises(ConfigError, match=match):
        VirtualLinkage(points)


def test_bad_contact_and_arrays():
    with pytest.raises(ConfigError, match="contact"):
        VirtualLinkage(random_points(3, 0), "line")
    vl = VirtualLinkage(random_points(3, 0), "point")
    with pytest.raises(StateError, match="f must have shape"):
        vl.internal_forces(np.zeros((2, 3)))
    with pytest.raises(StateError, match="non-finite"):
        vl.internal_forces(np.full(9, np.inf))
    with pytest.raises(StateError, match="point-contact"):
        vl.internal_forces(np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(StateError, match="tensions"):
        vl.grasp_forces(np.zeros(3), np.zeros(3), np.zeros(2))
    with pytest.raises(StateError, match="internal_moments"):
        VirtualLinkage(random_points(3, 0), "surface").grasp_forces(
            np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(5))


def test_matrices_are_read_only():
    vl = VirtualLinkage(random_points(3, 0))
    with pytest.raises(ValueError):
        vl.G[0, 0] = 1.0


@pytest.mark.parametrize("n", [2, 3, 4])
def test_load_share_split_and_internal_in_world_axes(n):
    """LoadShare (the servo loop's precomputed G⁻¹ with the moment taken about the centre of
    mass, rotated by the load's orientation): the split's wrenches have the asked resultant at
    the centre of mass (summed grasp by grasp in world axes) and internal forces, and
    ``internal`` reads those back; both agree with VirtualLinkage built in world axes."""
    from opspace.cooperation import LoadShare, RigidLoad

    rng = np.random.default_rng(n)
    pts = random_points(n, 40 + n, offset=(0.0, 0.0, 0.0)) * 0.5
    share = LoadShare(RigidLoad.box(5.0, (0.4, 0.3, 0.1)), pts)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    x = rng.normal(size=3)  # the load's centre of mass in the world
    W = rng.normal(size=6) * 20
    t, mi = rng.normal(size=share.n_members) * 10, rng.normal(size=share.n_moments)
    w = share.split(R, W, t, mi)
    world = x + pts @ R.T
    F = w[:, :3].sum(axis=0)
    M = sum(np.cross(p - x, f) for p, f in zip(world, w[:, :3], strict=True)) + w[:, 3:].sum(0)
    np.testing.assert_allclose(np.concatenate([F, M]), W, atol=1e-9)
    t2, m2 = share.internal(R, w)
    np.testing.assert_allclose(t2, t, atol=1e-9)
    np.testing.assert_allclose(m2, mi, atol=1e-9)
    # tensions: the same as the world-frame linkage's (rotation invariant); the internal
    # moments are in load axes there, world axes here (N ≥ 3: the grasp moments themselves)
    ref = VirtualLinkage(world, "surface").internal_forces(w[:, :3], w[:, 3:])
    np.testing.assert_allclose(ref.tensions, t, atol=1e-9)
    # the servo loop's right-hand side: the load's own Newton–Euler wrench, in load axes
    F_star, twist, gain = rng.normal(size=6), rng.normal(size=6), 0.7
    ld = share.load.dynamics(R, twist[3:])
    W_L = gain * (ld.Lambda @ F_star + ld.mu + ld.p)
    b = share.rhs(R, twist, F_star, gain, t, mi)
    np.testing.assert_allclose(b, np.concatenate([R.T @ W_L[:3], R.T @ W_L[3:], t, mi]),
                               atol=1e-9)
    np.testing.assert_allclose(share.split_rhs(R, b), share.split(R, W_L, t, mi), atol=1e-9)
    # one robot's row of it, moved to the centre of mass (s: its grasp point − O, load axes)
    w_b = share.split_rhs(np.eye(3), b)
    for i, s in enumerate(pts):
        np.testing.assert_allclose(share.own_map(i, s) @ b, np.concatenate(
            [w_b[i, :3], w_b[i, 3:] + np.cross(s, w_b[i, :3])]), atol=1e-9)


@pytest.mark.parametrize("n", [2, 3])
def test_split_wrenches_at_the_centre_of_mass_sum_to_the_loads_own_wrench(n):
    """SplitWrenches with every robot's LoadShare.own_map stacked (a centralized controller's
    rows): each block is that grasp's wrench of the split (world axes) moved to the centre of
    mass, and the blocks sum to the load's Newton–Euler wrench gain (Λ_L F* + μ_L + p_L)."""
    from opspace.cooperation import LoadShare, RigidLoad
    from opspace.cooperation.grasp import SplitWrenches, wrench_to_point

    rng = np.random.default_rng(20 + n)
    pts = rng.normal(size=(n, 3)) * 0.4
    share = LoadShare(RigidLoad.box(7.0, (0.4, 0.3, 0.1)), pts)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    twist, F_star, gain = rng.normal(size=6), rng.normal(size=6) * 3, 0.7
    t, mi = rng.normal(size=share.n_members) * 10, rng.normal(size=share.n_moments)
    rows = np.vstack([share.own_map(i, s) for i, s in enumerate(pts)])
    b, W = SplitWrenches(share, rows)(R, twist, F_star, gain, t, mi)
    np.testing.assert_array_equal(b, share.rhs(R, twist, F_star, gain, t, mi))
    w = share.split_rhs(R, b)  # about each grasp, world axes
    for i in range(n):
        np.testing.assert_allclose(W[6 * i:6 * i + 6], wrench_to_point(w[i], R @ pts[i], 0.0),
                                   atol=1e-9)
    ld = share.load.dynamics(R, twist[3:])
    np.testing.assert_allclose(W.reshape(n, 6).sum(axis=0),
                               gain * (ld.Lambda @ F_star + ld.mu + ld.p), atol=1e-9)
