"""``carry``: two Stanford platforms lift a table top and carry it along a path, squeezing it.

Runs the same task with the centralized controller (the fixed-base PUMA reference structure)
and with the decentralized one at bus rates 1000/100/20 Hz × latencies 0/10/50 ms; one run
folder holds the headline variant's log and every variant's metrics (``metrics.json``
``variants``).  Options (``opspace run carry -o key=value``; ``--bus zenoh`` in the issue's
words is ``-o bus=zenoh``):

- ``bus=zenoh``: every robot controller in its own process, over Zenoh (loopback), in lockstep
  with the plant — the decentralized variants only (default ``variants=headline`` then);
- ``variants=all|headline|name,name``; ``rate=…`` (Hz) and ``latency=…`` (s): one custom
  decentralized variant; ``jitter=…`` (s), ``loss=…`` (0–1); ``squeeze=…`` (N, default 30);
  ``mass=…`` (kg, default 8); ``jobs=…`` worker processes for the in-process variants.
"""

from __future__ import annotations

import numpy as np

from opspace.cooperation.mission import Mission
from opspace.cooperation.scenario import (
    TEAM_OPTIONS,
    TeamSetup,
    check_duration,
    parse_options,
    select_variants,
)
from opspace.cooperation.scene import carry_scene
from opspace.scenarios._run import RunConfig

NAME = "carry"
DESCRIPTION = (
    "Two Stanford platforms (holonomic base + PUMA 560) grasp an 8 kg table top (rigid grasps: "
    "MuJoCo welds closed at t = 0.2 s, wrist force/torque sensors between wrist and load), take "
    "up its weight and a 30 N squeeze, lift it 10 cm and carry it 0.6 m sideways then 0.4 m on "
    "while turning it 0.3 rad. The load's dynamics at its centre is the augmented object "
    "(Λ⊕ = Λ_L + Σ Λ_i); grasp forces come from the virtual linkage (f = G⁻¹ [F; t]). The same "
    "task runs with one centralized controller and with the decentralized one (Khatib et al. "
    "1996): each robot servoes the load through its own grasp at 1 kHz and only object-level "
    "messages pass between the robots, at 1000/100/20 Hz with 0/10/50 ms latency.")
DURATION = 6.5
KEY_METRICS = ("object_pos_rms_m", "object_rot_rms_rad", "internal_force_rms_err_n", "grasp_force_peak_n")
OPTIONS = TEAM_OPTIONS  # -o key=value: the cooperation scenarios' options
HEADLINE = "decentralized_100hz_10ms"
LIFT = 0.10  # m
PATH = [(0.0, (0.0, 0.0, 0.0), 0.0), (1.0, (0.0, 0.0, LIFT), 0.0),
        (3.0, (0.0, 0.6, LIFT), 0.0), (5.0, (0.4, 0.6, LIFT), 0.3)]
"""Load path: (time from the end of the ramp, s; displacement from the start, m; yaw, rad)."""


def make_mission(scene, *, squeeze: float = 30.0, path=PATH) -> Mission:
    p0 = scene.object_pos
    wps = [(t, (p0 + np.asarray(d)).tolist(), y) for t, d, y in path]
    return Mission(scene.n_robots, scene.load, scene.grasp_points, p0, scene.object_R,
                   tensions=[-abs(squeeze)] * (1 if scene.n_robots == 2 else 3 * (scene.n_robots - 2)),
                   path=wps)


def _setup(cfg: RunConfig) -> TeamSetup:
    opts = parse_options(cfg.options, cfg.seed)
    if opts["bus"] == "zenoh" and "variants" not in cfg.options:
        opts["variants"] = "headline"
    duration = check_duration(cfg, DURATION)
    scene = carry_scene(2, mass=opts["mass"])
    mission = make_mission(scene, squeeze=opts["squeeze"])
    variants, headline = select_variants(opts, cfg.seed, HEADLINE)
    return TeamSetup(scene, mission, variants, headline, duration, opts["jobs"])


def session(cfg: RunConfig):
    """The headline variant (or the one ``-o rate=… latency=…`` names) as a session."""
    return _setup(cfg).session()


def run(cfg: RunConfig) -> dict:
    return _setup(cfg).run(cfg, name=NAME, description=DESCRIPTION,
                           params={"path": PATH, "lift_m": LIFT, "options": cfg.options})
