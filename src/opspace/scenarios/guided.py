"""``guided``: a person leads a load carried by two platforms around a corner.

The person (simulated) holds a handle on the table top's side and walks a scripted intention —
1 m straight, then 1 m to the left round a corner — pulling the handle toward where they want it
like a spring-damper, never harder than 60 N.  The robots do not know the intention: the leader
estimates the person's wrench from the wrist sensors (its own, and the commanded wrenches plus
reported disturbances of the others) and the load's model, ``F_h = Λ_L ẍ + μ_L + p_L − Σ W_i``,
and the team renders the admittance ``M_d ẍ + B_d ẋ = F_h`` (20 kg, 40 N·s/m; 4 kg·m²,
8 N·m·s/rad about the vertical; the load first lifted 6 cm off its stand) with a force limit of
40 N on the person's side (above half of it the rendered mass and damping shrink: the load
yields faster).  The squeeze (20 N) stays controlled.  Options as ``carry`` (``-o bus=zenoh``,
``rate``, ``latency``, ``variants=all|headline|…``): variants decentralized 100 Hz/10 ms
(headline) and centralized.
"""

from __future__ import annotations

import numpy as np

from opspace.cooperation.bus import ChannelModel
from opspace.cooperation.mission import Mission
from opspace.cooperation.runner import T_GRASP, Guidance, Variant
from opspace.cooperation.scenario import TEAM_OPTIONS, TeamSetup, check_duration, parse_options
from opspace.cooperation.scene import carry_scene
from opspace.errors import ConfigError
from opspace.scenarios._run import RunConfig

NAME = "guided"
DESCRIPTION = (
    "A person (simulated, force limit 60 N) leads a table top carried by two Stanford platforms "
    "around a corner by a handle on its side, following an intention the robots do not know. "
    "The team estimates the person's force from its wrist sensors and the load's model and "
    "renders a desired admittance M_d ẍ + B_d ẋ = F_h (decentralized: the leader runs it and "
    "sends the object-level command at 100 Hz with 10 ms latency), keeps a 20 N squeeze, and "
    "holds the person's force under 40 N: the person moves ~200 kg of robots and load with a "
    "few newtons.")
DURATION = 11.0
KEY_METRICS = ("human_force_rms_n", "human_force_peak_n", "internal_force_rms_err_n", "grasp_force_peak_n")
OPTIONS = TEAM_OPTIONS  # -o key=value: the cooperation scenarios' options
HEADLINE = "decentralized_100hz_10ms"
HANDLE = (0.0, 0.30, 0.0)  # m, in the load's frame: the side facing +y
#: The person's intention for the handle: (time from the start of the guidance, s; displacement
#: from the handle's start, m).  Straight 1 m along +y, then 1 m along −x (round the corner).
INTENTION = [(0.0, (0.0, 0.0, 0.0)), (0.5, (0.0, 0.0, 0.0)), (4.5, (0.0, 1.0, 0.0)),
             (8.5, (-1.0, 1.0, 0.0))]
ADMITTANCE = {"mass": 20.0, "damping": 40.0, "inertia": 4.0, "rot_damping": 8.0,
              "force_limit": 40.0, "lift": 0.06, "lift_start": 0.5, "lift_time": 0.8}
"""Rendered admittance; the team also lifts the load 6 cm off its stand once it holds it."""
PERSON = {"stiffness": 150.0, "damping": 30.0, "force_max": 60.0}
SQUEEZE = 20.0


def _setup(cfg: RunConfig) -> TeamSetup:
    """The first variant is the headline."""
    opts = parse_options(cfg.options, cfg.seed)
    duration = check_duration(cfg, DURATION)
    scene = carry_scene(2, mass=opts["mass"], handle=HANDLE, stem="carry_2_handle")
    mission = Mission(2, scene.load, scene.grasp_points, scene.object_pos, scene.object_R,
                      tensions=[-abs(opts["squeeze"] if "squeeze" in cfg.options else SQUEEZE)],
                      guided=dict(ADMITTANCE))
    h0 = scene.object_pos + scene.object_R @ np.asarray(HANDLE)
    guidance = Guidance([(t, (h0 + np.asarray(d)).tolist(), 0.0) for t, d in INTENTION],
                        **PERSON)
    if opts["bus"] == "zenoh" and "variants" not in cfg.options:
        opts["variants"] = "headline"
    if "custom" in opts:
        r, lat = opts["custom"]
        variants = [Variant(f"decentralized_{r:g}hz_{lat * 1e3:g}ms", channel=ChannelModel(
            r, lat, jitter=opts["jitter"], loss=opts["loss"], seed=cfg.seed), bus=opts["bus"])]
    else:
        dec = Variant(HEADLINE, channel=ChannelModel(100.0, 0.010, jitter=opts["jitter"],
                                                     loss=opts["loss"], seed=cfg.seed),
                      bus=opts["bus"])
        allv = [dec] + ([Variant("centralized", "centralized")] if opts["bus"] == "inprocess"
                        else [])
        sel = opts["variants"]
        if sel == "all":
            variants = allv
        elif sel == "headline":
            variants = [dec]
        else:
            by = {v.name: v for v in allv}
            names = [s.strip() for s in sel.split(",") if s.strip()]
            if any(n not in by for n in names):
                raise ConfigError(f"unknown variants {names}; known: {sorted(by)}")
            variants = [by[n] for n in names]
    return TeamSetup(scene, mission, variants, variants[0].name, duration, opts["jobs"],
                     guidance)


def session(cfg: RunConfig):
    """The headline variant (or the one ``-o rate=… latency=…`` names) as a session."""
    return _setup(cfg).session()


def run(cfg: RunConfig) -> dict:
    setup = _setup(cfg)
    lim = ADMITTANCE["force_limit"]
    plots = [
        {"file": "human_force.png", "title": "The person's force on the handle",
         "ylabel": "N", "series": [{"key": "human_force", "column": 0, "label": "F_x"},
                                   {"key": "human_force", "column": 1, "label": "F_y"},
                                   {"key": "human_force_est", "column": 0, "label": "F_x (estimate)",
                                    "style": "--"},
                                   {"key": "human_force_est", "column": 1, "label": "F_y (estimate)",
                                    "style": "--"}],
         "hline": [{"y": lim, "label": "force limit"}, {"y": -lim}]},
        {"type": "xy", "file": "guidance.png", "title": "Intention vs handle (top view)",
         "paths": [{"key": "human_target", "label": "person's intention", "style": "--"},
                   {"key": "handle_pos", "label": "handle"},
                   {"key": "obj_pos", "label": "load centre", "style": ":"}]},
    ]
    return setup.run(cfg, name=NAME, description=DESCRIPTION, plots_extra=plots,
                     params={"handle_m": list(HANDLE), "intention": INTENTION,
                             "admittance": ADMITTANCE, "person": PERSON,
                             "guidance_starts_s": T_GRASP + setup.mission.ramp_time,
                             "options": cfg.options})
