"""Running a carrying team in the plant: the loop, the variants, the log and the metrics.

The plant (MuJoCo) owns the world: the platforms, the load, the grippers (welds closed at grasp
time), the wrist sensors, a person pulling the handle.  Each servo cycle it hands every robot's
controller exactly what that robot could sense — its joints, its wrist force/torque sensor and its
gripper's state — and applies the torques it gets back.  Controllers are

- ``centralized``: one :class:`~opspace.cooperation.centralized.CentralizedController`;
- ``decentralized``: one :class:`~opspace.cooperation.decentralized.RobotAgent` per robot over an
  :class:`~opspace.cooperation.bus.InProcessBus` (``bus="inprocess"``) or each in its own process
  over Zenoh (``bus="zenoh"``, :mod:`opspace.cooperation.zenoh_bus`), stepped in lockstep.

A robot whose controller is gone (killed) gets its brakes: the plant holds its joints where
they were (a drive's safe stop), so the others must bring the load to rest against it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from math import sqrt

import numpy as np
import pinocchio as pin

from opspace import robots
from opspace.cooperation.bus import MODE_STOPPING, BusStats, ChannelModel, InProcessBus
from opspace.cooperation.centralized import CentralizedController
from opspace.cooperation.decentralized import AccelFilter, RobotAgent, human_wrench, smoothstep
from opspace.cooperation.grasp import LoadShare
from opspace.cooperation.human import SimulatedPerson
from opspace.cooperation.mission import Mission
from opspace.cooperation.reference import WaypointPath
from opspace.cooperation.scene import CarryScene, Grippers, object_state
from opspace.errors import ConfigError
from opspace.session import servo_loop
from opspace.sim import Plant, Recorder

T_GRASP = 0.2  # s: the grippers close
BRAKE_KP, BRAKE_KD = 400.0, 40.0  # 1/s², 1/s: a dead robot's joints held (× joint inertia)


@dataclass
class Variant:
    """One way of running the team: ``mode`` centralized / decentralized, its ``channel``, the
    ``bus`` (inprocess / zenoh), and an optional fault: robot ``kill[0]`` dies at ``kill[1]`` s
    (``kill_kind`` "process": liveliness lost at once; "silent": it just stops talking)."""

    name: str
    mode: str = "decentralized"
    channel: ChannelModel = field(default_factory=ChannelModel)
    bus: str = "inprocess"
    kill: tuple[int, float] | None = None
    kill_kind: str = "process"
    sync: str = "playout"  # see Mission.sync

    def __post_init__(self):
        if self.mode not in ("centralized", "decentralized"):
            raise ConfigError(f"mode must be centralized or decentralized, got {self.mode!r}")
        if self.bus not in ("inprocess", "zenoh"):
            raise ConfigError(f"bus must be inprocess or zenoh, got {self.bus!r}")
        if self.mode == "centralized" and (self.bus != "inprocess" or self.kill):
            raise ConfigError("the centralized controller runs in one process, without faults")
        if self.kill_kind not in ("process", "silent"):
            raise ConfigError(f"kill_kind must be process or silent, got {self.kill_kind!r}")


@dataclass
class Observation:
    q: np.ndarray
    v: np.ndarray
    ft_force: np.ndarray
    ft_torque: np.ndarray
    grasped: bool


class CentralTeam:
    def __init__(self, mission: Mission, models, dt: float):
        self.mission = mission
        self.ctl = CentralizedController(models, mission, dt)
        self.ref = mission.reference()
        self.adm = mission.admittance()
        self.t_grasp = None
        self.x_d = mission.object_pos.copy()
        self.accel = AccelFilter(dt)
        self.F_h = np.zeros(6)

    def step(self, i: int, t: float, obs: list[Observation]) -> list[np.ndarray]:
        c, m = self.ctl, self.mission
        if not c.grasped and all(o.grasped for o in obs):
            c.grasp([o.q for o in obs])
            self.t_grasp = t
            if self.adm is not None:
                self.adm.reset(m.object_pos, m.object_R)
        if c.grasped:
            c.load_gain = smoothstep((t - self.t_grasp) / m.ramp_time)
            if self.ref is not None:
                target = self.ref.sample(t - self.t_grasp - m.ramp_time)
            else:
                F_h = np.zeros(6)
                if c.load_gain >= 1.0:
                    F_h = self._human_force()
                self.F_h = F_h
                target = self.adm.step(F_h, c.dt)
            c.set_target(*target)
            self.x_d = target[0]
        taus = c.compute([o.q for o in obs], [o.v for o in obs],
                         [(o.ft_force, o.ft_torque) for o in obs])
        if c.grasped:
            self.accel.update(c.twist)
        return taus

    def _human_force(self) -> np.ndarray:
        c = self.ctl
        grasp_world = c.x + c.share.points @ c.R.T
        return human_wrench(c.mission.load, c.R, c.x, c.twist, self.accel.value, c.measured,
                            grasp_world)

    def human_estimate(self) -> np.ndarray:
        return self.F_h

    def stats(self) -> BusStats:
        return BusStats()

    def modes(self) -> np.ndarray:
        return np.ones(self.mission.n_robots)

    def cmd_age(self) -> float:
        return 0.0

    def close(self) -> None:
        pass


class LocalTeam:
    """Decentralized agents over the in-process bus."""

    def __init__(self, mission: Mission, models, dt: float, variant: Variant):
        self.mission = mission
        share = LoadShare(mission.load, mission.grasp_points)
        self.bus = InProcessBus(mission.n_robots, mission.channel, share.n_members,
                                share.n_moments)
        self.agents = [RobotAgent(k, mission, self.bus.endpoint(k), models[k], dt)
                       for k in range(mission.n_robots)]
        self.dead = [False] * mission.n_robots
        self.variant = variant

    def kill(self, k: int) -> None:
        self.dead[k] = True
        if self.variant.kill_kind == "process":
            self.bus.kill(k)

    def step(self, i: int, t: float, obs: list[Observation]) -> list[np.ndarray | None]:
        out = []
        for k, (a, o) in enumerate(zip(self.agents, obs, strict=False)):
            if self.dead[k]:
                out.append(None)
                continue
            out.append(a.step(i, t, o.q, o.v, o.ft_force, o.ft_torque, o.grasped))
        return out

    @property
    def x_d(self) -> np.ndarray:
        return self.agents[self.mission.leader].x_d

    def stats(self) -> BusStats:
        return self.bus.stats()

    def modes(self) -> np.ndarray:
        return np.array([a.mode for a in self.agents], float)

    def faults(self) -> list:
        return [(a.fault, a.t_fault) for a in self.agents]

    def reflexes(self) -> list:
        """Per robot, what its reflexes did (``Reflexes.metrics``)."""
        return [a.reflexes.metrics() for a in self.agents]

    def cmd_age(self) -> float:
        """Age (s) of the newest command sample the followers hold (made by the leader)."""
        ages = [a.t - (a.cmd.t - a.playout) for a in self.agents
                if not a.leader and a.cmd is not None]
        return max(ages) if ages else 0.0

    def human_estimate(self) -> np.ndarray:
        return self.agents[self.mission.leader].admittance_force

    def close(self) -> None:
        pass


class Brakes:
    """A dead robot's drives hold its joints: ``τ = bias + K (q_lock − q) − D q̇`` (plant side)."""

    def __init__(self, plant: Plant, port):
        m = plant.model
        self.plant, self.port = plant, port
        self.q_lock = port.q().copy()
        self.Mdiag = 1.0 / np.maximum(m.dof_invweight0[port.vadr], 1e-9)  # ~ joint inertia

    def torque(self) -> np.ndarray:
        d = self.plant.data
        q, v = self.port.q(), self.port.v()
        tau = d.qfrc_bias[self.port.vadr] + self.Mdiag * (BRAKE_KP * (self.q_lock - q) - BRAKE_KD * v)
        lim = self.port.robot.limits.tau
        return np.clip(tau, -lim, lim)


@dataclass
class Guidance:
    """A person leading the load: handle ``intention`` path (times from the end of the ramp)."""

    intention: list
    stiffness: float = 150.0
    damping: float = 30.0
    force_max: float = 60.0


class TeamSession:
    """One variant of a carrying team in the plant, one servo period at a time (a
    :class:`~opspace.session.Session`): each :meth:`step` hands every robot's controller what it
    senses, applies its torques (a dead robot's: its brakes), lets the person pull, logs the
    load's state against the reference, steps the plant and releases a grasp overloaded.

    ``team``: the controllers (default: built from ``variant`` — centralized, in-process agents or
    Zenoh robot processes). Call :meth:`close` when done (it ends robot processes)."""

    def __init__(self, scene: CarryScene, mission: Mission, variant: Variant, *, duration: float,
                 guidance: Guidance | None = None, team=None):
        self.scene, self.mission, self.variant = scene, mission, variant
        self.plant = plant = Plant(scene.path)
        self.dt = plant.dt
        plant.reset("home")
        self.n = n = scene.n_robots
        self.model = model = robots.stanford_platform()
        self.ports = [plant.port(model, f"platform{k}/") for k in range(1, n + 1)]
        self.grip = Grippers(plant, n)
        self.share = share = LoadShare(mission.load, mission.grasp_points)
        mission.channel = variant.channel if variant.mode == "decentralized" else mission.channel
        mission.sync = variant.sync
        if team is None:
            if variant.mode == "centralized":
                team = CentralTeam(mission, [model] * n, plant.dt)
            elif variant.bus == "inprocess":
                team = LocalTeam(mission, [robots.stanford_platform() for _ in range(n)],
                                 plant.dt, variant)
            else:
                from opspace.cooperation.zenoh_bus import ZenohTeam

                team = ZenohTeam(mission, plant.dt, variant)
        self.team = team
        self.guided = guidance is not None
        self.person = None
        if guidance is not None:
            self.person = SimulatedPerson(plant, WaypointPath(guidance.intention),
                                          stiffness=guidance.stiffness, damping=guidance.damping,
                                          force_max=guidance.force_max,
                                          start=T_GRASP + mission.ramp_time)
        self.ref = mission.reference()
        self.steps = steps = int(round(duration / plant.dt))
        self.rec = rec = Recorder(plant, steps)
        nm = share.n_members
        for name, shape in [("obj_pos", (3,)), ("obj_ref", (3,)), ("obj_err", ()),
                            ("obj_rot_err", ()), ("tension", (nm,)), ("tension_d", (nm,)),
                            ("internal_moment", ()), ("grasp_force", (n,)), ("human_force", (3,)),
                            ("human_force_est", (3,)), ("human_target", (3,)),
                            ("handle_pos", (3,)), ("cmd_age_ms", ()), ("mode", (n,)),
                            ("obj_speed", ()), ("tau", (n, model.nv)),
                            ("eq_active", (plant.model.neq,)),
                            ("eq_data", (plant.model.neq, plant.model.eq_data.shape[1]))]:
            rec.channel(name, shape)
        self.brakes: dict[int, Brakes] = {}
        self.killed_at = self.killed_robot = None  # a robot's controller gone: when, which
        self.released_at = None
        self.i = 0
        self.last: dict = {}
        self._object = plant.body_id("object")
        self._act = np.array([p.act for p in self.ports])  # (n, nv): the robots' actuators

    def step(self) -> None:
        plant, team, grip, mission, person = self.plant, self.team, self.grip, self.mission, \
            self.person
        ports, brakes, variant, ref, i = self.ports, self.brakes, self.variant, self.ref, self.i
        t = plant.time
        if i == int(round(T_GRASP / plant.dt)):
            for k in range(self.n):
                grip.close(k)
            if person is not None:
                person.active = True
        if variant.kill and self.killed_at is None and t >= variant.kill[1]:
            k = variant.kill[0]
            team.kill(k)
            brakes[k] = Brakes(plant, ports[k])
            self.killed_at, self.killed_robot = t, k
        closed = grip.closed()
        obs = [Observation(p.q(), p.v(), *grip.readings(k), bool(closed[k]))  # (copies)
               for k, p in enumerate(ports)]
        taus = team.step(i, t, obs)
        for k, (p, tau) in enumerate(zip(ports, taus, strict=False)):
            if k in brakes or tau is None:
                if k not in brakes:
                    brakes[k] = Brakes(plant, p)
                    if self.killed_at is None:  # its controller died on its own (killed outside)
                        self.killed_at, self.killed_robot = t, k
                tau = brakes[k].torque()
            p.apply(tau)
        F_h = person.apply(t) if person is not None else np.zeros(3)
        # log this step (state before stepping)
        x, R, tw = object_state(plant, self._object)
        W = grip.wrenches()
        loads = grip.loads(W)
        t_true, m_true = self.share.internal(R, W)
        tg = team_grasp_time(team)
        if ref is not None and tg is not None:
            x_d, R_d, _, _ = ref.sample(t - tg - mission.ramp_time)
        else:
            x_d, R_d = team_reference(team, mission)
        ramp = smoothstep((t - T_GRASP) / mission.ramp_time) if t >= T_GRASP else 0.0
        est = team.human_estimate() if hasattr(team, "human_estimate") else np.zeros(6)
        e, e_rot = x - x_d, pin.log3(R @ R_d.T)
        self.last = dict(obj_pos=x, obj_ref=x_d, obj_err=sqrt(e @ e),
                         obj_rot_err=sqrt(e_rot @ e_rot), tension=t_true,
                         tension_d=ramp * mission.tensions,
                         internal_moment=sqrt(m_true @ m_true) if m_true.size else 0.0,
                         grasp_force=loads[:, 0], human_force=F_h,
                         human_force_est=est[:3],
                         human_target=person.target if person else np.zeros(3),
                         handle_pos=person.handle_position() if person else np.zeros(3),
                         cmd_age_ms=1e3 * team.cmd_age(), mode=team.modes(),
                         obj_speed=sqrt(tw[:3] @ tw[:3]),
                         tau=plant.data.ctrl[self._act],
                         eq_active=plant.data.eq_active, eq_data=plant.model.eq_data)
        self.rec.record(**self.last)
        plant.step()
        if grip.enforce_limits(W, loads) and self.released_at is None:
            self.released_at = plant.time
        self.i = i + 1

    def record(self) -> dict:
        return self.rec.sample(self.last)

    def metrics(self) -> dict:
        return compute_metrics(self.rec.log(), self.mission, self.scene, self.variant, self.team,
                               self.grip, self.model, killed_at=self.killed_at,
                               killed_robot=self.killed_robot, released_at=self.released_at,
                               guided=self.guided,
                               force_limit=_force_limit(self.mission), dt=self.dt)

    def close(self) -> None:
        """End the team's controllers (robot processes, buses)."""
        self.team.close()


def run_variant(scene: CarryScene, mission: Mission, variant: Variant, *, duration: float,
                guidance: Guidance | None = None, progress: bool = False, label: str = "",
                team=None) -> dict:
    """Run one variant to its end (:class:`TeamSession` driven by
    :func:`~opspace.session.servo_loop`); returns {"log": arrays, "metrics": {...}, "loop":
    :class:`~opspace.session.LoopTime`, "plant", "recorder"}."""
    s = TeamSession(scene, mission, variant, duration=duration, guidance=guidance, team=team)
    try:
        loop = servo_loop(s, s.steps, progress=progress, label=label or variant.name)
    finally:
        s.close()
    metrics = s.metrics()
    metrics["wall_time_s"] = float(loop)
    return {"log": s.rec.log(), "metrics": metrics, "loop": loop, "plant": s.plant,
            "recorder": s.rec}


def _force_limit(mission: Mission) -> float | None:
    return None if mission.guided is None else float(mission.guided.get("force_limit", 40.0))


def team_grasp_time(team) -> float | None:
    if isinstance(team, CentralTeam):
        return team.t_grasp
    if hasattr(team, "grasp_time"):
        return team.grasp_time()
    a = team.agents[team.mission.leader]
    return a.t_grasp


def team_reference(team, mission: Mission):
    """The leader's current object-level reference (guided runs)."""
    if isinstance(team, CentralTeam):
        c = team.ctl
        return (c.x_d, c.R_d) if c.grasped else (mission.object_pos, mission.object_R)
    if hasattr(team, "reference"):
        return team.reference()
    a = team.agents[mission.leader]
    return a.x_d, a.R_d


def compute_metrics(log, mission, scene, variant, team, grip, model, *, killed_at, released_at,
                    guided, force_limit, dt: float, killed_robot: int | None = None) -> dict:
    """The variant's metrics from its log (``dt``: the servo period, s).

    The load's errors (``object_*``, ``internal_*``) are those while it was carried: from the
    end of the ramp to the first stop — a robot's controller gone (``killed_at``: scripted, or
    its process killed from outside) or a robot leaving MODE_CARRY (a watchdog fault, an ordered
    stop) — not of a stopped load against a path that keeps moving. A stop is reported as
    ``stopped``, ``stop_cause``, ``stop_time_s`` and ``stopped_safely`` (every live robot
    stopping, the load kept and at rest at the end)."""
    t = log["time"]
    if t.size == 0:  # a variant that did not run (Ctrl-C came before it: session.interruptible)
        return {"variant": variant.name, "controller": variant.mode, "duration_s": 0.0}
    modes = log["mode"]
    leaving = np.any(modes >= MODE_STOPPING, axis=1)
    t_stop = min(([float(t[np.argmax(leaving)])] if leaving.any() else []) +
                 ([float(killed_at)] if killed_at is not None else []), default=None)
    carry = t >= T_GRASP + mission.ramp_time
    if t_stop is not None:
        carry &= t < t_stop
    err, rot = log["obj_err"][carry], log["obj_rot_err"][carry]
    terr = (log["tension"] - log["tension_d"])[carry]
    rms = lambda a: float(np.sqrt(np.mean(np.square(a)))) if a.size else 0.0  # noqa: E731
    stats = team.stats()
    lat = np.asarray(stats.latencies_ms, float)
    m = {
        "variant": variant.name,
        "controller": variant.mode,
        "bus": variant.bus if variant.mode == "decentralized" else "none",
        "n_robots": mission.n_robots,
        "duration_s": float(t.size * dt),
        "object_pos_rms_m": rms(err),
        "object_pos_max_m": float(err.max()) if err.size else 0.0,
        "object_rot_rms_rad": rms(rot),
        "object_rot_max_rad": float(rot.max()) if rot.size else 0.0,
        "internal_force_rms_err_n": rms(terr),
        "internal_force_max_err_n": float(np.abs(terr).max()) if terr.size else 0.0,
        "internal_moment_rms_nm": rms(log["internal_moment"][carry]),
        "desired_internal_force_n": mission.tensions.tolist(),
        "grasp_force_peak_n": float(log["grasp_force"].max()),
        "load_dropped": bool(released_at is not None or grip.released.any()
                             or log["obj_pos"][-1, 2] < scene.stand_top - 0.05),
        "max_torque_ratio": float(np.max(np.abs(log["tau"]) / model.limits.tau)),
        "messages_sent": int(stats.sent),
        "messages_dropped": int(stats.dropped + stats.malformed + stats.out_of_order),
        "messages_lost": int(stats.dropped),
        "messages_malformed": int(stats.malformed),
        "messages_out_of_order": int(stats.out_of_order),
        "bus_latency_ms_p50": float(np.percentile(lat, 50)) if lat.size else None,
        "bus_latency_ms_p99": float(np.percentile(lat, 99)) if lat.size else None,
        "bus_latency_kind": ("measured (wall clock, transport)" if variant.bus == "zenoh"
                             else "simulated (channel model)") if lat.size else None,
        "command_age_ms_max": float(log["cmd_age_ms"].max()),
        "final_object_speed_mps": float(log["obj_speed"][-1]),
    }
    if hasattr(team, "reflexes"):  # what each robot's reflexes did (in-process or its process)
        rf = team.reflexes()
        got = [r for r in rf if r is not None]
        m.update(protective_stops=sum(r["protective_stops"] for r in got),
                 torque_rate_limited_steps=sum(r["torque_rate_limited_steps"] for r in got),
                 reflex_events=[f"robot {k}: {e}" for k, r in enumerate(rf) if r is not None
                                for e in r["reflex_events"]])
        if len(got) < len(rf):  # a robot process killed before it reported
            m["reflexes_unreported_robots"] = [k for k, r in enumerate(rf) if r is None]
    if hasattr(team, "scheduling"):  # robot processes (Zenoh): SCHED_FIFO when permitted
        m["robot_scheduling"] = team.scheduling()
    if variant.mode == "decentralized":
        ch = variant.channel
        m.update(bus_rate_hz=ch.rate_hz, bus_latency_s=ch.latency, bus_jitter_s=ch.jitter,
                 bus_loss=ch.loss)
    m["stopped"] = t_stop is not None
    if t_stop is not None:
        after = t >= t_stop
        alive = [k for k in range(mission.n_robots) if k != killed_robot]
        stopped = np.all(modes[:, alive] >= MODE_STOPPING, axis=1) & after
        det = float(t[np.argmax(stopped)] - t_stop) if stopped.any() else None
        faults = team.faults() if hasattr(team, "faults") else []
        if killed_at is not None and killed_at <= t_stop:
            how = "killed (scripted)" if variant.kill else "exited (killed from outside)"
            cause = f"robot {killed_robot} controller {how}"
        else:
            timed = sorted((tf if tf is not None else np.inf, f) for f, tf in faults if f)
            cause = timed[0][1] if timed else "a robot left carrying"
        m.update(stop_cause=cause, stop_time_s=t_stop, stop_detected_after_s=det,
                 stopped_safely=bool(det is not None and not m["load_dropped"]
                                     and m["final_object_speed_mps"] < 0.02),
                 grasp_force_peak_after_fault_n=float(log["grasp_force"][after].max()))
        if faults:
            m["faults"] = [f for f, _ in faults]
    if killed_at is not None:
        m.update(killed_robot=killed_robot, killed_at_s=killed_at)
    if guided:
        F = log["human_force"]
        g = t >= T_GRASP + mission.ramp_time
        Fn = np.linalg.norm(F, axis=1)
        m.update(human_effort_ns=float(np.sum(Fn) * dt), human_force_rms_n=rms(Fn[g]),
                 human_force_peak_n=float(Fn.max()), human_force_limit_n=force_limit,
                 human_force_limit_respected=bool(force_limit is None or Fn.max() <= force_limit),
                 handle_to_intention_final_m=float(np.linalg.norm(
                     (log["handle_pos"][-1] - log["human_target"][-1])[:2])),
                 load_travel_m=float(np.sum(np.linalg.norm(np.diff(log["obj_pos"][:, :2], axis=0),
                                                           axis=1))),
                 human_force_estimate_rms_err_n=rms(np.linalg.norm(
                     (log["human_force_est"] - F)[g][:, :2], axis=1)))
    return m
