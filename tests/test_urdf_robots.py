"""URDF robots on the compiled path: held-out external robots (``example-robot-data``) and a
branched URDF written here, each loaded with ``backend="compiled"`` and ``backend="reference"``
from the same file; model quantities, operational space and whole controller cycles agree to
1e-10 (relative to the largest entry) on random states.
"""

from importlib import metadata
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
from twins import close, pair

from opspace import WholeBodyController, backend
from opspace.behaviors import JointLimitAvoidance, NominalPosture
from opspace.dynamics import operational_space
from opspace.model import RobotModel
from opspace.tasks import PoseTask, PostureTask

pytestmark = pytest.mark.skipif(not backend.available(), reason="opspace._kernel is not built")



def _erd_robots() -> Path | None:
    try:
        root = metadata.distribution("example-robot-data").locate_file(
            "cmeel.prefix/share/example-robot-data/robots")
    except metadata.PackageNotFoundError:
        return None
    return Path(str(root))


ERD = _erd_robots()
# (file under example-robot-data/robots, floating base, task frame)
HELD_OUT = [
    ("panda_description/urdf/panda.urdf", False, "panda_hand"),
    ("ur_description/urdf/ur10_robot.urdf", False, "tool0"),
    ("kinova_description/robots/kinova.urdf", False, None),
    ("double_pendulum_description/urdf/double_pendulum_continuous.urdf", False, None),
    ("baxter_description/urdf/baxter.urdf", False, "right_gripper"),
    ("solo_description/robots/solo12.urdf", True, "FL_FOOT"),
]

BRANCHED_URDF = """<?xml version="1.0"?>
<robot name="branched">
  <link name="base"><inertial><origin xyz="0 0 0.1"/><mass value="8"/>
    <inertia ixx="0.2" iyy="0.2" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial></link>
  {links}
</robot>
"""


def _chain(prefix: str, parent: str, n: int, side: float) -> str:
    """n revolute joints with offsets and alternating axes, hanging off ``parent``."""
    out, prev = [], parent
    axes = ["0 0 1", "0 1 0", "1 0 0"]
    for i in range(n):
        name = f"{prefix}{i}"
        out.append(
            f'<link name="{name}"><inertial><origin xyz="0.02 0 0.1"/><mass value="{1.5 - 0.1 * i}"/>'
            f'<inertia ixx="0.01" iyy="0.012" izz="0.008" ixy="0.001" ixz="0" iyz="0"/></inertial>'
            f'</link><joint name="{name}_joint" type="revolute"><parent link="{prev}"/>'
            f'<child link="{name}"/><origin xyz="0.03 {side if i == 0 else 0.0} 0.2" '
            f'rpy="0.1 {0.2 * i} 0"/><axis xyz="{axes[i % 3]}"/>'
            f'<limit lower="-2" upper="2" effort="{50 - 4 * i}" velocity="2"/></joint>')
        prev = name
    out.append(f'<link name="{prefix}tip"/><joint name="{prefix}tip_joint" type="fixed">'
               f'<parent link="{prev}"/><child link="{prefix}tip"/>'
               f'<origin xyz="0 0 0.1"/></joint>')
    return "".join(out)


def random_q(model: RobotModel) -> np.ndarray:
    """A random configuration within the limits (±1 where unlimited; unit quaternions and
    (cos, sin) pairs of continuous joints), from Pinocchio's generator (pin.seed)."""
    lo, hi = model.limits.q_lower.copy(), model.limits.q_upper.copy()
    lo[~np.isfinite(lo)], hi[~np.isfinite(hi)] = -1.0, 1.0
    return pin.randomConfiguration(model.pin_model, lo, hi)


def check_robot(ref: RobotModel, fast: RobotModel, frame: str | None, seed: int) -> None:
    """Model quantities, the operational space of ``frame`` and a pose + posture controller's
    cycles: compiled == reference."""
    frame = frame or ref.frame_names[-1]
    dr, dc = ref.create_data(), fast.create_data()
    rng = np.random.default_rng(seed)
    pin.seed(seed)  # pin.randomConfiguration's generator
    q_nom = random_q(ref)
    tasks = [PoseTask(frame, kp_pos=60.0, kp_rot=40.0),
             PostureTask([NominalPosture(ref, q_nom, k=9.0), JointLimitAvoidance(ref)], kv=4.0)]
    ctl_ref, ctl_fast = WholeBodyController(ref, tasks), WholeBodyController(fast, tasks)
    for _ in range(5):
        q, v = random_q(ref), rng.normal(size=ref.nv)
        dr.update(q, v)
        dc.update(q, v)
        for name in ("M", "Minv", "nle", "g"):
            close(getattr(dc, name), getattr(dr, name), what=name)
        close(dc.jacobian(frame), dr.jacobian(frame), what="J")
        close(dc.frame_Jdot_v(frame), dr.frame_Jdot_v(frame), what="Jdot_v")
        o_ref = operational_space(dr, q, v, frame)
        o_fast = operational_space(dc, q, v, frame)
        assert o_fast.rank == o_ref.rank
        for name in ("Lambda", "Jbar", "N", "mu", "p"):
            close(getattr(o_fast, name), getattr(o_ref, name), what=f"operational space {name}")
        x, R = dr.frame_pose(frame)
        tasks[0].set_target(x + rng.normal(scale=0.03, size=3), R, rng.normal(size=3),
                            rng.normal(size=3))
        tau_ref = ctl_ref.compute(q, v)
        errors_ref = [np.copy(t.error) for t in tasks]
        close(ctl_fast.compute(q, v), tau_ref, what="τ")
        close(ctl_fast.tau_unclipped, ctl_ref.tau_unclipped, what="Γ")
        assert ctl_fast.levels == ctl_ref.levels
        for t, e in zip(tasks, errors_ref, strict=True):
            close(t.error, e, what=f"{t.name}.error")
    assert all(not callable(p) for lv in ctl_fast.compiled_forms for p in lv)


@pytest.mark.skipif(ERD is None, reason="example-robot-data is not installed")
@pytest.mark.parametrize(("file", "floating", "frame"), HELD_OUT,
                         ids=[Path(f).stem for f, _, _ in HELD_OUT])
def test_held_out_urdf_robots_run_compiled_as_the_reference(file, floating, frame):
    path = ERD / file
    assert path.is_file(), path
    ref, fast = pair(path, floating_base=floating)
    if floating:
        assert ref.nq == ref.nv + 1
    check_robot(ref, fast, frame, seed=len(file))


@pytest.mark.parametrize("floating", [False, True])
def test_branched_urdf_with_offsets(tmp_path, floating):
    """A torso with a 7-joint arm and a 3-joint arm (offsets, tilted joint frames, alternating
    axes), fixed or on a free-flyer root."""
    path = tmp_path / "branched.urdf"
    path.write_text(BRANCHED_URDF.format(links=_chain("a", "base", 7, 0.15) +
                                         _chain("b", "base", 3, -0.15)))
    ref, fast = pair(path, floating_base=floating)
    assert ref.nv == 10 + 6 * floating
    check_robot(ref, fast, "atip", seed=3 + floating)
    check_robot(ref, fast, "btip", seed=5 + floating)


def test_one_joint_urdf(tmp_path):
    path = tmp_path / "one.urdf"
    path.write_text(BRANCHED_URDF.format(links=_chain("a", "base", 1, 0.0)))
    ref, fast = pair(path)
    assert ref.nv == 1
    dr, dc = ref.create_data(), fast.create_data()
    for q in (-1.0, 0.3, 1.9):
        dr.update([q], [0.7])
        dc.update([q], [0.7])
        close(dc.M, dr.M, what="M")
        close(dc.nle, dr.nle, what="nle")
