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
    "distance at its braking deceleration.")
DURATION = 24.0
KEY_METRICS = ("min_human_distance_m", "speed_scale_min", "goal_reached", "time_to_goal_s")
#: ``-o key=value`` options and their valid values (checked before a run)
OPTIONS = {"method": OneOf(*METHODS), "crossing_x": Num(-4.0, 4.0),
           "speed": Num(0.0, 5.0, lo_open=True), "t_cross": Num(0.0, 1e4)}
#: s: the strip meets the person where she will be (walking straight across): over 6 randomised
#: crossings the path ratio fell from 1.29–1.54 to 1.00–1.20 (StripParams.predict)
PREDICT = 4.0


def spec(seed: int = 0, *, crossing_x: float = 0.6, speed: float = 0.8, t_cross: float = 4.5,
         duration: float = DURATION) -> AvoidSpec:
    speed = number(speed, "avoid-person: the person's speed (m/s)", 0.0, 5.0, lo_open=True)
    y0, y1 = -2.6, 2.6
    person = Mover("person1", [t_cross + y0 / speed, t_cross + y1 / speed],
                   [[crossing_x, y0], [crossing_x, y1]])
    return AvoidSpec(NAME, DESCRIPTION, start=(-2.6, 0.0, 0.0), goal=(2.6, 0.0, 0.0),
                     duration=duration, people=[person], ssm=True,
                     params=StripParams(predict=PREDICT))


def _spec_of(cfg: RunConfig) -> AvoidSpec:
    kw = {k: float(cfg.options[k]) for k in ("crossing_x", "speed", "t_cross") if k in cfg.options}
    return spec(cfg.seed, **kw)


def session(cfg: RunConfig, *, record: bool = True) -> AvoidanceSession:
    return AvoidanceSession.of(cfg, _spec_of(cfg), record=record)


def run(cfg: RunConfig) -> dict:
    return run_avoidance(cfg, _spec_of(cfg), cfg.options.get("method", "strip"))
