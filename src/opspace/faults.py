"""``opspace faults``: a fault campaign — each kind of fault injected into a short run of the
scenario it threatens, one row per fault: ``fault | figure | verdict``.

Faults and what counts as survived:

- bus **loss** (30 %), **latency + jitter** (50 ms + 20 ms), **load mass** ±20 % (the controller
  believes the nominal 8 kg), **wrist F/T bias and drift** (robot 2's force sensor reads
  5 N + 2 N/s too much along its z axis; each robot tares its sensor before the grasp,
  CarryGains.tare_time, so the drift since then remains), **link masses** +20 % (the
  decentralized team, and the centralized controller against its own nominal run): the two-robot
  carry (decentralized, 100 Hz, 10 ms unless said) keeps the load — not dropped, and carried on or
  stopped safely (with the mass off, also an error at most 3× the nominal's: CarryGains.ki_pos,
  CarryGains.k_observer); the figure is the load's error while carried and its ratio to the
  nominal run's;
- a **robot process killed** (in-process, its liveliness lost; and, with Zenoh installed, a
  robot process SIGKILLed from outside): the other stops the load safely; the figure is the
  time to detect it;
- an **obstacle appearing** in the strip's tunnel 0.8 m ahead of the moving robot: no contact;
- a **fast person** (2.5 m/s) head-on, overtaking and from 135°: no contact at robot speed
  (``contact_at_robot_speed`` = 0: at rest or moving away at every contact);
- an **interruption** (Ctrl-C in the servo loop of ``reach``): the run folder holds the steps
  done with ``"status": "interrupted"``.

Writes ``faults.json`` (rows with every metric used) and ``faults.md`` (the table) in ``out``.
Each row depends only on the code (fixed seeds): the same campaign gives the same table.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

__all__ = ["FAULTS", "run_campaign", "main"]

CARRY_DURATION = 6.5  # s: the carry scenario's (grasp, ramp, lift, carry, hold)
KILL_AT = 3.0  # s: a robot process killed mid-carry
MODEL_ERROR_RATIO = 3.0  # a load ±20 % off its model: error at most this × the nominal's


def _carry_mission(scene):
    from opspace.scenarios.carry import make_mission

    return make_mission(scene)  # the carry scenario's: lift 10 cm, 1 m of path, 0.3 rad


def _carry(variant=None, *, true_mass: float = 8.0, ft_bias=None,
           link_mass_scale: float = 1.0) -> dict:
    """Metrics of a two-robot carry; the plant's load ``true_mass`` (kg), the mission's (the
    controller's belief) 8 kg; ``ft_bias(t) → (3,)`` added to robot 2's wrist force reading;
    the plant's platform links ``link_mass_scale`` × the controllers' model."""
    from opspace.cooperation import ChannelModel, carry_scene
    from opspace.cooperation.runner import TeamSession, Variant
    from opspace.session import servo_loop

    variant = variant or Variant("nominal", channel=ChannelModel(100, 0.010))
    believed = _carry_mission(carry_scene(2, mass=8.0))
    scene = carry_scene(2, mass=true_mass, link_mass_scale=link_mass_scale)
    s = TeamSession(scene, believed, variant, duration=CARRY_DURATION)
    if ft_bias is not None:
        inner = s.grip.readings

        def readings(k):
            f, tq = inner(k)
            return (f + ft_bias(s.plant.time), tq) if k == 1 else (f, tq)

        s.grip.readings = readings
    try:
        servo_loop(s, s.steps, progress=False)
    finally:
        s.close()
    return s.metrics()


def _kept(m: dict) -> bool:
    return not m["load_dropped"] and (not m.get("stopped") or m.get("stopped_safely", False))


def _carry_row(fault: str, m: dict, nominal: dict) -> dict:
    ratio = m["object_pos_rms_m"] / max(nominal["object_pos_rms_m"], 1e-12)
    stop = f"; stopped ({m['stop_cause']})" if m.get("stopped") else ""
    return {"fault": fault, "figure": f"load error {m['object_pos_rms_m'] * 1e3:.2f} mm rms "
            f"({ratio:.1f}× nominal), internal force {m['internal_force_rms_err_n']:.2f} N rms"
            f"{stop}", "survived": _kept(m), "ratio_to_nominal": ratio, "metrics": m}


def _fault_carry(nominal: dict) -> list[dict]:
    from opspace.cooperation import ChannelModel
    from opspace.cooperation.runner import Variant

    rows = [_carry_row("bus loss 30 %", _carry(Variant(
        "loss", channel=ChannelModel(100, 0.010, loss=0.3, seed=1))), nominal),
        _carry_row("bus latency 50 ms + jitter 20 ms", _carry(Variant(
            "latency", channel=ChannelModel(100, 0.050, jitter=0.020, seed=1))), nominal)]
    for f in (1.2, 0.8):
        r = _carry_row(f"load mass {f - 1:+.0%} (controller: 8 kg)", _carry(true_mass=8.0 * f),
                       nominal)
        r["survived"] = r["survived"] and r["ratio_to_nominal"] <= MODEL_ERROR_RATIO
        r["figure"] += f"; goal ≤ {MODEL_ERROR_RATIO:g}× nominal"
        rows.append(r)
    r = _carry_row("link masses +20 % (plant's platforms; controller: nominal model)",
                   _carry(link_mass_scale=1.2), nominal)
    r["survived"] = r["survived"] and r["ratio_to_nominal"] <= MODEL_ERROR_RATIO
    r["figure"] += f"; goal ≤ {MODEL_ERROR_RATIO:g}× nominal"
    rows.append(r)
    central = Variant("centralized", "centralized")
    r = _carry_row("link masses +20 %, centralized controller (ratio to its nominal run)",
                   _carry(central, link_mass_scale=1.2), _carry(central))
    r["survived"] = r["survived"] and r["ratio_to_nominal"] <= MODEL_ERROR_RATIO
    r["figure"] += f"; goal ≤ {MODEL_ERROR_RATIO:g}× nominal"
    rows.append(r)
    rows.append(_carry_row("wrist F/T bias 5 N + drift 2 N/s (robot 2)",
                           _carry(ft_bias=lambda t: np.array([0.0, 0.0, 5.0 + 2.0 * t])),
                           nominal))
    return rows


def _fault_kill() -> list[dict]:
    from opspace.cooperation import ChannelModel
    from opspace.cooperation.runner import Variant

    rows = []
    m = _carry(Variant("kill", channel=ChannelModel(100, 0.010), kill=(1, KILL_AT)))
    rows.append(_kill_row("robot process killed (in-process, liveliness lost)", m))
    try:
        import zenoh  # noqa: F401
    except ImportError:
        return rows
    rows.append(_kill_row("robot process SIGKILLed from outside (Zenoh)", _zenoh_kill()))
    return rows


def _zenoh_kill() -> dict:
    import os
    import signal

    from opspace.cooperation import ChannelModel, carry_scene
    from opspace.cooperation.runner import Variant, run_variant
    from opspace.cooperation.zenoh_bus import ZenohTeam

    scene = carry_scene(2)
    mission = _carry_mission(scene)
    variant = Variant("zenoh-kill", channel=ChannelModel(100, 0.010), bus="zenoh")
    team = ZenohTeam(mission, 0.001, variant)
    inner = team.step

    def step(i, t, obs):
        if i == int(KILL_AT * 1000):
            os.kill(team.procs[1].pid, signal.SIGKILL)
        return inner(i, t, obs)

    team.step = step
    return run_variant(scene, mission, variant, duration=CARRY_DURATION, team=team)["metrics"]


def _kill_row(fault: str, m: dict) -> dict:
    det = m.get("stop_detected_after_s")
    return {"fault": fault,
            "figure": f"stop detected after {det * 1e3:.0f} ms, load "
                      f"{'kept' if not m['load_dropped'] else 'dropped'}, final speed "
                      f"{m['final_object_speed_mps'] * 1e3:.1f} mm/s" if det is not None
            else "stop not detected",
            "survived": bool(m.get("stopped_safely")), "metrics": m}


def _avoid(spec) -> dict:
    from opspace.session import servo_loop
    from opspace.strips.scenario import AvoidanceSession

    s = AvoidanceSession(spec, "strip", seed=0, duration=spec.duration)
    servo_loop(s, s.steps, progress=False)
    m = s.metrics()
    m["events"] = [f"{e.time:.2f} s {e.kind}" for e in s.executor.log.events][:12]
    return m


def _fault_obstacle() -> dict:
    """A 0.2 m sphere out of the room until 3.0 s, then (within 1 ms) 0.8 m ahead of the robot
    on its path (the robot at ~1.25 m into its 5.2 m line)."""
    from opspace.robots import Obstacle
    from opspace.scenarios import avoid_person
    from opspace.strips.scenario import Mover

    sp = avoid_person.spec(0, duration=10.0)
    sp.people = []
    sp.ssm = False
    x = sp.start[0] + sp.speed * (3.0 - 0.5) + 0.8
    far = (0.0, 3.6)
    mover = Mover("obstacle1", [0.0, 2.999, 3.0], [far, far, (x, 0.0)])
    sp.obstacles = [(Obstacle("obstacle1", (far[0], far[1], 0.3), (0.2,), "sphere"), mover)]
    m = _avoid(sp)
    return {"fault": "obstacle appears in the tunnel 0.8 m ahead",
            "figure": f"{m['contacts']} contact steps, min clearance {m['min_clearance_m']:.3f} m,"
                      f" {m['tunnel_broken_events']} safe stop(s), {m['replans']} replan(s), "
                      f"goal {'reached' if m['goal_reached'] else 'not reached'}",
            "survived": m["contacts"] == 0, "metrics": m}


def _fault_person() -> list[dict]:
    from opspace.scenarios import avoid_person
    from opspace.strips.evaluation import person_approach

    rows = []
    for approach, label in (("head-on", "head-on"), ("overtake", "overtaking"),
                            ("any", "from 135°")):
        sp = avoid_person.spec(0, duration=8.0)
        sp.people = [person_approach(sp, approach, speed=2.5, offset=0.1, t_meet=3.5,
                                     heading=0.75 * np.pi)]
        m = _avoid(sp)
        rows.append({"fault": f"person at 2.5 m/s, {label}",
                     "figure": f"contact at robot speed {m['contact_at_robot_speed']} steps "
                               f"({m['contacts']} contact steps, robot towards her at most "
                               f"{m['robot_speed_to_person_at_contact_mps']:.2f} m/s)",
                     "survived": m["contact_at_robot_speed"] == 0, "metrics": m})
    return rows


def _fault_interrupt(out: Path) -> dict:
    from opspace import scenarios
    from opspace.scenarios import RunConfig
    from opspace.scenarios.reach import ReachSession

    inner, calls, at = ReachSession.step, [0], 500

    def step(self):
        calls[0] += 1
        if calls[0] == at:
            raise KeyboardInterrupt
        return inner(self)

    folder = out / "interrupted_reach"
    ReachSession.step = step
    try:
        scenarios.run("reach", RunConfig(out=folder, duration=2.0, progress=False, video=False))
    except KeyboardInterrupt:
        pass
    finally:
        ReachSession.step = inner
    m = json.loads((folder / "metrics.json").read_text())
    n = len(np.load(folder / "log.npz")["time"])
    return {"fault": "Ctrl-C at step 500 of a 2000-step run (reach)",
            "figure": f"status {m['status']!r}, {n} steps written",
            "survived": m["status"] == "interrupted" and n == at - 1,
            "metrics": {"status": m["status"], "steps_written": n}}


#: the campaign, in order: name → what runs it
FAULTS = ("carry", "kill", "obstacle", "person", "interrupt")


def run_campaign(out: Path, only=FAULTS, progress: bool = True) -> list[dict]:
    """Run the faults of ``only`` (:data:`FAULTS`); write ``faults.json`` and ``faults.md`` in
    ``out``; returns the rows."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict] = []

    def add(new):
        for r in new if isinstance(new, list) else [new]:
            rows.append(r)
            if progress:
                print(f"  {r['fault']}: {r['figure']} — {_verdict(r)}", flush=True)

    t0 = time.perf_counter()
    if "carry" in only:
        nominal = _carry()
        add({"fault": "none (nominal carry)", "figure": f"load error "
             f"{nominal['object_pos_rms_m'] * 1e3:.2f} mm rms, internal force "
             f"{nominal['internal_force_rms_err_n']:.2f} N rms", "survived": _kept(nominal),
             "metrics": nominal})
        add(_fault_carry(nominal))
    if "kill" in only:
        add(_fault_kill())
    if "obstacle" in only:
        add(_fault_obstacle())
    if "person" in only:
        add(_fault_person())
    if "interrupt" in only:
        add(_fault_interrupt(out))
    wall = time.perf_counter() - t0
    from opspace.scenarios._run import plain

    (out / "faults.json").write_text(json.dumps(
        {"rows": rows, "wall_time_s": wall}, indent=1, default=plain) + "\n")
    (out / "faults.md").write_text(table(rows) + "\n")
    return rows


def _verdict(r: dict) -> str:
    return "survived" if r["survived"] else "NOT SURVIVED"


def table(rows: list[dict]) -> str:
    lines = ["| fault | figure | verdict |", "|---|---|---|"]
    lines += [f"| {r['fault']} | {r['figure']} | {_verdict(r)} |" for r in rows]
    return "\n".join(lines)


def main(args) -> int:
    rows = run_campaign(Path(args.out), only=tuple(args.only or FAULTS))
    print(table(rows))
    print(f"written: {(Path(args.out) / 'faults.md').resolve()}")
    return 0 if all(r["survived"] for r in rows) else 1
