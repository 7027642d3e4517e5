"""Shared timing helper for the benchmark scripts (median of repeats, wall clock)."""

from __future__ import annotations

import os
import statistics
import time

REPEATS = int(os.environ.get("JAXWATER_BENCH_REPEATS", "5"))


def median_time(fn, repeats: int = REPEATS) -> float:
    """Median wall-clock seconds of ``fn()`` over ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _cpu_ticks():
    """(steal, total) jiffies of all CPUs from /proc/stat, or None off Linux."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    steal = fields[7] if len(fields) > 7 else 0
    return steal, sum(fields[:8])


class Steal:
    """The share of CPU time the hypervisor gave to other guests while the block ran.

    On a shared virtual machine that time is lost to every thread, so absolute timings drop
    with it while ratios taken in one run hold. ``str()`` is a line for the tables' notes."""

    def __enter__(self):
        self._t0 = _cpu_ticks()
        return self

    def __exit__(self, *exc):
        self._t1 = _cpu_ticks()

    @property
    def share(self) -> float | None:
        if self._t0 is None or self._t1 is None:
            return None
        total = self._t1[1] - self._t0[1]
        return (self._t1[0] - self._t0[0]) / total if total > 0 else None

    def __str__(self) -> str:
        s = self.share
        if s is None:
            return "(hypervisor steal: not measured on this system)"
        return f"(hypervisor steal while measuring: {100 * s:.0f} % of the CPU time)"
