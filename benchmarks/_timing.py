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


# The same fixed work in every process, timed by the process itself: plain Python (scalar
# integer work) and float32 matrix products on one BLAS thread (wide SIMD, like llvmpipe's
# and XLA's kernels).
_JOBS = {
    "scalar": "x = 0\nfor i in range(5_000_000): x += i * i",
    "SIMD": "import numpy as np\na = np.ones((256, 256), np.float32)\nfor _ in range(800): a @ a",
}
_WRAP = "import time\nt0 = time.perf_counter()\n{job}\nprint(time.perf_counter() - t0)"


def run_together(code: str, k: int, delay: float, env: dict | None = None) -> list[float]:
    """Run ``code`` in ``k`` Python processes at once; each prints one number last.

    ``code`` may hold ``{start}``: a wall-clock moment ``delay`` seconds from now that every
    process waits for (after its imports and warm-up), so the timed parts run side by side
    whatever each process's start-up took. Returns each process's last printed number."""
    import subprocess
    import sys

    text = code.replace("{start}", repr(time.time() + delay))
    procs = [
        subprocess.Popen([sys.executable, "-c", text], stdout=subprocess.PIPE, text=True, env=env)
        for _ in range(k)
    ]
    return [float(p.communicate()[0].strip().splitlines()[-1]) for p in procs]


def _spin_times(k: int, job: str) -> list[float]:
    """Seconds each of ``k`` processes, started together, takes for the same job."""
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    imports = "import numpy as np\n" if "numpy" in _JOBS[job] else ""
    wait = "while time.time() < {start}: time.sleep(0.001)\n"
    code = "import time\n" + imports + wait + _WRAP.format(job=_JOBS[job])
    return run_together(code, k, delay=0.6, env=env)


def core_throughput(job: str = "SIMD", repeats: int = 3) -> tuple[int, float]:
    """(cores, how many cores' worth of work the machine does with all of them busy).

    One process per core runs the same job (timed by itself: no GIL, one BLAS thread); each
    one's speed against the job run alone is summed. With idle, separate cores that is the
    core count; cores shared with other guests or hyper-threads give less, and that, not
    the core count, bounds work spread over threads (llvmpipe's rasteriser threads)."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    cores = max(1, cores or 1)
    one = statistics.median(_spin_times(1, job)[0] for _ in range(repeats))
    busy = statistics.median(sum(one / t for t in _spin_times(cores, job)) for _ in range(repeats))
    return cores, busy


def core_line() -> str:
    """A note for the tables: the measured throughput of all cores busy at once."""
    parts = []
    for job in _JOBS:
        cores, busy = core_throughput(job)
        parts.append(f"{busy:.2f} ({job} work)")
    return (
        f"({cores} cores busy at once did the work of {' and '.join(parts)} cores, measured now "
        "with one process per core)"
    )
