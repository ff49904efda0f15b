"""The message bus between robots: messages, validation, a simulated channel, an in-process bus.

Between robots only object-level information passes (Khatib et al. 1996): one
:class:`ObjectMsg` per robot and bus period — the robot's estimate of the load (pose, twist), the
grasp wrench it measures with its own wrist sensor, its mode, and, from the leader, the
object-level command (desired load pose, twist, acceleration and internal forces).

Wire format (little endian): a 28-byte header ``magic "OPS1", version u8, kind u8, sender u8,
flags u8, seq u32, step u64, wall_ns i64`` then ``float64`` fields whose number is fixed by the
kind and the team size.  :func:`decode_object` validates everything — size, magic, version, kind,
sender, header step and wall clock within range, finite values, unit quaternions, plausible
magnitudes — and raises :class:`MalformedMessage`; endpoints count and drop such messages (a
controller never sees them), and deliver only messages in sequence (:class:`SequenceCheck`:
serial arithmetic on the wrapping u32 seq, a window, resynchronisation — a forged seq cannot
silence a peer) and sent before the step they arrive in.

:class:`ChannelModel` simulates a link deterministically from the seed: a publishing rate, a
latency with jitter, and message loss, decided per (sender, receiver, sequence number) by a hash —
so the in-process bus and the lockstep Zenoh bus (:mod:`opspace.cooperation.zenoh_bus`) deliver
exactly the same messages at the same simulated steps.

An :class:`Endpoint` is all a robot's controller sees of the bus: ``publish(msg)``,
``receive(step)`` (messages due by that step, validated, stale ones dropped), ``alive(peer)``
(liveliness), and ``stats``.
"""

from __future__ import annotations

import heapq
import struct
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from opspace._validate import number
from opspace.errors import ConfigError, OpspaceError

MAGIC = b"OPS1"
VERSION = 1
HEADER = struct.Struct("<4sBBBBIQq")
MAX_MESSAGE_BYTES = 4096

KIND_OBJECT = 1
KIND_STATE = 10  # plant → robot process
KIND_TORQUE = 11  # robot process → plant

#: Robot modes carried by messages.
MODE_APPROACH, MODE_CARRY, MODE_STOPPING, MODE_STOPPED = 0, 1, 2, 3

FLAG_COMMAND = 1  # the message carries the leader's object-level command

# -- the limits of a valid object message (the one place they are defined) ---------------------
#: Plausible magnitudes (SI): positions (m), velocities (m/s, rad/s), accelerations (m/s²,
#: rad/s²), jerks (m/s³, rad/s³), wrenches and internal forces (N, N·m).
MAX_POSITION, MAX_VELOCITY, MAX_ACCEL, MAX_WRENCH = 1e3, 1e2, 1e4, 1e5
MAX_JERK = 1e2 * MAX_ACCEL
MAX_QUAT_COMPONENT = 2.0  # a quaternion's component (before the unit test below)
MAX_TIME = 1e7  # s: time stamps t, t_exec in [0, MAX_TIME)
MAX_STEP = 2**40  # header step in [0, MAX_STEP] (35 years at 1 kHz)
MAX_WALL_NS = 10**18  # header wall clock (ns of the monotonic clock) in [0, MAX_WALL_NS] (31 years)
#: sequence numbers (u32, wrapping): a message is in sequence when it is at most SEQ_WINDOW ahead
#: of the sender's last accepted one (a burst of losses); SEQ_RESYNC consecutive messages that are
#: in sequence among themselves but not with the last accepted one resynchronise (so one forged
#: seq — far ahead, or a little ahead — holds back at most SEQ_RESYNC − 1 genuine messages)
SEQ_WINDOW, SEQ_RESYNC = 64, 3
QUAT_TOLERANCE = 1e-3  # a unit quaternion: ||q|² − 1| ≤ QUAT_TOLERANCE
MODES = (MODE_APPROACH, MODE_CARRY, MODE_STOPPING, MODE_STOPPED)


class MalformedMessage(OpspaceError, ValueError):
    """A message failed validation (size, header, shape, non-finite or implausible values)."""


def now_ns() -> int:
    """System-wide monotonic clock (ns): comparable between processes on one machine."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


# payload layout of an object message (float64, little endian): the scalars t, mode, t_exec,
# then (field, size, plausible magnitude); the leader's command starts at x_d; the tensions and
# internal moments (bounded by MAX_WRENCH in a command) follow
_LAYOUT = (("x", 3, MAX_POSITION), ("quat", 4, MAX_QUAT_COMPONENT), ("twist", 6, MAX_VELOCITY),
           ("wrench", 6, MAX_WRENCH), ("disturbance", 6, MAX_WRENCH), ("x_d", 3, MAX_POSITION),
           ("quat_d", 4, MAX_QUAT_COMPONENT), ("v_d", 6, MAX_VELOCITY), ("a_d", 6, MAX_ACCEL),
           ("j_d", 6, MAX_JERK))
_SLICES = {}
_o = 3  # t, mode, t_exec
for _name, _size, _ in _LAYOUT:
    _SLICES[_name] = slice(_o, _o + _size)
    _o += _size
_FIXED = _o  # tensions, then internal moments, follow
COMMAND_AT = _SLICES["x_d"].start  # where the leader's command starts in a payload
del _o, _name, _size


def _scalar(i: int, cast, doc: str) -> property:
    def get(self):
        return cast(self.payload[i])

    def set_(self, value) -> None:
        self.payload[i] = value

    return property(get, set_, doc=doc)


def _field(name: str, doc: str) -> property:
    s = _SLICES[name]

    def get(self) -> np.ndarray:
        return self.payload[s]

    def set_(self, value) -> None:
        self.payload[s] = value

    return property(get, set_, doc=doc)


class ObjectMsg:
    """Object-level information one robot shares with the team (all world axes, SI).

    ``x``, ``quat`` [w x y z], ``twist`` [v; ω]: the sender's estimate of the load at its centre
    of mass; ``wrench`` [f; m]: the grasp wrench it applies to the load (its wrist sensor), moment
    about its grasp point; ``disturbance``: that wrench minus the one it commands (what it feels
    beyond its share); ``mode``: MODE_*.  With ``command``: the leader's object-level command,
    to be executed at ``t_exec`` (s) by every robot: desired load pose ``x_d``, ``quat_d``, twist
    ``v_d``, acceleration ``a_d``, jerk ``j_d``, and the internal-force loop's correction:
    tensions ``tensions`` (N) and internal moments ``moments`` (N·m, load axes).

    Every float lives in one flat ``payload`` (float64, the wire order: ``t, mode, t_exec``, the
    fields above, tensions, moments): the fields are views of it, assigning one fills its slice
    (a sender refills one message in place), encoding is one copy of it, and a decoded message's
    payload is a read-only copy of the values received (:func:`decode_object`).
    """

    __slots__ = ("sender", "seq", "step", "command", "wall_ns", "payload", "n_members")

    def __init__(self, sender: int, seq: int, step: int, t: float, mode: int, x, quat, twist,
                 wrench, disturbance=None, command: bool = False, x_d=None, quat_d=None,
                 v_d=None, a_d=None, j_d=None, tensions=(), moments=(), t_exec: float = 0.0,
                 wall_ns: int = 0):
        tensions, moments = np.ravel(tensions), np.ravel(moments)
        self.sender, self.seq, self.step = int(sender), int(seq), int(step)
        self.command, self.wall_ns = bool(command), int(wall_ns)
        self.n_members = tensions.size
        p = self.payload = np.zeros(_FIXED + tensions.size + moments.size, dtype="<f8")
        p[0], p[1], p[2] = t, mode, t_exec
        p[_SLICES["quat_d"].start] = 1.0
        for name, value in (("x", x), ("quat", quat), ("twist", twist), ("wrench", wrench),
                            ("disturbance", disturbance), ("x_d", x_d), ("quat_d", quat_d),
                            ("v_d", v_d), ("a_d", a_d), ("j_d", j_d)):
            if value is not None:
                p[_SLICES[name]] = value
        p[_FIXED:_FIXED + tensions.size] = tensions
        p[_FIXED + tensions.size:] = moments

    @classmethod
    def of_payload(cls, sender: int, seq: int, step: int, command: bool, wall_ns: int,
                   payload: np.ndarray, n_members: int) -> ObjectMsg:
        """A message around an already validated ``payload`` (no copy, no checks)."""
        m = cls.__new__(cls)
        m.sender, m.seq, m.step, m.command, m.wall_ns = sender, seq, step, command, wall_ns
        m.payload, m.n_members = payload, n_members
        return m

    t = _scalar(0, float, "time stamp (s)")
    mode = _scalar(1, int, "MODE_*")
    t_exec = _scalar(2, float, "execution time of the command (s)")
    x = _field("x", "load position (3,) m")
    quat = _field("quat", "load orientation (4,) [w x y z]")
    twist = _field("twist", "load twist (6,) [v; ω]")
    wrench = _field("wrench", "grasp wrench (6,) [f; m about the grasp]")
    disturbance = _field("disturbance", "measured − commanded grasp wrench (6,)")
    x_d = _field("x_d", "commanded load position (3,) m")
    quat_d = _field("quat_d", "commanded orientation (4,)")
    v_d = _field("v_d", "commanded twist (6,)")
    a_d = _field("a_d", "commanded acceleration (6,)")
    j_d = _field("j_d", "commanded jerk (6,)")

    def command_fields(self) -> tuple:
        """``(t_exec, x_d, quat_d, v_d, a_d, j_d, tensions, moments)`` in one call (views)."""
        p, nt = self.payload, _FIXED + self.n_members
        return (float(p[2]), p[_SLICES["x_d"]], p[_SLICES["quat_d"]], p[_SLICES["v_d"]],
                p[_SLICES["a_d"]], p[_SLICES["j_d"]], p[_FIXED:nt], p[nt:])

    @property
    def tensions(self) -> np.ndarray:
        return self.payload[_FIXED:_FIXED + self.n_members]

    @tensions.setter
    def tensions(self, value) -> None:
        self.payload[_FIXED:_FIXED + self.n_members] = value

    @property
    def moments(self) -> np.ndarray:
        return self.payload[_FIXED + self.n_members:]

    @moments.setter
    def moments(self, value) -> None:
        self.payload[_FIXED + self.n_members:] = value


def object_fields(n_members: int, n_moments: int) -> int:
    return _FIXED + n_members + n_moments


def pack_header(kind: int, sender: int, flags: int, seq: int, step: int, wall_ns: int) -> bytes:
    """The :data:`HEADER` bytes of a message (``seq`` modulo 2³²); :func:`parse_header` reads it."""
    return HEADER.pack(MAGIC, VERSION, kind, sender, flags, seq & 0xFFFFFFFF, step, wall_ns)


def encode_object(m: ObjectMsg) -> bytes:
    """Wire bytes of ``m``: the :data:`HEADER` (``seq`` modulo 2³², ``wall_ns`` now unless set),
    then its payload as it is (float64, little endian)."""
    flags, wall_ns = FLAG_COMMAND if m.command else 0, m.wall_ns or now_ns()
    return pack_header(KIND_OBJECT, m.sender, flags, m.seq, m.step, wall_ns) + m.payload.tobytes()


def parse_header(data: bytes) -> tuple[int, int, int, int, int, int]:
    """(kind, sender, flags, seq, step, wall_ns) of a raw message; MalformedMessage if broken."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise MalformedMessage(f"message must be bytes, got {type(data).__name__}")
    if len(data) < HEADER.size:
        raise MalformedMessage(f"message of {len(data)} bytes is shorter than its header")
    if len(data) > MAX_MESSAGE_BYTES:
        raise MalformedMessage(f"message of {len(data)} bytes exceeds {MAX_MESSAGE_BYTES}")
    magic, version, kind, sender, flags, seq, step, wall_ns = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise MalformedMessage(f"bad magic {magic!r}")
    if version != VERSION:
        raise MalformedMessage(f"unsupported version {version}")
    if step > MAX_STEP:
        raise MalformedMessage(f"implausible header step {step} (> {MAX_STEP})")
    if not 0 <= wall_ns <= MAX_WALL_NS:
        raise MalformedMessage(f"implausible header wall clock {wall_ns} ns")
    return kind, sender, flags, seq, step, wall_ns


def parse_payload(data: bytes, n: int) -> np.ndarray:
    """The ``n`` float64 values after the header of ``data`` (a copy); MalformedMessage if the
    size is not ``n`` values or one is not finite."""
    if len(data) != HEADER.size + 8 * n:
        raise MalformedMessage(f"payload of {len(data) - HEADER.size} bytes, expected {8 * n}")
    a = np.frombuffer(data, dtype="<f8", offset=HEADER.size).astype(np.float64)
    if not np.all(np.isfinite(a)):
        raise MalformedMessage("payload has non-finite values")
    return a


@lru_cache(maxsize=16)
def object_bounds(n_members: int, n_moments: int, command: bool) -> np.ndarray:
    """Per-value plausible magnitude of an object message's payload (read-only), from
    :data:`_LAYOUT`: the command's fields and the internal forces are bounded only when the
    message carries a command; elsewhere (the scalars, which have tests of their own, and an
    unused command) the largest finite float, so that the one test ``|a| ≤ bound`` also
    rejects NaN and ±∞ everywhere."""
    b = np.full(object_fields(n_members, n_moments), np.finfo(np.float64).max)
    for name, _, bound in _LAYOUT:
        if command or _SLICES[name].start < COMMAND_AT:
            b[_SLICES[name]] = bound
    if command:
        b[_FIXED:] = MAX_WRENCH
    b.flags.writeable = False
    return b


def _check_unit_quaternion(q: np.ndarray, name: str) -> None:
    w, x, y, z = q.tolist()
    qq = w * w + x * x + y * y + z * z
    if abs(qq - 1.0) > QUAT_TOLERANCE:
        raise MalformedMessage(f"{name} is not a unit quaternion (|q|² = {qq:.4g})")


def check_object_payload(a: np.ndarray, bounds: np.ndarray, command: bool) -> None:
    """The test of an object message's payload ``a``; MalformedMessage with the reason.

    Every value finite and within its field's plausible magnitude, ``|a_i| ≤ bounds_i``
    (:func:`object_bounds`); a known mode (:data:`MODES`); time stamps ``t``, ``t_exec`` in
    ``[0, MAX_TIME)`` s; unit quaternions, ``||q|² − 1| ≤ QUAT_TOLERANCE`` (``quat``, and
    ``quat_d`` with a command; not renormalised here: :func:`opspace._math.matrix_of`
    normalises)."""
    if not (np.abs(a) <= bounds).all():  # NaN compares False
        if not np.isfinite(a).all():
            raise MalformedMessage("payload has non-finite values")
        raise MalformedMessage("a field is out of its plausible range")
    t, mode, t_exec = a[:3].tolist()
    if mode not in MODES:
        raise MalformedMessage(f"unknown mode {mode}")
    if not (0.0 <= t < MAX_TIME and 0.0 <= t_exec < MAX_TIME):
        raise MalformedMessage(f"implausible time stamp {t} / {t_exec}")
    _check_unit_quaternion(a[_SLICES["quat"]], "quat")
    if command:
        _check_unit_quaternion(a[_SLICES["quat_d"]], "quat_d")


def decode_object(data: bytes, n_robots: int, n_members: int, n_moments: int) -> ObjectMsg:
    """Validated :class:`ObjectMsg` from bytes (team of ``n_robots``, virtual linkage of
    ``n_members`` members and ``n_moments`` internal moments); MalformedMessage else.

    Checks: size, header (:func:`parse_header`), kind, sender, then the payload
    (:func:`check_object_payload`).  The message's payload is a read-only copy of the values
    received (aligned, and unaffected by what later happens to ``data``)."""
    kind, sender, flags, seq, step, wall_ns = parse_header(data)
    if kind != KIND_OBJECT:
        raise MalformedMessage(f"kind {kind} is not an object message")
    if sender >= n_robots:
        raise MalformedMessage(f"sender {sender} not in a team of {n_robots}")
    n = object_fields(n_members, n_moments)
    if len(data) != HEADER.size + 8 * n:
        raise MalformedMessage(f"payload of {len(data) - HEADER.size} bytes, expected {8 * n}")
    a = np.frombuffer(data, dtype="<f8", offset=HEADER.size).copy()
    a.flags.writeable = False
    command = bool(flags & FLAG_COMMAND)
    check_object_payload(a, object_bounds(n_members, n_moments, command), command)
    return ObjectMsg.of_payload(sender, seq, step, command, wall_ns, a, n_members)


# -- plant ↔ robot process (lockstep simulation over Zenoh) --------------------------------------

def encode_state(robot: int, step: int, t: float, q, v, ft_force, ft_torque, grasped: bool,
                 alive_mask: int = 0) -> bytes:
    payload = np.concatenate([[t, float(grasped)], q, v, ft_force, ft_torque]).astype("<f8")
    return pack_header(KIND_STATE, robot, alive_mask & 0xFF, step & 0xFFFFFFFF, step, now_ns()) \
        + payload.tobytes()


def decode_state(data: bytes, nv: int):
    """(robot, step, t, q, v, ft_force, ft_torque, grasped, flags) from a plant state message."""
    kind, robot, flags, _, step, _ = parse_header(data)
    if kind != KIND_STATE:
        raise MalformedMessage(f"kind {kind} is not a plant state message")
    a = parse_payload(data, 2 + 2 * nv + 6)
    return (robot, step, float(a[0]), a[2:2 + nv], a[2 + nv:2 + 2 * nv],
            a[2 + 2 * nv:5 + 2 * nv], a[5 + 2 * nv:8 + 2 * nv], bool(a[1] > 0.5), flags)


# -- the simulated channel ------------------------------------------------------------------------

_MASK = (1 << 64) - 1


def _splitmix(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _MASK
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _MASK
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _MASK
    return x ^ (x >> 31)


def uniform(seed: int, *keys: int) -> float:
    """A deterministic uniform number in [0, 1) from ``seed`` and integer keys."""
    h = _splitmix(seed & _MASK)
    for k in keys:
        h = _splitmix(h ^ (k & _MASK))
    return (h >> 11) * (1.0 / (1 << 53))


@dataclass(frozen=True)
class ChannelModel:
    """A simulated link between robots: ``rate_hz`` (messages per second each robot publishes),
    ``latency`` (s), uniform ``jitter`` in [0, jitter] s added, independent ``loss`` probability.

    A message sent at step ``s`` is delivered at ``s + max(1, round((latency + jitter·u)/dt))``:
    never in the step it was sent (the receiver computed its torques already).
    """

    rate_hz: float = 100.0
    latency: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0
    seed: int = 0
    dt: float = 0.001

    def __post_init__(self):
        number(self.dt, "bus dt", 0.0, 1.0, lo_open=True)
        number(self.seed, "bus seed", 0, 2**64 - 1, integer=True)
        if not (np.isfinite(self.rate_hz) and 0 < self.rate_hz <= 1.0 / self.dt + 1e-9):
            raise ConfigError(f"bus rate must be in (0, {1 / self.dt:g}] Hz, got {self.rate_hz}")
        for name in ("latency", "jitter"):
            v = getattr(self, name)
            if not (np.isfinite(v) and 0 <= v <= 10.0):
                raise ConfigError(f"bus {name} must be in [0, 10] s, got {v}")
        if not (0.0 <= self.loss < 1.0):
            raise ConfigError(f"bus loss must be in [0, 1), got {self.loss}")

    @cached_property
    def period_steps(self) -> int:
        """Steps between two messages of one robot."""
        return max(1, int(round(1.0 / (self.rate_hz * self.dt))))

    def publishes(self, step: int) -> bool:
        return step % self.period_steps == 0

    def dropped(self, sender: int, receiver: int, seq: int) -> bool:
        return self.loss > 0 and uniform(self.seed, 1, sender, receiver, seq) < self.loss

    @cached_property
    def fixed_delay_steps(self) -> int | None:
        """:meth:`delay_steps` of every message when there is no jitter (None with jitter)."""
        return None if self.jitter > 0 else max(1, int(round(self.latency / self.dt)))

    def delay_steps(self, sender: int, receiver: int, seq: int) -> int:
        d = self.latency
        if self.jitter > 0:
            d += self.jitter * uniform(self.seed, 2, sender, receiver, seq)
        return max(1, int(round(d / self.dt)))

    def to_dict(self) -> dict:
        return {"rate_hz": self.rate_hz, "latency": self.latency, "jitter": self.jitter,
                "loss": self.loss, "seed": self.seed, "dt": self.dt}


def seq_ahead(seq: int, last: int) -> int:
    """How far the u32 sequence number ``seq`` is ahead of ``last`` modulo 2³² (RFC 1982 serial
    arithmetic): in [−2³¹, 2³¹); 1 for the next message, also across the wrap 2³² − 1 → 0."""
    return ((seq - last + 0x80000000) & 0xFFFFFFFF) - 0x80000000


class SequenceCheck:
    """Which messages of each sender are new (see :data:`SEQ_WINDOW`): the first message of a
    sender is; then one ``0 < seq − last ≤ SEQ_WINDOW`` ahead (modulo 2³²) of the last accepted;
    any other (a duplicate, an older one, a jump) is not — unless it completes a run of
    SEQ_RESYNC rejected messages each ``0 < ahead ≤ SEQ_WINDOW`` of the one before it: then the
    sender restarted or a forged message had moved ``last``, and the run's last one is accepted."""

    def __init__(self):
        self.last: dict[int, int] = {}  # sender → last accepted seq
        self._run: dict[int, tuple[int, int]] = {}  # sender → (seq, length) of rejected ones

    def accept(self, sender: int, seq: int) -> bool:
        last = self.last.get(sender)
        if last is None or 0 < seq_ahead(seq, last) <= SEQ_WINDOW:
            self.last[sender] = seq
            self._run.pop(sender, None)
            return True
        prev, n = self._run.get(sender, (None, 0))
        n = n + 1 if prev is not None and 0 < seq_ahead(seq, prev) <= SEQ_WINDOW else 1
        if n >= SEQ_RESYNC:
            self.last[sender] = seq
            self._run.pop(sender, None)
            return True
        self._run[sender] = (seq, n)
        return False


#: latencies an endpoint keeps at most (BusStats.add_latency; 1 MB, float64): all of them for 2 min
#: of a 1 kHz peer, 55 min of a 20 Hz one
MAX_LATENCY_SAMPLES = 1 << 17


class BusStats:
    """Counters of one endpoint (messages it sent / that reached it) and the transport latencies
    (ms) of the delivered messages it keeps (:meth:`add_latency`; ``latencies_ms``, a list).

    The kept latencies live in one float64 buffer of :data:`MAX_LATENCY_SAMPLES`, allocated and
    written whole at the first: the endpoint's memory does not grow with the run (a list of
    Python floats grew ~40 B a delivered message until the bound: 0.1 MB a simulated minute of
    a 20 Hz pair, for 55 minutes)."""

    def __init__(self, sent: int = 0, delivered: int = 0, dropped: int = 0, malformed: int = 0,
                 out_of_order: int = 0, latencies_ms=()):
        self.sent = sent  # messages published (one per receiver)
        self.delivered = delivered
        self.dropped = dropped  # lost on the simulated channel
        self.malformed = malformed  # failed validation
        self.out_of_order = out_of_order  # not in sequence (stale, duplicate or a jump)
        #: every ``latency_stride``-th delivered message's latency is kept (add_latency)
        self.latency_stride = 1
        self._latency_count = 0
        self._kept = np.array(latencies_ms, dtype=float) if len(latencies_ms) else None
        self._n = 0 if self._kept is None else self._kept.size  # kept so far: _kept[:_n]

    @property
    def latencies_ms(self) -> list:
        """The kept latencies (ms), in delivery order (a new list)."""
        return [] if self._kept is None else self._kept[:self._n].tolist()

    def add_latency(self, ms: float) -> None:
        """Keep a delivered message's latency (ms) — bounded memory for runs of any length: at
        :data:`MAX_LATENCY_SAMPLES` kept, every other one is dropped and from then on only every
        ``latency_stride``-th (doubled) is kept — an evenly spaced, deterministic sample of the
        run's latencies (``values[::latency_stride]``; all of them up to that many)."""
        k = self._latency_count  # (0-based: kept are the messages k = 0, stride, 2 stride, …)
        self._latency_count = k + 1
        if k % self.latency_stride:
            return
        kept, n = self._kept, self._n
        if kept is None or n == kept.size:  # the first (or a merged record's): room for the bound
            kept = self._kept = np.concatenate((kept[:n] if n else np.empty(0),
                                                np.full(MAX_LATENCY_SAMPLES, np.nan)))
        kept[n] = ms
        n += 1
        if n >= MAX_LATENCY_SAMPLES:
            h = (n + 1) // 2
            kept[:h] = kept[:n:2]  # (numpy copies an overlapping source first)
            n = h
            self.latency_stride *= 2
        self._n = n

    def merge(self, other: BusStats) -> BusStats:
        return BusStats(self.sent + other.sent, self.delivered + other.delivered,
                        self.dropped + other.dropped, self.malformed + other.malformed,
                        self.out_of_order + other.out_of_order,
                        self.latencies_ms + other.latencies_ms)

    def __repr__(self) -> str:
        return (f"BusStats(sent={self.sent}, delivered={self.delivered}, dropped={self.dropped}, "
                f"malformed={self.malformed}, out_of_order={self.out_of_order}, "
                f"latencies kept={self._n}, stride={self.latency_stride})")


class Endpoint(ABC):
    """One robot's access to the bus."""

    def __init__(self, index: int, n_robots: int, n_members: int, n_moments: int,
                 channel: ChannelModel):
        self.index, self.n_robots = int(index), int(n_robots)
        self.n_members, self.n_moments = int(n_members), int(n_moments)
        self.channel = channel
        self.stats = BusStats()
        self.sequence = SequenceCheck()  # which messages are new, per sender

    @abstractmethod
    def publish(self, msg: ObjectMsg) -> None:
        """Send ``msg`` to every other robot."""

    @abstractmethod
    def receive(self, step: int) -> list[ObjectMsg]:
        """Messages due by ``step``, validated, in (step, sender, seq) order; stale ones dropped."""

    @abstractmethod
    def alive(self, peer: int) -> bool:
        """Liveliness of ``peer`` (False once its token has disappeared)."""

    def close(self) -> None:  # noqa: B027 - optional
        pass

    def _accept(self, data, now: int) -> ObjectMsg | None:
        """Validate one raw message (bytes, or an already decoded :class:`ObjectMsg`) delivered
        at step ``now``; count and drop it if malformed, from this robot itself, sent at ``now``
        or later (a message is never delivered in the step it was sent), or not in sequence."""
        if isinstance(data, ObjectMsg):
            m = data
        else:
            try:
                m = decode_object(data, self.n_robots, self.n_members, self.n_moments)
            except MalformedMessage:
                self.stats.malformed += 1
                return None
        if m.sender == self.index or m.step >= now:
            self.stats.malformed += 1
            return None
        if not self.sequence.accept(m.sender, m.seq):
            self.stats.out_of_order += 1
            return None
        self.stats.delivered += 1
        return m


class InProcessBus:
    """All robots in one process; delivery simulated by ``channel`` (deterministic from its seed).

    ``endpoint(k)`` gives robot k's :class:`Endpoint`.  ``kill(k)`` removes robot k's liveliness
    token (as when its process dies); ``inject(k, raw_bytes, step)`` delivers raw bytes to robot
    k at ``step`` (tests: malformed and out-of-order messages).
    """

    def __init__(self, n_robots: int, channel: ChannelModel, n_members: int = 1,
                 n_moments: int = 5):
        self.n, self.channel = int(n_robots), channel
        self.n_members, self.n_moments = int(n_members), int(n_moments)
        self._queues: list[list] = [[] for _ in range(self.n)]
        self._counter = 0
        self._alive = [True] * self.n
        self.endpoints = [_InProcessEndpoint(self, k) for k in range(self.n)]

    def endpoint(self, k: int) -> Endpoint:
        return self.endpoints[k]

    def kill(self, k: int) -> None:
        self._alive[k] = False

    def is_alive(self, k: int) -> bool:
        """Whether robot k's liveliness token is there (not :meth:`kill`-ed)."""
        return self._alive[k]

    def inject(self, k: int, data: bytes, step: int) -> None:
        self.deliver(k, step, 255, data)

    def deliver(self, k: int, due: int, sender: int, data: bytes) -> None:
        """Queue raw ``data`` from ``sender`` for robot k, to be received at step ``due``."""
        self._counter += 1
        heapq.heappush(self._queues[k], (due, sender, self._counter, data))

    def take(self, k: int, step: int) -> list[bytes]:
        """The raw messages queued for robot k that are due by ``step``, in delivery order."""
        q, out = self._queues[k], []
        while q and q[0][0] <= step:
            out.append(heapq.heappop(q)[3])
        return out

    def stats(self) -> BusStats:
        s = BusStats()
        for e in self.endpoints:
            s = s.merge(e.stats)
        return s


class _InProcessEndpoint(Endpoint):
    def __init__(self, bus: InProcessBus, index: int):
        super().__init__(index, bus.n, bus.n_members, bus.n_moments, bus.channel)
        self.bus = bus
        self._receivers = [k for k in range(bus.n) if k != index]

    def publish(self, msg: ObjectMsg) -> None:
        bus, i = self.bus, self.index
        if not bus.is_alive(i):
            return
        data = encode_object(msg)
        ch, stats, seq = self.channel, self.stats, msg.seq
        lossy, delay = ch.loss > 0, ch.fixed_delay_steps  # (the draws only where they matter)
        stats.sent += len(self._receivers)
        for k in self._receivers:
            if lossy and ch.dropped(i, k, seq):
                stats.dropped += 1
                continue
            d = delay or ch.delay_steps(i, k, seq)
            bus.deliver(k, msg.step + d, i, data)
            bus.endpoints[k].stats.add_latency(d * ch.dt * 1e3)

    def receive(self, step: int) -> list[ObjectMsg]:
        out = []
        for data in self.bus.take(self.index, step):
            m = self._accept(data, step)
            if m is not None:
                out.append(m)
        return out

    def alive(self, peer: int) -> bool:
        return self.bus.is_alive(peer)
