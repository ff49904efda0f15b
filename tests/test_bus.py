"""The bus between robots: wire format and validation, the simulated channel, the in-process bus,
and the Zenoh bus with real robot processes on loopback."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from opspace.cooperation.bus import (
    HEADER,
    MAX_MESSAGE_BYTES,
    MAX_STEP,
    MAX_WALL_NS,
    SEQ_RESYNC,
    SEQ_WINDOW,
    ChannelModel,
    InProcessBus,
    MalformedMessage,
    ObjectMsg,
    SequenceCheck,
    decode_object,
    encode_object,
    seq_ahead,
    uniform,
)
from opspace.errors import ConfigError

N_MEMBERS, N_MOMENTS = 1, 5


def _msg(sender=0, seq=0, step=0, **kw):
    base = dict(sender=sender, seq=seq, step=step, t=step * 0.001, mode=1,
                x=np.array([0.1, 0.2, 1.2]), quat=np.array([1.0, 0, 0, 0]), twist=np.zeros(6),
                wrench=np.array([1.0, 2, 3, 0, 0, 0]), tensions=np.zeros(N_MEMBERS),
                moments=np.zeros(N_MOMENTS))
    base.update(kw)
    return ObjectMsg(**base)


def test_roundtrip_is_exact():
    m = _msg(sender=1, seq=7, step=42, command=True, x_d=np.array([1.0, 2, 3]),
             v_d=np.arange(6.0), a_d=np.ones(6) * 0.5, j_d=-np.ones(6), t_exec=0.05,
             tensions=np.array([-30.0]), moments=np.arange(5.0), disturbance=np.ones(6))
    d = decode_object(encode_object(m), 2, N_MEMBERS, N_MOMENTS)
    assert (d.sender, d.seq, d.step, d.command) == (1, 7, 42, True)
    for f in ("x", "twist", "wrench", "x_d", "v_d", "a_d", "j_d", "tensions", "moments",
              "disturbance"):
        np.testing.assert_array_equal(getattr(d, f), getattr(m, f))
    assert d.t_exec == 0.05


def test_message_is_one_payload_and_decodes_to_a_read_only_copy():
    """A message's fields are slices of its one payload (assigning a field fills it, in wire
    order); a decoded message re-encodes to the very same bytes; its fields are read-only
    views of one copy of the values received (a receiver cannot alter what it got, nor does a
    buffer reused for the next message)."""
    m = _msg(sender=1, seq=3, step=9, command=True, t_exec=0.02, wall_ns=12345,
             tensions=np.array([-30.0]), moments=np.arange(5.0))
    m.twist = np.arange(6.0)
    m.mode = 2
    assert m.payload[1] == 2.0 and m.mode == 2
    np.testing.assert_array_equal(m.payload[10:16], np.arange(6.0))  # after t, mode, t_exec, x, quat
    np.testing.assert_array_equal(m.payload[-5:], np.arange(5.0))
    data = encode_object(m)
    assert len(data) == HEADER.size + 8 * m.payload.size
    d = decode_object(data, 2, N_MEMBERS, N_MOMENTS)
    assert encode_object(d) == data and d.wall_ns == 12345 and d.mode == 2
    assert np.shares_memory(d.twist, d.payload) and d.payload.flags.aligned
    buf = bytearray(data)
    d = decode_object(buf, 2, N_MEMBERS, N_MOMENTS)
    buf[HEADER.size + 8 * 10:] = bytes(len(buf) - HEADER.size - 8 * 10)
    np.testing.assert_array_equal(d.twist, np.arange(6.0))
    for a, b in zip(d.command_fields(), (d.t_exec, d.x_d, d.quat_d, d.v_d, d.a_d, d.j_d,
                                         d.tensions, d.moments), strict=True):
        np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError):
        d.x[0] = 1.0


def _corrupt(data: bytes, offset: int, value: float) -> bytes:
    b = bytearray(data)
    struct.pack_into("<d", b, HEADER.size + 8 * offset, value)
    return bytes(b)


@pytest.mark.parametrize("make", [
    lambda d: d[:-8],  # truncated payload
    lambda d: d + b"\0" * 8,  # one field too many
    lambda d: b"XXXX" + d[4:],  # bad magic
    lambda d: d[:4] + b"\x09" + d[5:],  # unknown version
    lambda d: d[:5] + b"\x0b" + d[6:],  # wrong kind (a torque message)
    lambda d: d[:6] + b"\x05" + d[7:],  # sender 5 not in a team of 2
    lambda d: _corrupt(d, 3, float("nan")),  # NaN in the load position
    lambda d: _corrupt(d, 6, 2.0),  # quaternion not unit
    lambda d: _corrupt(d, 16, 1e9),  # implausible wrench
    lambda d: _corrupt(d, 1, 7.0),  # unknown mode
    lambda d: d[:10],  # shorter than the header
    lambda d: d + b"\0" * MAX_MESSAGE_BYTES,  # oversize
    lambda d: "not bytes",
])
def test_malformed_messages_are_rejected(make):
    data = encode_object(_msg())
    with pytest.raises(MalformedMessage):
        decode_object(make(data), 2, N_MEMBERS, N_MOMENTS)


def _team_message(command: bool, n_members: int = 3, n_moments: int = 3) -> ObjectMsg:
    """A valid message of robot 2 in a team of 3 robots (3 members, 3 internal moments)."""
    rng = np.random.default_rng(10)
    return ObjectMsg(2, 7, 70, 0.07, 1, rng.normal(size=3), np.array([0.5, 0.5, 0.5, 0.5]),
                     rng.normal(size=6), rng.normal(size=6) * 10, rng.normal(size=6),
                     command=command, x_d=rng.normal(size=3),
                     quat_d=np.array([0.0, 0.6, 0.0, 0.8002]), v_d=rng.normal(size=6),
                     a_d=rng.normal(size=6), j_d=rng.normal(size=6),
                     tensions=rng.normal(size=n_members), moments=rng.normal(size=n_moments),
                     t_exec=0.09, wall_ns=123456789)


def _with(good: bytes, **values) -> bytes:
    """``good`` with payload values replaced (index → value, keys ``i<index>``)."""
    b = good
    for k, v in values.items():
        b = _corrupt(b, int(k[1:]), v)
    return b


@pytest.mark.parametrize("command", [False, True])
def test_decode_accepts_exactly_the_valid_messages_and_says_why_not(command):
    """The wire format's rules, case by case: each kind of broken header, size or payload is
    rejected with its reason; a valid message is accepted from bytes, bytearray or memoryview
    with the sender's header fields and values (read-only); the command's fields and the
    internal forces are bounded only in a message that carries a command; a quaternion just
    within the unit tolerance (|q|² = 1.0005) passes, one beyond it (1.0101) does not."""
    m = _team_message(command)
    good = encode_object(m)
    qd = 32  # quat_d's x (0.6): |q_d|² = 0.36 + 0.8002² = 1.00032
    cases = [
        (good, None), (bytearray(good), None), (memoryview(good), None),
        (good[:6] + b"\x00" + good[7:], None),  # sender 0: another member of the team
        (b"XPS1" + good[4:], "bad magic"), (good[:4] + b"\x02" + good[5:], "unsupported version"),
        (good[:5] + b"\x0a" + good[6:], "not an object message"),
        (good[:6] + b"\x03" + good[7:], "not in a team of 3"),
        (good[:-1], "payload of"), (good + b"\x00", "payload of"),
        (good[:20], "shorter than its header"), (good + bytes(5000), "exceeds"),
        (encode_object(_team_message(command, n_members=4)), "payload of"),  # another layout
        ([1, 2, 3], "must be bytes"),
        (_with(good, i0=-1.0), "time stamp"), (_with(good, i2=2e7), "time stamp"),
        (_with(good, i1=2.5), "unknown mode"), (_with(good, i1=1.0 - 1e-9), "unknown mode"),
        (_with(good, i4=np.nan), "non-finite"), (_with(good, i20=np.inf), "non-finite"),
        (_with(good, i11=1e9), "plausible range"),  # a twist of 10⁹ m/s
        (_with(good, i6=0.51), "quat is not a unit quaternion"), (_with(good, i6=0.5005), None),
    ]
    for i in (30, 33, 40, 55):  # x_d, quat_d, v_d, a tension: never non-finite
        cases.append((_with(good, **{f"i{i}": np.inf}), "non-finite"))
    # a_d of 2·10⁴ m/s², a tension of 2·10⁵ N: implausible in a command, unused otherwise
    cases += [(_with(good, i41=2e4), "plausible range" if command else None),
              (_with(good, i53=2e5), "plausible range" if command else None)]
    if command:
        cases += [(_with(good, **{f"i{qd}": 0.61}), "quat_d is not a unit quaternion"),
                  (_with(good, **{f"i{qd}": 0.6002}), None)]
    for data, reason in cases:
        if reason is not None:
            with pytest.raises(MalformedMessage, match=reason):
                decode_object(data, 3, 3, 3)
            continue
        d = decode_object(data, 3, 3, 3)
        assert (d.seq, d.step, d.command, d.wall_ns) == (7, 70, command, 123456789)
        assert d.sender in (0, 2) and not d.payload.flags.writeable
        np.testing.assert_array_equal(d.payload, np.frombuffer(bytes(data)[HEADER.size:], "<f8"))


def test_sequence_numbers_wrap_and_a_command_decodes_to_its_rotation():
    """The header's seq is the sender's modulo 2³²; a command's quat_d (the unit quaternion of a
    rotation R_d, ``_math.quat_of``) decodes back to R_d (``_math.matrix_of``)."""
    import pinocchio as pin

    from opspace._math import matrix_of, quat_of

    R_d = pin.exp3(np.array([0.3, -1.1, 2.0]))
    m = _msg(seq=2**32 + 5, command=True, quat_d=quat_of(R_d))
    d = decode_object(encode_object(m), 2, N_MEMBERS, N_MOMENTS)
    assert d.seq == 5
    np.testing.assert_allclose(matrix_of(d.command_fields()[2]), R_d, atol=1e-15)


def test_endpoint_drops_and_counts_malformed_and_stale():
    bus = InProcessBus(2, ChannelModel(1000, 0.0), N_MEMBERS, N_MOMENTS)
    tx, rx = bus.endpoint(0), bus.endpoint(1)
    tx.publish(_msg(seq=5, step=0))
    bus.inject(1, b"garbage", 0)
    bus.inject(1, _corrupt(encode_object(_msg(seq=6)), 3, float("inf")), 0)
    bus.inject(1, encode_object(_msg(seq=3, step=0)), 1)  # older than seq 5: stale
    bus.inject(1, encode_object(_msg(sender=1, seq=9)), 1)  # claims to be the receiver itself
    got = rx.receive(1)
    assert [m.seq for m in got] == [5]
    assert rx.stats.malformed == 3 and rx.stats.out_of_order == 1 and rx.stats.delivered == 1


def test_agent_survives_malformed_messages():
    """A decentralized agent fed junk keeps computing finite torques."""
    from opspace import robots
    from opspace.cooperation import Mission, RobotAgent, carry_scene

    sc = carry_scene(2)
    mission = Mission(2, sc.load, sc.grasp_points, sc.object_pos, sc.object_R, [-20.0],
                      path=[(0.0, sc.object_pos.tolist(), 0.0)])
    bus = InProcessBus(2, mission.channel, N_MEMBERS, N_MOMENTS)
    model = robots.stanford_platform()
    agent = RobotAgent(1, mission, bus.endpoint(1), model)
    q = np.concatenate([sc.poses[1], robots.PUMA_POSTURES["qn"]])
    rng = np.random.default_rng(0)
    for step in range(30):
        bus.inject(1, rng.bytes(int(rng.integers(0, 600))), step)
        bus.inject(1, _corrupt(encode_object(_msg(seq=step)), 5, float("nan")), step)
        tau = agent.step(step, step * 0.001, q, np.zeros(9), np.zeros(3), np.zeros(3), step > 5)
        assert np.all(np.isfinite(tau))
    assert bus.endpoint(1).stats.malformed == 60


def test_channel_model_is_deterministic_and_calibrated():
    ch = ChannelModel(100, 0.010, jitter=0.005, loss=0.2, seed=3)
    assert ch.period_steps == 10 and ch.publishes(20) and not ch.publishes(21)
    drops = [ch.dropped(0, 1, s) for s in range(5000)]
    assert drops == [ch.dropped(0, 1, s) for s in range(5000)]  # same seed, same decisions
    assert 0.17 < np.mean(drops) < 0.23
    delays = np.array([ch.delay_steps(0, 1, s) for s in range(2000)])
    assert delays.min() >= 10 and delays.max() <= 15
    other = ChannelModel(100, 0.010, jitter=0.005, loss=0.2, seed=4)
    assert [other.dropped(0, 1, s) for s in range(200)] != drops[:200]
    assert ChannelModel(1000, 0.0).delay_steps(0, 1, 0) == 1  # never in the same step
    assert 0.0 <= uniform(1, 2, 3) < 1.0
    for bad in (dict(rate_hz=0), dict(rate_hz=2000), dict(latency=-1), dict(loss=1.0)):
        with pytest.raises(ConfigError):
            ChannelModel(**bad)


def test_in_process_bus_delivers_on_schedule_with_loss():
    ch = ChannelModel(100, 0.020, loss=0.3, seed=1)
    bus = InProcessBus(3, ch, N_MEMBERS, N_MOMENTS)
    seq = 0
    arrivals = {1: [], 2: []}
    for step in range(0, 400):
        if ch.publishes(step):
            bus.endpoint(0).publish(_msg(seq=seq, step=step))
            seq += 1
        for k in (1, 2):
            for m in bus.endpoint(k).receive(step):
                arrivals[k].append((step, m.step))
    for k in (1, 2):
        assert all(a - s == 20 for a, s in arrivals[k])
        lost = [s for s in range(0, 380, 10) if s not in [m for _, m in arrivals[k]]]
        assert lost == [s for s in range(0, 380, 10) if ch.dropped(0, k, s // 10)]
    st = bus.stats()
    assert st.sent == 2 * seq and st.dropped > 0


# -- forged headers and sequence numbers --------------------------------------------------------

@pytest.mark.parametrize("field,value,ok", [
    ("step", 2**64 - 1, False), ("step", MAX_STEP + 1, False), ("step", MAX_STEP, True),
    ("wall_ns", 2**63 - 1, False), ("wall_ns", -1, False), ("wall_ns", MAX_WALL_NS + 1, False),
    ("wall_ns", MAX_WALL_NS, True)])
def test_header_step_and_wall_clock_are_bounded(field, value, ok):
    """A header step or wall clock beyond plausibility is a malformed message; the bound itself
    passes (and decodes to the value sent)."""
    m = _msg(seq=3, step=5, wall_ns=1000)
    data = bytearray(encode_object(m))
    at = {"step": 12, "wall_ns": 20}[field]
    struct.pack_into("<Q" if field == "step" else "<q", data, at, value)
    if ok:
        assert getattr(decode_object(bytes(data), 2, N_MEMBERS, N_MOMENTS), field) == value
    else:
        with pytest.raises(MalformedMessage, match="implausible header"):
            decode_object(bytes(data), 2, N_MEMBERS, N_MOMENTS)


def test_seq_ahead_is_serial_arithmetic():
    for last in (0, 5, 2**31 - 1, 2**31, 2**32 - 1):
        for d in (1, 2, SEQ_WINDOW, -1, -(2**31), 2**31 - 1):
            assert seq_ahead((last + d) % 2**32, last) == d


def _deliver(seqs: list[int], start: int = 0) -> tuple[list[int], object]:
    """Publish messages of robot 0 with header ``seqs`` at steps 0, 10, 20, …; the seqs robot 1
    delivered, and its endpoint."""
    bus = InProcessBus(2, ChannelModel(100, 0.0), N_MEMBERS, N_MOMENTS)
    got = []
    for i, seq in enumerate(seqs):
        bus.endpoint(0).publish(_msg(seq=seq, step=start + 10 * i))
        got += [m.seq for m in bus.endpoint(1).receive(start + 10 * i + 1)]
    return got, bus.endpoint(1)


def test_sequence_wraps():
    seqs = [(2**32 - 3 + i) % 2**32 for i in range(7)]
    got, ep = _deliver(seqs)
    assert got == seqs and ep.stats.out_of_order == 0


@given(st.integers(1, 60), st.integers(0, 2**32 - 1), st.integers(0, 2**32 - 100))
@settings(max_examples=200, deadline=None)
def test_one_forged_sequence_number_holds_back_at_most_resync_minus_one(at, forged, first):
    """A genuine stream (consecutive seqs from ``first``, wrapping) with one forged message of any
    seq after the ``at``-th: every genuine message before it is delivered; of those after it, at
    most SEQ_RESYNC − 1 are held back, and from then on every one is (the peer is not silenced)."""
    genuine = [(first + i) % 2**32 for i in range(80)]
    check, got = SequenceCheck(), []
    for i, seq in enumerate(genuine):
        if i == at:
            check.accept(0, forged)
        if check.accept(0, seq):
            got.append(i)
    assert got[:at] == list(range(at))
    after = [i for i in got if i >= at]
    assert after and after == list(range(after[0], 80))
    assert after[0] - at <= SEQ_RESYNC - 1


def test_a_restarted_sender_resynchronises():
    """A sender that restarts from seq 0 is heard again after SEQ_RESYNC messages; a stale
    duplicate, a replay and a lone far jump are not delivered."""
    seqs = list(range(500, 510)) + [505, 3, 2**31] + list(range(0, 10))
    got, ep = _deliver(seqs)
    assert got == list(range(500, 510)) + list(range(SEQ_RESYNC - 1, 10))
    assert ep.stats.out_of_order == 3 + SEQ_RESYNC - 1


def test_a_message_stamped_in_the_future_is_malformed():
    """A message is never delivered in the step it was sent, so one whose header step is the
    step of delivery or later was forged."""
    bus = InProcessBus(2, ChannelModel(100, 0.0), N_MEMBERS, N_MOMENTS)
    bus.inject(1, encode_object(_msg(seq=1, step=50)), 20)
    bus.inject(1, encode_object(_msg(seq=2, step=19)), 20)
    assert [m.seq for m in bus.endpoint(1).receive(20)] == [2]
    assert bus.endpoint(1).stats.malformed == 1


def test_a_forged_sequence_number_does_not_stop_the_team():
    """Carrying with two robots over the in-process bus, a forged but well-formed message from
    robot 1 to robot 0 with seq = 2³² − 1 (the issue's case), then one 30 ahead of robot 1's, do
    not make robot 0's watchdog declare robot 1 gone: the team ends the run carrying, with no
    fault, and robot 0 delivered every genuine message but at most 2 (SEQ_RESYNC − 1) of robot 1."""
    from opspace.cooperation import Mission, carry_scene
    from opspace.cooperation.bus import MODE_CARRY
    from opspace.cooperation.runner import LocalTeam, Variant, run_variant

    sc = carry_scene(2)
    p0 = sc.object_pos
    mission = Mission(2, sc.load, sc.grasp_points, p0, sc.object_R, [-20.0],
                      path=[(0.0, p0.tolist(), 0.0), (0.6, (p0 + [0, 0.05, 0.03]).tolist(), 0.0)])
    from opspace import robots

    models = [robots.stanford_platform() for _ in range(2)]
    team = LocalTeam(mission, models, 0.001, Variant("forged"))
    inner = team.step

    def step(i, t, obs):
        if i in (300, 500):
            seq = 2**32 - 1 if i == 300 else team.agents[1].seq + 30
            team.bus.inject(0, encode_object(_msg(sender=1, seq=seq, step=i - 1, t=(i - 1) * 1e-3,
                                                  x=p0, wall_ns=1)), i)
        return inner(i, t, obs)

    team.step = step
    r = run_variant(sc, mission, Variant("forged"), duration=1.0, team=team)
    assert [f for f, _ in team.faults()] == [None, None]
    assert [a.mode for a in team.agents] == [MODE_CARRY, MODE_CARRY]
    ep = team.bus.endpoint(0)
    sent_by_1 = team.agents[1].seq
    assert ep.stats.out_of_order <= 1 + SEQ_RESYNC - 1
    assert ep.stats.delivered >= sent_by_1 - (SEQ_RESYNC - 1) - 1  # (the last may be in flight)
    assert not r["metrics"]["load_dropped"]


# -- Zenoh: real processes on loopback ----------------------------------------------------------

zenoh = pytest.importorskip("zenoh")


@pytest.fixture(scope="module")
def carry_setup():
    from opspace.cooperation import Mission, carry_scene

    sc = carry_scene(2)
    p0 = sc.object_pos
    path = [(0.0, p0.tolist(), 0.0), (0.5, (p0 + [0, 0, 0.04]).tolist(), 0.0),
            (1.0, (p0 + [0, 0.08, 0.04]).tolist(), 0.0)]
    return sc, Mission(2, sc.load, sc.grasp_points, p0, sc.object_R, [-20.0], path=path)


def test_zenoh_processes_match_in_process_run(carry_setup):
    """Two robot processes over Zenoh (peer mode, tcp/127.0.0.1) in lockstep with the plant give
    the in-process run's log bit for bit; junk injected on the bus is counted, not obeyed, and
    so is a valid but stale message (a replay of one robot 1 sent long ago)."""
    from opspace.cooperation.runner import Variant, run_variant
    from opspace.cooperation.zenoh_bus import ZenohTeam

    sc, mission = carry_setup
    ch = ChannelModel(100, 0.010, jitter=0.004, loss=0.1, seed=5)
    team = ZenohTeam(mission, 0.001, Variant("z", channel=ch, bus="zenoh"))
    inner = team.step
    old = next(s for s in range(5, 30) if not ch.dropped(1, 0, s))  # not lost on the channel

    def step(i, t, obs):
        if i in (100, 400):
            team.inject(1, b"\x00garbage")
            team.inject(0, encode_object(_msg(sender=1, seq=10**6))[:-16])
        if i == 400:
            team.inject(0, encode_object(_msg(sender=1, seq=old, step=old * ch.period_steps)))
        return inner(i, t, obs)

    team.step = step
    rz = run_variant(sc, mission, Variant("z", channel=ch, bus="zenoh"), duration=1.0,
                     team=team)
    ri = run_variant(sc, mission, Variant("i", channel=ch), duration=1.0)
    for k in ("qpos", "qvel", "ctrl", "tension", "obj_pos"):
        np.testing.assert_array_equal(rz["log"][k], ri["log"][k], err_msg=k)
    mz, mi = rz["metrics"], ri["metrics"]
    assert mz["messages_sent"] == mi["messages_sent"] > 0
    assert mz["messages_lost"] == mi["messages_lost"] > 0
    assert mz["messages_malformed"] == 4 and mi["messages_malformed"] == 0
    assert mz["messages_out_of_order"] == 1 and mi["messages_out_of_order"] == 0
    assert mz["bus_latency_ms_p50"] is not None and mz["bus_latency_ms_p50"] < 50
    assert not mz["load_dropped"]
    # each robot process reports its reflexes: the same as the in-process robots' (same run)
    for k in ("protective_stops", "torque_rate_limited_steps", "reflex_events"):
        assert k in mz and mz[k] == mi[k], k
    assert "reflexes_unreported_robots" not in mz


def test_zenoh_robot_process_killed_mid_carry(carry_setup):
    """SIGKILL one robot process while carrying: its token vanishes, the other robot brings the
    load to a controlled stop, the load is not dropped."""
    from opspace.cooperation.runner import Variant, run_variant

    sc, mission = carry_setup
    r = run_variant(sc, mission, Variant("zk", channel=ChannelModel(100, 0.010), bus="zenoh",
                                         kill=(1, 1.1)), duration=2.0)
    m = r["metrics"]
    assert m["stop_detected_after_s"] is not None and m["stop_detected_after_s"] < 0.05
    assert "liveliness" in (m["faults"][0] or "")
    assert not m["load_dropped"] and m["final_object_speed_mps"] < 0.02
    assert m["stopped_safely"]


def test_zenoh_robot_process_killed_from_outside_is_in_the_metrics(carry_setup):
    """A robot process killed by someone else (SIGKILL from outside the team, as a crash or an
    operator would): the plant brakes it, the other robot stops the load, and the metrics say
    which robot, when, and why — with the errors those while carried."""
    import os
    import signal

    from opspace.cooperation.runner import Variant, run_variant
    from opspace.cooperation.zenoh_bus import ZenohTeam

    sc, mission = carry_setup
    variant = Variant("zx", channel=ChannelModel(100, 0.010), bus="zenoh")
    team = ZenohTeam(mission, 0.001, variant)
    inner = team.step

    def step(i, t, obs):
        if i == 1100:
            os.kill(team.procs[1].pid, signal.SIGKILL)
        return inner(i, t, obs)

    team.step = step
    m = run_variant(sc, mission, variant, duration=2.0, team=team)["metrics"]
    assert m["killed_robot"] == 1 and 1.099 < m["killed_at_s"] < 1.2
    assert m["stopped"] and "killed from outside" in m["stop_cause"]
    assert m["stop_time_s"] <= m["killed_at_s"]
    assert m["stopped_safely"] and not m["load_dropped"]
    assert m["object_pos_rms_m"] < 5e-3


def test_cli_run_carry_bus_zenoh(tmp_path, capsys):
    """The issue's command, ``opspace run carry --bus zenoh``: each robot controller in its own
    process (the run's metrics say so and carry the measured transport latency); ``--bus`` is
    ``-o bus=…`` and a contradiction between the two is a clear error."""
    import json

    from opspace.cli import main

    out = tmp_path / "carry"
    assert main(["run", "carry", "--bus", "zenoh", "--duration", "0.8", "--no-video", "--quiet",
                 "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["bus"] == "zenoh" and m["bus_latency_kind"].startswith("measured")
    # each robot process asked for SCHED_FIFO and recorded what it got
    assert len(m["robot_scheduling"]) == 2
    assert all(s == "SCHED_FIFO 1" or s.startswith("SCHED_OTHER (") for s in m["robot_scheduling"])
    assert m["messages_sent"] > 0 and m["bus_latency_ms_p50"] is not None
    assert not m["load_dropped"]
    capsys.readouterr()
    assert main(["run", "carry", "--bus", "zenoh", "-o", "bus=inprocess", "--out",
                 str(tmp_path / "x")]) == 2
    assert "contradicts" in capsys.readouterr().err


def test_latency_stats_stay_bounded_and_evenly_sampled():
    """A long run's latencies: at most MAX_LATENCY_SAMPLES kept, and those kept are every
    stride-th of the delivered ones in order (values[::stride]) — so their percentiles are those
    of an even sample of the run (here the values' own ranks: the median of 0…n−1)."""
    from opspace.cooperation.bus import MAX_LATENCY_SAMPLES, BusStats

    s = BusStats()
    n = 3 * MAX_LATENCY_SAMPLES + 12345
    for x in range(n):
        s.add_latency(float(x))
    assert len(s.latencies_ms) < MAX_LATENCY_SAMPLES and s.latency_stride == 4
    assert s.latencies_ms == [float(x) for x in range(0, n, s.latency_stride)]
    assert abs(np.median(s.latencies_ms) - (n - 1) / 2) < s.latency_stride
