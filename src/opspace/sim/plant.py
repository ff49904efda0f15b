"""The MuJoCo plant: the simulated world that the controllers act on.

The plant is torque-controlled (one motor per joint, gear 1, ``ctrl`` in N·m or N) and stepped
at the MJCF's timestep (1 kHz for the shipped robots). A controller reaches it only through a
:class:`RobotPort`: the joint positions and velocities of its robot and its sensors, and the
torques it commands — exactly what a real robot's controller sees.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import mujoco
import numpy as np

from opspace._validate import finite_vector, number
from opspace.errors import FrameNotFoundError, ModelLoadError
from opspace.model import RobotModel


class Plant:
    """A MuJoCo model + data built from one MJCF (file path or XML string)."""

    def __init__(self, mjcf: str | Path):
        try:
            if isinstance(mjcf, Path) or (isinstance(mjcf, str) and "<mujoco" not in mjcf):
                path = Path(mjcf)
                if not path.is_file():
                    raise ModelLoadError(f"scene not found: {path}")
                self.model = mujoco.MjModel.from_xml_path(str(path))
            else:
                self.model = mujoco.MjModel.from_xml_string(mjcf)
        except ValueError as e:
            raise ModelLoadError(f"MuJoCo cannot load the scene: {e}") from e
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        # mj_saveLastXML writes the XML MuJoCo loaded *last in this process*: capture ours now.
        with tempfile.TemporaryDirectory() as tmp:
            mujoco.mj_saveLastXML(str(Path(tmp) / "scene.xml"), self.model)
            self.xml = (Path(tmp) / "scene.xml").read_text()

    @classmethod
    def from_urdf(cls, path: str | Path, *, package_dirs: dict[str, Path] | None = None,
                  dt: float = 0.001) -> Plant:
        """A plant simulating the URDF robot at ``path``: MuJoCo's own URDF import (the same
        links, joints, inertias, limits and joint damping that Pinocchio reads), one motor per
        hinge/slide joint (gear 1, ``ctrl`` = τ), a floor and a light, timestep ``dt`` (s).

        The URDF's collision meshes are drawn but collide with nothing (``contype = 0``): the
        arm is simulated as its rigid-body dynamics, without self-contact. ``package_dirs``
        maps ``package://NAME/…`` mesh URIs to folders (missing meshes: ModelLoadError).
        """
        dt = number(dt, "Plant.from_urdf dt (s)", 0.0, 0.1, lo_open=True)
        path = Path(path)
        if not path.is_file():
            raise ModelLoadError(f"URDF not found: {path}")
        try:
            spec = mujoco.MjSpec.from_file(str(path))
        except Exception as e:  # MuJoCo raises ValueError (parse) or its own errors
            raise ModelLoadError(f"MuJoCo cannot parse URDF {path}: {e}") from e
        dirs = package_dirs or {}
        for mesh in spec.meshes:
            uri = mesh.file
            if uri.startswith("package://"):
                package, _, rest = uri[len("package://"):].partition("/")
                if package not in dirs:
                    raise ModelLoadError(f"URDF {path.name}: mesh {uri!r} is in package "
                                         f"{package!r}, not in package_dirs")
                mesh.file = str(Path(dirs[package]) / rest)
            elif not Path(uri).is_absolute():
                mesh.file = str(path.parent / uri)
        for geom in spec.geoms:
            geom.contype = geom.conaffinity = 0
        for joint in spec.joints:
            if joint.type in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
                motor = spec.add_actuator()
                motor.name, motor.target = joint.name, joint.name
                motor.trntype = mujoco.mjtTrn.mjTRN_JOINT
        spec.option.timestep = dt
        spec.compiler.discardvisual = False  # it would drop the drawn-only geoms
        spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE,
                                size=[3.0, 3.0, 0.05], rgba=[0.8, 0.8, 0.8, 1.0],
                                contype=0, conaffinity=0)
        spec.worldbody.add_light(pos=[0.0, 0.0, 3.0], dir=[0.0, 0.0, -1.0])
        try:
            spec.compile()
        except ValueError as e:
            raise ModelLoadError(f"MuJoCo cannot compile URDF {path}: {e}") from e
        return cls(spec.to_xml())

    # ------------------------------------------------------------------ scene
    def save_xml(self, path: str | Path) -> Path:
        """Write the exact MJCF that was compiled into this plant (``scene.xml``)."""
        path = Path(path)
        path.write_text(self.xml)
        return path

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, keyframe: str | None = None) -> None:
        """Reset the simulation (to the MJCF keyframe ``keyframe`` if given) and run forward."""
        if keyframe is None:
            mujoco.mj_resetData(self.model, self.data)
        else:
            kid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_KEY, keyframe)
            if kid < 0:
                raise FrameNotFoundError(f"keyframe {keyframe!r} not in the scene")
            mujoco.mj_resetDataKeyframe(self.model, self.data, kid)
        mujoco.mj_forward(self.model, self.data)

    def forward(self) -> None:
        mujoco.mj_forward(self.model, self.data)

    def step(self, n: int = 1) -> None:
        """Advance ``n`` timesteps with the current ``ctrl`` held."""
        mujoco.mj_step(self.model, self.data, nstep=n)

    # ------------------------------------------------------------------ ports
    def port(self, robot: RobotModel, prefix: str = "") -> RobotPort:
        """The interface a controller of ``robot`` gets to the plant (joints named prefix+name)."""
        return RobotPort(self, robot, prefix)

    def sensor(self, name: str) -> np.ndarray:
        """Reading of the MuJoCo sensor ``name`` (a copy)."""
        sid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SENSOR, name)
        if sid < 0:
            raise FrameNotFoundError(f"sensor {name!r} not in the scene")
        a, n = self.model.sensor_adr[sid], self.model.sensor_dim[sid]
        return self.data.sensordata[a:a + n].copy()

    def body_id(self, name: str) -> int:
        bid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0:
            raise FrameNotFoundError(f"body {name!r} not in the scene")
        return bid

    def mocap_id(self, body: str) -> int:
        """Index into ``data.mocap_pos`` of the mocap body ``body``."""
        mid = int(self.model.body_mocapid[self.body_id(body)])
        if mid < 0:
            raise FrameNotFoundError(f"body {body!r} is not a mocap body")
        return mid


_HINGE_SLIDE = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


class RobotPort:
    """One robot's joints, actuators and sensors inside a :class:`Plant`.

    The robot's model coordinates map one-to-one onto the plant's joints called
    ``prefix + dof_name`` (hinge and slide joints: MuJoCo's and Pinocchio's q and v coincide).
    """

    def __init__(self, plant: Plant, robot: RobotModel, prefix: str = ""):
        m = plant.model
        self.plant, self.robot, self.prefix = plant, robot, prefix
        qadr, vadr, act = [], [], []
        dof_to_act = {int(m.jnt_dofadr[m.actuator_trnid[a, 0]]): a for a in range(m.nu)
                      if int(m.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT)}
        for name in robot.dof_names:
            j = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, prefix + name)
            if j < 0:
                raise FrameNotFoundError(f"joint {prefix + name!r} of {robot.name!r} not in scene")
            if int(m.jnt_type[j]) not in _HINGE_SLIDE:
                raise ModelLoadError(f"joint {prefix + name!r}: only hinge/slide joints map "
                                     "directly between MuJoCo and Pinocchio")
            qadr.append(m.jnt_qposadr[j])
            vadr.append(m.jnt_dofadr[j])
            if m.jnt_dofadr[j] not in dof_to_act:
                raise ModelLoadError(f"joint {prefix + name!r} has no motor actuator")
            act.append(dof_to_act[m.jnt_dofadr[j]])
        self.qadr, self.vadr, self.act = (np.array(x, dtype=int) for x in (qadr, vadr, act))
        gear = m.actuator_gear[self.act, 0]
        self._inv_gear = 1.0 / gear

    def q(self) -> np.ndarray:
        """Joint positions (nq,) of this robot, in its model's order."""
        return self.plant.data.qpos[self.qadr]

    def v(self) -> np.ndarray:
        """Joint velocities (nv,)."""
        return self.plant.data.qvel[self.vadr]

    def set_state(self, q, v=None) -> None:
        self.plant.data.qpos[self.qadr] = finite_vector(q, self.robot.nq, "q")
        self.plant.data.qvel[self.vadr] = 0.0 if v is None else finite_vector(v, self.robot.nv, "v")

    def apply(self, tau) -> None:
        """Command joint torques (nv,) N·m / N; held until the next call."""
        self.plant.data.ctrl[self.act] = finite_vector(tau, self.robot.nv, "tau") * self._inv_gear

    def sensor(self, name: str) -> np.ndarray:
        """Reading of this robot's sensor ``name`` (prefix added)."""
        return self.plant.sensor(self.prefix + name)
