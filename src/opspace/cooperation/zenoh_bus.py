"""The bus over Zenoh: each robot's controller in its own process (eclipse-zenoh, peer mode).

Sessions are Zenoh *peers* with explicit ``tcp/127.0.0.1:<port>`` endpoints (one listening port
per process, a full mesh of connections), multicast and gossip scouting off — on one machine in
tests, one computer per robot in the field (give each its own address).

Key space under a run prefix ``P`` (each process subscribes to its own inbox only):

==============================  ==========================================================
``P/in/<k>/state``              plant → robot k: its joints, wrist sensor, gripper (lockstep)
``P/in/<k>/obj/<j>``            robot j → robot k: :class:`~opspace.cooperation.bus.ObjectMsg`
``P/in/plant/tau/<k>``          robot k → plant: torques + telemetry
``P/in/plant/stats/<k>``        robot k → plant: its bus counters at the end (JSON)
``P/alive/<name>``              liveliness tokens (``plant``, ``robot<k>``): the watchdog
==============================  ==========================================================

Lockstep simulation.  The plant sends every robot its state for step ``i`` and waits for all
torques of step ``i`` before stepping.  A robot, before computing step ``i``, waits until it holds
every message its live peers published up to step ``i − 1`` (their schedule is known: one per
bus period), then applies the same :class:`~opspace.cooperation.bus.ChannelModel` as the
in-process bus (loss, latency, jitter by hash of seed, sender, receiver, sequence number) — so a
multi-process run delivers the same messages at the same simulated steps and gives the same log
as the in-process run.  The transport's own latency is measured (monotonic clock, shared by the
processes of one machine) and reported.

Watchdog.  Every process holds a liveliness token; when a peer's token disappears (its process
died, its link broke) the others are woken and stop waiting for it, and their agents bring the
load to a controlled stop.  Malformed messages (wrong size, kind, sender, non-finite, …) are
counted and dropped.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from opspace.cooperation.bus import (
    KIND_TORQUE,
    SEQ_WINDOW,
    BusStats,
    ChannelModel,
    Endpoint,
    MalformedMessage,
    ObjectMsg,
    decode_object,
    decode_state,
    encode_object,
    encode_state,
    now_ns,
    pack_header,
    parse_header,
    parse_payload,
    seq_ahead,
)
from opspace.errors import ConfigError, OpspaceError

TELEMETRY = 13  # mode, x_d (3), quat_d (4), human force estimate (3), command age (s), grasp t
WAKE = b"wake"
READY_TIMEOUT = 90.0  # s: robot processes start (imports, models) within this
STEP_TIMEOUT = 20.0  # s of wall time without news from a live peer: it is considered gone
GAVE_UP = 1 << 40  # a live peer silent for STEP_TIMEOUT: no longer waited for


class BusError(OpspaceError):
    """The Zenoh bus could not be set up or a peer broke the protocol."""


def _zenoh():
    try:
        import zenoh
    except ImportError as e:  # pragma: no cover - dependency missing
        raise BusError("the Zenoh bus needs eclipse-zenoh (pip install eclipse-zenoh)") from e
    return zenoh


def free_ports(n: int) -> list[int]:
    """``n`` free TCP ports on 127.0.0.1 (bound then released)."""
    socks, ports = [], []
    for _ in range(n):
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        socks.append(s)
        ports.append(s.getsockname()[1])
    for s in socks:
        s.close()
    return ports


def zenoh_config(listen: str, connect: list[str], *, multicast: bool = False):
    """A peer-mode Zenoh config: listen on ``listen``, connect to ``connect`` (explicit
    endpoints, e.g. ``tcp/127.0.0.1:7447``), scouting off unless ``multicast``, the low-latency
    unicast transport."""
    zenoh = _zenoh()
    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("listen/endpoints", json.dumps([listen]))
    c.insert_json5("connect/endpoints", json.dumps(list(connect)))
    c.insert_json5("scouting/multicast/enabled", "true" if multicast else "false")
    c.insert_json5("scouting/gossip/enabled", "false")
    c.insert_json5("connect/retry",
                   '{"period_init_ms": 20, "period_max_ms": 200, "period_increase_factor": 1.5}')
    # the low-latency unicast transport (no batching, no per-priority queues; messages must fit
    # one batch, ours are < 4 kB): p50 round trip ~10–15 % lower than the default transport in
    # interleaved runs (benchmarks/bench_cooperation.py); every process of a team uses it
    c.insert_json5("transport/unicast/lowlatency", "true")
    c.insert_json5("transport/unicast/qos/enabled", "false")
    return c


class Node:
    """One process's Zenoh session: an inbox (one FIFO subscriber on ``P/in/<inbox>/**``),
    publishers, its liveliness token ``P/alive/<name>`` (:meth:`announce`) and the liveliness
    of the others.  A ticker wakes a blocked :meth:`pull` every ``tick`` s."""

    def __init__(self, prefix: str, name: str, listen: str, connect: list[str],
                 inbox: str | None = None, tick: float = 0.5):
        zenoh = _zenoh()
        self.zenoh, self.prefix, self.name = zenoh, prefix, name
        self.box = inbox or name
        self.session = zenoh.open(zenoh_config(listen, connect))
        self.inbox = self.session.declare_subscriber(f"{prefix}/in/{self.box}/**",
                                                     zenoh.handlers.FifoChannel(4096))
        self._pubs: dict[str, object] = {}
        self.alive: set[str] = set()
        self.gone: set[str] = set()
        self._lock = threading.Lock()
        self.token = None
        self._live_sub = self.session.liveliness().declare_subscriber(
            f"{prefix}/alive/*", self._on_liveliness, history=True)
        self._wake_pub = self.session.declare_publisher(f"{prefix}/in/{self.box}/wake")
        self._closed = threading.Event()
        self._ticker = threading.Thread(target=self._tick, args=(tick,), daemon=True)
        self._ticker.start()

    def announce(self) -> None:
        """Declare this process's liveliness token ``P/alive/<name>``."""
        if self.token is None:
            self.token = self.session.liveliness().declare_token(f"{self.prefix}/alive/{self.name}")

    def _tick(self, period: float) -> None:
        while not self._closed.wait(period):
            self.wake()

    def _on_liveliness(self, sample) -> None:
        who = str(sample.key_expr).rsplit("/", 1)[-1]
        with self._lock:
            if sample.kind == self.zenoh.SampleKind.PUT:
                self.alive.add(who)
            else:
                self.alive.discard(who)
                self.gone.add(who)
        self.wake()

    def wake(self) -> None:
        """Unblock a pending :meth:`pull` (liveliness changed)."""
        try:
            self._wake_pub.put(WAKE)
        except Exception:  # noqa: BLE001 - session closing
            pass

    def is_alive(self, who: str) -> bool:
        with self._lock:
            return who in self.alive and who not in self.gone

    def _publisher(self, key: str):
        pub = self._pubs.get(key)
        if pub is None:  # lockstep needs every message: block rather than drop on congestion
            z = self.zenoh
            pub = self._pubs[key] = self.session.declare_publisher(
                f"{self.prefix}/{key}", congestion_control=z.CongestionControl.BLOCK,
                reliability=z.Reliability.RELIABLE, priority=z.Priority.REAL_TIME,
                express=True)
        return pub

    def put(self, key: str, data: bytes) -> None:
        self._publisher(key).put(data)

    def wait_routes(self, keys: list[str], timeout: float = READY_TIMEOUT) -> None:
        """Block until every key has a matching subscriber (the route exists): a message put
        before that would be lost, and lockstep waits for every message."""
        pubs = [self._publisher(k) for k in keys]
        t0 = time.monotonic()
        while not all(p.matching_status.matching for p in pubs):
            if time.monotonic() - t0 > timeout:
                missing = [k for k, p in zip(keys, pubs, strict=False) if not p.matching_status.matching]
                raise BusError(f"{self.name}: no subscriber for {missing} after {timeout} s")
            time.sleep(0.005)

    def pull(self, block: bool = True):
        """The next inbox message as (key suffix after ``in/<name>/``, bytes, arrival ns), or
        None (non-blocking and empty)."""
        s = self.inbox.recv() if block else self.inbox.try_recv()
        if s is None:
            return None
        key = str(s.key_expr)
        base = f"{self.prefix}/in/{self.box}/"
        return key[len(base):] if key.startswith(base) else key, s.payload.to_bytes(), now_ns()

    def close(self) -> None:
        self._closed.set()
        try:
            if self.token is not None:
                self.token.undeclare()
        except Exception:  # noqa: BLE001
            pass
        try:
            self.session.close()
        except Exception:  # noqa: BLE001
            pass


class ZenohEndpoint(Endpoint):
    """A robot's :class:`~opspace.cooperation.bus.Endpoint` over Zenoh, in lockstep (module
    docstring).  ``other``: the process's handler for non-object inbox messages."""

    def __init__(self, node: Node, index: int, n_robots: int, n_members: int, n_moments: int,
                 channel: ChannelModel, other=None):
        super().__init__(index, n_robots, n_members, n_moments, channel)
        self.node, self.other = node, other
        self._pending: list[tuple[int, int, int, bytes]] = []  # (due, sender, seq, data)
        self._max_seq = {j: -1 for j in range(n_robots) if j != index}

    def publish(self, msg: ObjectMsg) -> None:
        data = encode_object(msg)
        for k in range(self.n_robots):
            if k != self.index:
                self.stats.sent += 1
                self.node.put(f"in/{k}/obj/{self.index}", data)

    def handle(self, key: str, data: bytes, arrival: int) -> None:
        """An inbox message: object messages are queued through the channel model."""
        if not key.startswith("obj/"):
            if self.other is not None:
                self.other(key, data, arrival)
            return
        try:  # validated in full before it may count as "received" (lockstep bookkeeping)
            m = decode_object(data, self.n_robots, self.n_members, self.n_moments)
            if m.sender == self.index:
                raise MalformedMessage("a message from this robot itself")
        except MalformedMessage:
            self.stats.malformed += 1
            return
        self.stats.add_latency((arrival - m.wall_ns) * 1e-6)
        top = self._max_seq[m.sender]  # (GAVE_UP: stays)
        if top != GAVE_UP and 0 < seq_ahead(m.seq, top) <= SEQ_WINDOW:  # not a forged jump
            self._max_seq[m.sender] = m.seq
        ch = self.channel
        if ch.dropped(m.sender, self.index, m.seq):
            self.stats.dropped += 1
            return
        self._pending.append((m.step + ch.delay_steps(m.sender, self.index, m.seq), m.sender,
                              m.seq, m))

    def _missing(self, step: int) -> list[int]:
        if step < 1:
            return []
        need = (step - 1) // self.channel.period_steps
        return [j for j, s in self._max_seq.items() if s < need and self.alive(j)]

    def receive(self, step: int) -> list[ObjectMsg]:
        t0 = time.monotonic()
        while True:
            while (item := self.node.pull(block=False)) is not None:
                self.handle(*item)
            missing = self._missing(step)
            if not missing:
                break
            item = self.node.pull(block=True)
            self.handle(*item)
            if os.environ.get("OPSPACE_ZENOH_DEBUG") and time.monotonic() - t0 > 2.0:
                print(f"robot {self.index} step {step} waiting for {missing}: max_seq "
                      f"{self._max_seq}", file=sys.stderr, flush=True)
            if time.monotonic() - t0 > STEP_TIMEOUT:
                for j in missing:  # silent but alive: give up on it (it will time out)
                    self._max_seq[j] = GAVE_UP
                break
        self._pending.sort(key=lambda it: it[:3])
        out, keep = [], []
        for item in self._pending:
            if item[0] > step:
                keep.append(item)
                continue
            m = self._accept(item[3], step)
            if m is not None:
                out.append(m)
        self._pending = keep
        return out

    def alive(self, peer: int) -> bool:
        return self.node.is_alive(f"robot{peer}")


# -- plant ↔ robot messages --------------------------------------------------------------------

def encode_tau(robot: int, step: int, tau, telemetry, mode: int) -> bytes:
    return pack_header(KIND_TORQUE, robot, mode & 0xFF, step & 0xFFFFFFFF, step, now_ns()) + \
        np.concatenate([tau, telemetry]).astype("<f8").tobytes()


def decode_tau(data: bytes, nv: int):
    kind, robot, flags, _, step, wall = parse_header(data)
    if kind != KIND_TORQUE:
        raise MalformedMessage(f"kind {kind} is not a torque message")
    a = parse_payload(data, nv + TELEMETRY)
    return robot, step, a[:nv], a[nv:], flags, wall


FLAG_END = 0x80  # in a state message: the run is over


# -- the robot process --------------------------------------------------------------------------

def request_realtime(priority: int = 1) -> str:
    """Ask for ``SCHED_FIFO`` ``priority`` for this thread and the threads it starts later (a
    robot computer's usual scheduling for its controller: on a shared machine the bus's tail
    latency comes from waits for a CPU, ``opspace bench --suite cooperation``).  Returns the
    scheduling obtained, for the run's metrics: ``"SCHED_FIFO 1"``, or ``"SCHED_OTHER (…)"``
    with the reason where it is not permitted or not available (no error: the run goes on)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as e:  # not Linux, or no CAP_SYS_NICE / RLIMIT_RTPRIO
        return f"SCHED_OTHER ({type(e).__name__}: {getattr(e, 'strerror', None) or e})"
    return f"SCHED_FIFO {priority}"


def robot_main(argv=None) -> int:
    """Entry point of one robot's controller process (``python -m opspace.cooperation.zenoh_bus
    robot --index k …``): a :class:`~opspace.cooperation.decentralized.RobotAgent` that sees only
    its state messages and the bus."""
    p = argparse.ArgumentParser(prog="opspace-robot")
    p.add_argument("--index", type=int, required=True)
    p.add_argument("--prefix", required=True)
    p.add_argument("--listen", required=True)
    p.add_argument("--connect", nargs="*", default=[])
    p.add_argument("--mission", required=True, help="mission JSON file")
    a = p.parse_args(argv)
    scheduling = request_realtime()  # first: Zenoh's threads inherit it
    from opspace import robots
    from opspace._math import quat_of
    from opspace.cooperation.decentralized import RobotAgent
    from opspace.cooperation.grasp import LoadShare
    from opspace.cooperation.mission import Mission

    mission = Mission.from_json(Path(a.mission).read_text())
    model = robots.stanford_platform()
    nv = model.nv
    share = LoadShare(mission.load, mission.grasp_points)
    node = Node(a.prefix, f"robot{a.index}", a.listen, a.connect, inbox=str(a.index))
    states: list = []

    def other(key, data, arrival):
        if key == "state":
            states.append(data)

    ep = ZenohEndpoint(node, a.index, mission.n_robots, share.n_members, share.n_moments,
                       mission.channel, other)
    agent = RobotAgent(a.index, mission, ep, model, mission.channel.dt)
    # ready once the controller is built and every route it sends on exists
    node.wait_routes([f"in/plant/tau/{a.index}"] +
                     [f"in/{j}/obj/{a.index}" for j in range(mission.n_robots) if j != a.index])
    node.announce()
    code = 0
    try:
        while True:
            while not states:
                item = node.pull(block=True)
                ep.handle(*item)
                if not states and not node.is_alive("plant") and "plant" in node.gone:
                    raise BusError("the plant is gone")
            data = states.pop(0)
            try:
                robot, step, t, q, v, f, tq, grasped, flags = decode_state(data, nv)
            except MalformedMessage:
                continue
            if flags & FLAG_END:
                break
            tau = agent.step(step, t, q, v, f, tq, grasped)
            c = agent.cmd
            tel = np.zeros(TELEMETRY)
            tel[0] = agent.mode
            tel[1:4], tel[4:8] = agent.x_d, quat_of(agent.R_d)
            if c is not None:
                tel[11] = t - (c.t - agent.playout)
            tel[8:11] = agent.admittance_force[:3]
            tel[12] = -1.0 if agent.t_grasp is None else agent.t_grasp
            node.put(f"in/plant/tau/{a.index}", encode_tau(a.index, step, tau, tel, agent.mode))
        s = ep.stats
        node.put(f"in/plant/stats/{a.index}", json.dumps({
            "sent": s.sent, "delivered": s.delivered, "dropped": s.dropped,
            "malformed": s.malformed, "out_of_order": s.out_of_order,
            "latencies_ms": s.latencies_ms, "fault": agent.fault, "t_fault": agent.t_fault,
            "scheduling": scheduling, "reflexes": agent.reflexes.metrics(),
        }, default=float).encode())
        time.sleep(0.05)
    except BusError:
        code = 3
    finally:
        node.close()
    return code


# -- the plant side ------------------------------------------------------------------------------

class ZenohTeam:
    """The plant's side of a multi-process decentralized team: spawns one robot process per
    platform, exchanges states and torques in lockstep, kills a process on request."""

    def __init__(self, mission, dt: float, variant, *, python: str | None = None):
        mission.channel, mission.sync = variant.channel, variant.sync
        self.mission, self.dt, self.variant = mission, float(dt), variant
        self.n = mission.n_robots
        self.prefix = f"opspace/{uuid.uuid4().hex[:12]}"
        ports = free_ports(self.n + 1)
        self.endpoints = [f"tcp/127.0.0.1:{p}" for p in ports]
        self.node = Node(self.prefix, "plant", self.endpoints[0], [])
        self.node.announce()
        self._tmp = tempfile.TemporaryDirectory(prefix="opspace-zenoh-")
        mfile = Path(self._tmp.name) / "mission.json"
        mfile.write_text(mission.to_json())
        self.procs: list[subprocess.Popen] = []
        env = dict(os.environ)
        env.setdefault("OMP_NUM_THREADS", "1")
        for k in range(self.n):
            cmd = [python or sys.executable, "-m", "opspace.cooperation.zenoh_bus", "robot",
                   "--index", str(k), "--prefix", self.prefix, "--listen",
                   self.endpoints[k + 1], "--mission", str(mfile), "--connect",
                   *self.endpoints[:k + 1]]
            debug = bool(os.environ.get("OPSPACE_ZENOH_DEBUG"))
            self.procs.append(subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                               stderr=None if debug else subprocess.PIPE))
        self.dead = [False] * self.n
        self.telemetry = np.zeros((self.n, TELEMETRY))
        self.telemetry[:, 1:4] = mission.object_pos
        self.telemetry[:, 4] = 1.0
        self.telemetry[:, 12] = -1.0
        self.robot_stats: dict[int, dict] = {}
        self.rtt_ms: list[float] = []  # plant → robot → plant per step (wall clock)
        self._wait_ready()

    def _wait_ready(self) -> None:
        t0 = time.monotonic()
        while not all(self.node.is_alive(f"robot{k}") for k in range(self.n)):
            for k, p in enumerate(self.procs):
                if p.poll() is not None:
                    err = p.stderr.read().decode(errors="replace")[-2000:] if p.stderr else ""
                    self.close()
                    raise BusError(f"robot process {k} exited ({p.returncode}) at start:\n{err}")
            if time.monotonic() - t0 > READY_TIMEOUT:
                self.close()
                raise BusError(f"robot processes not ready after {READY_TIMEOUT} s")
            time.sleep(0.02)
        self.node.wait_routes([f"in/{k}/state" for k in range(self.n)])

    def kill(self, k: int) -> None:
        """Kill robot k's process (SIGKILL): its liveliness token disappears."""
        if not self.dead[k]:
            self.procs[k].send_signal(signal.SIGKILL)
            self.procs[k].wait()
            self.dead[k] = True

    def inject(self, k: int, data: bytes) -> None:
        """Put raw bytes into robot k's object inbox as if from a peer (tests)."""
        self.node.put(f"in/{k}/obj/99", data)

    def step(self, i: int, t: float, obs) -> list:
        t_send = now_ns()
        for k, o in enumerate(obs):
            if not self.dead[k]:
                self.node.put(f"in/{k}/state", encode_state(k, i, t, o.q, o.v, o.ft_force,
                                                            o.ft_torque, o.grasped))
        taus: list = [None] * self.n
        waiting = {k for k in range(self.n) if not self.dead[k]}
        t0 = time.monotonic()
        while waiting:
            item = self.node.pull(block=True)
            key, data, _ = item
            if key.startswith("tau/"):
                try:
                    robot, step, tau, tel, mode, _ = decode_tau(data, 9)
                except MalformedMessage:
                    continue
                if step == i and robot in waiting:
                    taus[robot] = tau
                    self.telemetry[robot] = tel
                    waiting.discard(robot)
            elif key.startswith("stats/"):
                self.robot_stats[int(key.split("/")[1])] = json.loads(data)
            for k in list(waiting):
                if not self.node.is_alive(f"robot{k}") and (f"robot{k}" in self.node.gone
                                                            or self.procs[k].poll() is not None):
                    self.dead[k] = True
                    waiting.discard(k)
            if waiting and time.monotonic() - t0 > STEP_TIMEOUT:
                raise BusError(f"no torques from robots {sorted(waiting)} for {STEP_TIMEOUT} s")
        self.rtt_ms.append((now_ns() - t_send) * 1e-6)
        return taus

    # -- what the plant logs ----------------------------------------------------------------------
    def modes(self) -> np.ndarray:
        return self.telemetry[:, 0].copy()

    def cmd_age(self) -> float:
        ages = [self.telemetry[k, 11] for k in range(self.n) if k != self.mission.leader]
        return float(max(ages)) if ages else 0.0

    def grasp_time(self) -> float | None:
        tg = self.telemetry[self.mission.leader, 12]
        return None if tg < 0 else float(tg)

    def reference(self):
        from opspace._math import matrix_of

        tel = self.telemetry[self.mission.leader]
        return tel[1:4].copy(), matrix_of(tel[4:8])

    def human_estimate(self) -> np.ndarray:
        return np.concatenate([self.telemetry[self.mission.leader, 8:11], np.zeros(3)])

    def faults(self) -> list:
        return [(self.robot_stats.get(k, {}).get("fault", "process killed" if self.dead[k]
                                                 else None), None) for k in range(self.n)]

    def scheduling(self) -> list:
        """Per robot process, the scheduling it got (:func:`request_realtime`; None: no report)."""
        return [self.robot_stats.get(k, {}).get("scheduling") for k in range(self.n)]

    def reflexes(self) -> list:
        """Per robot process, what its reflexes did (``Reflexes.metrics``, reported when the
        process ends; None for a process killed before it could report)."""
        return [self.robot_stats.get(k, {}).get("reflexes") for k in range(self.n)]

    def stats(self) -> BusStats:
        s = BusStats()
        for d in self.robot_stats.values():
            s = s.merge(BusStats(d["sent"], d["delivered"], d["dropped"], d["malformed"],
                                 d["out_of_order"], list(d["latencies_ms"])))
        return s

    def close(self) -> None:
        """End the run: robots report their counters and exit."""
        live = [k for k in range(self.n) if not self.dead[k] and self.procs[k].poll() is None]
        for k in live:
            self.node.put(f"in/{k}/state", encode_state(k, 0, 0.0, np.zeros(9), np.zeros(9),
                                                        np.zeros(3), np.zeros(3), False,
                                                        FLAG_END))
        t0 = time.monotonic()
        while any(k not in self.robot_stats for k in live) and time.monotonic() - t0 < 10.0:
            item = self.node.pull(block=False)
            if item is None:
                time.sleep(0.005)
                continue
            key, data, _ = item
            if key.startswith("stats/"):
                self.robot_stats[int(key.split("/")[1])] = json.loads(data)
        for p in self.procs:
            try:
                p.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
            if p.stderr:
                p.stderr.close()
        self.node.close()
        self._tmp.cleanup()


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] != "robot":
        raise ConfigError("usage: python -m opspace.cooperation.zenoh_bus robot --index K …")
    return robot_main(argv[1:])


if __name__ == "__main__":
    sys.exit(main())
