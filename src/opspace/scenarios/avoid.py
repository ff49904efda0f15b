"""``avoid``: the paper's Fig. 6/7 — a platform drives a straight line keeping its arm's posture;
the second platform crosses its path; the elastic strip bends around it and straightens after."""

from __future__ import annotations

import numpy as np

from opspace._validate import Num, OneOf, number
from opspace.errors import ConfigError
from opspace.scenarios._run import RunConfig
from opspace.strips.scenario import METHODS, AvoidanceSession, AvoidSpec, Mover, run_avoidance
from opspace.strips.strip import StripParams

NAME = "avoid"
DESCRIPTION = (
    "Elastic strip (Brock & Khatib), the paper's Fig. 6/7: platform 1 (holonomic base + PUMA 560) "
    "is commanded a 5.2 m straight line at 0.5 m/s while keeping its arm's posture (the transport "
    "task: the strip's modification is projected so that the arm joints never change, only the "
    "base path bends). Platform 2 crosses the line. The strip — protective hulls of spheres on "
    "every link, bubbles of free space forming the elastic tunnel, internal contraction and "
    "external repulsion mapped through the control points' Jacobians — is updated at 100 Hz "
    "against platform 2's hull as perceived at 50 Hz; the whole-body controller tracks it at 1 kHz (base "
    "as a joint-space task, arm posture and obstacle potential in the null space). When platform "
    "2 has passed, the internal forces pull the strip back to the straight line, and once the "
    "straight chord to the goal keeps 0.25 m from platform 2 where it will be, the whole strip "
    "contracts to it.")
DURATION = 18.0
KEY_METRICS = ("min_clearance_m", "goal_reached", "time_to_goal_s", "straightened_deviation_m")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {"method": OneOf(*METHODS), "task": OneOf("transport", "manipulation"),
           "crossing_x": Num(-4.0, 4.0), "speed2": Num(0.0, 5.0, lo_open=True),
           "t_cross": Num(0.0, 1e4), "angle": Num(-10.0, 10.0)}
#: s: the strip meets platform 2 where it will be (it crosses at constant velocity); over 8
#: randomised crossings this raised the worst clearance from 0.17 to 0.44 m (StripParams.predict)
PREDICT = 4.0
#: the strip's gains in avoid, per update at the strip's 100 Hz (Rates): configurations out of
#: every influence zone straighten towards the chord at 10 % per update (StripParams.straighten),
#: a coordinate moves at most 2 cm per update (2 m/s), contraction 55 N/m (α k_c = 0.495 < 0.5).
#: Measured on this scenario (seed 0), straightened_deviation_m / min clearance (m), at 200 Hz
#: with half the straightening and step: defaults 0.28 / 0.46; straighten alone 0.23 / 0.45;
#: + k_c 55 0.20 / 0.45; at 100 Hz: 0.22 / 0.45 (0.31 / 0.46 with the 200 Hz per-update values).
#: The rest of the bend is held by repulsion: after platform 2 has left by MuJoCo geometry, its
#: conservative hull, met where it will be, is still within d0 of the robot's hull for ~1.8 s
#: (a straight line from there to the goal passes ~0.2 m nearer platform 2's future positions).
#: A stronger straightening changes nothing (20 %: 0.22); a weaker repulsion straightens more
#: but loses clearance (k_r 200: 0.14 / 0.44; 150: 0.13 / 0.43; at 200 Hz 100: 0.11 / 0.43); a
#: larger d0 moves the metric's own "obstacle left" threshold.
#: Contracting every configuration towards the straight chord robot → goal as soon as that chord
#: keeps 0.25 m from platform 2 where it will be (StripParams.shortcut_margin), at 30 % per
#: update: 0.12 / 0.447 (margin 0.2: 0.12 / 0.449 at 10 %, 0.13 / 0.43 at 30 %; 0.15: 0.18 /
#: 0.41, the chord taken during the approach; 0.3 and 0.35: 0.24 / 0.45, free only after the
#: bend; 30 % vs 60 %: the same; with k_r 200: 0.11 / 0.44). What remains: at the metric's
#: "obstacle left" the robot still heads ~30° off the chord to the goal, because that chord
#: passes within 0.25 m of where platform 2 will be (it sweeps the robot's x-range), and turns
#: over ~1 s.
GAINS = dict(straighten=0.3, k_c=55.0, max_step=0.02, shortcut_margin=0.25)


ROOM = (8.0, 6.0)  # the room (m): platform_room's default, AvoidSpec.room_size
WALL_MARGIN = 0.55  # m from a wall to platform 2's centre (its chassis is 0.35 m long each way)


def spec(seed: int = 0, *, crossing_x: float = 0.6, speed2: float = 0.3, t_cross: float = 9.5,
         angle: float = np.pi / 2, duration: float = DURATION) -> AvoidSpec:
    """The scenario: platform 2 crosses the line y = 0 at x = ``crossing_x`` (m) at ``t_cross``
    (s), at ``speed2`` (m/s), heading ``angle`` (rad; π/2 = straight across towards +y, π =
    head-on towards platform 1); it waits at the room's edge (``WALL_MARGIN`` from the wall)
    until its crossing starts and stops at the opposite edge."""
    speed2 = number(speed2, "avoid: platform 2's speed (m/s)", 0.0, 5.0, lo_open=True)
    u = np.array([np.cos(angle), np.sin(angle)])
    c = np.array([crossing_x, 0.0])
    s0, s1 = _span(c, u, ROOM, WALL_MARGIN)  # from the room's edge to the other edge through c
    p0, p1 = c + s0 * u, c + s1 * u
    t0, t1 = t_cross + s0 / speed2, t_cross + s1 / speed2
    mover = Mover("platform2", [t0, t1], [[*p0, angle], [*p1, angle]])
    return AvoidSpec(NAME, DESCRIPTION, start=(-2.6, 0.0, 0.0), goal=(2.6, 0.0, 0.0),
                     duration=duration, platform2=mover, room_size=ROOM,
                     params=StripParams(predict=PREDICT, **GAINS))


def _span(c, u, room, margin) -> tuple[float, float]:
    """[s0, s1] (m): the part of the line c + s u (|u| = 1) that stays ``margin`` inside the
    room [−lx/2, lx/2] × [−ly/2, ly/2]."""
    lo, hi = -np.inf, np.inf
    for k in range(2):
        half = room[k] / 2 - margin
        if abs(u[k]) > 1e-9:
            a, b = (-half - c[k]) / u[k], (half - c[k]) / u[k]
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        elif abs(c[k]) > half:
            raise ConfigError(f"platform 2's crossing at {c} leaves the room {room}")
    if not lo < hi:
        raise ConfigError(f"platform 2's crossing through {c} along {u} leaves the room {room}")
    return float(lo), float(hi)


def session(cfg: RunConfig, *, record: bool = True) -> AvoidanceSession:
    return AvoidanceSession.of(cfg, _spec_of(cfg), record=record)


def run(cfg: RunConfig) -> dict:
    return run_avoidance(cfg, _spec_of(cfg), cfg.options.get("method", "strip"))


def live(cfg: RunConfig):
    """``opspace view avoid``: the same session live; drag platform 2 (or, with ``-o
    task=manipulation``, the obstacle) and the strip deforms (:mod:`opspace.viewer.sessions`)."""
    from opspace.viewer.sessions import AvoidanceLive

    return AvoidanceLive(session(cfg, record=False))


def _spec_of(cfg: RunConfig) -> AvoidSpec:
    if cfg.options.get("task") == "manipulation":
        return manipulation_spec(cfg.seed)
    kw = {k: float(cfg.options[k]) for k in ("crossing_x", "speed2", "t_cross", "angle")
          if k in cfg.options}
    return spec(cfg.seed, **kw)


def manipulation_spec(seed: int = 0, duration: float = 14.0) -> AvoidSpec:
    """``-o task=manipulation``: the effector keeps its straight path (the task) while a low
    obstacle (a 0.15 m sphere at base height) crosses under the arm; base and elbow dodge in the
    effector task's null space."""
    from opspace.robots import Obstacle

    mover = Mover("obstacle1", [3.0, 12.0], [[-0.2, -2.2], [-0.2, 2.2]])
    ob = Obstacle("obstacle1", (-0.2, -2.2, 0.3), (0.15,), "sphere")
    return AvoidSpec(NAME, DESCRIPTION + " Variant: manipulation task (effector on its path).",
                     start=(-2.0, 0.0, 0.0), goal=(1.5, 0.0, 0.0), duration=duration,
                     obstacles=[(ob, mover)], speed=0.3, task="manipulation")

