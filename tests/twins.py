"""Test helpers for comparing the two backends: one robot loaded twice, and the comparison."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from opspace.model import RobotModel

RTOL = 1e-10  # relative to the largest entry


def close(a, b, rtol=RTOL, what=""):
    """``a`` equals ``b`` to ``rtol`` × max(1, max |b|), entry by entry (same shape)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape, f"{what}: shape {a.shape} != {b.shape}"
    scale = max(1.0, float(np.abs(b).max(initial=0.0)))
    err = float(np.abs(a - b).max(initial=0.0))
    assert err <= rtol * scale, f"{what}: max |Δ| = {err:.3g} > {rtol:g} × {scale:.3g}"


def pair(path, *, floating_base: bool = False) -> tuple[RobotModel, RobotModel]:
    """(reference model, compiled model) of one robot file: MJCF, or URDF (``floating_base``)."""
    if Path(path).suffix == ".urdf":
        ref = RobotModel.from_urdf(path, floating_base=floating_base, backend="reference")
        fast = RobotModel.from_urdf(path, floating_base=floating_base, backend="compiled")
    else:
        ref = RobotModel.from_mjcf(path, backend="reference")
        fast = RobotModel.from_mjcf(path, backend="compiled")
    assert (ref.backend, fast.backend) == ("reference", "compiled")
    assert ref.kernel_model is None and fast.kernel_model is not None
    return ref, fast
