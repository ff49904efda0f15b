"""Live sessions the viewer knows: the scenario's own ``live(cfg)``, or an adapter kept here.

:func:`live_factory` finds, for a target name, a callable ``cfg -> LiveSession``:

1. ``opspace.scenarios.<name>.live`` if the scenario module defines one (``avoid``: an
   :class:`AvoidanceLive`);
2. else an adapter of this module (:class:`ReachLive` for ``reach``; :class:`AvoidanceLive`
   for ``avoid-person`` and ``avoid-many``) around the scenario's own
   :class:`~opspace.session.Session` (``module.session(cfg)``: the same plant, controller and
   trajectory ``opspace run`` steps), paced by the viewer;
3. else ``None``: the viewer then simulates the scenario headless and replays the run folder.

A target that is not a scenario name may be an importable module (``mypkg.my_scenario``) with a
``live`` function.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable

import numpy as np

from opspace.errors import ConfigError
from opspace.recipes import Q_ARM
from opspace.viewer.live import (
    Arrows,
    Draggable,
    FrameVisual,
    LiveSession,
    PlotGroup,
    Polyline,
    StripVisual,
    Visuals,
)

LiveFactory = Callable[[object], LiveSession]


def scenario_module(target: str):
    """The module of scenario ``target`` (registered name) or of an importable module path,
    or None when ``target`` names neither."""
    from opspace import scenarios

    if target in scenarios.names():
        return scenarios.get(target)
    if "." in target:
        try:
            spec = importlib.util.find_spec(target)
        except (ImportError, ValueError):
            spec = None
        if spec is not None:
            return importlib.import_module(target)
    return None


def live_factory(target: str, module=None) -> LiveFactory | None:
    """``cfg -> LiveSession`` for ``target`` (see the module docstring), or None."""
    module = module if module is not None else scenario_module(target)
    if module is None:
        from opspace import scenarios

        raise ConfigError(f"{target!r} is neither a scenario ({', '.join(scenarios.names())}), "
                          "an importable module with live(cfg), nor a run folder")
    fn = getattr(module, "live", None)
    if callable(fn):
        return fn
    name = getattr(module, "NAME", target)
    return ADAPTERS.get(name)


# --------------------------------------------------------------------------------------------
# reach
# --------------------------------------------------------------------------------------------


class ReachLive(LiveSession):
    """``reach`` live: the scenario's session, its effector line, then a goal a person drags.

    Until the goal gizmo is first moved, the effector target follows the scenario's own
    minimum-jerk line (:meth:`~opspace.scenarios.reach.ReachSession.line`); afterwards it follows
    the dragged goal through a critically damped third-order filter (pole ``GOAL_BANDWIDTH``
    rad/s, so the target's acceleration stays continuous).  The controller is the scenario's
    (:func:`opspace.recipes.reach_controller`): pose task first, base/arm coordination posture in
    its null space — drag the goal beyond the arm's reach and the base follows.  Draws the
    effector and target frames, the planned line and the effector's operational force
    ``F = J̄ᵀ Γ`` (= ``Λ F* + μ + p`` of the pose task).
    """

    GOAL_BANDWIDTH = 2.0  # rad/s
    ROOM_MARGIN = 0.55  # m kept between the goal and the walls

    def __init__(self, cfg):
        from opspace.scenarios import reach

        self.reach = reach
        self.s = s = reach.ReachSession(int(getattr(cfg, "seed", 0) or 0), record=False,
                                        target=self._target)
        super().__init__(s.plant, name=reach.NAME, description=reach.DESCRIPTION,
                         control_dt=s.dt)
        self.model, self.port, self.task = s.model, s.port, s.task
        self.x0, self.R0 = np.asarray(s.x0, float).copy(), s.R0
        self.arm_idx = s.arm_idx
        self.goal: np.ndarray | None = None
        self.xd = self.x0.copy()
        self.vd = np.zeros(3)
        self.ad = np.zeros(3)
        self._force_cache: tuple[float, np.ndarray] | None = None
        self._data = self.model.create_data()
        self.plots = [
            PlotGroup("Effector task error", "mm · mrad", ["ee_err_mm", "ee_rot_err_mrad"],
                      ["position (mm)", "orientation (mrad)"]),
            PlotGroup("Operational force at the effector", "N", ["force_n", "force_z_n"],
                      ["‖F‖ (N)", "F_z (N)"]),
            PlotGroup("Posture and torques", "rad · ratio", ["arm_dev_rad", "torque_ratio"],
                      ["‖q_arm − q_nom‖ (rad)", "max |Γ|/Γ_max"]),
        ]
        lx, ly = 8.0, 6.0  # platform_room's default room size (m)
        self._lim = np.array([lx / 2 - self.ROOM_MARGIN, ly / 2 - self.ROOM_MARGIN])

    @property
    def tau(self) -> np.ndarray:
        """The last command (N·m, N)."""
        return self.s.last.get("tau", np.zeros(self.model.nv))

    # ---- stepping
    def _target(self, t: float):
        if self.goal is None:
            x, v, a = self.s.line(t)
            self.xd, self.vd, self.ad = (np.asarray(z, float).copy() for z in (x, v, a))
        else:
            w, dt = self.GOAL_BANDWIDTH, self.control_dt
            jerk = w ** 3 * (self.goal - self.xd) - 3 * w ** 2 * self.vd - 3 * w * self.ad
            self.ad = self.ad + dt * jerk
            self.vd = self.vd + dt * self.ad
            self.xd = self.xd + dt * self.vd
        return self.xd, self.vd, self.ad

    def step(self) -> None:
        self.s.step()

    # ---- dragging
    def obstacles(self) -> list[Draggable]:
        pos = self.goal if self.goal is not None else self.x0 + self.reach.MOVE
        return [Draggable("goal", np.asarray(pos, float).copy(), kind="target",
                          label="effector goal (drag me)", size=0.35)]

    def move_obstacle(self, name: str, position) -> None:
        if name != "goal":
            return super().move_obstacle(name, position)
        p = np.asarray(position, float).reshape(3)
        if not np.all(np.isfinite(p)):
            raise ConfigError(f"goal must be 3 finite numbers (m), got {position!r}")
        p[:2] = np.clip(p[:2], -self._lim, self._lim)
        p[2] = float(np.clip(p[2], 0.15, 1.6))
        if self.goal is None:  # leave the scripted line smoothly, from its current state
            self._target(self.plant.time)
        self.goal = p

    # ---- what to draw
    def _effector_force(self) -> np.ndarray:
        """F = J̄ᵀ Γ (6,), the effector's operational force/moment (N, N·m), once per time."""
        t = self.plant.time
        if self._force_cache is not None and self._force_cache[0] == t:
            return self._force_cache[1]
        from opspace.dynamics import operational_space

        os_ = operational_space(self._data, self.port.q(), self.port.v(), "ee")
        F = os_.Jbar.T @ self.tau
        self._force_cache = (t, F)
        return F

    def visuals(self) -> Visuals:
        q = self.port.q()
        x, R = self.model.frame_pose(q, "ee")
        F = self._effector_force()
        return Visuals(
            frames=[FrameVisual("effector", np.asarray(x), np.asarray(R), label="effector"),
                    FrameVisual("target", self.xd.copy(), np.asarray(self.R0), kind="target",
                                label="target")],
            arrows=[Arrows("effector_force", np.asarray(x)[None], F[None, :3], kind="force",
                           scale=0.003)],
            lines=[Polyline("planned_line", np.stack([self.x0, self.x0 + self.reach.MOVE]),
                            color=(120, 120, 120))],
        )

    def signals(self) -> dict[str, float]:
        F = self._effector_force()
        q = self.port.q()
        return {
            "ee_err_mm": 1e3 * float(np.linalg.norm(self.task.position.error)),
            "ee_rot_err_mrad": 1e3 * float(np.linalg.norm(self.task.orientation.error)),
            "force_n": float(np.linalg.norm(F[:3])),
            "force_z_n": float(F[2]),
            "arm_dev_rad": float(np.linalg.norm(q[self.arm_idx] - Q_ARM)),
            "torque_ratio": float(np.max(np.abs(self.tau) / self.model.limits.tau)),
        }

    def status(self) -> str:
        x, _ = self.model.frame_pose(self.port.q(), "ee")
        base = self.port.q()[:2]
        g = self.goal if self.goal is not None else self.x0 + self.reach.MOVE
        return (f"effector at ({x[0]:.4f}, {x[1]:.4f}, {x[2]:.4f}) m · "
                f"goal ({g[0]:.3f}, {g[1]:.3f}, {g[2]:.3f}) m · "
                f"base at ({base[0]:.3f}, {base[1]:.3f}) m")



# --------------------------------------------------------------------------------------------
# the elastic-strip scenarios (avoid, avoid-person, avoid-many)
# --------------------------------------------------------------------------------------------


class AvoidanceLive(LiveSession):
    """An elastic-strip scenario live: the :class:`~opspace.strips.scenario.AvoidanceSession`
    that ``opspace run`` drives (same world, strip, executor and controller), paced by the viewer.

    Drawn beyond the MJCF: the strip — ``SHOWN_CONFIGURATIONS`` of its configurations, evenly
    spaced from the robot's (bold) to the goal, each as its protective hull's control points
    joined in order, with the hull spheres translucent (``kin.radii``, m), and the tunnel's
    spine through them (the paths of the first base sphere and of the last, the flange's); the
    base path of *every* configuration (blue line) and the plan (grey); the strip's repulsion
    on the robot's configuration at its last update (cyan, N) and the base's commanded force
    ``Γ_xy`` (green, N).  Dragging platform 2, an obstacle or a person calls
    :meth:`~opspace.strips.scenario.AvoidanceSession.drag`: the thing leaves its script and the
    robot perceives it where it was dragged.
    """

    SHOWN_CONFIGURATIONS = 10

    def __init__(self, session):
        self.s = session
        spec = session.spec
        super().__init__(session.plant, name=spec.name, description=spec.description,
                         control_dt=session.dt)
        a, b = (np.asarray(p[:2], float) for p in (spec.start, spec.goal))
        self._a, self._u = a, (b - a) / max(float(np.linalg.norm(b - a)), 1e-9)
        task = "effector" if self.s.manip else "base"
        self.plots = [
            PlotGroup("Task error", "mm · mrad", ["task_err_mm", "arm_dev_mrad"],
                      [f"{task} tracking (mm)", "arm posture, max |Δq| (mrad)"]),
            PlotGroup("Clearance", "m", ["clearance_m", "strip_clearance_m"]
                      + (["human_distance_m"] if spec.people else []),
                      ["robot ↔ obstacles (MuJoCo geoms)", "strip hulls (min over strip)"]
                      + (["hull ↔ person"] if spec.people else [])),
            PlotGroup("Forces", "N", ["base_force_n", "repulsion_n"],
                      ["‖Γ_base,xy‖ commanded", "strip repulsion, max over control points"]),
            PlotGroup("Speed", "m/s · ratio", ["speed_m_s", "speed_scale"],
                      ["reference speed (m/s)", "SSM scale"]),
        ]

    # ---- stepping and dragging
    def step(self) -> None:
        self.s.step()

    def obstacles(self) -> list[Draggable]:
        out = []
        for name, (kind, pos) in self.s.movable().items():
            if kind == "robot":
                out.append(Draggable(name, pos, kind="obstacle", label=f"{name} (drag me)",
                                     size=0.8))
            else:
                out.append(Draggable(name, pos, kind=kind, label=f"{name} (drag me)",
                                     size=0.6 if kind == "person" else 0.5))
        return out

    def move_obstacle(self, name: str, position) -> None:
        self.s.drag(name, position)

    # ---- what to draw
    def _shown(self) -> np.ndarray:
        n = self.s.strip.n
        return np.unique(np.linspace(0, n - 1, min(n, self.SHOWN_CONFIGURATIONS)).round()
                         .astype(int))

    def _repulsion(self) -> np.ndarray | None:
        """(P, 3) the strip's external force on the robot's configuration (N), last update."""
        cl = self.s.strip.last_clearance()
        if cl is None or cl.force.shape[0] < 1:
            return None
        return cl.force[0]

    def deviation(self) -> float:
        """Largest distance (m) of a configuration's base from the planned line."""
        xy = self.s.strip.Q[:, :2] - self._a
        return float(np.abs(xy @ np.array([-self._u[1], self._u[0]])).max())

    def visuals(self) -> Visuals:
        s = self.s
        kin, Q = s.kin, s.strip.Q
        idx = self._shown()
        pts = kin.points(Q[idx])
        radii = np.broadcast_to(kin.radii, pts.shape[:2])
        base = np.c_[Q[:, :2], np.full(len(Q), 0.03)]
        plan = np.c_[s.plan_xy, np.full(2, 0.02)]
        arrows = []
        F = self._repulsion()
        here = kin.points(Q[:1])[0]
        if F is not None and F.shape == here.shape:
            arrows.append(Arrows("strip_repulsion", here, F, kind="strip", scale=0.004))
        tau = s.last.get("tau")
        if tau is not None:
            q = s.port.q()
            arrows.append(Arrows("base_force", np.array([[q[0], q[1], 0.55]]),
                                 np.array([[tau[0], tau[1], 0.0]]), kind="force", scale=0.002))
        frames = []
        if s.manip:
            x, R = s.model.frame_pose(s.port.q(), "ee")
            frames.append(FrameVisual("effector", np.asarray(x), np.asarray(R), label="effector"))
        return Visuals(
            strips=[StripVisual("platform1", pts, radii, robot="platform1/", current=0,
                                spine=(0, kin.P - 1))],
            arrows=arrows, frames=frames,
            lines=[Polyline("strip_base_path", base, color=(0, 114, 178), thickness=0.008),
                   Polyline("plan", plan, color=(120, 120, 120), thickness=0.004)])

    def signals(self) -> dict[str, float]:
        s, last = self.s, self.s.last
        if not last:
            return {}
        if s.manip:
            err = 1e3 * float(np.linalg.norm(s.base_task.position.error))
        else:
            err = 1e3 * float(last["base_err"])
        F = self._repulsion()
        tau = last["tau"]
        out = {
            "task_err_mm": err,
            "arm_dev_mrad": 1e3 * float(last["arm_dev"]),
            "clearance_m": float(last["clearance"]),
            "strip_clearance_m": float(min(last["strip_clearance"], 2.0)),
            "base_force_n": float(np.hypot(tau[0], tau[1])),
            "repulsion_n": float(np.linalg.norm(F, axis=1).max()) if F is not None else 0.0,
            "speed_m_s": float(last["speed"]),
            "speed_scale": float(last["speed_scale"]),
        }
        if s.spec.people:
            out["human_distance_m"] = float(last["human_distance"])
        return out

    def status(self) -> str:
        s = self.s
        q = s.port.q()
        ex = s.executor
        lines = [f"platform1 at ({q[0]:.3f}, {q[1]:.3f}) m · {ex.state} at {ex.v:.2f} m/s"
                 + (f" (SSM ×{ex.scale:.2f})" if s.spec.ssm else ""),
                 f"elastic strip: {s.strip.n} configurations · base path up to "
                 f"{self.deviation():.4f} m from the plan · {ex.failures} failures, "
                 f"{ex.replans} replans"]
        for name, f in s.drags.items():
            lines.append(f"`{name}` dragged: going to ({f.goal[0]:.3f}, {f.goal[1]:.3f}) m at "
                         f"{float(np.linalg.norm(f.v)):.2f} m/s")
        return "  \n".join(lines)


def _avoid_person(cfg):
    from opspace.scenarios import avoid_person

    return AvoidanceLive(avoid_person.session(cfg, record=False))


def _avoid_many(cfg):
    from opspace.scenarios import avoid_many

    return AvoidanceLive(avoid_many.session(cfg, record=False))


ADAPTERS: dict[str, LiveFactory] = {"reach": ReachLive, "avoid-person": _avoid_person,
                                    "avoid-many": _avoid_many}
