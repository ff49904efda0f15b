"""Compiled cooperation helpers (``kernel/kernel.cpp``'s cooperation section), while they last.

They go back to numpy (issue 12); until then they are available when the default backend is
compiled (:func:`opspace.backend.default`). Everything else of the kernel is reached through
:mod:`opspace.backend`.
"""

from __future__ import annotations

import numpy as np

from opspace import backend
from opspace.backend import _kernel  # noqa: PLC2701 - this module's last use; it goes away


def enabled() -> bool:
    """True when the default backend is compiled."""
    return backend.default() == "compiled"


# ---------------------------------------------------------------------------------- cooperation
def grasp_share(rows, mass: float, p_L, inertia):
    """The compiled grasp-wrench map of a held load (``_kernel.GraspShare``), or None when the
    kernel is off: ``wrench(R, twist, F_star, gain, tensions, moments) -> (b, W)`` with ``b``
    :meth:`opspace.cooperation.grasp.LoadShare.rhs` and ``W`` every 3-row block of ``rows @ b``
    rotated by ``R`` (world axes). The numpy reference: ``LoadShare.rhs`` and that product
    (``tests/test_kernel.py`` compares the two)."""
    if not enabled():
        return None
    return _kernel.GraspShare(np.asarray(rows, dtype=float), float(mass),
                              np.asarray(p_L, dtype=float), np.asarray(inertia, dtype=float))


def quintic_sampler():
    """The compiled evaluation of a command segment (``_kernel.quintic_sample(K, tau, R0) ->
    (x, R, v, a)``: :meth:`opspace.cooperation.decentralized.CommandBuffer.at` between two
    samples), or None when the kernel is off (the numpy reference is used)."""
    return _kernel.quintic_sample if enabled() else None


def object_accept():
    """The compiled test of a whole raw object message (``_kernel.object_accept(data, n_robots,
    bounds, bounds_cmd, n_modes, quat_at, quat_d_at) -> (sender, command, seq, step, wall_ns)``
    or None when invalid: header, size, then the tests of
    :func:`opspace.cooperation.bus.check_object_payload` on the payload, read from the bytes),
    or None when the kernel is off. The numpy reference: :func:`opspace.cooperation.bus.
    decode_object` without it (``tests/test_kernel.py`` compares the two)."""
    return _kernel.object_accept if enabled() else None


def message_encode():
    """The compiled wire bytes of a message (``_kernel.message_encode(kind, sender, flags, seq,
    step, wall_ns, payload) -> bytes``: the 28-byte header then the float64 payload), or None
    when the kernel is off. The numpy reference: :func:`opspace.cooperation.bus.encode_object`
    without it (``tests/test_kernel.py`` compares the bytes)."""
    return _kernel.message_encode if enabled() else None


def command_unpack():
    """The compiled conversion of a received command (``_kernel.command_unpack(payload, t_at,
    at, n_members) -> (t_exec, x_d, R_d, v_d, a_d, j_d, tensions, moments)``, fresh arrays),
    or None when the kernel is off. The numpy reference:
    :meth:`opspace.cooperation.bus.ObjectMsg.command_fields` with
    :func:`opspace.cooperation.decentralized.matrix_of` of ``quat_d``
    (``tests/test_kernel.py`` compares the two)."""
    return _kernel.command_unpack if enabled() else None


def internal_step():
    """The leader's compiled internal-force step (``_kernel.internal_step(G_int, R, D, b_int,
    t_d, z, gain, kf, ki_dt, limit) -> (x, cmd)``: the internal forces of the disturbances and
    the PI loop's command, the integral ``z`` updated in place), or None when the kernel is off.
    The numpy reference: :meth:`opspace.cooperation.decentralized.RobotAgent._measure_internal`
    then :meth:`opspace.cooperation.centralized.InternalForceLoop.command`
    (``tests/test_kernel.py`` compares the two)."""
    return _kernel.internal_step if enabled() else None


def pose_pack():
    """The compiled fill of a message payload (``_kernel.pose_pack(out, start, x, R, vectors)
    -> end``: ``out[start:end] = [x; quaternion of R; v_1; v_2; …]`` in place), or None when the
    kernel is off. The numpy reference: ``np.concatenate((x, quat_of(R), *vectors), out=…)``
    (:meth:`opspace.cooperation.decentralized.RobotAgent._publish`; ``tests/test_kernel.py``
    compares the two)."""
    return _kernel.pose_pack if enabled() else None


def min_jerk_sample():
    """The compiled evaluation of one minimum-jerk segment (``_kernel.min_jerk_sample(t, T, p0,
    d, yaw0, dyaw, R0) -> (x, R, v, a, j)``:
    :meth:`opspace.cooperation.reference.WaypointPath.sample_jerk` inside a segment), or None
    when the kernel is off (the numpy reference is used; ``tests/test_kernel.py`` compares)."""
    return _kernel.min_jerk_sample if enabled() else None


def rotate_wrench():
    """The compiled ``[R f; R m]`` (``_kernel.rotate_wrench(f, m, R) -> (6,)``: a wrist wrench in
    world axes, :attr:`opspace.cooperation.decentralized.RobotAgent.wrench_meas`), or None when
    the kernel is off (numpy: ``np.concatenate((R @ f, R @ m))``; ``tests/test_kernel.py``
    compares)."""
    return _kernel.rotate_wrench if enabled() else None
