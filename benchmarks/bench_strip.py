"""Elastic-strip update time vs configurations, obstacles and robot size, as ratios to the
kinematics floor (K × pinocchio.computeJointJacobians), for the compiled kernel and the numpy
reference. Run: python benchmarks/bench_strip.py [--quick]."""

from __future__ import annotations

import json
import sys

from opspace.bench.strips import suite


def main() -> None:
    res = suite(quick="--quick" in sys.argv)
    for robot in ("platform", "humanoid27"):
        print(f"== {robot}")
        print(f"{'K':>4} {'obst':>5} {'P':>4} {'kernel ms':>10} {'numpy ms':>9} {'floor ms':>9} "
              f"{'ratio':>6} {'np ratio':>8} {'speedup':>7} {'Hz':>7}")
        for r in res[robot]:
            print(f"{r['K']:>4} {r['obstacles']:>5} {r['control_points']:>4} {r['update_ms']:>10.4f} "
                  f"{r['update_ref_ms']:>9.3f} {r['floor_ms']:>9.4f} {r['ratio']:>6.2f} "
                  f"{r['ratio_ref']:>8.1f} {r['speedup']:>7.1f} {r['rate_hz']:>7.0f}")
    print(json.dumps(res.get("target", {}), indent=1))
    if "--json" in sys.argv:
        print(json.dumps(res))


if __name__ == "__main__":
    main()
