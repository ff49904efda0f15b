"""The avoidance scenarios' shared machinery: a Stanford platform drives a plan in the room while
obstacles (another platform, people, mocap bodies) move; the elastic strip modifies the plan.

One :class:`AvoidSpec` describes a scenario (start and goal of ``platform1``, the other platform's
crossing, moving obstacles and people as trajectories); an :class:`AvoidanceSession` simulates it,
one servo period at a time, with one of three methods — :func:`run_avoidance` runs it to the end
and writes the standard run folder, ``opspace view avoid`` runs it live (a person may drag the
obstacles, people and the other platform):

- ``"strip"``: the elastic strip (task-consistent: the arm's posture is the task that is kept, the
  base path is modified), tracked by the whole-body controller — the base follows the strip's base
  coordinates (a joint-space task), the arm holds its posture through the posture behaviour
  ``Γ_posture = −∇(V_posture + V_obstacle)`` in the null space;
- ``"plan"``: the plan executed unmodified (baseline);
- ``"potential"``: a purely reactive potential field, no strip: the base reference is the plan's
  point displaced to the balance of an attractive spring and the obstacles' repulsion (baseline).

The controller sees its robot only through its :class:`RobotPort`; obstacles only through
:class:`Perception` (their poses, as sensed).
"""

from __future__ import annotations

import bisect
import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np

from opspace import robots
from opspace._validate import all_finite
from opspace.behaviors.base import Behavior
from opspace.errors import ConfigError, FrameNotFoundError, StateError
from opspace.recipes import ARM, Q_ARM, avoidance_controller
from opspace.safety import Reflexes, platform_limits
from opspace.scenarios._run import RunConfig, finish_run
from opspace.session import servo_loop
from opspace.sim import Plant, Recorder
from opspace.strips.clearance import strip_clearance
from opspace.strips.execution import STATES, JointPD, SpeedSeparation, StripExecutor, Timing
from opspace.strips.hull import protective_hull_from_mujoco
from opspace.strips.kinematics import BatchKinematics
from opspace.strips.perception import ClearanceMonitor, Perception
from opspace.strips.planner import RRTConnect, straight_line
from opspace.strips.spacetime import SpaceTimePlanner
from opspace.strips.strip import ElasticStrip, FrameTask, JointTask, StripParams

__all__ = ["Mover", "Rates", "AvoidSpec", "AvoidanceSession", "Follower", "run_avoidance", "METHODS",
           "platform_strip"]

METHODS = ("strip", "plan", "potential")


@dataclass
class Mover:
    """A moving thing: piecewise-linear through ``points`` (m) at ``times`` (s), held outside.
    For the other platform the points are (x, y, yaw)."""

    name: str
    times: np.ndarray
    points: np.ndarray

    def __post_init__(self):
        self.times = np.asarray(self.times, float)
        self.points = np.asarray(self.points, float)
        if self.times.ndim != 1 or self.points.shape[:1] != self.times.shape \
                or not np.all(np.diff(self.times) > 0):
            raise ConfigError(f"Mover {self.name!r}: times must increase, one per point; got "
                              f"{self.times.shape} times, {self.points.shape} points")
        self.breaks = self.times.tolist()  # the times as a list, for bisect (asked every period)

    def at(self, t: float) -> np.ndarray:
        """The pose at ``t``: ``p_k + (t − t_k)/(t_{k+1} − t_k) (p_{k+1} − p_k)`` on the segment
        ``t_k ≤ t < t_{k+1}``; the first / last point outside ``[t_0, t_m]``."""
        k = bisect.bisect_right(self.breaks, t)
        if k == 0:
            return self.points[0].copy()
        if k == len(self.breaks):
            return self.points[-1].copy()
        t0, t1 = self.breaks[k - 1], self.breaks[k]
        return self.points[k - 1] + (t - t0) / (t1 - t0) * (self.points[k] - self.points[k - 1])

    def velocity(self, t: float) -> np.ndarray:
        """The derivative of :meth:`at`: the slope of the segment ``t_k ≤ t < t_{k+1}``, zero
        outside ``[t_0, t_m)``."""
        k = bisect.bisect_right(self.breaks, t)
        if k == 0 or k == len(self.breaks):
            return np.zeros(self.points.shape[1])
        return (self.points[k] - self.points[k - 1]) / (self.breaks[k] - self.breaks[k - 1])


@dataclass(frozen=True)
class Rates:
    """How often each part of an avoidance run runs (Hz). The servo — the whole-body controller,
    the world's movers and the plant — runs at the plant's rate (1 kHz); the others every
    ``servo / rate`` periods, holding their last result in between:

    - ``reference``: the strip executor (:class:`StripExecutor`, stepped with this period,
      ``n`` servo periods) advances the robot's reference ``q_ref,k``, ``q̇_ref,k`` along the
      strip; the servo interpolates it from the last one, ``q_ref = q_ref,k−1 + (j + 1)/n
      (q_ref,k − q_ref,k−1)`` in the period's servo period ``j`` = 0 … n−1, ``q̇_ref = q̇_ref,k``
      (a trajectory generator below the servo rate, as robot controllers interpolate their
      host's set-points; at constant speed on a line, the reference of an executor stepped
      every servo period);
    - ``strip``: the elastic strip's update, at most the reference rate (every
      ``reference / strip`` reference periods);
    - ``perception``: the robot senses the obstacles (:class:`Perception`); the strip and the
      arm's obstacle potential use the latest sensing, at most ``1 / perception`` s old;
    - ``platform2``: the crossing platform's own joint servo (:class:`JointPD`, its torques held
      in between: the other robot's controller, not the one under test);
    - ``clearance``: the run's own measurement of the robot–obstacle clearance from MuJoCo
      geometry (:class:`ClearanceMonitor`; a metric, not seen by the robot). Contacts are
      counted every servo period."""

    reference: float = 100.0
    strip: float = 100.0
    perception: float = 50.0
    platform2: float = 250.0
    clearance: float = 100.0

    def periods(self, dt: float) -> dict[str, int]:
        """Servo periods per period of each rate, for the servo period ``dt`` (s)."""
        out = {}
        for name in ("reference", "strip", "perception", "platform2", "clearance"):
            hz = getattr(self, name)
            k = 1.0 / (hz * dt) if np.isfinite(hz) and hz > 0 else 0.0
            if k < 1.0 - 1e-9 or abs(k - round(k)) > 1e-6:
                raise ConfigError(f"Rates.{name} must divide the servo rate {1 / dt:g} Hz into "
                                  f"whole periods, got {hz!r} Hz")
            out[name] = int(round(k))
        if out["strip"] % out["reference"]:
            raise ConfigError(f"Rates.strip ({self.strip!r} Hz) must divide the reference rate "
                              f"({self.reference!r} Hz) into whole periods")
        return out

    def hz(self, dt: float) -> dict[str, float]:
        """The rates as run (Hz), with the servo's: for metrics.json."""
        return {"servo": 1.0 / dt, **{k: 1.0 / (n * dt) for k, n in self.periods(dt).items()}}


@dataclass
class AvoidSpec:
    """One avoidance scenario. Poses (x, y, yaw) in m, rad; times in s."""

    name: str
    description: str
    start: tuple
    goal: tuple
    duration: float
    platform2: Mover | None = None  # trajectory of the second platform's base
    obstacles: list = field(default_factory=list)  # (Obstacle, Mover | None)
    people: list = field(default_factory=list)  # Mover of (x, y)
    speed: float = 0.5
    ssm: bool = False
    params: StripParams = field(default_factory=StripParams)
    room_size: tuple = (8.0, 6.0)
    task: str = "transport"  # or "manipulation": the effector keeps its path, base and elbow dodge
    plan_margin: float | None = 0.2  # clearance the global planner's paths keep (m)
    rates: Rates = field(default_factory=Rates)
    timing: Timing | None = None  # the strip waits for gaps (StripExecutor's timing)
    spacetime: bool = False  # after a failure, space-time paths (SpaceTimePlanner), not RRT


def platform_strip(model, start, goal, params: StripParams, kin=None):
    """Kinematics + a transport strip (arm posture kept, base modified) from start to goal."""
    if kin is None:
        mj = mujoco.MjModel.from_xml_path(str(model.mjcf_path))
        kin = BatchKinematics(model, protective_hull_from_mujoco(mj))
    q0 = np.r_[start, Q_ARM]
    q1 = np.r_[goal, Q_ARM]
    active = np.zeros(model.nv, bool)
    active[:3] = True
    strip = ElasticStrip(kin, straight_line(q0, q1), params, task=JointTask(model, ARM),
                         active=active)
    return kin, strip


def _planner(room, seed):
    lx, ly = room
    lo = np.r_[-lx / 2 + 0.4, -ly / 2 + 0.4, -np.pi, Q_ARM]
    hi = np.r_[lx / 2 - 0.4, ly / 2 - 0.4, np.pi, Q_ARM]
    act = np.zeros(9, bool)
    act[:3] = True
    scale = np.r_[1.0, 1.0, 0.4, np.zeros(6)]
    return RRTConnect(lo, hi, act, step=0.4, resolution=0.08, scale=scale, seed=seed,
                      max_iterations=1500)


#: the space-time paths' speed limit, relative to the strip's nominal speed: 1.12 lets a layer's
#: move on the 5 cm grid be (1, 2) cells (0.45 m/s at 0.4), not only (1, 1) (0.28 m/s), so that a
#: path at any heading keeps near the nominal speed
SPACETIME_SPEED = 1.12


def _spacetime(kin, spec: AvoidSpec) -> SpaceTimePlanner:
    """The space-time planner of the room (the base kept 0.3 m inside the walls' lines; the
    walls themselves are obstacles it sees)."""
    half = np.asarray(spec.room_size, float) / 2 - 0.3
    return SpaceTimePlanner(kin, -half, half, speed=SPACETIME_SPEED * spec.speed,
                            d_min_human=spec.params.d_min_human)


class _Scripted:
    """Where all scripted movers are at time t, at once: ``(M, 3)`` positions (m), each mover
    linear on its current segment, ``x_m(t) = x_m(t_k) + (t − t_k) ẋ_m`` (:meth:`Mover.at`);
    the segments are looked up again only when t leaves the current ones (a breakpoint of some
    mover is passed, or time went back); ``v`` (M, 3), their velocities then. ``movers``: (Mover
    of (x, y) or (x, y, z) — or the other platform's (x, y, yaw) —, z (m) for the planar ones)."""

    def __init__(self, movers: list[tuple[Mover, float]]):
        self.movers = movers
        m = len(movers)
        self.x0, self.v, self.t0 = np.zeros((m, 3)), np.zeros((m, 3)), 0.0
        self.x = np.zeros((m, 3))  # the positions at the time asked last (updated in place)
        self.span = (np.inf, -np.inf)  # [t_lo, t_hi): every mover on its current segment

    def _segments(self, t: float) -> None:
        lo, hi = -np.inf, np.inf
        for j, (mv, z) in enumerate(self.movers):
            k = bisect.bisect_right(mv.breaks, t)
            x, v = mv.at(t), mv.velocity(t)
            self.x0[j, :x.shape[0]], self.v[j, :v.shape[0]] = x, v
            if x.shape[0] < 3:
                self.x0[j, 2], self.v[j, 2] = z, 0.0
            if k > 0:
                lo = max(lo, mv.breaks[k - 1])
            if k < len(mv.breaks):
                hi = min(hi, mv.breaks[k])
        self.span, self.t0 = (lo, hi), t

    def at(self, t: float) -> np.ndarray:
        """The (M, 3) positions at ``t`` (:attr:`x`, overwritten by the next call)."""
        if not self.span[0] <= t < self.span[1]:
            self._segments(t)
        np.multiply(self.v, t - self.t0, out=self.x)
        self.x += self.x0
        return self.x


class _Held(Behavior):
    """A posture potential evaluated at a lower rate and held in between (zero-order hold): the
    arm's obstacle potential ``V_obstacle``, whose obstacles are sensed at the perception rate,
    is evaluated when they are (at the robot's state then) and its ``V`` (J) and ``∇V`` (nv,)
    are held until the next sensing. Over one 20 ms period the robot's control points move
    ≤ 1 cm (0.5 m/s), a change of ``k_r`` × 1 cm = 4 N of the 400 N/m potential's force."""

    def __init__(self, behaviour: Behavior):
        self.behaviour = behaviour
        self.name = f"{behaviour.name} (held)"
        self._V, self._g = 0.0, np.zeros(0)

    def refresh(self, data) -> None:
        self._V = self.behaviour.potential(data)
        self._g = self.behaviour.gradient(data)

    def potential(self, data) -> float:  # noqa: ARG002 - the value held
        return self._V

    def gradient(self, data) -> np.ndarray:  # noqa: ARG002 - the value held
        return self._g.copy()


DRAG_BANDWIDTH = 4.0  # rad/s: a dragged thing follows the dragged point, critically damped
#: (speed m/s, acceleration m/s²) limits of a dragged obstacle or person (a person running) and of
#: the dragged platform 2 (its base servo brakes at 400 N / 211 kg ≈ 1.9 m/s²)
DRAG_LIMITS = {"obstacle": (2.5, 4.0), "person": (2.5, 4.0), "robot": (0.8, 1.0)}


class Follower:
    """How a dragged thing moves: towards the point a person put it, as a critically damped
    second-order system ``ẍ = ω² (x_goal − x) − 2ω ẋ`` (ω = ``DRAG_BANDWIDTH`` rad/s) with
    ``|ẍ| ≤ a_max`` (m/s²) and ``|ẋ| ≤ v_max`` (m/s), integrated once per servo period
    (semi-implicit Euler).  Position (m) and velocity (m/s) stay continuous: nothing teleports
    into the robot's hull, and the velocity is known (for the other platform's servo and for
    speed & separation monitoring)."""

    def __init__(self, x, v, goal, v_max: float, a_max: float):
        self.x = np.asarray(x, float).copy()
        self.v = np.asarray(v, float).copy()
        self.goal = np.asarray(goal, float).copy()
        self.v_max, self.a_max = float(v_max), float(a_max)

    def advance(self, dt: float) -> None:
        w = DRAG_BANDWIDTH
        a = w * w * (self.goal - self.x) - 2.0 * w * self.v
        na = float(np.linalg.norm(a))
        if na > self.a_max:
            a *= self.a_max / na
        self.v += dt * a
        s = float(np.linalg.norm(self.v))
        if s > self.v_max:
            self.v *= self.v_max / s
        self.x += dt * self.v


class AvoidanceSession:
    """One avoidance run, one servo period at a time (a :class:`~opspace.session.Session`; the
    batch run, the live viewer and ``opspace eval`` share it).

    :meth:`step` is one servo period: move the world (scripted movers, or what a person drags),
    step the crossing platform's servo and the robot's perception at their rates, step the strip
    executor at the reference rate (it updates the strip) and interpolate its reference (see
    :class:`Rates`), set the whole-body controller's targets, apply its torques, record, then
    ``plant.step()``.  :func:`run_avoidance` drives it through
    :func:`~opspace.session.servo_loop` and writes the run folder; ``opspace view avoid`` drives
    it paced to real time.

    A person may take over any obstacle, person or the other platform with :meth:`drag`: from
    then on the scripted :class:`Mover` is ignored and the thing follows the dragged point
    (:class:`Follower`).  The robot still senses the world only through :class:`Perception` (the
    mocap bodies' poses, the other platform's links): what it perceives is the dragged pose.  For
    speed & separation monitoring, the person's speed counted is ``max(v_human of ISO/TS 15066,
    the dragged person's speed)``.

    Args:
        spec: the scenario. method: one of :data:`METHODS`. seed: planner seed.
        duration: simulated seconds (None: the spec's). record: keep the per-step log (the batch
            run); without it only the latest sample is kept (:attr:`last`).
    """

    @classmethod
    def of(cls, cfg: RunConfig, spec: AvoidSpec, *, record: bool = True) -> AvoidanceSession:
        """``spec`` as ``cfg`` runs it: its seed, duration and ``-o method=strip|plan|potential``;
        ``record=False``: no log (a live session without end)."""
        return cls(spec, cfg.options.get("method", "strip"), seed=int(cfg.seed),
                   duration=cfg.duration, record=record)

    def __init__(self, spec: AvoidSpec, method: str = "strip", *, seed: int = 0,
                 duration: float | None = None, record: bool = True):
        if method not in METHODS:
            raise ConfigError(f"method must be one of {METHODS}, got {method!r}")
        self.spec, self.method = spec, method
        self.model = model = robots.stanford_platform()
        poses = [spec.start] + ([tuple(spec.platform2.at(0.0))] if spec.platform2 else [])
        obst = [o for o, _ in spec.obstacles]
        people = [(p.name, tuple(p.at(0.0))) for p in spec.people]
        self.plant = plant = Plant(robots.platform_room(poses=poses, obstacles=obst, people=people,
                                                        room_size=spec.room_size))
        self.dt = plant.dt
        self.port = plant.port(model, "platform1/")
        plant.reset("home")
        m, d = plant.model, plant.data
        self.params = params = spec.params
        # the hull from the scene's own model (loading another MJCF would break mj_saveLastXML)
        kin = BatchKinematics(model, protective_hull_from_mujoco(m, prefix="platform1/"),
                              prefix="platform1/")
        if spec.task == "manipulation":
            q0, q1 = np.r_[spec.start, Q_ARM], np.r_[spec.goal, Q_ARM]
            if params.k_posture <= 0:  # the arm returns to its posture in the task's null space
                self.params = params = replace(params, k_posture=3.0)
            strip = ElasticStrip(kin, straight_line(q0, q1), params, task=FrameTask(model, "ee"),
                                 q_posture=np.r_[np.nan, np.nan, np.nan, Q_ARM])
        else:
            kin, strip = platform_strip(model, spec.start, spec.goal, params, kin=kin)
        self.kin, self.strip = kin, strip
        others = ["platform2/"] if spec.platform2 else []
        self.perception = Perception(m, other_robots=others,
                                     obstacle_prefixes=("obstacle", "person", "walls"))
        self.monitor = ClearanceMonitor(m, "platform1/", others + ["obstacle", "person"])
        self.p2 = None
        if spec.platform2:
            self.port2 = plant.port(model, "platform2/")
            self.p2 = JointPD(model, np.r_[spec.platform2.at(0.0), Q_ARM], kp=49.0)
            self._qd2, self._vd2 = np.r_[np.zeros(3), Q_ARM], np.zeros(model.nv)
            self._script2 = _Scripted([(spec.platform2, 0.0)])  # its (x, y, yaw) and rates

        # movers: the scene's mocap bodies follow their trajectories (the world, not the robot)
        self.movers = {o.name: (plant.mocap_id(o.name), mv, float(o.pos[2]), "obstacle")
                       for o, mv in spec.obstacles}
        self.movers.update({p.name: (plant.mocap_id(p.name), p,
                                     float(d.mocap_pos[plant.mocap_id(p.name)][2]), "person")
                            for p in spec.people})
        self.drags: dict[str, Follower] = {}
        scripted = [(n, mid, mv, z) for n, (mid, mv, z, _) in self.movers.items() if mv is not None]
        self._script_names = [n for n, *_ in scripted]
        self._script_ids = np.array([mid for _, mid, _, _ in scripted], dtype=np.intp)
        self._script = _Scripted([(mv, z) for *_, mv, z in scripted])
        self._move_world(0.0)
        mujoco.mj_forward(m, d)
        self.every = spec.rates.periods(plant.dt)  # servo periods per strip/perception/clearance
        self.obstacles = self._perceive()  # the latest sensing (held between perceptions)

        self.executor = executor = StripExecutor(
            strip, self._sensed, planner=_planner(spec.room_size, int(seed)), speed=spec.speed,
            accel=0.5, decel=1.0, update_every=self.every["strip"] // self.every["reference"],
            dt=self.every["reference"] * plant.dt,
            ssm=SpeedSeparation() if spec.ssm else None, start_delay=0.5,
            plan_margin=spec.plan_margin, timing=spec.timing,
            spacetime=_spacetime(kin, spec) if spec.spacetime else None, spacetime_period=0.5)
        self._ssm0 = executor.ssm
        self.modify = method == "strip"
        if not self.modify:  # baselines never modify the plan nor stop on its failures
            executor.planner = executor.timing = executor.spacetime = None
        self.manip = spec.task == "manipulation"
        self.reflexes = Reflexes(model, platform_limits(model), plant.dt)  # opspace.safety
        self.ctl, self.base_task, self.avoid, self.nominal = avoidance_controller(
            model, kin, np.r_[spec.start, Q_ARM], manipulation=self.manip)
        # the arm's obstacle potential at the perception rate, held in between
        posture = self.ctl.tasks[-1]
        self._held = _Held(self.avoid)
        posture.behaviors[posture.behaviors.index(self.avoid)] = self._held
        self.avoid.set_obstacles(self.obstacles)
        self._held.refresh(self.ctl.data.update(self.port.q(), self.port.v()))

        self.duration = float(duration or spec.duration)
        self.steps = int(round(self.duration / plant.dt))
        # the log's CHANNELS: step i writes its sample into row i in place (_log_step); without
        # a log, into one row, overwritten (the latest sample, :attr:`last`)
        self.rec = Recorder(plant, self.steps) if record else None
        shapes = [(name, (model.nv,) if shape == "nv" else shape) for name, shape in CHANNELS
                  if name not in SCALARS]
        if self.rec is not None:
            for name, shape in shapes:
                self.rec.channel(name, shape)
            self._log = {name: self.rec.arrays[name] for name, _ in shapes}
        else:
            self._log = {name: np.zeros((1, *shape)) for name, shape in shapes}
        self._rows = len(self._log["tau"])
        # the SCALARS channels: the columns of one block, a step's values written as its row
        self._scalars = np.zeros((self._rows, len(SCALARS)))
        for k, name in enumerate(SCALARS):
            self._log[name] = self._scalars[:, k]
            if self.rec is not None:
                self.rec.arrays[name] = self._scalars[:, k]
        self.i = 0
        # the servo's reference, interpolated between the executor's last two (Rates.reference)
        self._q_ref, self._q_prev = executor.q_ref.copy(), executor.q_ref.copy()
        self._dq = np.zeros_like(self._q_ref)
        self.snapshots: list[np.ndarray] = []
        self.snap_every = max(1, int(round(self.duration / 6 / plant.dt)))
        self.pf_offset = np.zeros(3)
        self.clear_now = self.monitor.distance(d)
        self.update_ms: list[float] = []
        self.reached_t = None
        self.plan_xy = np.array([spec.start[:2], spec.goal[:2]], float)
        self.ee_line = (model.frame_pose(np.r_[spec.start, Q_ARM], "ee")[0],
                        model.frame_pose(np.r_[spec.goal, Q_ARM], "ee")[0])
        # the potential-field baseline: base displaced to the balance of attraction and repulsion
        self.K_att = 2.0 * params.k_r / max(kin.P, 1)

    # ---------------------------------------------------------------- the world
    def _perceive(self):
        """The robot senses the obstacles now (:class:`Perception` of the plant's data)."""
        return self.perception(self.plant.data)

    def _sensed(self):
        """The latest sensing (:attr:`obstacles`, at most one perception period old)."""
        return self.obstacles

    def _move_world(self, t: float) -> None:
        """The mocap bodies where their scripts (all at once) or the people dragging them put
        them at ``t``."""
        d, dt = self.plant.data, self.plant.dt
        if self._script_ids.size:
            d.mocap_pos[self._script_ids] = self._script.at(t)
        for name, f in self.drags.items():
            if name in self.movers:
                f.advance(dt)
                d.mocap_pos[self.movers[name][0]] = f.x

    def movable(self) -> dict[str, tuple[str, np.ndarray]]:
        """What a person may drag: name → (kind ``"obstacle"``/``"person"``/``"robot"``,
        position (3,) m; the other platform's at its base, 0.6 m up)."""
        d = self.plant.data
        out = {name: (kind, d.mocap_pos[mid].copy())
               for name, (mid, _, _, kind) in self.movers.items()}
        if self.p2 is not None:
            out["platform2"] = ("robot", np.r_[self.port2.q()[:2], 0.6])
        return out

    def drag(self, name: str, position) -> None:
        """A person put ``name`` (see :meth:`movable`) at ``position`` (3,) m: it leaves its
        scripted motion and follows that point (clipped to the room; a person stays on the floor,
        the other platform on its wheels)."""
        p = np.asarray(position, dtype=float).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ConfigError(f"a dragged position must be 3 finite numbers (m), got {position!r}")
        lx, ly = self.spec.room_size
        t = self.plant.time
        if name == "platform2" and self.p2 is not None:
            lim = np.array([lx / 2 - 0.6, ly / 2 - 0.6])
            goal = np.clip(p[:2], -lim, lim)
            if name not in self.drags:  # from the scripted reference, continuously
                mv = self.spec.platform2
                self._yaw2 = float(mv.at(t)[2])
                self.drags[name] = Follower(mv.at(t)[:2], mv.velocity(t)[:2], goal,
                                            *DRAG_LIMITS["robot"])
            self.drags[name].goal = goal
            return
        if name not in self.movers:
            raise FrameNotFoundError(f"nothing named {name!r} to drag; there is "
                                     f"{', '.join(self.movable()) or 'nothing'}")
        mid, mv, z, kind = self.movers[name]
        lim = np.array([lx / 2 - 0.3, ly / 2 - 0.3])
        goal = np.r_[np.clip(p[:2], -lim, lim), z if kind == "person" else np.clip(p[2], 0.1, 2.0)]
        if name not in self.drags:
            x0 = self.plant.data.mocap_pos[mid].copy()
            v0 = np.zeros(3)
            if mv is not None:
                v = mv.velocity(t)
                v0[:v.shape[0]] = v[:3]
            self.drags[name] = Follower(x0, v0, goal, *DRAG_LIMITS[kind])
        self.drags[name].goal = goal

    def _ssm_speed(self) -> None:
        """SSM counts the fastest dragged person at her speed when above the ISO value."""
        v = max((float(np.linalg.norm(self.drags[n].v)) for n in self.drags
                 if self.movers.get(n, (0, 0, 0, ""))[3] == "person"), default=0.0)
        v_h = max(self._ssm0.v_human, v)
        if v_h != self.executor.ssm.v_human:
            self.executor.ssm = replace(self._ssm0, v_human=v_h)

    # ---------------------------------------------------------------- one servo period
    def step(self) -> None:
        """One servo period: world, strip, controller, record, ``plant.step()``."""
        plant, ex, kin, i = self.plant, self.executor, self.kin, self.i
        t = plant.time
        self._move_world(t)
        if self.p2 is not None and i % self.every["platform2"] == 0:  # the other robot's servo
            f = self.drags.get("platform2")
            qd2, vd2 = self._qd2, self._vd2  # (x, y, yaw, arm posture), (ẋ, ẏ, 0, 0…)
            if f is None:
                qd2[:3] = self._script2.at(t)[0]
                vd2[:3] = self._script2.v[0]
            else:
                f.advance(self.every["platform2"] * plant.dt)
                qd2[:3] = (f.x[0], f.x[1], self._yaw2)
                vd2[:3] = (f.v[0], f.v[1], 0.0)
            self.port2.apply(self.p2.compute(self.port2.q(), self.port2.v(), qd2, vd2))
        if self._ssm0 is not None and self.drags:
            self._ssm_speed()
        sense = i % self.every["perception"] == 0
        if sense:
            self.obstacles = self._perceive()
        q, v = self.port.q(), self.port.v()
        n_ref = self.every["reference"]
        j = i % n_ref
        if j == 0:  # the executor's period: its next reference
            self._q_prev[:] = ex.q_ref
            if self.modify:
                n = len(ex.log.update_s)
                ex.step(q)
                if len(ex.log.update_s) > n:  # the strip was updated
                    self.update_ms.append(ex.log.update_s[-1] * 1e3)
            else:
                _drive_plan(ex, q)
                if self.method == "potential" and i % self.every["strip"] == 0:
                    self._potential_field(ex.q_ref)
            if not (all_finite(ex.q_ref) and all_finite(ex.qd_ref)):  # (then so is q_ref(t))
                raise StateError(f"the strip executor's reference is not finite at t = {t:.3f} s")
            np.subtract(ex.q_ref, self._q_prev, out=self._dq)
        # the servo interpolates the period: q_ref = q_ref,k−1 + (j + 1)/n (q_ref,k − q_ref,k−1)
        q_ref, qd_ref = self._q_ref, ex.qd_ref
        np.multiply(self._dq, (j + 1) / n_ref, out=q_ref)
        q_ref += self._q_prev
        if self.method == "potential":
            q_ref[:3] += self.pf_offset
        if self.manip:
            stq = kin.forward(q_ref)
            x_d, R_d = kin.frame_poses(stq, "ee")
            Jd = kin.frame_jacobians(stq, "ee")[0]
            tw = Jd @ qd_ref
            self.base_task.set_target(x_d[0], R_d[0], tw[:3], tw[3:])
            self.nominal.q_nominal = q_ref.copy()  # V_posture = ½ Σ k m (q − q_strip)²
        else:
            self.base_task.assign_target(q_ref[:3], qd_ref[:3])  # (checked: see above)
        tau_ctl = self.ctl.compute(q, v)
        base_err = math.hypot(q[0] - q_ref[0], q[1] - q_ref[1])  # m
        rf = self.reflexes  # a protective stop holds the executor and resumes once clear
        if rf.stopped and rf.resume_when_clear(t, v, base_err):
            ex.resume()
        tau = rf.apply(t, q, v, tau_ctl, base_err)
        if rf.stopped:
            ex.protective_stop()
        if sense:  # the arm's obstacle potential for the next period, at the state now
            self.avoid.set_obstacles(self.obstacles)
            self._held.refresh(self.ctl.data)
        self.port.apply(tau)
        d = plant.data
        if i % self.every["clearance"] == 0:
            self.clear_now = self.monitor.distance(d)
        if self.rec is not None and i % self.snap_every == 0 and self.modify:
            self.snapshots.append(self.strip.Q.copy())
        if self.reached_t is None and ex.state == "done":
            self.reached_t = t
        self._log_step(q, q_ref, tau, base_err)
        plant.step()
        self.i += 1

    def _log_step(self, q, q_ref, tau, base_err: float) -> None:
        """This step's sample of the :data:`CHANNELS`, written into its row of the log (no log:
        the one row, overwritten) with the plant's state (``Recorder.record``). A full log
        records no more (as ``Recorder.record``). The :data:`DERIVED` channels follow from the
        logged states: :meth:`log` fills them in whole arrays."""
        r = 0 if self.rec is None else self.i
        if r >= self._rows:
            return
        log, ex = self._log, self.executor
        if self.rec is None:  # (with a log: from its plant states, by log())
            self._derive(q, r)
        log["ref_xy"][r] = q_ref[:2]
        log["tau"][r] = tau
        self._scalars[r] = (  # SCALARS, in their order (the baselines have no strip: NaN)
            self.clear_now, ex.status.min_clearance if self.modify else np.nan, ex.v, ex.scale,
            STATES[ex.state], self.strip.n, min(ex.human_distance, 5.0),
            self.monitor.contacts(self.plant.data), base_err)
        if self.manip:
            log["ee_line_dev"][r] = _line_dev(self.model, q, self.ee_line)
        if self.rec is not None:
            self.rec.record()

    def _derive(self, q, rows) -> None:
        """The :data:`DERIVED` channels of the robot's configurations ``q`` (n, nq) into the log's
        ``rows``: ``base_xy`` (m) and ``arm_dev`` = max_j |q_arm,j − q_arm,nominal,j| (rad)."""
        self._log["base_xy"][rows] = q[..., :2]
        self._log["arm_dev"][rows] = np.abs(q[..., 3:9] - Q_ARM).max(axis=-1)

    def log(self) -> dict[str, np.ndarray]:
        """The recorded log (``Recorder.log``) with its :data:`DERIVED` channels filled in from
        the logged plant states (in ``rec.arrays`` too, so that they are saved)."""
        rec = self.rec
        if rec is None:
            raise StateError("no per-step log: build the session with record=True")
        self._derive(rec.arrays["qpos"][:rec.n][:, self.port.qadr], slice(0, rec.n))
        return rec.log()

    @property
    def last(self) -> dict:
        """The latest sample: channel → value ({} before the first step); without a log, copies
        (the one row is overwritten by the next step)."""
        rec = self.rec
        if rec is None:
            return {k: a[0].copy() for k, a in self._log.items()} if self.i else {}
        if rec.n:
            self._derive(rec.arrays["qpos"][rec.n - 1, self.port.qadr], rec.n - 1)
        return rec.sample(self._log)

    def record(self) -> dict:
        return self.last

    def _potential_field(self, q_ref) -> None:
        obs = self.obstacles
        kin, params = self.kin, self.params
        q = q_ref.copy()
        q[:3] += self.pf_offset
        st = kin.forward(q)
        cl = strip_clearance(st.points, st.group_centres, kin.group_lo, kin.group_hi,
                             kin.group_radius, kin.radii, obs, d_cap=params.d0_human,
                             d0=params.d0, k_r=params.k_r,
                             d0_human=params.d0_human if np.any(obs.human) else None)
        Qg = kin.generalized_force(st, cl.force)[0][:3]
        target = Qg / (self.K_att * self.strip.metric[:3])
        self.pf_offset += 0.2 * (np.clip(target, -1.0, 1.0) - self.pf_offset)

    # ---------------------------------------------------------------- the run's results
    def metrics(self) -> dict:
        if self.rec is None:
            raise StateError("metrics need the per-step log: build the session with record=True")
        m = _metrics(self.log(), self.spec, self.executor, self.update_ms, self.reached_t,
                     self.params, self.monitor, self.plant.data)
        m.update(self.reflexes.metrics())
        if self.spec.people:
            log, qadr = self.log(), self.port.qadr
            m.update(person_contact_metrics(
                log, self.plant.dt, [self.movers[p.name][0] for p in self.spec.people],
                points=lambda rows: self.kin.points(log["qpos"][rows][:, qadr]),
                radii=self.kin.radii))
        m["hull_spheres"] = int(self.kin.P)
        # the multi-rate loop as run (Rates): servo, strip, perception, clearance measurement
        m.update({f"{k}_rate_hz": v for k, v in self.spec.rates.hz(self.plant.dt).items()})
        # volume(hull ∪ links) / volume(links), Monte Carlo with a fixed seed
        m["hull_volume_ratio"] = float(self.kin.hull.tightness(n_samples=4000, seed=0).ratio)
        return m

    def write(self, cfg: RunConfig, metrics: dict, loop) -> dict:
        """Write the run folder at ``cfg.out`` with ``metrics`` (:meth:`metrics`); ``loop``: the
        servo loop's times (:func:`~opspace.session.servo_loop`)."""
        kin, spec, params, rec = self.kin, self.spec, self.params, self.rec
        out = Path(cfg.out)
        out.mkdir(parents=True, exist_ok=True)
        rec.arrays["plan_xy"] = self.plan_xy
        snaps = self.snapshots[:6]
        for k, Q in enumerate(snaps):  # the strip's configurations (K, nq) at six times
            rec.arrays[f"strip_xy_{k}"] = Q[:, :2]
            rec.arrays[f"strip_q_{k}"] = Q
        # what log.mcap needs to draw the protective hull, at the robot and along each strip
        hull = kin.hull
        rec.arrays["hull_body"] = hull.body_ids[hull.body_index]  # MuJoCo body of each sphere
        rec.arrays["hull_centres"] = hull.local_centres  # (P, 3) m, in that body's frame
        rec.arrays["hull_radii"] = hull.radii  # (P,) m
        rec.arrays["strip_qpos_adr"] = self.port.qadr  # where a strip configuration goes in qpos
        plots = _plots(self.log(), spec, snaps, self.plan_xy, params, self.modify)
        if self.update_ms and cfg.report:
            _timing_plot(out, np.asarray(self.update_ms))
        events = [{"time_s": round(e.time, 4), "kind": e.kind, "message": e.message}
                  for e in self.executor.log.events]
        (out / "events.json").write_text(json.dumps(events, indent=2) + "\n")
        finish_run(cfg, plant=self.plant, recorder=rec, metrics=metrics, name=spec.name,
                   description=spec.description,
                   params={"method": self.method, "speed_m_s": spec.speed, "k_c": params.k_c,
                           "k_r": params.k_r, "d0_m": params.d0, "d0_human_m": params.d0_human,
                           "d_min_m": params.d_min, "spacing_m": params.spacing,
                           **{f"{k}_rate_hz": v for k, v in spec.rates.hz(self.plant.dt).items()},
                           "hull_spheres": kin.P, "ssm": spec.ssm},
                   plots=plots, loops={"": loop})
        return metrics


CHANNELS = [("base_xy", (2,)), ("ref_xy", (2,)), ("clearance", ()), ("strip_clearance", ()),
            ("speed", ()), ("speed_scale", ()), ("state", ()), ("strip_n", ()),
            ("human_distance", ()), ("arm_dev", ()), ("contact", ()), ("tau", "nv"),
            ("base_err", ()), ("ee_line_dev", ())]
#: the channels that follow from the logged plant states (:meth:`AvoidanceSession.log`)
DERIVED = ("base_xy", "arm_dev")
#: the scalar channels written each step, as one row of a block (:meth:`AvoidanceSession.
#: _log_step`): the log's arrays of these names are its columns
SCALARS = ("clearance", "strip_clearance", "speed", "speed_scale", "state", "strip_n",
           "human_distance", "contact", "base_err")


def run_avoidance(cfg: RunConfig, spec: AvoidSpec, method: str = "strip", *,
                  report: bool = True) -> dict:
    """Simulate ``spec`` with ``method`` and write the run folder at ``cfg.out``; return metrics."""
    s = AvoidanceSession(spec, method, seed=int(cfg.seed), duration=cfg.duration)
    loop = servo_loop(s, s.steps, progress=cfg.progress, label=f"{spec.name}:{method}")
    metrics = s.metrics()
    return s.write(cfg, metrics, loop) if report else metrics


def _time_to_goal(log, goal, tol: float = 0.05) -> float:
    """First time (s) the base is within ``tol`` (m) of the goal; NaN if never. (An obstacle may
    push the robot off the goal afterwards: ``goal_error_m`` is where it ends.)"""
    at = np.flatnonzero(np.linalg.norm(log["base_xy"] - goal, axis=1) < tol)
    return float(log["time"][at[0]]) if at.size else float("nan")


def _left_index(clearance, d0: float) -> int:
    """The step from which the obstacles have left: after the closest approach, once the robot's
    clearance (MuJoCo geometry, m) is at least the strip's influence distance ``d0`` (m; a
    person's, with people) for good (no obstacle repels the robot any more)."""
    c = np.asarray(clearance, float)
    near = np.flatnonzero(c < d0)
    return int(min(max(int(np.argmin(c)), near[-1] + 1 if near.size else 0), c.size - 1))


def _free_straightening(log, xy, goal, d0: float) -> dict:
    """How straight the robot drives to the goal once its strip is free: from the step after the
    closest approach from which no configuration of the strip is within the influence distance
    ``d0`` (m) of an obstacle, as the strip sees them (protective hull, obstacles where they will
    be: the logged ``strip_clearance``, capped at ``d0``) for good, the largest distance (m) of
    the base from the segment from where it is then to the goal (``straightened_free_deviation_m``,
    at ``strip_free_s``). MuJoCo's clearance reaches ``d0`` earlier (``obstacle_left_s``): the hull
    is larger than the links, so the strip still bends away from an obstacle then. Only the
    samples before the reference arrives count (the strip is not updated after): NaN when the
    strip is not free before then, and for the baselines (no strip)."""
    nan = {"straightened_free_deviation_m": float("nan"), "strip_free_s": float("nan")}
    c = np.asarray(log["strip_clearance"], float)
    done = np.flatnonzero(np.asarray(log["state"]) == STATES["done"])
    c = c[:done[0] if done.size else c.size]
    if not (c.size and np.isfinite(c).all()):
        return nan
    k = _left_index(c, d0 - 1e-6)
    if c[k] < d0 - 1e-6:  # within d0 up to the arrival
        return nan
    return {"straightened_free_deviation_m": float(_line_distance(xy[k:], xy[k], goal).max()),
            "strip_free_s": float(log["time"][k])}


def _line_distance(xy, a, b) -> np.ndarray:
    """(n,) distances (m) of the points xy (n, d) from the segment a → b."""
    ab = b - a
    t = np.clip((xy - a) @ ab / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(xy - (a + t[:, None] * ab), axis=1)


def _pct(values, q) -> float:
    v = np.asarray(values, float) * 1e3
    return float(np.percentile(v, q)) if v.size else float("nan")


def _line_dev(model, q, line) -> float:
    """Distance (m) of the effector from the planned straight effector segment."""
    return float(_line_distance(model.frame_pose(q, "ee")[0][None], *line)[0])


def _drive_plan(ex: StripExecutor, q):
    """Baselines: advance along the (unmodified) plan without strip updates or safety stops."""
    if ex.tick == 0:
        ex.seg = ex.strip.segment_lengths()
    st = ex.state
    if st != "held":  # (a protective stop holds the baselines too)
        ex.state = "drive"
    upd = ex.update_every
    ex.update_every = 10**9  # never update the strip
    ex.tick = max(ex.tick, 1)
    out = ex.step(q)
    ex.update_every = upd
    if st == "done":
        ex.state = "done"
    return out


#: m/s: a robot slower than this towards a person is at rest (numerical creep, a person's push)
V_REST = 0.05


def person_contact_metrics(log, dt: float, person_mocap: list[int], points=None,
                           radii=None) -> dict:
    """Who caused the contacts with a person. At each contact step, the velocity towards the
    nearest person of the robot's point closest to her, ``v_c · (p_person − p_c)/‖·‖`` (m/s,
    in the floor plane: a person is upright): ``p_c`` the centre of the protective-hull sphere
    (base or arm) nearest her surface, ``argmin_i ‖p_person − p_i‖ − r_i``, its velocity from
    the logged configurations (central differences). A contact at more than :data:`V_REST`
    towards her is one the robot drove into (``contact_at_robot_speed``, steps; it must be 0);
    one at rest or moving away, one the person walked into.

    ``points(rows) → (len(rows), P, 3)``: the hull's sphere centres (m) at the logged steps
    ``rows``, ``radii`` (P,) m; None: the base (``log["base_xy"]``) is the robot's one point."""
    contact = log["contact"] > 0
    if not contact.any():
        return {"contact_at_robot_speed": 0, "robot_speed_to_person_at_contact_mps": 0.0}
    k = np.flatnonzero(contact)
    n = contact.size
    lo, hi = np.maximum(k - 1, 0), np.minimum(k + 1, n - 1)
    if points is None:
        xy = log["base_xy"]
        p, pl, ph = xy[k][:, None, :], xy[lo][:, None, :], xy[hi][:, None, :]
        r = np.zeros(1)
    else:
        p, pl, ph = (points(rows)[..., :2] for rows in (k, lo, hi))
        r = np.asarray(radii, float)
    span = np.maximum(hi - lo, 1) * dt  # (one-sided at the log's ends)
    v = (ph - pl) / span[:, None, None]  # (m, P, 2) m/s
    people = log["mocap_pos"][k][:, person_mocap, :2]  # (m, J, 2)
    rel = people[:, :, None, :] - p[:, None, :, :]  # (m, J, P, 2): point → person
    dist = np.linalg.norm(rel, axis=3) - r  # to her axis, less the sphere's radius
    flat = dist.reshape(len(k), -1).argmin(axis=1)
    j, i = np.unravel_index(flat, dist.shape[1:])
    d = rel[np.arange(len(k)), j, i]  # (m, 2)
    vc = v[np.arange(len(k)), i]
    at = np.einsum("ij,ij->i", vc, d) / np.maximum(np.linalg.norm(d, axis=1), 1e-9)
    return {"contact_at_robot_speed": int(np.count_nonzero(at > V_REST)),
            "robot_speed_to_person_at_contact_mps": float(max(at.max(), 0.0))}


def _metrics(log, spec, ex, update_ms, reached_t, params, monitor, d) -> dict:
    xy = log["base_xy"]
    a, b = np.asarray(spec.start[:2], float), np.asarray(spec.goal[:2], float)
    L = float(np.linalg.norm(b - a))
    u = (b - a) / L
    rel = xy - a
    lat = np.abs(rel @ np.array([-u[1], u[0]]))
    travelled = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
    k = _left_index(log["clearance"], params.d0_human if spec.people else params.d0)
    goal_err = float(np.linalg.norm(xy[-1] - b))
    t_goal = _time_to_goal(log, b)  # reached: arrived within 5 cm, and no contact in the run
    contact_steps = int(np.count_nonzero(log["contact"] > 0))
    ms = np.asarray(update_ms) if update_ms else np.array([np.nan])
    m = {
        "min_clearance_m": float(np.min(log["clearance"])),
        "contacts": contact_steps,
        "path_length_ratio": travelled / L,
        "final_deviation_m": float(lat[k:].max()),
        "straightened_deviation_m": float(_line_distance(xy[k:], xy[k], b).max()),
        "obstacle_left_s": float(log["time"][k]),
        **_free_straightening(log, xy, b, params.d0_human if spec.people else params.d0),
        "max_deviation_m": float(lat.max()),
        "strip_update_ms_p50": float(np.percentile(ms, 50)),
        "strip_update_ms_p99": float(np.percentile(ms, 99)),
        "strip_update_cpu_ms_p50": _pct(ex.log.update_cpu_s, 50),
        "strip_update_cpu_ms_p99": _pct(ex.log.update_cpu_s, 99),
        "tunnel_broken_events": int(ex.failures),
        "replans": int(ex.replans),
        "waits": int(ex.waits),
        "goal_reached": bool(np.isfinite(t_goal) and contact_steps == 0),
        "goal_error_m": goal_err,
        "time_to_goal_s": t_goal,
        "arm_posture_dev_max_rad": float(log["arm_dev"].max()),
        "speed_scale_min": float(log["speed_scale"].min()),
        "max_base_tracking_err_m": float(log["base_err"].max()),
    }
    if spec.people:
        m["min_human_distance_m"] = float(np.min(log["human_distance"]))
    if spec.task == "manipulation":
        m["ee_path_dev_max_m"] = float(log["ee_line_dev"].max())
    return m


def _plots(log, spec, snaps, plan_xy, params, modify) -> list[dict]:
    # obstacles where they were at the robot's closest approach
    k = int(np.argmin(log["clearance"]))
    circles = []
    if "mocap_pos" in log and log["mocap_pos"].shape[1]:
        for j in range(log["mocap_pos"].shape[1]):
            c = log["mocap_pos"][k, j, :2]
            circles.append({"center": [float(c[0]), float(c[1])], "radius": 0.2,
                            "label": "obstacle at closest approach" if j == 0 else None})
    if spec.platform2 is not None:
        q2 = log["qpos"][k, 9:11]
        circles.append({"center": [float(q2[0]), float(q2[1])], "radius": 0.46,
                        "label": "platform 2 at closest approach"})
    circles = [{kk: vv for kk, vv in c.items() if vv is not None} for c in circles]
    paths = [{"key": "plan_xy", "label": "plan", "style": "--"},
             {"key": "base_xy", "label": "executed base"}]
    if modify:
        T = log["time"][-1] if log["time"].size else 0.0
        paths += [{"key": f"strip_xy_{i}", "label": f"strip at t = {i * T / 6:.1f} s", "style": ":"}
                  for i in range(len(snaps))]
    plots = [
        {"type": "xy", "file": "paths.png", "title": "Planned, strip and executed base paths",
         "paths": paths, "circles": circles},
        {"file": "clearance.png", "title": "Robot–obstacle clearance (MuJoCo geometry)",
         "ylabel": "distance (m)",
         "series": [{"key": "clearance", "label": "min geom distance"}]
         + ([{"key": "strip_clearance", "label": "strip hulls (min over strip)", "style": "--"}]
            if modify else []),
         "hline": [{"y": 0.0, "label": "contact"}, {"y": params.d_min, "label": "d_min"}]},
        {"file": "speed.png", "title": "Executed speed and speed scaling",
         "ylabel": "m/s, ratio",
         "series": [{"key": "speed", "label": "reference speed (m/s)"},
                    {"key": "speed_scale", "label": "SSM scale", "style": "--"},
                    {"key": "state", "label": "state (0 drive,1 stop,2 stopped,3 done,4 held)",
                     "style": ":"}]},
        {"file": "strip_size.png", "title": "Strip configurations", "ylabel": "count",
         "series": [{"key": "strip_n", "label": "configurations"}]},
        {"file": "arm_posture.png", "title": "Arm posture (the transport task) and base tracking",
         "ylabel": "rad, m",
         "series": [{"key": "arm_dev", "label": "max |q_arm − q_nom| (rad)"},
                    {"key": "base_err", "label": "|base − reference| (m)"}]},
    ]
    if spec.people:
        plots.append({"file": "human.png", "title": "Separation from the person",
                      "ylabel": "m", "series": [{"key": "human_distance",
                                                 "label": "hull–person distance"}]})
    return plots


def _timing_plot(out: Path, ms: np.ndarray) -> None:
    from opspace.report.plots import plot_timeseries

    t = np.arange(ms.size, dtype=float)
    plot_timeseries({"update": t, "ms": ms}, {
        "file": "strip_update_time.png", "title": "Strip update wall time (not in log.npz)",
        "ylabel": "ms", "x": "update", "xlabel": "update #",
        "series": [{"key": "ms", "label": "update time"}],
        "hline": [{"y": 1.0, "label": "1 kHz budget"}]}, out / "strip_update_time.png")

