"""Benchmark: the 24-DOF humanoid's controller cycle as a ratio to the Pinocchio floor.

Everything is measured in this process, in this run, on this thread's CPU time (see
:func:`opspace.bench.humanoid.suite`):

- floor — ``pin.computeAllTerms`` + ``pin.computeMinverse`` on the humanoid's model, what any
  Pinocchio-based controller pays before computing a single task quantity;
- cycle — ``WholeBodyController.compute`` with the scenario's four levels (hands 12-D, gaze 2-D,
  torso 2-D, posture with nominal posture + joint limits + self-collision), with the compiled
  kernel (one ``Kernel.cycle`` call) and with the numpy reference (``OPSPACE_KERNEL=0``'s code);
- update — the kernel's ``RobotData.update`` alone (A, A⁻¹, b + g);
- plant step and loop (cycle + ``mj_step``), and the real-time factor they allow at 1 kHz.

Targets (issue #5): cycle ≤ 2 × floor; ``opspace run humanoid`` real-time factor ≥ 10 on one
core. ``--run SECONDS`` also runs the scenario (no video) and reports its measured real-time
factor. Usage::

    python benchmarks/bench_humanoid.py [--quick] [--run 2.0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true", help="fewer repetitions")
    p.add_argument("--run", type=float, default=0.0, metavar="SECONDS",
                   help="also run the scenario for this long and report its real-time factor")
    p.add_argument("--hierarchy", default="levels", choices=["levels", "paper"])
    p.add_argument("--json", help="write the results here")
    args = p.parse_args(argv)

    from opspace.bench.humanoid import suite
    from opspace.scenarios import humanoid

    number, repeat = (100, 3) if args.quick else (1000, 7)
    res = suite(number=number, repeat=repeat, hierarchy=args.hierarchy)
    print(f"humanoid ({res['dof']} DOF, {res['levels']} levels, "
          f"{res['self_collision_active_pairs']} self-collision pairs active), one process, "
          "thread CPU time")
    print(f"{'what':<40}{'time (µs)':>11}{'/ floor':>9}")
    for key, label in (("floor", "floor: computeAllTerms + Minverse"),
                       ("cycle", "controller cycle, compiled kernel"),
                       ("update", "  of which RobotData.update"),
                       ("cycle_reference", "controller cycle, numpy reference"),
                       ("plant_step", "plant step (mj_step)"),
                       ("loop", "loop: kernel cycle + step")):
        print(f"{label:<40}{res[key]:>11.1f}{res[key] / res['floor']:>9.2f}")
    print(f"cycle / floor = {res['ratio_cycle_to_floor']:.2f} kernel, "
          f"{res['ratio_reference_to_floor']:.2f} numpy reference (target ≤ 2)")
    print(f"real-time factor the loop allows = {res['realtime_factor_estimate']:.1f} (target ≥ 10)")
    if args.run > 0:
        from opspace.scenarios import RunConfig

        with tempfile.TemporaryDirectory() as tmp:
            cfg = RunConfig(out=Path(tmp), duration=args.run, progress=False, video=False,
                            options={"hierarchy": args.hierarchy})
            metrics = humanoid.run(cfg)
        res["run_realtime_factor"] = metrics["realtime_factor"]
        res["run_realtime_factor_cpu"] = metrics.get("realtime_factor_cpu")
        res["run_duration_s"] = metrics["duration_s"]
        print(f"opspace run humanoid ({args.run:g} s, with in-run checks and logging): "
              f"real-time factor {metrics['realtime_factor']:.2f} wall, "
              f"{metrics.get('realtime_factor_cpu', float('nan')):.2f} CPU")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
