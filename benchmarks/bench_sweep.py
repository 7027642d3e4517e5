"""Sweep speed and memory: look atlases (`jaxwater.fit.sweep`) on 1 vs 2 CPU devices.

Same run, each device count in its own process (XLA_FLAGS=--xla_force_host_platform_device_
count=N, the flag must be set before JAX starts):
- rollouts/s and vertex-steps/s of a sweep of the paper pool (the landing test, m = 1, the
  push re-cast every step, 31 x 41 vertices, 500 steps) at batch sizes (points per chunk)
  1, 4, 16, 64, 256: each timed after a warm-up sweep of the same shape, median of repeats;
- the 64 x 64 (spring x damping) sweep of fitting/atlases/paper_pool.toml as a user runs it
  (the TOML's chunks of 256 points, compile included, no resume), wall time and rollouts/s;
- peak memory (RSS) of a process that sweeps a 10^4-point grid vs one that sweeps a
  10^6-point grid with the same chunk (a 3 x 3 pool, 10 steps, so the grids run in minutes):
  memory is bounded by the chunk, not the grid.
Run: python benchmarks/bench_sweep.py  (or python benchmarks/run.py bench_sweep).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BATCHES = (1, 4, 16, 64, 256)
REPEATS = int(os.environ.get("JAXWATER_BENCH_REPEATS", "3"))
N_VERTICES = 31 * 41
N_STEPS = 500


def _worker_speed() -> dict:
    from jaxwater.fit import load_sweep, sweep

    spec = load_sweep(ROOT / "fitting" / "atlases" / "paper_pool.toml")
    out = {"batches": {}}
    for b in BATCHES:
        grid = {"spring": {"log": [5.0, 80.0, b]}}
        sweep(spec.test, grid, fixed={"damping": 5.0}, chunk=b, progress=False)  # compile
        times = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            sweep(spec.test, grid, fixed={"damping": 5.0}, chunk=b, progress=False)
            times.append(time.perf_counter() - t0)
        out["batches"][b] = statistics.median(times)
    t0 = time.perf_counter()
    spec.run(progress=False, out=None)  # the TOML's chunk, as `jaxwater sweep` runs it
    out["grid64"] = time.perf_counter() - t0
    return out


def _worker_memory(n: int) -> dict:
    import resource

    from jaxwater.fit import SettlingTest, sweep

    test = SettlingTest(kind="landing", mass=1.0, duration=0.2, pool=(3.0, 3.0))
    side = int(round(n**0.5))
    t0 = time.perf_counter()
    sweep(
        test,
        {"spring": {"log": [5, 80, side]}, "damping": {"log": [0.5, 20, side]}},
        chunk=1024,
        progress=False,
    )
    return {
        "points": side * side,
        "seconds": time.perf_counter() - t0,
        "rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def _run(args: list[str], devices: int) -> dict:
    env = dict(os.environ)
    flags = os.environ.get("XLA_FLAGS", "")  # the caller's flags (an ISA cap, say) stay
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    p = subprocess.run(
        [sys.executable, __file__, *args], env=env, capture_output=True, text=True, check=False
    )
    if p.returncode:
        raise RuntimeError(p.stderr[-3000:])
    return json.loads(p.stdout.strip().splitlines()[-1])


def main() -> None:
    from _timing import Steal

    with Steal() as steal:
        speed = {d: _run(["--speed"], d) for d in (1, 2)}
        mem = {n: _run(["--memory", str(n)], 1) for n in (10**4, 10**6)}
    print("\n### Sweep of the paper pool (landing, 500 steps, 1271 vertices), CPU devices\n")
    print(
        "| points per chunk | 1 device rollouts/s | 2 devices rollouts/s | 2 / 1 "
        "| 1 device Mvertex-steps/s | 2 devices Mvertex-steps/s |"
    )
    print("|---:|---:|---:|---:|---:|---:|")
    for b in BATCHES:
        r1 = b / speed[1]["batches"][str(b)]
        r2 = b / speed[2]["batches"][str(b)]
        vs = N_VERTICES * N_STEPS / 1e6
        print(f"| {b} | {r1:.2f} | {r2:.2f} | {r2 / r1:.2f} | {r1 * vs:.1f} | {r2 * vs:.1f} |")
    print(
        "\n| 64 x 64 sweep (4096 points, the TOML's chunks of 256, compile included) | wall (s) "
        "| rollouts/s |"
    )
    print("|---|---:|---:|")
    for d in (1, 2):
        w = speed[d]["grid64"]
        print(f"| {d} device{'s' if d > 1 else ''} | {w:.1f} | {4096 / w:.1f} |")
    print("\n| grid (3 x 3 pool, 10 steps, chunks of 1024) | points | wall (s) | peak RSS (MiB) |")
    print("|---|---:|---:|---:|")
    for n, r in mem.items():
        print(f"| 10^{len(str(n)) - 1} | {r['points']} | {r['seconds']:.1f} | {r['rss_mib']:.0f} |")
    print(f"\n{steal}")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--speed":
        print(json.dumps(_worker_speed()))
    elif len(sys.argv) > 1 and sys.argv[1] == "--memory":
        print(json.dumps(_worker_memory(int(sys.argv[2]))))
    else:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        main()
