"""``carry-3``: three Stanford platforms carry a disc; virtual linkage with three members.

As ``carry`` with N = 3: the grasp points form a triangle, the virtual linkage has 3 prismatic
members (tensions) and 9 internal moments, ``G`` is 18 × 18.  Variants: centralized,
decentralized 1000 Hz / 0 ms and 100 Hz / 10 ms (headline) and 20 Hz / 50 ms.  Options as
``carry`` (``-o bus=zenoh``: three robot processes).
"""

from __future__ import annotations

from opspace.cooperation.scenario import (
    TEAM_OPTIONS,
    TeamSetup,
    check_duration,
    parse_options,
    select_variants,
)
from opspace.cooperation.scene import carry_scene
from opspace.scenarios._run import RunConfig
from opspace.scenarios.carry import make_mission

NAME = "carry-3"
DESCRIPTION = (
    "Three Stanford platforms evenly spaced around an 9 kg disc grasp it rigidly, take up its "
    "weight and a 25 N squeeze in each of the three members of the virtual linkage (Williams & "
    "Khatib: 3(N−2) = 3 members, 3N = 9 internal moments), lift it 10 cm and carry it 0.5 m "
    "while turning it 0.3 rad — centralized, and decentralized with object-level messages at "
    "1000/100/20 Hz.")
DURATION = 5.5
KEY_METRICS = ("object_pos_rms_m", "object_rot_rms_rad", "internal_force_rms_err_n", "grasp_force_peak_n")
OPTIONS = TEAM_OPTIONS  # -o key=value: the cooperation scenarios' options
HEADLINE = "decentralized_100hz_10ms"
PATH = [(0.0, (0.0, 0.0, 0.0), 0.0), (1.0, (0.0, 0.0, 0.10), 0.0),
        (4.0, (0.5, 0.0, 0.10), 0.3)]
RATES, LATENCIES = (1000.0, 100.0, 20.0), (0.0, 0.010, 0.050)
DEFAULT = ("centralized,decentralized_1000hz_0ms,decentralized_100hz_10ms,"
           "decentralized_20hz_50ms")


def _setup(cfg: RunConfig) -> TeamSetup:
    opts = parse_options(cfg.options, cfg.seed)
    if "variants" not in cfg.options:
        opts["variants"] = "headline" if opts["bus"] == "zenoh" else DEFAULT
    duration = check_duration(cfg, DURATION)
    scene = carry_scene(3, mass=opts["mass"] if "mass" in cfg.options else 9.0,
                        grasp_spacing=0.8)
    mission = make_mission(scene, squeeze=opts["squeeze"] if "squeeze" in cfg.options else 25.0,
                           path=PATH)
    variants, headline = select_variants(opts, cfg.seed, HEADLINE, rates=RATES,
                                         latencies=LATENCIES)
    return TeamSetup(scene, mission, variants, headline, duration, opts["jobs"])


def session(cfg: RunConfig):
    """The headline variant (or the one ``-o rate=… latency=…`` names) as a session."""
    return _setup(cfg).session()


def run(cfg: RunConfig) -> dict:
    return _setup(cfg).run(cfg, name=NAME, description=DESCRIPTION,
                           params={"path": PATH, "options": cfg.options})
