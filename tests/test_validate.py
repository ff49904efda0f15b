"""Boundary checks: the fast paths (one dot product, scalar arithmetic) decide as the exact checks."""

import numpy as np
import pinocchio as pin
import pytest

from opspace._validate import finite_array, finite_vector, rotation_matrix
from opspace.errors import StateError
from opspace.tasks import OrientationTask


def test_finite_checks_agree_with_isfinite():
    rng = np.random.default_rng(0)
    for _ in range(200):
        x = rng.normal(size=5) * 10.0 ** rng.integers(-3, 200)  # up to 1e200: x @ x overflows
        if rng.random() < 0.3:
            x[rng.integers(5)] = rng.choice([np.nan, np.inf, -np.inf])
        ok = bool(np.all(np.isfinite(x)))
        for check in (lambda a: finite_vector(a, 5, "x"), lambda a: finite_array(a, (5,), "x")):
            if ok:
                np.testing.assert_array_equal(check(x), x)
            else:
                with pytest.raises(StateError, match="x"):
                    check(x)


def test_rotation_matrix_accepts_rotations_only():
    rng = np.random.default_rng(1)
    for _ in range(100):
        R = pin.exp3(rng.normal(size=3) * 2.0)
        np.testing.assert_array_equal(rotation_matrix(R, "R"), R)
        for bad in (-R, R @ np.diag([1.0, 1.0, -1.0]), 1.001 * R, R + 1e-3 * rng.normal(size=(3, 3))):
            with pytest.raises(StateError, match="R_d is not a rotation"):
                rotation_matrix(bad, "R_d")
    with pytest.raises(StateError, match="non-finite"):
        rotation_matrix(np.full((3, 3), np.nan), "R")


def test_orientation_target_is_validated():
    task = OrientationTask("ee")
    with pytest.raises(StateError, match="orientation.R_d"):
        task.set_target(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(StateError, match="orientation.w_d"):
        task.set_target(np.eye(3), [np.nan, 0.0, 0.0])
