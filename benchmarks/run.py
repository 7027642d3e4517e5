"""Run every benchmark in one process, so all ratios come from the same run.

Each ``benchmarks/bench_*.py`` has a ``main()`` that prints a markdown table. Figures, not
pass/fail: these machines are shared and noisy, so compare ratios, not absolute times.
"""

from __future__ import annotations

import importlib.util
import pathlib
import sys
import time

HERE = pathlib.Path(__file__).resolve().parent
ORDER = ["bench_water", "bench_bodies", "bench_fit", "bench_sweep", "bench_render", "bench_play"]


def main(argv: list[str]) -> int:
    wanted = argv or [p.stem for p in sorted(HERE.glob("bench_*.py"))]
    wanted.sort(key=lambda n: ORDER.index(n) if n in ORDER else len(ORDER))
    from _timing import core_line

    # what the cores deliver with all of them busy (shared hosts and hyper-threads give less
    # than their count), measured before and after the benchmarks
    print(f"machine before: {core_line()}", flush=True)
    for name in wanted:
        spec = importlib.util.spec_from_file_location(name, HERE / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        t0 = time.perf_counter()
        mod.main()
        print(f"\n({name}: {time.perf_counter() - t0:.0f} s)", flush=True)
    print(f"\nmachine after: {core_line()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
