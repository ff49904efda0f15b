"""Compiled kernel vs numpy reference vs the Pinocchio floor, as ratios measured in one run.

    python benchmarks/bench_kernel.py [--mjcf PATH] [--frame ee] [--number 2000] [--repeat 9]

- **floor**: ``pin.computeAllTerms`` + ``pin.computeMinverse`` called from Python on the same model
  (what any Pinocchio-based Python controller pays, no task quantities at all);
- **reference**: the readable numpy code (``backend="reference"``);
- **kernel**: the same public calls on a ``backend="compiled"`` model (``operational_space(data,
  …)``, ``ctl.compute(q, v)``), and the kernel's own parts.

Default robot: the 9-DOF Stanford platform and the reach scenario's controller (pose task +
base/arm coordination and joint-limit posture), as in ``opspace bench``. The functions are timed
round-robin (``repeat`` rounds of ``number`` calls each), so a load change on the machine hits
them alike; figures are the median over rounds (and the best round) of the mean time per call.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pinocchio as pin

from opspace import backend
from opspace.dynamics import operational_space
from opspace.model import RobotModel


def rounds(fns: dict, number: int, repeat: int, clock=time.perf_counter) -> dict[str, list]:
    for fn in fns.values():
        fn()
    out = {name: [] for name in fns}
    for _ in range(repeat):
        for name, fn in fns.items():
            t0 = clock()
            for _ in range(number):
                fn()
            out[name].append((clock() - t0) / number)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--mjcf", help="robot MJCF (default: the Stanford platform)")
    ap.add_argument("--frame", default="ee")
    ap.add_argument("--number", type=int, default=2000)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--clock", choices=["wall", "cpu"], default="wall",
                    help="cpu: this thread's CPU time (less sensitive to a loaded machine)")
    args = ap.parse_args(argv)
    if not backend.available():
        print("opspace._kernel is not built: nothing to compare")
        return 1

    if args.mjcf:
        path = args.mjcf
    else:
        from opspace import robots

        path = robots.stanford_platform_path()
    ref = RobotModel.from_mjcf(path, backend="reference")
    model = RobotModel.from_mjcf(path, backend="compiled")

    rng = np.random.default_rng(0)
    q = ref.neutral() + rng.uniform(-0.3, 0.3, ref.nq)
    v = rng.uniform(-0.5, 0.5, ref.nv)
    fid = ref.frame_id(args.frame)
    pm = ref.pin_model
    pd = pm.createData()

    def floor():
        pin.computeAllTerms(pm, pd, q, v)
        pin.computeMinverse(pm, pd, q)

    data_ref, data_k = ref.create_data(), model.create_data()
    ctl_ref, ctl_k = make_controller(ref, q, args.frame), make_controller(model, q, args.frame)
    k = data_k.kernel

    # same results (the tests check this thoroughly; here a guard against benchmarking nonsense)
    o_ref, o_k = (operational_space(d, q, v, args.frame) for d in (data_ref, data_k))
    assert np.allclose(o_k.Lambda, o_ref.Lambda, rtol=1e-9, atol=1e-9 * np.abs(o_ref.Lambda).max())
    tau_ref, tau_k = ctl_ref.compute(q, v), ctl_k.compute(q, v)
    assert np.allclose(tau_k, tau_ref, rtol=1e-9, atol=1e-9 * np.abs(tau_ref).max())

    plan = ctl_k._plan  # noqa: SLF001 - the kernel's part of the cycle, alone
    fns = {
        "floor": floor,
        "operational_space reference": lambda: operational_space(data_ref, q, v, args.frame),
        "operational_space kernel": lambda: operational_space(data_k, q, v, args.frame),
        "operational_space(RobotModel) kernel": lambda: operational_space(model, q, v, args.frame),
        "controller_cycle reference": lambda: ctl_ref.compute(q, v),
        "controller_cycle kernel": lambda: ctl_k.compute(q, v),
        "  kernel: update": lambda: k.update(q, v),
        "  kernel: operational_space only": lambda: k.operational_space(fid, [0, 1, 2, 3, 4, 5],
                                                                        1e-3),
        "  kernel: cycle only (tasks + hierarchy)": lambda: k.cycle(plan, None, ctl_k.rcond,
                                                                   ctl_k.tau_limit, False),
    }
    clock = time.perf_counter if args.clock == "wall" else time.thread_time
    res = rounds(fns, args.number, args.repeat, clock)
    med = {n: float(np.median(t)) for n, t in res.items()}
    best = {n: float(np.min(t)) for n, t in res.items()}
    f_med, f_best = med["floor"], best["floor"]
    print(f"{ref.name}: nq={ref.nq}, nv={ref.nv}, frame {args.frame!r}; {args.clock} clock")
    print(f"{'what':<44}{'median µs':>11}{'× floor':>9}{'best µs':>10}{'× floor':>9}")
    for n in fns:
        print(f"{n:<44}{med[n] * 1e6:>11.2f}{med[n] / f_med:>9.2f}"
              f"{best[n] * 1e6:>10.2f}{best[n] / f_best:>9.2f}")
    print(f"speed-up, median: operational_space "
          f"{med['operational_space reference'] / med['operational_space kernel']:.1f}×, "
          f"controller cycle {med['controller_cycle reference'] / med['controller_cycle kernel']:.1f}×")
    return 0


def make_controller(model: RobotModel, q, frame: str):
    """The reach scenario's controller on the platform; pose + nominal/limit posture elsewhere."""
    from opspace import WholeBodyController
    from opspace.behaviors import JointLimitAvoidance, NominalPosture
    from opspace.tasks import PoseTask, PostureTask

    if "base_x" in model.dof_names and frame == "ee":
        from opspace.recipes import reach_controller

        ctl, task = reach_controller(model)
    else:
        task = PoseTask(frame, kp_pos=100.0, kp_rot=100.0)
        posture = PostureTask([NominalPosture(model, model.neutral(), k=16.0),
                               JointLimitAvoidance(model)], kv=8.0)
        ctl = WholeBodyController(model, [task, posture])
    x, R = model.frame_pose(q, frame)
    task.set_target(x + 0.05, R)
    return ctl


if __name__ == "__main__":
    raise SystemExit(main())
