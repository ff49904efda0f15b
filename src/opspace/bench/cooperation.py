"""Benchmarks of cooperation: the team's control cycle against the robots' own, and the Zenoh
bus round trip between two processes at 1 kHz.

What is compared (the target: team cycle ≤ 3 × Σ the robots' own cycles — the robots'
controller cycles are compiled, their ``ObjectTask`` with its share of the load split included;
the centralized object level, the messages, command playout, observers and reflexes are numpy):

- a robot's **own cycle** is what that robot computes alone, per servo step, for the same kind
  of task at its grasp: its whole-body controller (:func:`~opspace.recipes.
  carry_controller`: the 6-D operational point O of the load reached through its grasp as
  level 1, base/arm coordination and joint limits as the posture) at a fixed target, with no
  load share, no messages and no object level;
- the **team's cycle** is everything the team computes per servo step, object level included:
  centralized — one :meth:`CentralizedController.compute` (the load's estimate from every
  grasp, the object servo ``F*``, the virtual-linkage split of ``Λ_L F* + μ_L + p_L`` and of the
  internal forces, the internal-force loop, the N whole-body controllers); decentralized — Σ of
  the N :meth:`RobotAgent.step` (each robot's own estimate, playout of the leader's command,
  its share through ``G⁻¹``, its messages: validation, encoding, the in-process bus).
  The augmented object's ``Λ_⊕`` itself is not part of either cycle (no controller inverts it:
  each robot carries its own ``Λ_i F* + μ_i + p_i``); it is timed alone.

:func:`suite` returns (times in µs unless noted):

- ``own_cycle_us[N]``: Σ over N robots of the own cycle above (the baseline);
  ``own_pose_cycle_us[N]``: Σ of a plain 6-D pose task at the flange (the kernel's fastest
  path, no grasp offset) — a reference only;
- ``centralized_cycle_us[N]``, ``decentralized_cycle_us[N]`` (bus at 1 kHz: a message from
  every robot every cycle, the worst case), ``decentralized_100hz_cycle_us[N]`` (the carry
  headline's rate);
- ``*_ratio[N]``: team cycle / Σ own cycles (target ≤ 3), ``*_ratio_to_pose``: / Σ pose cycles;
- ``augmented_us[N]``: ``Λ_⊕``, ``μ_⊕ + p_⊕`` from the robots' own cycles
  (:meth:`AugmentedObject.from_tasks`: each ``Λ_i`` reused), ``augmented_direct_us[N]``: the
  same recomputed from the robots' states (:meth:`AugmentedObject.effector` + ``combine``);
- ``zenoh_rtt_ms``: p50 / p99 / max round trip of a 0.5 kB message between two processes on
  loopback at 1 kHz (target p99 ≤ 1 ms), with each round trip's CPU wait (the tail's cause on a
  shared machine: a process runnable but not running); ``zenoh_rtt_realtime_ms``: the same with
  both processes under ``SCHED_FIFO`` 1 (a controller's usual scheduling); ``inprocess_rtt_ms``:
  the in-process bus's publish → receive of one message, as a floor.

Cycle figures are the median over repeats of the mean CPU time of the calling thread per call
(``time.thread_time``: robust to other processes sharing the cores), all functions interleaved
repeat by repeat; ratios are medians of per-repeat ratios.  Round trips are wall clock.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import time

import numpy as np


def _timeit(fn, number: int, repeat: int) -> float:
    """Median over ``repeat`` runs of the mean *CPU time of this thread* per call (s): on a
    shared machine the wall clock also counts the time other processes hold the core."""
    fn()
    ts = []
    for _ in range(repeat):
        t0 = time.thread_time()
        for _ in range(number):
            fn()
        ts.append((time.thread_time() - t0) / number)
    return float(np.median(ts))


def _paired(fns: dict, number: int, repeat: int) -> dict:
    """Like :func:`_timeit` for several functions, interleaved repeat by repeat (so that a slow
    spell of the machine hits all of them alike); also returns the per-repeat values."""
    for f in fns.values():
        f()
    runs = {k: [] for k in fns}
    for _ in range(repeat):
        for k, f in fns.items():
            t0 = time.thread_time()
            for _ in range(number):
                f()
            runs[k].append((time.thread_time() - t0) / number)
    return {k: np.array(v) for k, v in runs.items()}


def _team(n: int, rate_hz: float = 1000.0):
    """A grasped team of n platforms at a carrying state: the ``carry`` mission's in-process
    team (:class:`~opspace.cooperation.runner.TeamSession`) stepped for 0.8 s."""
    from opspace.cooperation.bus import ChannelModel
    from opspace.cooperation.runner import Observation, TeamSession, Variant
    from opspace.cooperation.scene import carry_scene
    from opspace.scenarios.carry import make_mission

    sc = carry_scene(n, mass=8.0 if n == 2 else 9.0)
    mission = make_mission(sc)
    s = TeamSession(sc, mission, Variant("b", channel=ChannelModel(rate_hz, 0.0)), duration=0.8)
    for _ in range(s.steps):
        s.step()
    obs = [Observation(p.q().copy(), p.v().copy(), *s.grip.readings(k), True)
           for k, p in enumerate(s.ports)]
    return sc, mission, s.model, s.team, obs, s.steps, s.plant.time


def cycle_suite(n: int, number: int = 300, repeat: int = 5) -> dict:
    """Team cycles for ``n`` robots vs the sum of their own cycles (see module docstring)."""
    from opspace import WholeBodyController
    from opspace.behaviors import BaseArmCoordination, JointLimitAvoidance
    from opspace.cooperation.augmented import AugmentedObject
    from opspace.cooperation.centralized import CentralizedController
    from opspace.recipes import ARM, carry_controller
    from opspace.robots import PUMA_POSTURES
    from opspace.tasks import PoseTask, PostureTask

    sc, mission, model, team, obs, step0, t0 = _team(n, 1000.0)
    *_, team100, obs100, step100, t100 = _team(n, 100.0)
    g = mission.gains
    pose_ctls = []
    for o in obs:  # reference: a plain 6-D pose task at the flange, same posture
        task = PoseTask("flange", g.kp_pos, g.kp_rot)
        post = PostureTask([BaseArmCoordination(model, ARM, PUMA_POSTURES["qn"], k_base=g.k_base,
                                                k_arm=g.k_arm), JointLimitAvoidance(model)],
                           kv=g.kv_posture)
        ctl = WholeBodyController(model, [task, post], posture_mode="projected")
        p, R = model.frame_pose(o.q, "flange")
        task.set_target(p + 0.01, R)
        pose_ctls.append((ctl, o))

    def pose():
        for c, o in pose_ctls:
            c.compute(o.q, o.v)

    # each robot's own cycle: its carrying controller (the load's point through its grasp as
    # level 1) alone, at a fixed target, without the team's logic
    own_ctls = []
    for a, o in zip(team.agents, obs, strict=True):
        ctl, task = carry_controller(model, g)
        task.set_grasp(a.task.grasp)
        task.set_target(a.task.x_d, a.task.R_d)
        task.set_wrench(np.zeros(6))
        own_ctls.append((ctl, o))

    def own():
        for c, o in own_ctls:
            c.compute(o.q, o.v)

    central = CentralizedController([model] * n, mission)
    central.grasp([o.q for o in obs])
    central.load_gain = 1.0
    central.set_target(mission.object_pos + [0, 0, 0.01], mission.object_R)
    qs, vs = [o.q for o in obs], [o.v for o in obs]
    wrist = [(o.ft_force, o.ft_torque) for o in obs]
    state = {"s1": step0, "s2": step100}

    def dec1000():
        s = state["s1"]
        team.step(s, t0 + (s - step0) * 0.001, obs)
        state["s1"] = s + 1

    def dec100():
        s = state["s2"]
        team100.step(s, t100 + (s - step100) * 0.001, obs100)
        state["s2"] = s + 1

    aug = AugmentedObject(mission.load, n)
    central.compute(qs, vs, wrist)  # its robots' tasks hold this cycle's Λ_i, F_i

    def augmented():
        return aug.from_tasks(central.R, central.twist[3:], central.tasks)

    datas = [model.create_data() for _ in range(n)]

    def augmented_direct():
        effs = []
        for d, o in zip(datas, obs, strict=False):
            d.update(o.q, o.v)
            p_f, _ = d.frame_pose("flange")
            effs.append(aug.effector(d, "flange", mission.object_pos - p_f))
        return aug.combine(mission.object_R, np.zeros(3), effs)

    r = _paired({"own": own, "pose": pose,
                 "central": lambda: central.compute(qs, vs, wrist),
                 "dec1000": dec1000, "dec100": dec100, "aug": augmented,
                 "aug_direct": augmented_direct}, number, repeat)
    med = {k: float(np.median(v)) for k, v in r.items()}
    ratio = lambda k, b="own": float(np.median(r[k] / r[b]))  # noqa: E731 - per-repeat pairs
    return {"own_cycle_us": med["own"] * 1e6, "own_pose_cycle_us": med["pose"] * 1e6,
            "centralized_cycle_us": med["central"] * 1e6,
            "decentralized_cycle_us": med["dec1000"] * 1e6,
            "decentralized_100hz_cycle_us": med["dec100"] * 1e6,
            "augmented_us": med["aug"] * 1e6, "augmented_direct_us": med["aug_direct"] * 1e6,
            "centralized_ratio": ratio("central"), "decentralized_ratio": ratio("dec1000"),
            "decentralized_100hz_ratio": ratio("dec100"),
            "centralized_ratio_to_pose": ratio("central", "pose"),
            "decentralized_ratio_to_pose": ratio("dec1000", "pose"),
            "decentralized_100hz_ratio_to_pose": ratio("dec100", "pose")}


# -- Zenoh round trip -------------------------------------------------------------------------------

CPU_WAIT_MS = 0.2
"""A round trip during which one of the two processes waited this long (ms) for a CPU (runnable,
not running) is counted as delayed by the machine, not by the bus."""


def runqueue_ns() -> int:
    """Σ over this process's threads of the time spent runnable but waiting for a CPU (ns), from
    ``/proc/self/task/*/schedstat`` (Linux; 0 elsewhere)."""
    total = 0
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return 0
    for t in tasks:
        try:
            with open(f"/proc/self/task/{t}/schedstat") as f:
                total += int(f.read().split()[1])
        except (OSError, IndexError, ValueError):
            pass
    return total


def _echo_main(argv) -> int:
    """Child process: echo every message of ``P/in/echo/**`` back to ``P/in/bench/pong``, its
    first 8 bytes replaced by this process's run-queue total (ns, :func:`runqueue_ns`) read
    just after the previous reply (outside the round trip being timed)."""
    from opspace.cooperation.zenoh_bus import Node

    prefix, listen, connect = argv
    node = Node(prefix, "echo", listen, [connect])
    node.wait_routes(["in/bench/pong"])
    node.announce()
    waited = runqueue_ns()
    while True:
        key, data, _ = node.pull(block=True)
        if key == "wake":
            continue
        if data == b"quit":
            break
        node.put("in/bench/pong", struct.pack("<q", waited) + data[8:])
        waited = runqueue_ns()
    node.close()
    return 0


def zenoh_rtt(samples: int = 3000, size: int = 512, rate_hz: float = 1000.0) -> dict:
    """Round trips (ms) of ``size``-byte messages at ``rate_hz`` to an echo process, both sides
    on :class:`~opspace.cooperation.zenoh_bus.Node` (the bus's own code path: publish, the
    inbox's FIFO handler, a blocking ``recv`` on the main thread).

    Also where the tail comes from: each round trip's CPU wait of both processes (time their
    threads were runnable but not running; the echo's since its previous reply, an upper
    bound): ``slow`` = round trips > 1 ms, ``slow_with_cpu_wait`` = those with ≥
    :data:`CPU_WAIT_MS` of it, ``p99_without_cpu_wait`` = p99 of the round trips without."""
    import uuid

    from opspace.cooperation.zenoh_bus import Node, free_ports

    prefix = f"opspace/bench-{uuid.uuid4().hex[:8]}"
    p0, p1 = free_ports(2)
    a, b = f"tcp/127.0.0.1:{p0}", f"tcp/127.0.0.1:{p1}"
    node = Node(prefix, "bench", a, [])
    node.announce()
    child = subprocess.Popen([sys.executable, "-m", "opspace.bench.cooperation", "echo", prefix,
                              b, a], stdout=subprocess.DEVNULL)
    try:
        t0 = time.monotonic()
        while not node.is_alive("echo"):
            if child.poll() is not None or time.monotonic() - t0 > 60:
                raise RuntimeError("echo process did not start")
            time.sleep(0.01)
        node.wait_routes(["in/echo/ping"])
        payload = bytes(size)
        period = 1.0 / rate_hz
        rows = []  # (rtt s, own CPU wait ns, echo's run-queue total ns)
        for i in range(samples + 101):
            w0 = runqueue_ns()
            t_send = time.perf_counter()
            node.put("in/echo/ping", payload)
            while True:
                key, data, _ = node.pull(block=True)
                if key == "pong":
                    break
            rtt = time.perf_counter() - t_send
            w1 = runqueue_ns()
            if i >= 100:  # warm-up
                rows.append((rtt, w1 - w0, struct.unpack_from("<q", data)[0]))
            rest = period - (time.perf_counter() - t_send)
            if rest > 0:
                time.sleep(rest)
        node.put("in/echo/ping", b"quit")
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        node.close()
    a_ = np.array(rows, dtype=float)
    r = a_[:-1, 0] * 1e3  # the last one has no following echo total
    wait = (a_[:-1, 1] + np.diff(a_[:, 2])) * 1e-6  # ms, own + echo's
    slow, waited = r > 1.0, wait >= CPU_WAIT_MS
    return {"p50": float(np.percentile(r, 50)), "p99": float(np.percentile(r, 99)),
            "max": float(r.max()), "samples": len(r), "size_bytes": size, "rate_hz": rate_hz,
            "slow": int(slow.sum()), "slow_with_cpu_wait": int((slow & waited).sum()),
            "p99_without_cpu_wait": float(np.percentile(r[~waited], 99)) if (~waited).any()
            else None, "cpu_wait_share": float(waited.mean())}


def inprocess_rtt(samples: int = 3000) -> dict:
    """The in-process bus's publish → receive cost for one message (ms), as a floor."""
    from opspace.cooperation.bus import ChannelModel, InProcessBus, ObjectMsg

    bus = InProcessBus(2, ChannelModel(1000, 0.0), 1, 5)
    m = ObjectMsg(0, 0, 0, 0.0, 1, np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(6), np.zeros(6),
                  tensions=np.zeros(1), moments=np.zeros(5))
    ts = []
    for i in range(samples):
        m.seq, m.step = i, i
        t0 = time.perf_counter()
        bus.endpoint(0).publish(m)
        bus.endpoint(1).receive(i + 1)
        ts.append((time.perf_counter() - t0) * 1e3)
    r = np.array(ts)
    return {"p50": float(np.percentile(r, 50)), "p99": float(np.percentile(r, 99)),
            "max": float(r.max()), "samples": len(r)}


def zenoh_rtt_realtime(samples: int) -> dict:
    """:func:`zenoh_rtt` in a child process whose two processes run under ``SCHED_FIFO``
    priority 1 (as a robot computer would run its controller): the same bus, without the waits
    for a CPU that other processes on the machine cause.  ``{"error": …}`` where not permitted."""
    r = subprocess.run([sys.executable, "-m", "opspace.bench.cooperation", "rtt-realtime",
                        str(samples)], capture_output=True, text=True, timeout=300)
    if r.returncode != 0:
        return {"error": (r.stderr.strip().splitlines() or ["failed"])[-1]}
    return json.loads(r.stdout.strip().splitlines()[-1])


def suite(quick: bool = False, zenoh: bool = True) -> dict:
    """All cooperation timings (module docstring) as a JSON-able dict."""
    # many short repeats (same calls in all): medians robust to a busy spell of the machine
    number, repeat = (80, 3) if quick else (100, 15)
    out = {"cycles": {str(n): cycle_suite(n, number, repeat) for n in (2, 3)},
           "targets": {"team_cycle_ratio_max": 3.0, "zenoh_rtt_p99_ms_max": 1.0}}
    samples = 500 if quick else 3000
    out["inprocess_rtt_ms"] = inprocess_rtt(samples)
    if zenoh:
        try:
            out["zenoh_rtt_ms"] = zenoh_rtt(samples)
        except Exception as e:  # noqa: BLE001 - zenoh missing or blocked: report, do not fail
            out["zenoh_rtt_ms"] = {"error": f"{type(e).__name__}: {e}"}
        out["zenoh_rtt_realtime_ms"] = zenoh_rtt_realtime(samples)
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "echo":
        return _echo_main(argv[1:])
    if argv and argv[0] == "rtt-realtime":  # inherited by the echo process
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
        print(json.dumps(zenoh_rtt(int(argv[1])) | {"scheduling": "SCHED_FIFO 1"}))
        return 0
    quick = "--quick" in argv
    res = suite(quick=quick)
    print("Cooperation: team control cycle vs the robots' own (µs of thread CPU, one process)")
    print(f"{'N':>3}{'Σ own':>8}{'central':>9}{'ratio':>7}{'dec 1kHz':>10}{'ratio':>7}"
          f"{'dec 100Hz':>11}{'ratio':>7}{'Λ⊕ reuse':>10}{'Λ⊕ recomp':>11}{'Σ pose':>8}")
    for n, c in res["cycles"].items():
        print(f"{n:>3}{c['own_cycle_us']:>8.0f}{c['centralized_cycle_us']:>9.0f}"
              f"{c['centralized_ratio']:>7.2f}{c['decentralized_cycle_us']:>10.0f}"
              f"{c['decentralized_ratio']:>7.2f}{c['decentralized_100hz_cycle_us']:>11.0f}"
              f"{c['decentralized_100hz_ratio']:>7.2f}{c['augmented_us']:>10.1f}"
              f"{c['augmented_direct_us']:>11.0f}{c['own_pose_cycle_us']:>8.0f}")
    ip = res["inprocess_rtt_ms"]
    print(f"In-process bus, one message: p50 {ip['p50']:.3f} ms, p99 {ip['p99']:.3f} ms, "
          f"max {ip['max']:.3f} ms")
    z = res.get("zenoh_rtt_ms", {})
    if "p50" in z:
        print(f"Zenoh round trip at {z['rate_hz']:g} Hz, {z['size_bytes']} B, two processes: "
              f"p50 {z['p50']:.3f} ms, p99 {z['p99']:.3f} ms, max {z['max']:.3f} ms")
        nw = z["p99_without_cpu_wait"]
        print(f"  {z['slow']} of {z['samples']} round trips > 1 ms, {z['slow_with_cpu_wait']} of "
              f"them with ≥ {CPU_WAIT_MS} ms of CPU wait (a process runnable, not running); "
              f"{100 * z['cpu_wait_share']:.1f} % of all had such a wait; p99 without them "
              + ("n/a" if nw is None else f"{nw:.3f} ms"))
    else:
        print(f"Zenoh round trip: {z}")
    zr = res.get("zenoh_rtt_realtime_ms", {})
    if "p50" in zr:
        print(f"  the same under SCHED_FIFO 1: p50 {zr['p50']:.3f} ms, p99 {zr['p99']:.3f} ms, "
              f"max {zr['max']:.3f} ms ({zr['slow']} > 1 ms)")
    elif zr:
        print(f"  under SCHED_FIFO: {zr}")
    if "--json" in argv:
        print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
