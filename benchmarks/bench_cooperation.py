"""Cooperation benchmark: team control cycle (2 and 3 robots) vs the robots' own cycles, and the
Zenoh bus round trip between two processes at 1 kHz.

    python benchmarks/bench_cooperation.py [--quick] [--json] [--out FILE]

Targets: team cycle ≤ 2 × Σ robots' own cycles; Zenoh p99 round trip ≤ 1 ms on loopback.
"""

import json
import sys
from pathlib import Path

from opspace.bench.cooperation import main, suite

if __name__ == "__main__":
    if "--out" in sys.argv:
        i = sys.argv.index("--out")
        res = suite(quick="--quick" in sys.argv)
        Path(sys.argv[i + 1]).write_text(json.dumps(res, indent=2) + "\n")
        print(json.dumps(res, indent=2))
        sys.exit(0)
    sys.exit(main(sys.argv[1:]))
