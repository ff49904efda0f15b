"""``avoid-person``: a walking person (capsule, tagged human) crosses the platform's path; the strip
keeps a larger clearance from the person and the speed is scaled by speed and separation
monitoring."""

from __future__ import annotations

from opspace._validate import Num, OneOf, number
from opspace.scenarios._run import RunConfig
from opspace.strips.scenario import METHODS, AvoidanceSession, AvoidSpec, Mover, run_avoidance
from opspace.strips.strip import StripParams

NAME = "avoid-person"
DESCRIPTION = (
    "Elastic strip with a person: platform 1 drives a 5.2 m straight line at 0.5 m/s keeping its "
    "arm's posture while a walking person (a 1.75 m capsule, tagged human) crosses its path at "
    "0.8 m/s. Near the person the strip uses a larger influence distance (d0_human) and treats "
    "a clearance below d_min_human as a collision; the executed speed is scaled by speed and "
    "separation monitoring (ISO/TS 15066): the protective distance counts the person's 1.6 m/s "
    "over the robot's reaction and stopping time, the robot's reaction distance and its stopping "
    "distance at its braking deceleration. Once she has passed, the configurations out of every "
    "influence zone contract to the straight chord between the held ones.")
DURATION = 24.0
KEY_METRICS = ("min_human_distance_m", "speed_scale_min", "goal_reached", "time_to_goal_s")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {"method": OneOf(*METHODS), "crossing_x": Num(-4.0, 4.0),
           "speed": Num(0.0, 5.0, lo_open=True), "t_cross": Num(0.0, 1e4)}
#: s: the strip meets the person where she will be (walking straight across): over 6 randomised
#: crossings the path ratio fell from 1.29–1.54 to 1.00–1.20 (StripParams.predict)
PREDICT = 4.0
#: the fraction of the way (per update, at the strip's 100 Hz) that configurations out of every
#: influence zone move towards the chord between the held ones (StripParams.straighten). Seed 0:
#: straightened_deviation_m 0.136 → 0.009 m, min clearance 0.946 → 0.941 m (human distance 0.934
#: → 0.930), goal at 12.32 → 12.25 s. Not avoid's chord shortcut (shortcut_margin 0.25: 0.012 m
#: but clearance 0.86 m; 0.5: 0.011 at 0.87 m): once the person has left, the straight segment
#: from the robot keeps its clearance (benchmarks/bench_straighten.py: 0.946 m), so no shortcut
#: through her influence zone is needed.
STRAIGHTEN = 0.3


def spec(seed: int = 0, *, crossing_x: float = 0.6, speed: float = 0.8, t_cross: float = 4.5,
         duration: float = DURATION) -> AvoidSpec:
    speed = number(speed, "avoid-person: the person's speed (m/s)", 0.0, 5.0, lo_open=True)
    y0, y1 = -2.6, 2.6
    person = Mover("person1", [t_cross + y0 / speed, t_cross + y1 / speed],
                   [[crossing_x, y0], [crossing_x, y1]])
    return AvoidSpec(NAME, DESCRIPTION, start=(-2.6, 0.0, 0.0), goal=(2.6, 0.0, 0.0),
                     duration=duration, people=[person], ssm=True,
                     params=StripParams(predict=PREDICT, straighten=STRAIGHTEN))


def _spec_of(cfg: RunConfig) -> AvoidSpec:
    kw = {k: float(cfg.options[k]) for k in ("crossing_x", "speed", "t_cross") if k in cfg.options}
    return spec(cfg.seed, **kw)


def session(cfg: RunConfig, *, record: bool = True) -> AvoidanceSession:
    return AvoidanceSession.of(cfg, _spec_of(cfg), record=record)


def run(cfg: RunConfig) -> dict:
    return run_avoidance(cfg, _spec_of(cfg), cfg.options.get("method", "strip"))
