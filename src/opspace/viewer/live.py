"""The live-session protocol: what a scenario gives the browser viewer to run it live.

``opspace view SCENARIO`` looks for a function ``live(cfg: RunConfig) -> LiveSession`` in the
scenario's module (``opspace.scenarios.<name>``; or any importable module named on the command
line, e.g. ``opspace view mypkg.my_scenario``).  The viewer then owns the clock: it calls
:meth:`LiveSession.step` as often as real time (× the speed slider) asks, and between frames reads
:meth:`~LiveSession.visuals`, :meth:`~LiveSession.signals` and :meth:`~LiveSession.obstacles` to
draw.  A person dragging an obstacle's gizmo in the browser calls
:meth:`~LiveSession.move_obstacle`.  Everything runs in one thread (the viewer's), so a session
needs no locks.

Writing one (wrap the scenario's own :class:`~opspace.session.Session` — its ``session(cfg)``, as
:mod:`opspace.viewer.sessions` does — so that ``run`` and ``live`` step the same code)::

    from opspace.viewer.live import LiveSession, Visuals, StripVisual, Spheres, PlotGroup

    class AvoidLive(LiveSession):
        def __init__(self, cfg):
            self.s = my_scenario.session(cfg)    # the Session `opspace run` steps
            super().__init__(self.s.plant, name=NAME, description=DESCRIPTION,
                             control_dt=self.s.dt)  # the plant the viewer draws, its clock
            self.plots = [PlotGroup("Clearance", "m", ["clearance_m"], ["min clearance"]),
                          PlotGroup("Task error", "mm", ["ee_err_mm"], ["effector"])]

        def step(self):                          # one control period: sense, control, plant.step()
            self.s.step()

        def visuals(self):
            strip = self.s.strip
            return Visuals(strips=[StripVisual("platform1", points=strip.points,
                                               radii=strip.bubble_radii)])

        def signals(self):
            r = self.s.record()                  # what the period logged
            return {"clearance_m": r["clearance"], "ee_err_mm": 1e3 * r["ee_err"]}

    def live(cfg: RunConfig) -> AvoidLive:
        return AvoidLive(cfg)

Protocol (all lengths m, forces N, times s, world frame of the MuJoCo scene):

- ``plant`` (:class:`opspace.sim.Plant`): the simulated world.  The viewer draws every geom of
  ``plant.model`` at the poses of ``plant.data`` (``xpos``/``xquat``, mocap bodies included), so
  robots and obstacles need no extra code.
- ``name``, ``description``: shown in the browser's side panel.
- ``control_dt``: simulated seconds one :meth:`step` advances (e.g. 0.001).
- ``step()``: advance one control period (read the ports, compute, apply, ``plant.step()``).
- ``visuals() -> Visuals``: what to draw beyond the MJCF — elastic strips (configurations ×
  control points, and their bubbles), other spheres (protective hulls), task frames, force and
  internal-force arrows, polylines.  Called at the frame rate (≈ 30 Hz), never per step.
- ``signals() -> dict[str, float]``: scalar signals, plotted live in the groups of ``plots``.
- ``plots: list[PlotGroup]``: which signals to plot together (title, unit, keys).
- ``obstacles() -> list[Draggable]``: the things a person may drag (a transform gizmo is drawn at
  each); default: every mocap body whose name starts with ``obstacle`` or ``person``.
- ``move_obstacle(name, position)``: a person dragged ``name`` to ``position``; default: write the
  mocap body's position (``data.mocap_pos``) and ``mj_forward``.  A scenario that moves an
  obstacle by itself (a walking person) should let the person's drag take over.
- ``status() -> str``: one or two short markdown lines for the status panel (optional).
- ``done``: True when the session has nothing more to simulate (the viewer then pauses).

The server side of a gizmo is the transform control ``/gizmos/<name>``: a
``TransformControlsUpdateMessage`` for it (what the browser sends while a gizmo is dragged) ends
in ``move_obstacle(name, position)``; the browser tests use exactly that message.

Replay of a run folder draws these log channels of ``log.npz`` when present (the same shapes as
:class:`StripVisual`, one sample per step, NaN rows for absent control points/configurations):
``strip_points`` (T, K, P, 3) and ``strip_radii`` (T, K, P); every (T, 3) channel whose name ends
in ``_target`` is drawn as a target marker.

This module imports neither viser nor anything heavy: scenarios may import it freely.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from opspace.errors import ConfigError, FrameNotFoundError

__all__ = [
    "LiveSession",
    "Visuals",
    "StripVisual",
    "Spheres",
    "FrameVisual",
    "Arrows",
    "Polyline",
    "PlotGroup",
    "Draggable",
    "mocap_draggables",
]


# --------------------------------------------------------------------------------------------
# What a session draws
# --------------------------------------------------------------------------------------------


@dataclass
class StripVisual:
    """An elastic strip: ``points`` (K, P, 3) — K configurations × P control points each (m).

    ``radii`` (K, P): the bubble radius (free-space distance, m) around each control point; the
    bubbles of one configuration are its protective hull, all of them the elastic tunnel.
    ``robot``: the name prefix of the robot the strip belongs to (``"platform1/"``), for its
    colour.  ``current``: index of the configuration the robot is at (drawn bold), or None.
    ``spine``: indices of the control points whose paths through the configurations are drawn as
    the tunnel's spine (None: every control point).
    NaN entries are skipped (configurations may be inserted/removed: pad to a fixed K if the
    log needs fixed shapes).
    """

    name: str
    points: np.ndarray
    radii: np.ndarray | None = None
    robot: str = ""
    current: int | None = 0
    spine: tuple[int, ...] | None = None


@dataclass
class Spheres:
    """Spheres drawn translucent: ``centres`` (n, 3) m, ``radii`` (n,) m (e.g. a protective hull).

    ``robot`` selects the colour of that robot (name prefix), else ``color`` (RGB 0–255)."""

    name: str
    centres: np.ndarray
    radii: np.ndarray
    robot: str = ""
    color: tuple[int, int, int] | None = None
    opacity: float = 0.22


@dataclass
class FrameVisual:
    """A task frame: ``position`` (3,) m and ``rotation`` (3, 3) (columns = frame axes in the
    world). ``kind``: ``"actual"`` (solid axes) or ``"target"`` (thin axes + a ring)."""

    name: str
    position: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    kind: str = "actual"
    label: str = ""
    length: float = 0.15


@dataclass
class Arrows:
    """Force arrows: ``origins`` (n, 3) m, ``vectors`` (n, 3) in N (or N·m), drawn ``scale`` m
    per N. ``kind``: ``"force"`` (green), ``"internal"`` (magenta, virtual-linkage tensions and
    moments), ``"strip"`` (strip forces on control points, cyan), or set ``color``."""

    name: str
    origins: np.ndarray
    vectors: np.ndarray
    kind: str = "force"
    scale: float = 0.002
    color: tuple[int, int, int] | None = None


@dataclass
class Polyline:
    """A path through ``points`` (n, 3) m (e.g. a planned effector path)."""

    name: str
    points: np.ndarray
    color: tuple[int, int, int] = (90, 90, 90)
    thickness: float = 0.006


@dataclass
class Visuals:
    """Everything a session draws in one frame beyond the MJCF geoms."""

    strips: list[StripVisual] = field(default_factory=list)
    spheres: list[Spheres] = field(default_factory=list)
    frames: list[FrameVisual] = field(default_factory=list)
    arrows: list[Arrows] = field(default_factory=list)
    lines: list[Polyline] = field(default_factory=list)


@dataclass
class PlotGroup:
    """One live plot: the signals ``keys`` (of :meth:`LiveSession.signals`) in ``unit``.

    ``labels`` default to the keys; ``window`` is the time span shown (s)."""

    title: str
    unit: str
    keys: list[str]
    labels: list[str] | None = None
    window: float = 10.0


@dataclass
class Draggable:
    """A thing a person may drag: ``name``, its current ``position`` (3,) m, ``kind``
    (``"obstacle"``, ``"person"`` or ``"target"``), an optional ``label`` and the gizmo size
    ``size`` (m; make it exceed the obstacle's radius so the arrows stick out)."""

    name: str
    position: np.ndarray
    kind: str = "obstacle"
    label: str = ""
    size: float = 0.4


def mocap_draggables(model: mujoco.MjModel, data: mujoco.MjData) -> list[Draggable]:
    """Every mocap body named ``obstacle…`` or ``person…``, at its current mocap position."""
    out = []
    for b in range(model.nbody):
        mid = int(model.body_mocapid[b])
        if mid < 0:
            continue
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or ""
        if name.startswith("obstacle") or name.startswith("person"):
            kind = "person" if name.startswith("person") else "obstacle"
            geoms = np.flatnonzero(model.geom_bodyid == b)
            rbound = float(model.geom_rbound[geoms].max()) if len(geoms) else 0.2
            out.append(Draggable(name, data.mocap_pos[mid].copy(), kind=kind,
                                 size=rbound + 0.35))
    return out


# --------------------------------------------------------------------------------------------
# The session
# --------------------------------------------------------------------------------------------


class LiveSession:
    """Base class of a scenario running live in the viewer (see the module docstring).

    Subclasses override :meth:`step` (required) and whichever of :meth:`visuals`,
    :meth:`signals`, :meth:`obstacles`, :meth:`move_obstacle`, :meth:`status` they need.
    """

    def __init__(self, plant, *, name: str, description: str = "",
                 control_dt: float | None = None):
        self.plant = plant
        self.name = str(name)
        self.description = str(description)
        self.control_dt = float(control_dt if control_dt is not None else plant.dt)
        if not (self.control_dt > 0 and np.isfinite(self.control_dt)):
            raise ConfigError(f"control_dt must be a positive time (s), got {control_dt!r}")
        self.plots: list[PlotGroup] = []
        self.done = False

    # ---- required
    def step(self) -> None:
        """Advance one control period (``control_dt`` simulated seconds)."""
        raise NotImplementedError(f"{type(self).__name__}.step")

    # ---- optional
    @property
    def time(self) -> float:
        """Simulated time (s)."""
        return float(self.plant.data.time)

    def visuals(self) -> Visuals:
        return Visuals()

    def signals(self) -> dict[str, float]:
        return {}

    def status(self) -> str:
        return ""

    def obstacles(self) -> list[Draggable]:
        return mocap_draggables(self.plant.model, self.plant.data)

    def move_obstacle(self, name: str, position) -> None:
        """Put the mocap body ``name`` at ``position`` (3,) m; FrameNotFoundError if unknown."""
        p = np.asarray(position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ConfigError(f"obstacle position must be 3 finite numbers (m), got {position!r}")
        m, d = self.plant.model, self.plant.data
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
        if bid < 0 or m.body_mocapid[bid] < 0:
            raise FrameNotFoundError(f"no draggable obstacle {name!r} in the scene")
        d.mocap_pos[m.body_mocapid[bid]] = p
        mujoco.mj_forward(m, d)

    def close(self) -> None:
        """Release resources (called when the viewer resets or exits)."""
