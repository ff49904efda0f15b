"""Test-wide set-up: render offscreen (EGL) before anything imports mujoco; under ``CI`` a
compiled kernel that did not build is a failure, not a silent fall-back to the numpy reference."""

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")


def _kernel_requested() -> bool:
    return os.environ.get("OPSPACE_KERNEL", "1").strip().lower() not in ("0", "false", "no", "off")


def pytest_sessionstart(session):
    """With ``CI`` set and the kernel not switched off, both compiled modules must load."""
    if not os.environ.get("CI") or not _kernel_requested():
        return
    from opspace import backend

    missing = [name for name, ok in (("opspace._kernel", backend.available()),
                                     ("opspace._strips", backend.strips_kernel() is not None))
               if not ok]
    if missing:
        pytest.exit(f"CI is set but the compiled kernel is missing ({', '.join(missing)}): "
                    "`make setup` builds it (g++, cmake, ninja-build); OPSPACE_KERNEL=0 selects "
                    "the numpy reference on purpose", returncode=3)
