"""``opspace bench``: timings as ratios to baselines measured in the same run, same process.

The benchmarks, in one place and imported by nothing but the command line (lazily) and the
scripts of ``benchmarks/``: this module (the operational-space suite, :func:`timeit`,
:func:`main`), :mod:`opspace.bench.strips` (the strip update), :mod:`opspace.bench.cooperation`
(team cycles, bus round trips), :mod:`opspace.bench.humanoid` (the humanoid's cycle),
:mod:`opspace.bench.envs` (Gymnasium environment steps per second).

Baselines for the operational-space computation of the 9-DOF Stanford platform's effector:

- **floor** — what any Pinocchio-based Python controller pays: ``computeAllTerms`` +
  ``computeMinverse`` on the same model (no task quantities at all);
- **naive numpy** — the textbook formulas with explicit inverses
  (``inv(A)``, ``inv(J A⁻¹ Jᵀ)``) on Pinocchio's ``A``, ``b + g`` and ``J``;
- **MuJoCo style** — what robosuite and mjctrl do: ``mj_forward``, ``mj_jacSite``, ``mj_solveM``
  and an explicit ``inv`` of ``J A⁻¹ Jᵀ``.

Each figure is the median over repeats of the mean time per call, in this thread's CPU time
(``time.thread_time``: the machines are shared, and other processes' load does not count);
ratios are to the floor measured in the same run.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

__all__ = ["SUITES", "timeit", "operational_space_suite", "main"]


def timeit(fn: Callable[[], object], *, number: int, repeat: int,
           clock: Callable[[], float] = time.thread_time) -> float:
    """Median over ``repeat`` runs of the mean time (s, ``clock``) of ``fn()`` over ``number`` calls."""
    fn()
    times = []
    for _ in range(repeat):
        t0 = clock()
        for _ in range(number):
            fn()
        times.append((clock() - t0) / number)
    return float(np.median(times))


def operational_space_suite(number: int = 2000, repeat: int = 7) -> dict:
    """Floor, naive, MuJoCo style, ``operational_space`` (given a RobotData, and given the
    RobotModel) and a full controller cycle (9 DOF)."""
    import mujoco
    import pinocchio as pin

    from opspace import WholeBodyController, robots
    from opspace.dynamics import operational_space
    from opspace.recipes import reach_controller

    model = robots.stanford_platform()
    pm = model.pin_model
    pd = pm.createData()
    rng = np.random.default_rng(0)
    q = model.neutral() + rng.uniform(-0.3, 0.3, model.nq)
    v = rng.uniform(-0.5, 0.5, model.nv)
    fid = model.frame_id("ee")
    world = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

    def floor():
        pin.computeAllTerms(pm, pd, q, v)
        pin.computeMinverse(pm, pd, q)

    def naive():
        pin.computeAllTerms(pm, pd, q, v)
        pin.updateFramePlacements(pm, pd)
        A = pd.M + np.triu(pd.M, 1).T
        g = pin.computeGeneralizedGravity(pm, pd, q)
        J = pin.getFrameJacobian(pm, pd, fid, world)
        pin.forwardKinematics(pm, pd, q, v, np.zeros(model.nv))
        Jdv = pin.getFrameClassicalAcceleration(pm, pd, fid, world).vector
        Ainv = np.linalg.inv(A)
        Lam = np.linalg.inv(J @ Ainv @ J.T)
        Jbar = Ainv @ J.T @ Lam
        N = np.eye(model.nv) - Jbar @ J
        mu = Jbar.T @ (pd.nle - g) - Lam @ Jdv
        p = Jbar.T @ g
        return Lam, Jbar, N, mu, p

    mj = mujoco.MjModel.from_xml_path(str(model.mjcf_path))
    md = mujoco.MjData(mj)
    md.qpos[:] = q
    md.qvel[:] = v
    sid = mujoco.mj_name2id(mj, mujoco.mjtObj.mjOBJ_SITE, "ee")
    jacp, jacr = np.zeros((3, mj.nv)), np.zeros((3, mj.nv))
    J6 = np.zeros((6, mj.nv))
    JMinv = np.zeros((6, mj.nv))  # rows: (A⁻¹ Jᵀ)ᵀ = J A⁻¹

    def mujoco_style():
        mujoco.mj_forward(mj, md)
        mujoco.mj_jacSite(mj, md, jacp, jacr, sid)
        J6[:3], J6[3:] = jacp, jacr
        mujoco.mj_solveM(mj, md, JMinv, J6)
        Lam = np.linalg.inv(J6 @ JMinv.T)
        Jbar = JMinv.T @ Lam
        N = np.eye(mj.nv) - Jbar @ J6
        return Lam, Jbar, N

    data = model.create_data()

    def ours():
        return operational_space(data, q, v, "ee")

    def ours_model():  # the README's first call: the model's own data, no RobotData in sight
        return operational_space(model, q, v, "ee")

    ctl, task = reach_controller(model)
    x, R = model.frame_pose(q, "ee")
    task.set_target(x + 0.05, R)
    assert isinstance(ctl, WholeBodyController)

    def cycle():
        return ctl.compute(q, v)

    res = {}
    for name, fn in [("floor", floor), ("naive_numpy", naive), ("mujoco_style", mujoco_style),
                     ("operational_space", ours), ("operational_space(RobotModel)", ours_model),
                     ("controller_cycle", cycle)]:
        res[name] = timeit(fn, number=number, repeat=repeat)
    return res


def _print_core(res: dict) -> None:
    floor = res["floor"]
    print("Operational space of the 9-DOF Stanford platform effector (one process, one run, "
          "thread CPU time)")
    print(f"{'what':<30}{'time (µs)':>12}{'ratio to floor':>18}")
    for k, t in res.items():
        print(f"{k:<30}{t * 1e6:>12.2f}{t / floor:>18.2f}")


def _print_rows(title: str, rows: list[dict], keys: list[str]) -> None:
    print(title)
    print("".join(f"{k:>16}" for k in keys))
    for r in rows:
        print("".join(f"{r[k]:>16.3f}" if isinstance(r[k], float) else f"{r[k]:>16}" for k in keys))


SUITES = ("core", "strips", "cooperation", "humanoid", "envs")


def main(quick: bool = False, out: str | None = None, suites: tuple[str, ...] = SUITES) -> int:
    """Run the benchmark suites and print them; ``out`` also writes them as JSON."""
    payload: dict = {}
    if "core" in suites:
        number, repeat = (300, 3) if quick else (2000, 7)
        res = operational_space_suite(number, repeat)
        _print_core(res)
        payload["core"] = {k: {"us": t * 1e6, "ratio_to_floor": t / res["floor"]}
                           for k, t in res.items()}
    if "strips" in suites:
        from opspace.bench.strips import suite as strip_suite

        res = strip_suite(quick=quick)
        for robot in ("platform", "humanoid27"):
            if robot in res:
                _print_rows(f"\nElastic strip update, {robot} (ratio to K × (FK + Jacobians))",
                            res[robot], ["K", "obstacles", "control_points", "update_ms",
                                         "update_ref_ms", "floor_ms", "ratio", "ratio_ref",
                                         "speedup", "rate_hz"])
        payload["strips"] = res
    if "cooperation" in suites:
        from opspace.bench.cooperation import suite as coop_suite

        res = coop_suite(quick=quick)
        print("\nCooperation")
        print(json.dumps(res, indent=1, default=float))
        payload["cooperation"] = res
    if "humanoid" in suites:
        from opspace.bench.humanoid import suite as humanoid_suite

        res = humanoid_suite(number=100 if quick else 500, repeat=3 if quick else 5)
        print("\n24-DOF humanoid controller cycle (4 levels) vs its Pinocchio floor")
        print(json.dumps(res, indent=1, default=float))
        payload["humanoid"] = res
    if "envs" in suites:
        from opspace.bench.envs import suite as env_suite

        res = env_suite(quick=quick)
        print("\nGymnasium environments at 20 Hz (thread CPU time; overhead vs the bare session)")
        print(json.dumps(res, indent=1, default=float))
        payload["envs"] = res
    if out:
        Path(out).write_text(json.dumps(payload, indent=2, default=float) + "\n")
    return 0
