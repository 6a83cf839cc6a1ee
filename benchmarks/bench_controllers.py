"""DVMPC solver benchmark (issue #4): ``python benchmarks/bench_controllers.py [--quick] [--json]``.

Same as ``pneumpc bench``; the logic lives in :mod:`pneumpc.bench.solve_time`.
"""

from __future__ import annotations

import sys

from pneumpc.cli.bench import bench

if __name__ == "__main__":
    bench.main(args=sys.argv[1:], prog_name="bench_controllers.py")
