"""``log.mcap``: a run's log in Foxglove's well-known schemas, so Foxglove opens it as it is.

Written from the same data as ``log.npz`` (the recorder's arrays, ``scene.xml``'s model and
``events.json``), with the ``foxglove-sdk`` writer (protobuf messages; JSON for the scenario's
own signals). Log times are the simulated time ``time[i]`` in nanoseconds (the run starts at
0 ns). Topics:

=====================  ========================  ===============================================
topic                  schema                    content, rate
=====================  ========================  ===============================================
``/joint_states``      ``foxglove.JointStates``  every logged step: each joint's position (rad,
                                                 m), velocity, effort (actuator force/torque,
                                                 gear · ctrl); a free/ball joint is one entry per
                                                 ``qpos`` coordinate, ``NAME[k]``
``/signals``           JSON (``opspace.Signals``) every logged step: every scenario channel of
                                                 ``log.npz`` (task targets and errors, wrist
                                                 wrenches, torques, clearances, …), by name;
                                                 non-finite values are ``null``
``/tf``                ``foxglove.FrameTransforms``  at ``scene_rate`` Hz: ``world`` → every body
                                                 and every site (robots, obstacles, people)
``/scene/robots``      ``foxglove.SceneUpdate``  once: the geoms of every non-mocap body, locked
                                                 to its frame (boxes, spheres, cylinders,
                                                 capsules; planes as thin boxes)
``/scene/obstacles``   ``foxglove.SceneUpdate``  once: the mocap bodies (obstacles; ``person*``
                                                 are people), locked to their frames
``/scene/strip``       ``foxglove.SceneUpdate``  once: the plan and the logged elastic-strip
                                                 configurations (base path, ``strip_xy_k``)
``/scene/targets``     ``foxglove.SceneUpdate``  at ``scene_rate`` Hz: a sphere at each 3-D
                                                 ``*_target`` / ``*_ref`` channel (world, m)
``/events``            ``foxglove.Log``          each event of ``events.json`` (tunnel broken,
                                                 stop, replan, …) at its time
=====================  ========================  ===============================================

:func:`read_state` reads ``/joint_states`` and ``/tf`` back into ``qpos`` and mocap poses, so
``opspace replay DIR --source mcap`` renders the video from ``log.mcap`` alone.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import msgspec
import mujoco
import numpy as np

from opspace.errors import ConfigError, StateError

MCAP_NAME = "log.mcap"
#: Hz of the geometry topics (/tf, /scene/targets): above any video frame rate, a fraction of the
#: 1 kHz log
SCENE_RATE_HZ = 100.0
STATE_KEYS = ("time", "qpos", "qvel", "ctrl", "mocap_pos", "mocap_quat")
BOX, PLANE, SPHERE, ELLIPSOID, CYLINDER, CAPSULE = (int(getattr(mujoco.mjtGeom, f"mjGEOM_{n}")) for n in (
    "BOX", "PLANE", "SPHERE", "ELLIPSOID", "CYLINDER", "CAPSULE"))


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


def stride_of(time: np.ndarray, rate_hz: float = SCENE_RATE_HZ) -> int:
    """Every how many logged steps the geometry topics are written (>= 1)."""
    if time.shape[0] < 2:
        return 1
    dt = float(np.median(np.diff(time)))
    return max(1, int(round(1.0 / (rate_hz * dt)))) if dt > 0 else 1


def joint_coordinate_names(model: mujoco.MjModel) -> list[tuple[str, int, int | None]]:
    """``(name, qpos index, dof index or None)`` of every entry of ``/joint_states``."""
    out = []
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"joint{j}"
        a, d = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
        t = int(model.jnt_type[j])
        if t in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
            out.append((name, a, d))
        else:
            nq = 7 if t == int(mujoco.mjtJoint.mjJNT_FREE) else 4
            out += [(f"{name}[{k}]", a + k, None) for k in range(nq)]
    return out


def _names(model, obj, n) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) or f"{obj.name}{i}" for i in range(n)]


def signal_keys(log: Mapping[str, np.ndarray]) -> list[str]:
    """The scenario's per-step channels: arrays with one row per logged step, state aside."""
    T = len(log["time"])
    return [k for k, a in log.items() if k not in STATE_KEYS and np.ndim(a) >= 1
            and len(a) == T and np.asarray(a).dtype.kind in "biuf"]


def _columns(a: np.ndarray) -> list:
    """Per-step values of ``a`` (T, ...) as Python floats / lists (msgspec writes NaN as null)."""
    a = np.asarray(a)
    return a.tolist() if a.dtype.kind == "b" else a.astype(float).tolist()


def _signals_schema(log, keys) -> dict:
    def schema(a):
        if a.ndim == 1:
            return {"type": ["number", "null"]}
        return {"type": "array", "items": schema(a[0])}

    return {"title": "opspace.Signals", "type": "object",
            "properties": {k: schema(np.asarray(log[k])) for k in keys}}


# --------------------------------------------------------------------------------------------
# scene entities
# --------------------------------------------------------------------------------------------

def _pose(fg, pos, quat_wxyz):
    w, x, y, z = (float(c) for c in quat_wxyz)
    return fg.Pose(position=fg.Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
                   orientation=fg.Quaternion(x=x, y=y, z=z, w=w))


def _color(fg, rgba):
    return fg.Color(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _geom_rgba(model, g):
    mat = int(model.geom_matid[g])
    return model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[g]


def _body_entity(fg, model, b, kind):
    """A SceneEntity of body ``b``'s visible geoms in its own frame (frame_locked)."""
    cubes, spheres, cylinders = [], [], []
    for g in np.flatnonzero(model.geom_bodyid == b):
        rgba = _geom_rgba(model, g)
        if rgba[3] <= 0:
            continue
        p, qt, s, t = model.geom_pos[g], model.geom_quat[g], model.geom_size[g], int(model.geom_type[g])
        pose, col = _pose(fg, p, qt), _color(fg, rgba)
        if t == BOX:
            cubes.append(fg.CubePrimitive(pose=pose, size=fg.Vector3(x=2 * s[0], y=2 * s[1],
                                                                    z=2 * s[2]), color=col))
        elif t == PLANE:
            sx = 2 * s[0] if s[0] > 0 else 20.0
            sy = 2 * s[1] if s[1] > 0 else 20.0
            cubes.append(fg.CubePrimitive(pose=pose, size=fg.Vector3(x=sx, y=sy, z=0.002),
                                          color=col))
        elif t in (SPHERE, ELLIPSOID):
            d = 2 * (s if t == ELLIPSOID else np.repeat(s[0], 3))
            spheres.append(fg.SpherePrimitive(pose=pose, size=fg.Vector3(x=d[0], y=d[1], z=d[2]),
                                              color=col))
        elif t in (CYLINDER, CAPSULE):
            cylinders.append(fg.CylinderPrimitive(
                pose=pose, size=fg.Vector3(x=2 * s[0], y=2 * s[0], z=2 * s[1]), bottom_scale=1.0,
                top_scale=1.0, color=col))
            if t == CAPSULE:  # the two caps, on the geom's z axis
                R = np.empty(9)
                mujoco.mju_quat2Mat(R, qt)
                zax = R.reshape(3, 3)[:, 2]
                for sign in (-1.0, 1.0):
                    spheres.append(fg.SpherePrimitive(
                        pose=_pose(fg, p + sign * s[1] * zax, qt),
                        size=fg.Vector3(x=2 * s[0], y=2 * s[0], z=2 * s[0]), color=col))
    if not (cubes or spheres or cylinders):
        return None
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) or f"body{b}"
    return fg.SceneEntity(timestamp=fg.Timestamp(0, 0), frame_id=name, id=f"body/{name}",
                          frame_locked=True, cubes=cubes, spheres=spheres, cylinders=cylinders,
                          metadata=[fg.KeyValuePair(key="kind", value=kind)])


def _strip_entities(fg, log, t0):
    ents = []
    keys = [k for k in log if k == "plan_xy" or k.startswith("strip_xy_")]
    for k in sorted(keys):
        xy = np.asarray(log[k], float)
        if xy.ndim != 2 or xy.shape[1] != 2 or not len(xy):
            continue
        plan = k == "plan_xy"
        rgba = (0.5, 0.5, 0.5, 1.0) if plan else (0.1, 0.5, 0.9, 0.9)
        pts = [fg.Point3(x=float(x), y=float(y), z=0.02) for x, y in xy]
        ident = _pose(fg, (0, 0, 0), (1, 0, 0, 0))
        spheres = [] if plan else [fg.SpherePrimitive(
            pose=_pose(fg, (x, y, 0.02), (1, 0, 0, 0)),
            size=fg.Vector3(x=0.06, y=0.06, z=0.06), color=_color(fg, rgba)) for x, y in xy]
        ents.append(fg.SceneEntity(
            timestamp=t0, frame_id="world", id=k, spheres=spheres,
            lines=[fg.LinePrimitive(type=fg.LinePrimitiveLineType.LineStrip, pose=ident,
                                    thickness=0.02, points=pts, color=_color(fg, rgba))],
            metadata=[fg.KeyValuePair(key="kind", value="plan" if plan else "elastic strip")]))
    return ents


def _target_keys(log, keys):
    return [k for k in keys if (k.endswith("_target") or k.endswith("_ref"))
            and np.asarray(log[k]).shape[1:] == (3,)]


# --------------------------------------------------------------------------------------------
# writing
# --------------------------------------------------------------------------------------------

def write_mcap(run_dir: str | Path, log: Mapping[str, np.ndarray], model: mujoco.MjModel, *,
               scene_rate: float = SCENE_RATE_HZ) -> Path:
    """Write ``run_dir/log.mcap`` (module docstring) of the recorder's ``log`` (the arrays of
    log.npz) for the scene ``model``, and return its path. Events come from
    ``run_dir/events.json`` if it exists (a list of ``{time_s, kind, message}``).

    For an existing run folder: ``write_mcap(d, report.video.load_log(d),
    report.video.load_model(d))``.
    """
    import foxglove
    import foxglove.channels as ch
    import foxglove.messages as fg

    run_dir = Path(run_dir)
    time = np.asarray(log["time"], float).reshape(-1)
    T = time.shape[0]
    if "qpos" not in log or np.shape(log["qpos"]) != (T, model.nq):
        raise StateError(f"log must have qpos of shape ({T}, {model.nq}) for this scene")
    qpos = np.asarray(log["qpos"], float)
    qvel = np.asarray(log["qvel"], float) if "qvel" in log else None
    ctrl = np.asarray(log["ctrl"], float) if "ctrl" in log else None
    stamps = [_ns(t) for t in time]
    stride = stride_of(time, scene_rate)
    geo_idx = range(0, T, stride)

    # joint effort = gear · ctrl of the joint actuators
    effort = np.zeros((T, model.nv))
    if ctrl is not None and model.nu:
        for a in range(model.nu):
            if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_JOINT):
                effort[:, model.jnt_dofadr[model.actuator_trnid[a, 0]]] += (
                    model.actuator_gear[a, 0] * ctrl[:, a])

    path = run_dir / MCAP_NAME
    ctx = foxglove.Context()
    with foxglove.open_mcap(path, allow_overwrite=True, context=ctx):
        js = ch.JointStatesChannel("/joint_states", context=ctx)
        coords = joint_coordinate_names(model)
        qcols = [qpos[:, a].tolist() for _, a, _ in coords]
        vcols = [None if d is None or qvel is None else qvel[:, d].tolist() for _, _, d in coords]
        ecols = [None if d is None else effort[:, d].tolist() for _, _, d in coords]
        names = [n for n, _, _ in coords]
        for i in range(T):
            js.log(fg.JointStates(timestamp=fg.Timestamp(stamps[i] // 10**9, stamps[i] % 10**9),
                                  joints=[fg.JointState(
                                      name=names[c], position=qcols[c][i],
                                      velocity=None if vcols[c] is None else vcols[c][i],
                                      effort=None if ecols[c] is None else ecols[c][i])
                                      for c in range(len(coords))]),
                   log_time=stamps[i])

        keys = signal_keys(log)
        if keys:
            sig = foxglove.Channel("/signals", schema=_signals_schema(log, keys), context=ctx)
            cols = {k: _columns(log[k]) for k in keys}
            encode = msgspec.json.Encoder().encode
            for i in range(T):
                sig.log(encode({k: c[i] for k, c in cols.items()}), log_time=stamps[i])

        # frame transforms of bodies and sites, at the geometry rate
        d = mujoco.MjData(model)
        tf = ch.FrameTransformsChannel("/tf", context=ctx)
        bodies = _names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)
        sites = _names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite)
        mp, mq = log.get("mocap_pos"), log.get("mocap_quat")
        squat = np.empty(4)
        targets = _target_keys(log, keys)
        tg = ch.SceneUpdateChannel("/scene/targets", context=ctx) if targets else None
        for i in geo_idx:
            d.qpos[:] = qpos[i]
            if mp is not None and model.nmocap:
                d.mocap_pos[:] = mp[i]
                d.mocap_quat[:] = mq[i]
            mujoco.mj_kinematics(model, d)
            ts = fg.Timestamp(stamps[i] // 10**9, stamps[i] % 10**9)
            tfs = [fg.FrameTransform(timestamp=ts, parent_frame_id="world", child_frame_id=bodies[b],
                                     translation=_vec(fg, d.xpos[b]), rotation=_quat(fg, d.xquat[b]))
                   for b in range(1, model.nbody)]
            for s in range(model.nsite):
                mujoco.mju_mat2Quat(squat, d.site_xmat[s])
                tfs.append(fg.FrameTransform(timestamp=ts, parent_frame_id="world",
                                             child_frame_id=sites[s],
                                             translation=_vec(fg, d.site_xpos[s]),
                                             rotation=_quat(fg, squat)))
            tf.log(fg.FrameTransforms(transforms=tfs), log_time=stamps[i])
            if tg is not None:
                tg.log(fg.SceneUpdate(entities=[fg.SceneEntity(
                    timestamp=ts, frame_id="world", id=k, spheres=[fg.SpherePrimitive(
                        pose=_pose(fg, log[k][i], (1, 0, 0, 0)),
                        size=fg.Vector3(x=0.05, y=0.05, z=0.05),
                        color=fg.Color(r=1.0, g=0.3, b=0.1, a=0.9))])
                    for k in targets if np.all(np.isfinite(log[k][i]))]), log_time=stamps[i])

        t0 = fg.Timestamp(stamps[0] // 10**9, stamps[0] % 10**9) if T else fg.Timestamp(0, 0)
        robots_, obstacles = [], []
        for b in range(1, model.nbody):
            mocap = model.body_mocapid[b] >= 0
            kind = ("person" if bodies[b].startswith("person") else "obstacle") if mocap else "robot"
            e = _body_entity(fg, model, b, kind)
            if e is not None:
                (obstacles if mocap else robots_).append(e)
        world = _body_entity(fg, model, 0, "world")
        if world is not None:
            robots_.insert(0, world)
        t_first = stamps[0] if T else 0
        ch.SceneUpdateChannel("/scene/robots", context=ctx).log(
            fg.SceneUpdate(entities=robots_), log_time=t_first)
        ch.SceneUpdateChannel("/scene/obstacles", context=ctx).log(
            fg.SceneUpdate(entities=obstacles), log_time=t_first)
        strip = _strip_entities(fg, log, t0)
        if strip:
            ch.SceneUpdateChannel("/scene/strip", context=ctx).log(
                fg.SceneUpdate(entities=strip), log_time=t_first)

        events = _events(run_dir)
        if events:
            ev = ch.LogChannel("/events", context=ctx)
            for e in events:
                ns = _ns(e["time_s"])
                ev.log(fg.Log(timestamp=fg.Timestamp(ns // 10**9, ns % 10**9),
                              level=fg.LogLevel.Warning if e["kind"] != "replan"
                              else fg.LogLevel.Info,
                              message=str(e.get("message", "")), name=str(e["kind"])),
                       log_time=ns)
    return path


def _vec(fg, p):
    return fg.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _quat(fg, q):
    return fg.Quaternion(x=float(q[1]), y=float(q[2]), z=float(q[3]), w=float(q[0]))


def _events(run_dir: Path) -> list[dict]:
    p = run_dir / "events.json"
    if not p.is_file():
        return []
    try:
        ev = json.loads(p.read_text())
    except ValueError as e:
        raise StateError(f"{p} is not JSON: {e}") from e
    if not isinstance(ev, list) or not all(isinstance(e, dict) and "time_s" in e and "kind" in e
                                           for e in ev):
        raise StateError(f"{p} must be a list of {{time_s, kind, message}}")
    return [e for e in ev if math.isfinite(float(e["time_s"]))]


# --------------------------------------------------------------------------------------------
# reading back (replay)
# --------------------------------------------------------------------------------------------

def decoded_messages(path: str | Path, topics: list[str] | None = None):
    """``(topic, log_time_ns, message)`` of ``path``: protobuf decoded with the file's own
    descriptors (``google.protobuf``), JSON parsed."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader

    classes: dict[int, object] = {}
    with open(path, "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages(topics=topics):
            if channel.message_encoding == "json":
                yield channel.topic, msg.log_time, json.loads(msg.data)
                continue
            if channel.message_encoding != "protobuf":
                raise StateError(f"{path}: {channel.topic} has encoding "
                                 f"{channel.message_encoding!r}")
            cls = classes.get(schema.id)
            if cls is None:
                fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                pool = descriptor_pool.DescriptorPool()
                for fd in fds.file:
                    pool.Add(fd)
                cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
                classes[schema.id] = cls
            yield channel.topic, msg.log_time, cls.FromString(msg.data)


def read_state(path: str | Path, model: mujoco.MjModel) -> dict[str, np.ndarray]:
    """``time``, ``qpos`` and (if the scene has mocap bodies) ``mocap_pos``/``mocap_quat`` of a
    ``log.mcap`` for ``model``: qpos from ``/joint_states`` (every step), mocap poses from ``/tf``
    (at its rate, held until the next transform)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no {path}")
    coords = {n: a for n, a, _ in joint_coordinate_names(model)}
    mocap_body = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b): int(model.body_mocapid[b])
                  for b in range(model.nbody) if model.body_mocapid[b] >= 0}
    times, rows, tf_t, tf_p, tf_q = [], [], [], [], []
    for topic, t, m in decoded_messages(path, ["/joint_states", "/tf"]):
        if topic == "/joint_states":
            q = np.full(model.nq, np.nan)
            for j in m.joints:
                if j.name in coords:
                    q[coords[j.name]] = j.position
            times.append(t * 1e-9)
            rows.append(q)
        elif mocap_body:
            p = np.zeros((model.nmocap, 3))
            qq = np.tile([1.0, 0, 0, 0], (model.nmocap, 1))
            for x in m.transforms:
                k = mocap_body.get(x.child_frame_id)
                if k is not None:
                    p[k] = (x.translation.x, x.translation.y, x.translation.z)
                    qq[k] = (x.rotation.w, x.rotation.x, x.rotation.y, x.rotation.z)
            tf_t.append(t * 1e-9)
            tf_p.append(p)
            tf_q.append(qq)
    if not rows:
        raise StateError(f"{path} has no /joint_states messages")
    out = {"time": np.array(times), "qpos": np.array(rows)}
    if np.isnan(out["qpos"]).any():
        raise StateError(f"{path}: /joint_states does not cover every qpos coordinate of the scene")
    if mocap_body:
        if not tf_t:
            raise StateError(f"{path} has no /tf for the scene's mocap bodies")
        k = np.clip(np.searchsorted(np.array(tf_t), out["time"] + 1e-12, side="right") - 1, 0,
                    len(tf_t) - 1)
        out["mocap_pos"] = np.array(tf_p)[k]
        out["mocap_quat"] = np.array(tf_q)[k]
    return out
