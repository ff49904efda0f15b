"""Elastic-strip geometry: distances, gradients, repulsion, protective hulls.

Every check is against an independent computation: dense sampling of the obstacle (brute force),
closed forms, finite differences, and MuJoCo's own geom poses for the hulls.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opspace.errors import ConfigError, FrameNotFoundError, StateError
from opspace.strips.geometry import (
    Obstacles,
    distance_matrix,
    nearest_obstacle,
    nearest_sphere,
    point_box_distances,
    point_capsule_distances,
    point_sphere_distances,
    repulsion,
    repulsive_force,
    repulsive_potential,
    sphere_distances,
    surface_distances,
)
from opspace.strips.hull import ProtectiveHull, geom_signed_distance, protective_hull_from_mujoco


def rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


def fd_gradient(f, x, eps=1e-6):
    """Central differences of a function (P,3) → (P,) applied row-wise."""
    g = np.zeros_like(x)
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        g[:, k] = (f(x + e) - f(x - e)) / (2 * eps)
    return g


# ---------------------------------------------------------------------------------------------
# independent surface samplers (geom frame, MuJoCo conventions: axis along z, half sizes)
# ---------------------------------------------------------------------------------------------


def box_surface(h, n=25):
    """Grid points on the 6 faces of a box of half sizes h, edges and corners included."""
    u = np.linspace(-1.0, 1.0, n)
    A, B = np.meshgrid(u, u, indexing="ij")
    pts = []
    for k in range(3):
        i, j = [m for m in range(3) if m != k]
        for s in (-1.0, 1.0):
            p = np.zeros((A.size, 3))
            p[:, i], p[:, j], p[:, k] = A.ravel() * h[i], B.ravel() * h[j], s * h[k]
            pts.append(p)
    return np.vstack(pts)


def cylinder_surface(r, h, n=48):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(-h, h, n // 2)
    T, Z = np.meshgrid(th, z, indexing="ij")
    side = np.stack([r * np.cos(T).ravel(), r * np.sin(T).ravel(), Z.ravel()], 1)
    rho = np.linspace(0, r, n // 4)
    T2, P2 = np.meshgrid(th, rho, indexing="ij")
    disc = np.stack([P2.ravel() * np.cos(T2).ravel(), P2.ravel() * np.sin(T2).ravel()], 1)
    caps = [np.column_stack([disc, np.full(len(disc), s * h)]) for s in (-1, 1)]
    return np.vstack([side, *caps])


def sphere_surface(r, n=400, centre=(0.0, 0.0, 0.0)):
    i = np.arange(n) + 0.5
    z = 1 - 2 * i / n
    phi = i * np.pi * (3 - np.sqrt(5))
    s = np.sqrt(1 - z * z)
    return np.asarray(centre) + r * np.stack([s * np.cos(phi), s * np.sin(phi), z], 1)


def capsule_surface(r, h, n=48):
    th = np.linspace(0, 2 * np.pi, n, endpoint=False)
    z = np.linspace(-h, h, n // 2)
    T, Z = np.meshgrid(th, z, indexing="ij")
    side = np.stack([r * np.cos(T).ravel(), r * np.sin(T).ravel(), Z.ravel()], 1)
    s = sphere_surface(r, 300)
    return np.vstack([side, s[s[:, 2] >= 0] + [0, 0, h], s[s[:, 2] <= 0] - [0, 0, h]])


def geom_surface(kind, size):
    return {"box": lambda: box_surface(size[:3]),
            "cylinder": lambda: cylinder_surface(size[0], size[1]),
            "capsule": lambda: capsule_surface(size[0], size[1]),
            "sphere": lambda: sphere_surface(size[0])}[kind]()


# ---------------------------------------------------------------------------------------------
# point-to-primitive distances
# ---------------------------------------------------------------------------------------------


def test_point_sphere_closed_form():
    rng = np.random.default_rng(1)
    x, c, r = rng.normal(size=(20, 3)), rng.normal(size=(4, 3)), rng.uniform(0.1, 0.5, 4)
    d, g = point_sphere_distances(x, c, r)
    for p in range(20):
        for s in range(4):
            v = x[p] - c[s]
            assert d[p, s] == pytest.approx(np.linalg.norm(v) - r[s], abs=1e-12)
            np.testing.assert_allclose(g[p, s], v / np.linalg.norm(v), atol=1e-12)


def test_point_capsule_against_dense_axis_sampling():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    r = np.array([0.1, 0.3, 0.05])
    x = rng.normal(scale=1.5, size=(50, 3))
    d, _ = point_capsule_distances(x, a, b, r)
    t = np.linspace(0, 1, 50001)
    for c in range(3):
        seg = a[c] + t[:, None] * (b[c] - a[c])
        for p in range(50):
            brute = np.sqrt(((seg - x[p]) ** 2).sum(1)).min() - r[c]
            assert d[p, c] == pytest.approx(brute, abs=5e-5)


def test_point_capsule_degenerate_is_a_sphere_and_axis_gradient_is_unit():
    a = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    b = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    x = np.array([[0.3, 0.4, 0.0], [0.0, 0.0, 0.5]])
    d, g = point_capsule_distances(x, a, b, [0.1, 0.2])
    assert d[0, 0] == pytest.approx(0.4)  # |(0.3,0.4,0)| − 0.1
    assert d[1, 1] == pytest.approx(-0.2)  # on the axis: −radius
    np.testing.assert_allclose(np.linalg.norm(g, axis=2), 1.0)
    assert abs(g[1, 1] @ (b[1] - a[1])) < 1e-12  # sub-gradient ⟂ axis


def test_point_box_closed_forms():
    h = np.array([0.3, 0.2, 0.1])
    R, c = np.eye(3), np.zeros(3)
    cases = {  # point: exact signed distance
        (0.5, 0.0, 0.0): 0.2,                      # along a face normal
        (0.0, 0.0, 0.0): -0.1,                     # centre: minus the smallest half size
        (0.3 + 0.1, 0.2 + 0.2, 0.1 + 0.2): 0.3,    # beyond a corner: |(0.1,0.2,0.2)|
        (0.25, 0.0, 0.05): -0.05,                  # inside, nearest face ±x or ±z
        (0.3, 0.2, 0.1): 0.0,                      # on the corner
    }
    x = np.array(list(cases))
    d, g = point_box_distances(x, c, R, h)
    np.testing.assert_allclose(d[:, 0], list(cases.values()), atol=1e-12)
    np.testing.assert_allclose(g[0, 0], [1, 0, 0])
    np.testing.assert_allclose(g[2, 0], np.array([0.1, 0.2, 0.2]) / 0.3)
    np.testing.assert_allclose(np.linalg.norm(g, axis=2), 1.0)


def test_point_box_against_dense_surface_sampling():
    rng = np.random.default_rng(3)
    B = 3
    c = rng.normal(size=(B, 3))
    R = np.array([rotation(rng) for _ in range(B)])
    h = rng.uniform(0.05, 0.4, size=(B, 3))
    x = rng.normal(scale=0.8, size=(40, 3)) + c[0]
    d, _ = point_box_distances(x, c, R, h)
    for b in range(B):
        surf = box_surface(h[b], n=101) @ R[b].T + c[b]
        spacing = 2 * h[b].max() / 100
        loc = (x - c[b]) @ R[b]
        inside = np.all(np.abs(loc) < h[b], axis=1)
        brute = np.sqrt(((x[:, None] - surf[None]) ** 2).sum(2)).min(1)
        brute = np.where(inside, -brute, brute)
        np.testing.assert_allclose(d[:, b], brute, atol=spacing)
        assert np.all((d[:, b] < 0) == inside)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_point_box_matches_clamp_projection(seed):
    """Outside: distance to the clamped point; inside: minus the smallest face depth."""
    rng = np.random.default_rng(seed)
    R, c, h = rotation(rng), rng.normal(size=3), rng.uniform(0.01, 1.0, 3)
    x = c + rng.normal(size=(16, 3))
    d, g = point_box_distances(x, c[None], R[None], h[None])
    loc = (x - c) @ R
    clamped = np.clip(loc, -h, h)
    out = np.linalg.norm(loc - clamped, axis=1)
    depth = (h - np.abs(loc)).min(axis=1)
    expect = np.where(out > 0, out, -depth)
    np.testing.assert_allclose(d[:, 0], expect, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(g[:, 0], axis=1), 1.0, atol=1e-12)


def test_gradients_by_finite_differences():
    rng = np.random.default_rng(4)
    obs = Obstacles(
        sphere_centres=rng.normal(size=(2, 3)), sphere_radii=[0.2, 0.1],
        capsule_a=rng.normal(size=(2, 3)), capsule_b=rng.normal(size=(2, 3)),
        capsule_radii=[0.1, 0.05],
        box_centres=rng.normal(size=(2, 3)), box_rotations=[rotation(rng), rotation(rng)],
        box_half_sizes=rng.uniform(0.1, 0.4, size=(2, 3)))
    x = rng.normal(scale=1.5, size=(60, 3))
    rho = rng.uniform(0, 0.1, 60)
    D, G = surface_distances(x, rho, obs)
    np.testing.assert_allclose(np.linalg.norm(G, axis=2), 1.0, atol=1e-12)
    for j in range(obs.n):
        fd = fd_gradient(lambda y, j=j: surface_distances(y, rho, obs)[0][:, j], x)
        # skip the rare points within eps of a non-smooth set (box medial surface)
        ok = np.abs(np.linalg.norm(fd, axis=1) - 1.0) < 1e-4
        assert ok.mean() > 0.9
        np.testing.assert_allclose(G[ok, j], fd[ok], atol=1e-5)


# ---------------------------------------------------------------------------------------------
# query spheres, nearest obstacle, sphere sets
# ---------------------------------------------------------------------------------------------


def scene(rng):
    return Obstacles(
        sphere_centres=[[1.0, 0.0, 0.5]], sphere_radii=[0.1],
        capsule_a=[[0.0, 1.0, 0.0], [-1, -1, 0]], capsule_b=[[0.0, 1.0, 1.8], [-1, -1, 1]],
        capsule_radii=[0.2, 0.1],
        box_centres=[[0.0, -1.0, 0.4]], box_rotations=[rotation(rng)],
        box_half_sizes=[[0.4, 0.3, 0.4]], human=[False, True, False, False])


def test_surface_distances_layout_and_nearest():
    rng = np.random.default_rng(5)
    obs = scene(rng)
    x = rng.uniform(-1.5, 1.5, size=(30, 3))
    rho = rng.uniform(0.0, 0.2, 30)
    D, G = surface_distances(x, rho, obs)
    assert D.shape == (30, 4) and G.shape == (30, 4, 3)
    ds, _ = point_sphere_distances(x, obs.sphere_centres, obs.sphere_radii)
    dc, _ = point_capsule_distances(x, obs.capsule_a, obs.capsule_b, obs.capsule_radii)
    db, _ = point_box_distances(x, obs.box_centres, obs.box_rotations, obs.box_half_sizes)
    np.testing.assert_allclose(D, np.hstack([ds, dc, db]) - rho[:, None], atol=1e-14)
    cl = nearest_obstacle(x, rho, obs)
    np.testing.assert_array_equal(cl.index, D.argmin(1))
    np.testing.assert_allclose(cl.distance, D.min(1))
    np.testing.assert_allclose(cl.gradient, G[np.arange(30), D.argmin(1)])
    assert obs.kind(1) == ("capsule", 0) and obs.kind(3) == ("box", 0)
    hum = nearest_obstacle(x, rho, obs, mask=obs.human)
    np.testing.assert_array_equal(hum.index, 1)
    np.testing.assert_allclose(hum.distance, D[:, 1])


def test_preallocated_out_buffers_are_filled():
    rng = np.random.default_rng(6)
    obs = scene(rng)
    x = rng.normal(size=(7, 3))
    D, G = np.empty((7, obs.n)), np.empty((7, obs.n, 3))
    D2, G2 = surface_distances(x, 0.05, obs, out=(D, G))
    assert D2 is D and G2 is G
    ref = surface_distances(x, 0.05, obs)
    np.testing.assert_allclose(D, ref[0])
    np.testing.assert_allclose(G, ref[1])


def test_no_obstacles_gives_inf_and_no_force():
    x = np.zeros((3, 3))
    cl = nearest_obstacle(x, 0.1, Obstacles())
    assert np.all(np.isinf(cl.distance)) and np.all(cl.index == -1) and np.all(cl.gradient == 0)
    rep = repulsion(x, 0.1, Obstacles(), d0=0.3, k_r=100.0)
    assert np.all(rep.potential == 0) and np.all(rep.force == 0)


def test_sphere_sets_against_loops():
    rng = np.random.default_rng(7)
    a, ra = rng.normal(size=(9, 3)), rng.uniform(0.05, 0.2, 9)
    b, rb = rng.normal(size=(5, 3)) + 1.0, rng.uniform(0.05, 0.2, 5)
    D, G = sphere_distances(a, ra, b, rb)
    for i in range(9):
        for j in range(5):
            v = a[i] - b[j]
            assert D[i, j] == pytest.approx(np.linalg.norm(v) - ra[i] - rb[j], abs=1e-12)
            np.testing.assert_allclose(G[i, j], v / np.linalg.norm(v), atol=1e-12)
    cl = nearest_sphere(a, ra, b, rb)
    np.testing.assert_array_equal(cl.index, D.argmin(1))
    # the same through Obstacles.from_spheres (another robot's hull as obstacles)
    cl2 = nearest_obstacle(a, ra, Obstacles.from_spheres(b, rb, human=True))
    np.testing.assert_allclose(cl2.distance, cl.distance)
    # two touching spheres: zero distance
    d, _ = sphere_distances([[0, 0, 0]], [0.5], [[1.0, 0, 0]], [0.5])
    assert d[0, 0] == pytest.approx(0.0)


# ---------------------------------------------------------------------------------------------
# repulsion
# ---------------------------------------------------------------------------------------------


def test_repulsive_potential_closed_form():
    d = np.array([-0.1, 0.0, 0.1, 0.3, 0.5, np.inf])
    V = repulsive_potential(d, 0.3, 200.0)
    np.testing.assert_allclose(V, 0.5 * 200.0 * np.maximum(0.3 - d, 0) ** 2)
    assert V[3] == 0 and V[4] == 0 and V[5] == 0
    F = repulsive_force(d, np.tile([0.0, 0.0, 1.0], (6, 1)), 0.3, 200.0)
    np.testing.assert_allclose(F[:, 2], 200.0 * np.maximum(0.3 - d, 0))


@pytest.mark.parametrize("d0_human", [None, 0.9])
def test_repulsive_force_is_minus_gradient_of_potential(d0_human):
    rng = np.random.default_rng(8)
    obs = scene(rng)
    x = rng.uniform(-1.5, 1.5, size=(80, 3))
    rho = 0.05
    rep = repulsion(x, rho, obs, d0=0.5, k_r=300.0, d0_human=d0_human)
    assert np.any(rep.potential > 0)
    fd = -fd_gradient(lambda y: repulsion(y, rho, obs, d0=0.5, k_r=300.0,
                                          d0_human=d0_human).potential, x)
    np.testing.assert_allclose(rep.force, fd, atol=1e-4)
    far = rep.clearance.distance >= 0.9
    assert np.all(rep.force[far] == 0)


def test_human_influence_distance_is_larger():
    obs = Obstacles(sphere_centres=[[0, 0, 0], [2, 0, 0]], sphere_radii=[0.1, 0.1],
                    human=[False, True])
    x = np.array([[1.3, 0.0, 0.0]])  # 1.2 from the object, 0.6 from the person
    assert repulsion(x, 0.0, obs, d0=0.5, k_r=1.0).potential[0] == 0.0
    r = repulsion(x, 0.0, obs, d0=0.5, k_r=1.0, d0_human=1.0)
    assert r.clearance.index[0] == 1
    assert r.potential[0] == pytest.approx(0.5 * 0.4**2)
    np.testing.assert_allclose(r.force[0], [-0.4, 0, 0])  # pushed away from the person (−x)


# ---------------------------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------------------------


def test_bad_input_is_typed():
    with pytest.raises(StateError):
        surface_distances(np.zeros((3, 2)), 0.1, Obstacles())
    with pytest.raises(StateError):
        surface_distances(np.array([[0, 0, np.nan]]), 0.1, Obstacles())
    with pytest.raises(StateError):
        surface_distances(np.zeros((3, 3)), np.zeros(2), Obstacles())
    with pytest.raises(ConfigError):
        surface_distances(np.zeros((3, 3)), -0.1, Obstacles())
    with pytest.raises(ConfigError):
        Obstacles(sphere_centres=[[0, 0, 0]], sphere_radii=[-1.0])
    with pytest.raises(StateError):
        Obstacles(sphere_centres=[[0, 0, 0]], sphere_radii=[1.0, 2.0])
    with pytest.raises(ConfigError):
        Obstacles(box_centres=[[0, 0, 0]], box_rotations=[2 * np.eye(3)],
                  box_half_sizes=[[1, 1, 1]])
    with pytest.raises(StateError):
        Obstacles(sphere_centres=[[0, 0, 0]], sphere_radii=[1.0], human=[True, False])
    with pytest.raises(ConfigError):
        repulsion(np.zeros((1, 3)), 0.1, Obstacles(), d0=0.0, k_r=1.0)
    with pytest.raises(ConfigError):
        repulsive_potential([0.1], 0.3, -5.0)
    with pytest.raises(StateError):
        repulsive_potential([np.nan], 0.3, 5.0)
    obs = Obstacles(sphere_centres=[[0, 0, 0]], sphere_radii=[1.0])
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs.sphere_radii = np.ones(1)
    with pytest.raises(ValueError):
        obs.sphere_radii[0] = 3.0  # read-only arrays


# ---------------------------------------------------------------------------------------------
# protective hulls
# ---------------------------------------------------------------------------------------------

MJCF = """
<mujoco>
  <worldbody>
    <geom type="plane" size="5 5 0.1"/>
    <body name="r/base">
      <freejoint/>
      <geom type="box" size="0.35 0.30 0.25" pos="0 0 0.27"/>
      <geom type="cylinder" size="0.25 0.04" pos="0 0 0.56"/>
      <geom type="box" size="0.05 0.05 0.05" contype="0" conaffinity="0" group="2"/>
      <body name="r/link1" pos="0 0 0.6">
        <joint name="j1" type="hinge" axis="0 0 1"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.4" size="0.06"/>
        <geom type="cylinder" fromto="0 -0.1 0.4 0 0.1 0.4" size="0.07"/>
        <body name="r/link2" pos="0 0 0.4">
          <joint name="j2" type="hinge" axis="0 1 0"/>
          <geom type="capsule" fromto="-0.05 0 0 0.43 0 0" size="0.05"/>
          <geom type="box" size="0.2 0.04 0.03" pos="0.2 0 0.08" euler="0 10 20"/>
          <body name="r/hand" pos="0.45 0 0">
            <joint name="j3" type="hinge" axis="1 0 0"/>
            <geom type="sphere" size="0.05"/>
            <geom type="capsule" size="0.02 0.05" pos="0.05 0 0" euler="0 90 0"/>
          </body>
        </body>
      </body>
    </body>
    <body name="other/link" pos="3 0 0">
      <geom type="capsule" size="0.05 0.2"/>
    </body>
  </worldbody>
</mujoco>
"""


@pytest.fixture(scope="module")
def model():
    return mujoco.MjModel.from_xml_string(MJCF)


@pytest.fixture(scope="module")
def hull(model):
    return protective_hull_from_mujoco(model, prefix="r/", max_overshoot=0.02,
                                       max_spheres_per_geom=12)


def test_hull_selects_the_robot_bodies_and_collision_geoms(model, hull):
    assert hull.body_names == ["r/base", "r/link1", "r/link2", "r/hand"]
    assert isinstance(hull, ProtectiveHull)
    P = hull.n_spheres
    assert hull.local_centres.shape == (P, 3) and hull.radii.shape == (P,)
    assert hull.body_index.shape == (P,) and set(hull.body_index) == {0, 1, 2, 3}
    visual = [g for g in range(model.ngeom) if model.geom_contype[g] == 0]
    assert not set(visual) & set(hull.geom_ids.tolist())
    assert len(hull.geom_ids) == 8
    everything = protective_hull_from_mujoco(model, prefix="r/", collision_only=False)
    assert len(everything.geom_ids) == 9
    explicit = protective_hull_from_mujoco(model, ["r/hand", "other/link"])
    assert explicit.body_names == ["r/hand", "other/link"]
    with pytest.raises(FrameNotFoundError):
        protective_hull_from_mujoco(model, ["r/nope"])
    with pytest.raises(ConfigError):
        protective_hull_from_mujoco(model, prefix="nobody/")
    with pytest.raises(ConfigError):
        protective_hull_from_mujoco(model, prefix="r/", max_overshoot=0.0)


def test_hull_covers_every_geom_surface_in_body_frame(hull):
    for g, kind in enumerate(hull.geom_kinds):
        surf = geom_surface(kind, hull.geom_size[g]) @ hull.geom_rot[g].T + hull.geom_pos[g]
        c, r = hull.local_centres[hull.sphere_geom == g], hull.radii[hull.sphere_geom == g]
        slack = (np.sqrt(((surf[:, None] - c[None]) ** 2).sum(2)) - r[None]).min(1)
        assert slack.max() <= 1e-9, (kind, slack.max())


def test_hull_covers_link_geometry_in_world_at_random_configurations(model, hull):
    """Independent of the hull's stored geom frames: MuJoCo's geom_xpos/geom_xmat."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(9)
    for _ in range(3):
        data.qpos[:] = rng.normal(size=model.nq)
        data.qpos[3:7] /= np.linalg.norm(data.qpos[3:7])
        mujoco.mj_kinematics(model, data)
        world = hull.world_centres_mujoco(data)
        for gi, g in enumerate(hull.geom_ids):
            kind = hull.geom_kinds[gi]
            surf = geom_surface(kind, model.geom_size[g])
            surf = surf @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
            b = hull.geom_body[gi]
            c, r = world[hull.body_index == b], hull.radii[hull.body_index == b]
            slack = (np.sqrt(((surf[:, None] - c[None]) ** 2).sum(2)) - r[None]).min(1)
            assert slack.max() <= 1e-9


def test_world_centres_batched_matches_per_configuration(hull):
    rng = np.random.default_rng(10)
    K, nb = 4, hull.n_bodies
    x = rng.normal(size=(K, nb, 3))
    R = np.array([[rotation(rng) for _ in range(nb)] for _ in range(K)])
    batched = hull.world_centres(x, R)
    assert batched.shape == (K, hull.n_spheres, 3)
    for k in range(K):
        for i in range(hull.n_spheres):
            b = hull.body_index[i]
            np.testing.assert_allclose(batched[k, i], x[k, b] + R[k, b] @ hull.local_centres[i])
    with pytest.raises(StateError):
        hull.world_centres(x[:, :-1], R)


def test_hull_overshoot_is_honest_and_meets_target_where_budget_allows(hull):
    for g, kind in enumerate(hull.geom_kinds):
        m = hull.sphere_geom == g
        loc = (hull.local_centres[m] - hull.geom_pos[g]) @ hull.geom_rot[g]  # → geom frame
        shell = np.vstack([sphere_surface(r, 600, c) for c, r in zip(loc, hull.radii[m], strict=True)])
        measured = np.maximum(geom_signed_distance(kind, hull.geom_size[g], shell), 0).max()
        assert measured <= hull.geom_overshoot[g] + 1e-3
        assert measured >= hull.geom_overshoot[g] - 2e-3
        if kind in ("capsule", "sphere"):
            assert hull.geom_overshoot[g] <= 0.02 + 1e-12


def test_hull_tightness_is_bounded_and_reproducible(model, hull):
    t = hull.tightness(n_samples=20000, seed=0)
    assert 1.0 <= t.ratio <= 3.0
    assert all(1.0 <= v <= 3.0 for v in t.per_body.values())
    assert t.std_error < 0.05
    assert hull.tightness(n_samples=20000, seed=0).ratio == t.ratio
    coarse = protective_hull_from_mujoco(model, prefix="r/", max_overshoot=0.1,
                                         max_spheres_per_geom=4)
    tc = coarse.tightness(n_samples=20000, seed=0)
    assert tc.ratio > t.ratio  # a finer resolution gives a tighter hull
    assert coarse.n_spheres < hull.n_spheres
    print(f"\nhull: {hull.n_spheres} spheres, volume ratio {t.ratio:.3f} ± {t.std_error:.3f}; "
          f"coarse: {coarse.n_spheres} spheres, {tc.ratio:.3f}")


def test_single_primitive_coverings():
    for xml, kind, vol in [
        ('<geom type="capsule" size="0.05 0.2"/>', "capsule",
         np.pi * 0.05**2 * 0.4 + 4 / 3 * np.pi * 0.05**3),
        ('<geom type="box" size="0.3 0.2 0.1"/>', "box", 0.6 * 0.4 * 0.2),
        ('<geom type="cylinder" size="0.3 0.05"/>', "cylinder", np.pi * 0.09 * 0.1),
        ('<geom type="cylinder" size="0.04 0.3"/>', "cylinder", np.pi * 0.0016 * 0.6),
        ('<geom type="sphere" size="0.1"/>', "sphere", 4 / 3 * np.pi * 0.001),
    ]:
        m = mujoco.MjModel.from_xml_string(f"<mujoco><worldbody><body name='b'>{xml}"
                                           "</body></worldbody></mujoco>")
        h = protective_hull_from_mujoco(m, max_overshoot=0.01, max_spheres_per_geom=16)
        assert h.geom_kinds == (kind,)
        t = h.tightness(n_samples=40000, seed=1)
        assert t.link_volume == pytest.approx(vol, rel=0.05)
        assert t.ratio <= 3.0
        surf = geom_surface(kind, m.geom_size[0])
        slack = (np.sqrt(((surf[:, None] - h.local_centres[None]) ** 2).sum(2)) - h.radii).min(1)
        assert slack.max() <= 1e-9
        if kind == "sphere":
            assert h.n_spheres == 1 and t.ratio == pytest.approx(1.0)


def test_ellipsoid_and_mesh_are_covered_through_their_bounding_boxes():
    xml = """
    <mujoco>
      <asset><mesh name="tet" vertex="0 0 0  0.3 0 0  0 0.15 0  0.05 0.02 0.25"/></asset>
      <worldbody>
        <body name="b" pos="0.1 0.2 0.3" euler="10 20 30">
          <geom type="ellipsoid" size="0.2 0.1 0.05" pos="0.1 0 0" euler="0 30 0"/>
          <geom type="mesh" mesh="tet" pos="0 0.3 0" euler="40 0 10"/>
        </body>
      </worldbody>
    </mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(m)
    mujoco.mj_kinematics(m, data)
    h = protective_hull_from_mujoco(m, max_overshoot=0.01, max_spheres_per_geom=12)
    assert h.geom_kinds == ("box", "box")
    world = h.world_centres_mujoco(data)
    unit = sphere_surface(1.0, 800)
    ell = unit * m.geom_size[0]  # ellipsoid surface, geom frame
    v0, nv = m.mesh_vertadr[0], m.mesh_vertnum[0]
    verts = m.mesh_vert[v0:v0 + nv]
    # mesh surface: its vertices and points along every edge (a convex tetrahedron)
    t = np.linspace(0, 1, 21)[:, None]
    edges = np.vstack([verts[i] + t * (verts[j] - verts[i])
                       for i in range(nv) for j in range(i + 1, nv)])
    for g, pts in ((0, ell), (1, edges)):
        w = pts @ data.geom_xmat[g].reshape(3, 3).T + data.geom_xpos[g]
        slack = (np.sqrt(((w[:, None] - world[None]) ** 2).sum(2)) - h.radii[None]).min(1)
        assert slack.max() <= 1e-9
    assert h.tightness(n_samples=5000).ratio <= 3.0


def test_box_meets_overshoot_when_budget_allows_and_finer_is_tighter():
    m = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><body name='b'><geom type='box' size='0.1 0.1 0.1'/>"
        "</body></worldbody></mujoco>")
    ratios = []
    for delta, budget in ((0.2, 1), (0.05, 64), (0.03, 200)):
        h = protective_hull_from_mujoco(m, max_overshoot=delta, max_spheres_per_geom=budget)
        assert h.geom_overshoot[0] <= delta
        assert h.n_spheres <= budget
        ratios.append(h.tightness(n_samples=20000).ratio)
    assert ratios[0] > ratios[1] > ratios[2] >= 1.0
    assert ratios[0] == pytest.approx(4 / 3 * np.pi * 3**1.5 / 8, rel=0.03)  # one sphere: √3 h


def test_empty_queries_and_shapes():
    obs = Obstacles(sphere_centres=[[0, 0, 0]], sphere_radii=[0.1])
    cl = nearest_obstacle(np.zeros((0, 3)), 0.1, obs)
    assert cl.distance.shape == (0,) and cl.gradient.shape == (0, 3)
    D, G = surface_distances(np.zeros((0, 3)), np.zeros(0), obs)
    assert D.shape == (0, 1) and G.shape == (0, 1, 3)
    cl = nearest_obstacle([0.0, 0.0, 1.0], 0.0, obs)  # a single point (3,) is one query
    assert cl.distance[0] == pytest.approx(0.9)
    np.testing.assert_allclose(cl.gradient[0], [0, 0, 1])
    merged = Obstacles.concatenate(obs, Obstacles.from_spheres([[1, 0, 0]], 0.2, human=True),
                                   Obstacles(box_centres=[[0, 3, 0]], box_half_sizes=[[1, 1, 1]]))
    assert merged.n == 3 and merged.human.tolist() == [False, True, False]


def test_trusted_obstacles_share_the_derived_capsule_geometry_only_of_the_same_axes():
    """``Obstacles.trusted(..., like=)`` (a sensor's capsules that only translated): the derived
    axis arrays are the earlier obstacles' own when every axis is the same, and the distances
    are those of obstacles derived afresh; a changed axis (a capsule tilted) is derived again:
    its distances are a freshly built capsule's, not the old one's."""
    rng = np.random.default_rng(4)
    a = rng.integers(-8, 8, (3, 3)) / 4.0  # quarters: the translated axes come out exact
    b = a + rng.integers(1, 8, (3, 3)) / 4.0
    z3, z = np.zeros((0, 3)), np.zeros(0)

    def make(a, b, like=None):
        return Obstacles.trusted(z3, z, a.copy(), b.copy(), np.full(3, 0.1), z3,
                                 np.zeros((0, 3, 3)), z3, np.zeros(3, bool), np.zeros((3, 3)),
                                 like=like)

    first = make(a, b)
    x = rng.normal(size=(50, 3))
    moved = make(a + 0.25, b + 0.25, like=first)  # translated: the same axes
    assert moved.capsule_perp is first.capsule_perp and moved.capsule_axis is first.capsule_axis
    np.testing.assert_array_equal(distance_matrix(x, moved),
                                  distance_matrix(x, make(a + 0.25, b + 0.25)))
    b2 = b.copy()
    b2[1] += 0.2  # one capsule tilted
    tilted = make(a, b2, like=first)
    assert tilted.capsule_perp is not first.capsule_perp
    np.testing.assert_array_equal(distance_matrix(x, tilted), distance_matrix(x, make(a, b2)))
    assert not np.array_equal(distance_matrix(x, tilted), distance_matrix(x, first))
