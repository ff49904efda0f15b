"""Robots by name: every robot of the catalogue loads, and its operational-space quantities
satisfy their defining identities against computations that do not go through opspace.

Independent references, from Python Pinocchio on the same ``pin_model`` (never the opspace data
cache nor the compiled kernel):

- ``A`` from the kinetic energy ``T(q, v) = ½ vᵀ A v`` (``pin.computeKineticEnergy``: a sum
  over the bodies' spatial velocities and inertias, no CRBA), by polarisation
  ``A_ij = T(e_i + e_j) − T(e_i) − T(e_j)`` (Pinocchio 4 counts the rotor inertias
  ``½ Σ armature v²`` in T);
- ``J`` by central finite differences of the frame placement along ``pin.integrate``;
- ``g`` and ``b + g`` by RNEA; ``J̇ q̇`` from Pinocchio's classical frame acceleration at q̈ = 0;
- the forward dynamics (ABA) under the operational-space torque: the task decouples.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from opspace import backend, robots
from opspace.cli import main as cli_main
from opspace.dynamics import operational_space
from opspace.errors import ConfigError

NAMES = robots.catalog.names()


def _state(model, seed=3):
    """A random configuration inside the joint limits and a random velocity."""
    rng = np.random.default_rng(seed)
    pin.seed(seed)  # randomConfiguration draws from Pinocchio's own generator
    pm = model.pin_model
    lo = np.where(np.isfinite(model.limits.q_lower), model.limits.q_lower, -np.pi)
    hi = np.where(np.isfinite(model.limits.q_upper), model.limits.q_upper, np.pi)
    q = pin.randomConfiguration(pm, np.maximum(lo, -np.pi), np.minimum(hi, np.pi))
    return q, rng.uniform(-0.5, 0.5, model.nv)


def _mass_matrix_from_kinetic_energy(model, q):
    pm = model.pin_model
    pd = pm.createData()
    nv = model.nv

    def T(v):
        return pin.computeKineticEnergy(pm, pd, q, v)

    E = np.eye(nv)
    Tii = np.array([T(E[i]) for i in range(nv)])
    A = np.diag(2.0 * Tii)
    for i in range(nv):
        for j in range(i + 1, nv):
            A[i, j] = A[j, i] = T(E[i] + E[j]) - Tii[i] - Tii[j]
    return A


def _jacobian_fd(model, q, frame, h=1e-6):
    pm = model.pin_model
    pd = pm.createData()
    fid = model.frame_id(frame)  # first frame of that name, as opspace picks it

    def placement(dq):
        qq = pin.integrate(pm, q, dq)
        pin.framesForwardKinematics(pm, pd, qq)
        return pd.oMf[fid].copy()

    J = np.zeros((6, model.nv))
    for k in range(model.nv):
        e = np.zeros(model.nv)
        e[k] = h
        Mp, Mm = placement(e), placement(-e)
        J[:3, k] = (Mp.translation - Mm.translation) / (2 * h)
        J[3:, k] = pin.log3(Mp.rotation @ Mm.rotation.T) / (2 * h)  # world-axes rotation
    return J


@pytest.mark.parametrize("seed", [3, 4])
@pytest.mark.parametrize("name", NAMES)
def test_named_robot_operational_space(name, seed, record_property):
    """At random states (so101, a 5-DOF arm, keeps rank 5 of the 6-D frame task)."""
    model = robots.load(name)
    e = robots.catalog.entry(name)
    record_property("backend", model.backend)
    # on the compiled backend (the default where the kernel is built: CI, tests/conftest.py),
    # every named robot runs on the kernel
    assert (model.kernel_model is not None) == (backend.default() == "compiled")
    assert model.nv >= 5 and e.effector in model.frame_names
    q, v = _state(model, seed)
    os_ = operational_space(model, q, v, e.effector)
    pm = model.pin_model
    pd = pm.createData()

    A = _mass_matrix_from_kinetic_energy(model, q)
    J = _jacobian_fd(model, q, e.effector)
    np.testing.assert_allclose(os_.J, J, atol=1e-6 * (1 + np.abs(J).max()))
    Ainv = np.linalg.inv(A)
    Lambda_inv = J @ Ainv @ J.T
    scale = np.abs(Lambda_inv).max()
    np.testing.assert_allclose(os_.Lambda_inv, Lambda_inv, atol=1e-6 * scale)

    # a generalized inverse, exact on the kept rank: J J̄ is the identity on the kept task
    # directions and annihilates the dropped ones; Λ Λ⁻¹ Λ = Λ
    P = os_.J @ os_.Jbar
    np.testing.assert_allclose(P @ P, P, atol=1e-8)
    assert np.isclose(np.trace(P), os_.rank, atol=1e-8)
    if os_.rank == 6:
        np.testing.assert_allclose(P, np.eye(6), atol=1e-8)
    np.testing.assert_allclose(os_.Lambda @ Lambda_inv @ os_.Lambda, os_.Lambda,
                               atol=1e-6 * np.abs(os_.Lambda).max())
    # dynamic consistency: a null-space torque Nᵀ Γ0 produces no acceleration along the kept
    # task directions (J A⁻¹ Nᵀ = (I − P) J A⁻¹, zero at full rank)
    G0 = np.random.default_rng(7).normal(size=model.nv)
    np.testing.assert_allclose(P @ J @ Ainv @ (os_.N.T @ G0), 0.0,
                               atol=1e-7 * np.abs(J @ Ainv @ G0).max())

    # p = J̄ᵀ g, with g by RNEA
    g = pin.rnea(pm, pd, q, np.zeros(model.nv), np.zeros(model.nv))
    np.testing.assert_allclose(os_.p, os_.Jbar.T @ g, atol=1e-6 * (1 + np.abs(g).max()))

    # decoupling through the forward dynamics: Γ = Jᵀ(Λ a* + μ + p) gives ẍ = a* on the kept
    # directions (Pinocchio's ABA, an algorithm opspace never uses)
    a_star = np.random.default_rng(11).normal(size=6)
    tau = os_.J.T @ (os_.Lambda @ a_star + os_.mu + os_.p)
    ddq = pin.aba(pm, pd, q, v, tau)
    pin.forwardKinematics(pm, pd, q, v, np.zeros(model.nv))
    fid = model.frame_id(e.effector)
    Jdot_v = pin.getFrameClassicalAcceleration(pm, pd, fid, pin.LOCAL_WORLD_ALIGNED).vector
    xdd = J @ ddq + Jdot_v
    np.testing.assert_allclose(P @ xdd, P @ a_star, atol=1e-5 * (1 + np.abs(a_star).max()))


def test_names_aliases_and_errors():
    assert robots.load("puma").nv == robots.load("puma560").nv == 6
    with pytest.raises(ConfigError, match="unknown robot 'nope'.*panda"):
        robots.load("nope")
    with pytest.raises(ConfigError, match="takes no options"):
        robots.load("platform", floating_base=True)
    free = robots.load("ur5", floating_base=True)
    assert (free.nq, free.nv) == (13, 12)


def test_cli_lists_every_robot_with_its_sizes(capsys):
    assert cli_main(["robots"]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split() for line in out.splitlines()[1:] if line.strip()}
    assert set(rows) == set(NAMES)
    panda = robots.load("panda")
    assert rows["panda"][1:4] == [str(panda.nq), str(panda.nv), str(len(panda.frame_names))]


# ------------------------------------------------------------------ simulated URDF arms
SIMULATED = robots.catalog.simulated()


def test_the_simulated_urdf_arms_are_the_ones_with_a_home_posture():
    assert "panda" in SIMULATED and "ur5" in SIMULATED
    for name in SIMULATED:
        e = robots.catalog.entry(name)
        model = robots.load(name)
        home = np.array(e.home)
        assert home.shape == (model.nq,)
        assert np.all(home >= model.limits.q_lower) and np.all(home <= model.limits.q_upper)


@pytest.mark.parametrize("name", SIMULATED)
def test_mujoco_plant_of_a_urdf_arm_has_pinocchios_dynamics(name):
    """MuJoCo's own URDF import vs Pinocchio's: the same mass matrix (MuJoCo's CRBA vs the
    kinetic-energy polarisation), the same bias forces ``b + g`` (MuJoCo's RNE vs Pinocchio's
    RNEA), up to the 6–7 significant digits MuJoCo's XML keeps; one motor per joint."""
    import mujoco

    model = robots.load(name)
    plant = robots.catalog.plant(name)
    m, d = plant.model, plant.data
    assert m.nu == model.nv and plant.dt == 0.001
    port = plant.port(model)
    np.testing.assert_allclose(port.q(), robots.catalog.entry(name).home)
    q, v = _state(model, seed=5)
    port.set_state(q, v)
    mujoco.mj_forward(m, d)
    M = np.zeros((m.nv, m.nv))
    mujoco.mj_fullM(m, M, d.qM) if hasattr(d, "qM") else mujoco.mj_fullM(m, d, M)
    A = _mass_matrix_from_kinetic_energy(model, q)
    np.testing.assert_allclose(M, A, atol=1e-5 * np.abs(A).max())
    pd = model.pin_model.createData()
    b = pin.rnea(model.pin_model, pd, q, v, np.zeros(model.nv))
    np.testing.assert_allclose(d.qfrc_bias[port.vadr], b, atol=1e-5 * max(1.0, np.abs(b).max()))


def test_reach_on_the_panda_tracks_its_line_with_unsaturated_torques():
    """``opspace run reach -o robot=panda``'s session: the effector follows the 0.245 m minimum-
    jerk line to a fraction of a millimetre (the plant is MuJoCo, the controller Pinocchio) and
    ends on the line's end, torques stay finite and below the URDF's effort limits."""
    from opspace.scenarios import reach

    s = reach.ReachSession(duration=7.0, robot="panda")
    end = s.x0 + reach.ARM_MOVE
    taus = []
    for _ in range(s.steps):
        s.step()
        taus.append(s.last["tau"])
    m = s.metrics()
    assert m["ee_max_err_m"] < 1e-3 and m["saturated_steps"] == 0
    tau = np.array(taus)
    assert np.isfinite(tau).all() and np.all(np.abs(tau) < s.model.limits.tau)
    # where the plant's joints put the flange (forward kinematics of MuJoCo's q): the line's end
    x = s.model.frame_pose(s.port.q().copy(), "panda_hand_tcp")[0]
    np.testing.assert_allclose(x, end, atol=1e-3)
