"""Strip update timing: ``suite()`` returns timings as ratios to the kinematics floor.

Floor: what any Pinocchio-based strip pays at least — ``K`` calls of
``pinocchio.computeJointJacobians`` (forward kinematics + all joint Jacobians) for the K
configurations, measured in the same process. The strip update (:meth:`ElasticStrip.update`:
batched kinematics of all control points, broad-phase clearance and repulsion, internal forces,
``Jᵀ F``, task projection, tunnel check, insertion/removal) is timed on the same K.

Robots: the 9-DOF Stanford platform (transport task), and a generated 27-DOF humanoid-like tree
(3-DOF waist, 2-DOF neck, two 7-DOF arms, two 4-DOF legs) of capsules, spacing = its plan's
longest step. Obstacles: spheres spread around the strip (a fixed random layout per count).
Times are this thread's CPU time per update (``time.thread_time``), immune to other processes on
a shared machine. Each row times the update
twice on the same strip and obstacles: with the compiled kernel (``opspace._strips``, when built)
and with the numpy reference (``OPSPACE_KERNEL=0``).
"""

from __future__ import annotations

import time

import mujoco
import numpy as np

from opspace import backend
from opspace.model import RobotModel
from opspace.strips.geometry import Obstacles
from opspace.strips.hull import protective_hull_from_mujoco
from opspace.strips.kinematics import BatchKinematics
from opspace.strips.strip import ElasticStrip, StripParams

__all__ = ["suite", "humanoid_mjcf", "time_update"]

#: the clock of the timings: this thread's CPU time (on a shared machine the wall clock also
#: counts other processes' time slices; on an idle core the two agree)
_clock = time.thread_time


def humanoid_mjcf() -> str:
    """A 27-DOF humanoid-like tree of capsules (hinges only), as MJCF text."""
    def chain(name, n, axis_cycle, length, radius, pos, indent):
        xml, close = "", ""
        for i in range(n):
            ax = axis_cycle[i % len(axis_cycle)]
            p = pos if i == 0 else f"0 0 {-length:.3f}"
            xml += (f'{indent}<body name="{name}{i}" pos="{p}">'
                    f'<joint name="{name}_j{i}" type="hinge" axis="{ax}" range="-2 2"/>'
                    f'<geom type="capsule" fromto="0 0 0 0 0 {-length:.3f}" size="{radius}"/>'
                    f'<inertial pos="0 0 {-length / 2:.3f}" mass="1" diaginertia="0.02 0.02 0.005"/>\n')
            close = "</body>" + close
        return xml + indent + close + "\n"

    arm = ["0 1 0", "1 0 0", "0 0 1"]
    body = ('<body name="pelvis" pos="0 0 0">'
            '<geom type="sphere" size="0.1" pos="0 0 0.95"/>\n'
            '<body name="torso" pos="0 0 1.0">'
            '<joint name="waist_z" type="hinge" axis="0 0 1"/>'
            '<joint name="waist_y" type="hinge" axis="0 1 0"/>'
            '<joint name="waist_x" type="hinge" axis="1 0 0"/>'
            '<geom type="capsule" fromto="0 0 0 0 0 0.5" size="0.15"/>'
            '<inertial pos="0 0 0.25" mass="20" diaginertia="1 1 0.5"/>\n'
            '<body name="head" pos="0 0 0.6"><joint name="neck_z" type="hinge" axis="0 0 1"/>'
            '<joint name="neck_y" type="hinge" axis="0 1 0"/>'
            '<geom type="sphere" size="0.12"/>'
            '<inertial pos="0 0 0" mass="3" diaginertia="0.02 0.02 0.02"/></body>\n'
            + chain("larm", 7, arm, 0.25, 0.05, "0 0.25 0.45", "  ")
            + chain("rarm", 7, arm, 0.25, 0.05, "0 -0.25 0.45", "  ")
            + "</body>\n"
            + chain("lleg", 4, arm, 0.4, 0.07, "0 0.12 0.95", "")
            + chain("rleg", 4, arm, 0.4, 0.07, "0 -0.12 0.95", "")
            + "</body>\n")
    return f'<mujoco model="humanoid27"><worldbody>{body}</worldbody></mujoco>'


def _model_from_xml(xml: str, backend: str | None = None):
    import tempfile
    from pathlib import Path

    path = Path(tempfile.gettempdir()) / "opspace_bench_humanoid27.xml"
    path.write_text(xml)
    return RobotModel.from_mjcf(path, backend=backend)


def _obstacles(n: int, centre, spread, seed: int = 0, strip: ElasticStrip | None = None,
               clearance: float = 0.1) -> Obstacles:
    """n spheres (r = 0.12 m) at random around ``centre``; with ``strip``, only where they keep
    ``clearance`` (m) from every control sphere (the update then does its full work: no failure
    returns early, every pair within the influence distance is evaluated)."""
    rng = np.random.default_rng(seed)
    keep = np.zeros((0, 3))
    pts = None if strip is None else strip.kin.points(strip.Q).reshape(-1, 3)
    rad = None if strip is None else np.tile(strip.kin.radii, strip.n)
    for _ in range(200):
        c = np.asarray(centre) + rng.uniform(-1, 1, (4 * n, 3)) * np.asarray(spread)
        if pts is not None:
            d = np.linalg.norm(c[:, None] - pts[None], axis=2) - rad[None] - 0.12
            c = c[d.min(axis=1) >= clearance]
        keep = np.vstack([keep, c])[:n]
        if keep.shape[0] >= n:
            break
    return Obstacles(sphere_centres=keep, sphere_radii=np.full(keep.shape[0], 0.12))


def time_update(strip: ElasticStrip, obstacles: Obstacles, number: int = 50,
                repeat: int = 5) -> float:
    """Least over ``repeat`` of the mean CPU time (s) of one update (state restored each time):
    the least disturbed estimate on a shared machine, as ``timeit`` recommends."""
    Q, rest, tg = strip.Q.copy(), strip.rest.copy(), strip.targets
    times = []
    for _ in range(repeat):
        t0 = _clock()
        for _ in range(number):
            strip.update(obstacles)
            strip.Q, strip.rest, strip.targets = Q.copy(), rest.copy(), tg
        times.append((_clock() - t0) / number)
    return float(np.min(times))


def _floor(model: RobotModel, Q: np.ndarray, number: int, repeat: int) -> float:
    import pinocchio as pin

    pm = model.pin_model
    pd = pm.createData()
    times = []
    for _ in range(repeat):
        t0 = _clock()
        for _ in range(number):
            for q in Q:
                pin.computeJointJacobians(pm, pd, q)
        times.append((_clock() - t0) / number)
    return float(np.min(times))


def _both(make, kins):
    """(``make(kin)`` on the compiled model's kinematics or None if the kernel is not built,
    the same strip on the reference model's); ``kins`` = :func:`_kinematics`."""
    return None if kins[0] is None else make(kins[0]), make(kins[1])


def _kinematics(load, **hull):
    """(kinematics of the robot ``load(backend)`` loads with the compiled backend, or None if
    the strip kernel is not built; the same with the reference backend)."""
    kins = []
    for b in ("compiled", "reference"):
        if b == "compiled" and not (backend.available() and backend.strips_kernel(b)):
            kins.append(None)
            continue
        model = load(b)
        mj = mujoco.MjModel.from_xml_path(str(model.mjcf_path))
        kins.append(BatchKinematics(model, protective_hull_from_mujoco(mj, **hull)))
    return kins


def _row(strip, ref, obs, model, number, repeat, P) -> dict:
    """One table row: kernel and reference update times (ms), ratios to the floor (measured
    just before, on the same configurations), rates (Hz)."""
    t_ref = time_update(ref, obs, number, repeat)
    fl = _floor(model, ref.Q, number, repeat)
    t = time_update(strip, obs, number, repeat) if strip is not None else t_ref
    return {"K": ref.n, "obstacles": obs.n, "control_points": P, "kernel": strip is not None,
            "update_ms": t * 1e3, "update_ref_ms": t_ref * 1e3, "floor_ms": fl * 1e3,
            "ratio": t / fl, "ratio_ref": t_ref / fl, "speedup": t_ref / t, "rate_hz": 1.0 / t}




def suite(quick: bool = False) -> dict:
    """Timings (ms) and ratios to the floor for K configurations × obstacle counts, both robots.

    Returns ``{"platform": [rows], "humanoid27": [rows], "target": {...}}``; each row has K,
    obstacles, control points, update_ms (the kernel; the reference if it is not built),
    update_ref_ms (numpy reference), floor_ms, ratio, ratio_ref, speedup, rate_hz.
    """
    number, repeat = (20, 5) if quick else (40, 7)
    Ks = (10, 30, 60) if quick else (10, 20, 30, 45, 60)
    Ns = (1, 20, 100) if quick else (1, 5, 20, 50, 100)
    out: dict = {}
    from opspace import robots
    from opspace.strips.scenario import platform_strip

    kins = _kinematics(lambda b: robots.stanford_platform(backend=b))
    kin = kins[1]
    model = kin.model
    rows = []
    for K in Ks:
        L = 0.15 * (K - 1)
        params = StripParams(spacing=0.15, max_configs=max(80, 2 * K))

        def make(kin, params=params, L=L):
            return platform_strip(kin.model, (-L / 2, 0.0, 0.0), (L / 2, 0.0, 0.0), params,
                                  kin=kin)[1]

        strip, ref = _both(make, kins)
        for N in Ns:
            obs = _obstacles(N, (0.0, 0.0, 0.6), (L / 2 + 0.5, 1.5, 0.6), seed=N, strip=strip)
            rows.append(_row(strip, ref, obs, model, number, repeat, kin.P))
    out["platform"] = rows
    hkins = _kinematics(lambda b: _model_from_xml(humanoid_mjcf(), b), max_overshoot=0.03)
    hkin = hkins[1]
    hm = hkin.model
    rows = []
    for K in Ks:
        q0 = np.zeros(hm.nq)
        q1 = np.full(hm.nq, 0.3)
        # spacing = the plan's longest step: nothing inserted or removed, and the clearance cap
        # max(d0, 2 spacing) stays d0 (a huge spacing would make every pair "near")
        plan = np.linspace(q0, q1, K)
        step = float(np.linalg.norm(np.diff(hkin.points(plan), axis=0), axis=2).max())
        params = StripParams(spacing=1.01 * step, max_configs=max(80, 2 * K))

        def make(kin, params=params, plan=plan):
            return ElasticStrip(kin, plan, params)

        strip, ref = _both(make, hkins)
        for N in Ns:
            obs = _obstacles(N, (0.0, 0.0, 1.0), (1.5, 1.5, 1.0), seed=N, strip=strip)
            rows.append({**_row(strip, ref, obs, hm, number, repeat, hkin.P), "dof": hm.nv})
    out["humanoid27"] = rows
    tgt = [r for r in out["platform"] if r["K"] == 30 and r["obstacles"] == 20]
    if tgt:
        r = tgt[0]
        out["target"] = {"K": 30, "obstacles": 20, "rate_hz": r["rate_hz"],
                         "meets_1khz": r["rate_hz"] >= 1000.0, "ratio": r["ratio"],
                         "meets_3x_floor": r["ratio"] <= 3.0}
    return out
