"""``avoid-many``: the 9-DOF platform crosses a room among ≥ 10 moving obstacles."""

from __future__ import annotations

import numpy as np

from opspace._validate import OneOf
from opspace.robots import Obstacle
from opspace.scenarios._run import RunConfig
from opspace.strips.execution import Timing
from opspace.strips.scenario import METHODS, AvoidanceSession, AvoidSpec, Mover, run_avoidance
from opspace.strips.strip import StripParams

NAME = "avoid-many"
DESCRIPTION = (
    "Elastic strip in a busy room: the 9-DOF Stanford platform drives a 5.4 m straight plan at "
    "0.4 m/s, arm posture kept, among 12 obstacles (spheres at base and arm height and vertical "
    "capsules) each moving back and forth over 0.6-1.8 m across the room at 0.1-0.3 m/s, centres "
    "and phases random (seeded). "
    "The strip is deformed by all of them at 100 Hz (perceived at 50 Hz), meeting each where it "
    "will be (its turning "
    "points learned as it is watched); configurations are inserted and removed to "
    "keep the tunnel connected; a failure stops the robot, which then follows space-time paths: "
    "the earliest way through the obstacles as predicted, waiting in free pockets, planned again "
    "every 0.5 s and whenever an obstacle turns unexpectedly.")
DURATION = 40.0
KEY_METRICS = ("min_clearance_m", "contacts", "goal_reached", "time_to_goal_s")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {"method": OneOf(*METHODS), "timing": OneOf("off", "on"),
           "spacetime": OneOf("on", "off")}
N_OBSTACLES = 12
#: s: the strip meets the obstacles where they will be, their beat learned online (Perception's
#: turning points, the prediction reflected there); see StripParams.predict for what was measured
PREDICT = 4.0
#: waiting for gaps (StripExecutor's timing: the strip's path timed against the obstacles'
#: predicted beats every second, the robot waiting where it stands for the gap) is off: on the 12
#: seed-0 evaluation layouts it reached 7, as without (layouts 0, 5, 10 gained, 1, 8, 9 lost), in
#: 33.7 s on average instead of 27.8 s, worst clearance 0.11 m instead of 0.23 m; timed only at
#: the start and after a failure, 6 (README, avoid-many). ``-o timing=on`` turns it on.
TIMING: Timing | None = None
#: after a failure the robot follows space-time paths (SpaceTimePlanner: the earliest way
#: through the obstacles as predicted, waits included, planned again every second) instead of
#: RRT-Connect's; ``-o spacetime=off``: RRT-Connect
SPACETIME = True


def _timing(cfg: RunConfig) -> Timing | None:
    return Timing() if cfg.options.get("timing") == "on" else TIMING


def _spacetime(cfg: RunConfig) -> bool:
    return cfg.options.get("spacetime", "on" if SPACETIME else "off") == "on"


def spec(seed: int = 0, duration: float = DURATION, timing: Timing | None = TIMING,
         spacetime: bool = SPACETIME) -> AvoidSpec:
    rng = np.random.default_rng(seed)
    obstacles = []
    xs = np.linspace(-1.6, 1.8, N_OBSTACLES) + rng.uniform(-0.15, 0.15, N_OBSTACLES)
    for i, x in enumerate(xs):
        capsule = i % 3 == 2
        z = 0.6 if capsule else float(rng.choice([0.45, 0.95]))
        size = (0.12, 0.5) if capsule else (float(rng.uniform(0.1, 0.18)),)
        speed = float(rng.uniform(0.1, 0.3))
        amp = float(rng.uniform(0.3, 0.9))
        yc = float(rng.uniform(-1.8, 1.8))  # centre of its back-and-forth, across the room
        phase = float(rng.uniform(0, 1))
        # back and forth between yc ± amp (triangle wave) at `speed`, random phase
        T = 2 * amp / speed
        times = np.arange(-T, duration + 2 * T, T) - phase * T
        ys = yc + np.where(np.arange(times.size) % 2 == 0, -amp, amp)
        mv = Mover(f"obstacle{i}", times, np.c_[np.full(times.size, x), ys])
        y_start = mv.at(0.0)[1]
        obstacles.append((Obstacle(f"obstacle{i}", (x, y_start, z), size,
                                   "capsule" if capsule else "sphere"), mv))
    return AvoidSpec(NAME, DESCRIPTION, start=(-2.7, 0.0, 0.0), goal=(2.7, 0.0, 0.0),
                     duration=duration, obstacles=obstacles, speed=0.4,
                     params=StripParams(max_configs=160, predict=PREDICT), timing=timing,
                     spacetime=spacetime)


def session(cfg: RunConfig, *, record: bool = True) -> AvoidanceSession:
    sp = spec(cfg.seed, timing=_timing(cfg), spacetime=_spacetime(cfg))
    return AvoidanceSession.of(cfg, sp, record=record)


def run(cfg: RunConfig) -> dict:
    sp = spec(cfg.seed, timing=_timing(cfg), spacetime=_spacetime(cfg))
    return run_avoidance(cfg, sp, cfg.options.get("method", "strip"))
