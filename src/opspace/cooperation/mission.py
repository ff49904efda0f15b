"""What a carrying team is told: the load, the grasps, the path or the admittance, the gains, the
internal forces and the bus — a JSON-able :class:`Mission` shared by the centralized controller,
every decentralized robot agent and every robot process.

The mission holds only task knowledge a real team would have beforehand: the load's model
(mass, inertia), where it is and where it is grasped (its nominal pose and the grasp points on
it), the object-level path (known to the leader only), the desired internal forces, gains and
the link parameters.  Nothing of the simulator's state.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np

from opspace._validate import number
from opspace.cooperation.augmented import RigidLoad
from opspace.cooperation.bus import ChannelModel
from opspace.cooperation.reference import Admittance, WaypointPath
from opspace.errors import ConfigError


@dataclass
class CarryGains:
    """Gains of the object-level servo (1/s², 1/s), of the internal-force loop (unit-less P,
    1/s I) and of each robot's posture (bandwidths² 1/s², damping 1/s)."""

    kp_pos: float = 64.0
    kp_rot: float = 64.0
    kv_pos: float | None = None  # None: critical damping 2√kp
    kv_rot: float | None = None
    kf: float = 0.3  # internal-force proportional gain
    ki: float = 4.0  # internal-force integral gain (1/s)
    k_base: float = 49.0
    k_arm: float = 25.0
    kv_posture: float = 14.0
    #: integral gain on the load's position error (1/s; 0: off; on a path only — a guided load
    #: goes where the person takes it): the centralized servo's, and in the decentralized team
    #: the leader's command:
    #: ``x_d ← x_d − ki_pos ∫ (x − x_d) dt`` (the leader's estimate, from the end of the ramp),
    #: so that every robot servoes the same corrected command; it takes out the sag of a load
    #: heavier or lighter than the mission's model (closed loop
    #: ``s³ + k_v s² + k_p s + k_p ki_pos``: stable for ki_pos < kv_pos = 16; 8, half of it:
    #: with ±20 % load mass the carry's error is 2.8× / 2.2× the nominal 0.275 mm, 32× without;
    #: the nominal itself 0.304 mm)
    ki_pos: float = 8.0
    #: bandwidth (1/s; 0: off) of each robot's joint-space disturbance observer
    #: (:class:`~opspace.cooperation.observer.DisturbanceObserver`): the torques its model does
    #: not explain (links heavier than modelled), from its motion and wrist sensor, cancelled
    k_observer: float = 30.0
    #: s (0: off): each robot tares its wrist force/torque sensor on the mean of its readings
    #: over this long before its gripper closes (nothing held: the reading is the sensor's
    #: bias), and subtracts that from every later reading
    tare_time: float = 0.05

    def __post_init__(self):
        for name in ("kp_pos", "kp_rot", "kv_pos", "kv_rot", "kf", "ki", "k_base", "k_arm",
                     "kv_posture", "ki_pos", "k_observer", "tare_time"):
            if getattr(self, name) is not None:  # kv None: critical damping
                number(getattr(self, name), f"CarryGains.{name}", 0.0)


#: m: the largest correction the integral action (CarryGains.ki_pos) makes to the load position
MAX_INTEGRAL_OFFSET = 0.05


def integrate_error(z: np.ndarray, e: np.ndarray, ki: float, dt: float) -> None:
    """The integral action's state ``z ← z + e dt`` (m·s, in place) for the load's position
    error ``e`` (m), clamped so that the correction ``ki z`` stays within MAX_INTEGRAL_OFFSET
    (anti-windup). The servo then uses ``x − x_d + ki z`` as its position error."""
    z += e * dt
    bound = MAX_INTEGRAL_OFFSET / ki
    np.minimum(np.maximum(z, -bound, out=z), bound, out=z)  # clip in place


@dataclass
class Mission:
    """A cooperative carrying task (see module docstring).  Times in s from the grasp.

    ``path``: waypoints [(t, (x, y, z), yaw), …] of the load's centre, times from the end of the
    ramp (``ramp_time`` after the grasp, during which the load's weight and the squeeze are
    taken up); ``guided``: admittance parameters (then the person leads, there is no path).
    ``tensions``: desired internal tensions (N; negative = squeeze), one per linkage member.
    """

    n_robots: int
    load: RigidLoad
    grasp_points: np.ndarray  # (N, 3) in the load's frame
    object_pos: np.ndarray  # (3,) nominal pose of the load when grasped
    object_R: np.ndarray  # (3, 3)
    tensions: np.ndarray
    path: list | None = None
    guided: dict | None = None
    ramp_time: float = 0.5
    gains: CarryGains = field(default_factory=CarryGains)
    channel: ChannelModel = field(default_factory=ChannelModel)
    leader: int = 0
    timeout_periods: float = 4.0  # watchdog: peer silent for this many bus periods (+ latency)
    stop_time: float = 0.6  # s, to bring the load to rest after a fault
    stop_at: float | None = None  # s (plant time): leader orders a controlled stop (tests)
    #: "playout": commands executed by all robots a playout delay after the leader made them
    #: (same reference everywhere); "extrapolate": the leader uses its command at once, the
    #: followers extrapolate the last one they got (the naive scheme, for comparison)
    sync: str = "playout"

    def __post_init__(self):
        self.grasp_points = np.asarray(self.grasp_points, float)
        self.object_pos = np.asarray(self.object_pos, float)
        self.object_R = np.asarray(self.object_R, float)
        self.tensions = np.atleast_1d(np.asarray(self.tensions, float))
        if self.grasp_points.shape != (self.n_robots, 3):
            raise ConfigError(f"grasp_points must be ({self.n_robots}, 3), got "
                              f"{self.grasp_points.shape}")
        if (self.path is None) == (self.guided is None):
            raise ConfigError("a mission has either a path or a guided (admittance) spec")
        if self.sync not in ("playout", "extrapolate"):
            raise ConfigError(f"sync must be 'playout' or 'extrapolate', got {self.sync!r}")
        number(self.ramp_time, "mission ramp_time (s)", 0.0)
        number(self.timeout_periods, "mission timeout_periods", 1.0)
        number(self.stop_time, "mission stop_time (s)", 0.0, lo_open=True)
        if self.stop_at is not None:
            number(self.stop_at, "mission stop_at (s)", 0.0)
        if not 0 <= self.leader < self.n_robots:
            raise ConfigError(f"leader {self.leader} not in a team of {self.n_robots}")

    @property
    def timeout(self) -> float:
        """Watchdog timeout (s): a peer silent this long is considered gone."""
        ch = self.channel
        period = ch.period_steps * ch.dt
        return max(0.02, self.timeout_periods * period + ch.latency + ch.jitter)

    def reference(self) -> WaypointPath | None:
        return None if self.path is None else WaypointPath(self.path, self.object_R)

    def admittance(self) -> Admittance | None:
        return None if self.guided is None else Admittance(**self.guided)

    def to_json(self) -> str:
        d = {"n_robots": self.n_robots, "load": self.load.to_dict(),
             "grasp_points": self.grasp_points.tolist(), "object_pos": self.object_pos.tolist(),
             "object_R": self.object_R.tolist(), "tensions": self.tensions.tolist(),
             "path": self.path, "guided": self.guided, "ramp_time": self.ramp_time,
             "gains": asdict(self.gains), "channel": self.channel.to_dict(),
             "leader": self.leader, "timeout_periods": self.timeout_periods,
             "stop_time": self.stop_time, "stop_at": self.stop_at, "sync": self.sync}
        return json.dumps(d)

    @classmethod
    def from_json(cls, s: str) -> Mission:
        d = json.loads(s)
        d["load"] = RigidLoad.from_dict(d["load"])
        d["gains"] = CarryGains(**d["gains"])
        d["channel"] = ChannelModel(**d["channel"])
        return cls(**d)
