"""Water solver speed: jaxwater.rollout vs the plain NumPy rule, and vs memory bandwidth;
and the wave term's cost (at most 30 % over c = 0 at 256^2 with K = 4).

Everything in one run, so the ratios hold even on a shared, noisy machine. Medians of
repeats. Run: python benchmarks/bench_water.py  (or python benchmarks/run.py for all).
"""

from __future__ import annotations

import os
import statistics
import time

import jax
import numpy as np
from _timing import REPEATS, median_time

import jaxwater as jw
from jaxwater import reference

GRIDS = [("paper pool 31x41", (15.0, 20.0), 0.5)] + [
    (f"{n}x{n}", (float(n - 1), float(n - 1)), 1.0) for n in (64, 128, 256, 512)
]
PUSHES = (1, 4, 16)


def memory_bandwidth(n_bytes: int = 256 * 2**20) -> float:
    """Measured bytes/s of NumPy ``a += b`` on float32 arrays (3 x n_bytes moved per pass)."""
    a = np.ones(n_bytes // 4, np.float32)
    b = np.ones(n_bytes // 4, np.float32)
    times = []
    for _ in range(REPEATS + 2):
        t0 = time.perf_counter()
        a += b
        times.append(time.perf_counter() - t0)
    return 3 * n_bytes / statistics.median(times[2:])  # read a, read b, write a


def _case(size, spacing, k, seed=0):
    mesh = jw.grid_mesh(size, spacing)
    rng = np.random.default_rng(seed)
    ex, ez = mesh.extent
    pts = np.column_stack(
        [rng.uniform(-ex / 3, ex / 3, k), np.zeros(k), rng.uniform(-ez / 3, ez / 3, k)]
    )
    nrm = np.tile([0.0, 1.0, 0.0], (k, 1))
    f = rng.uniform(5, 20, k)
    return mesh, pts, nrm, f


def bench_case(size, spacing, k):
    mesh, pts, nrm, f = _case(size, spacing, k)
    params = jw.WaterParams()
    pushes = jw.Pushes(pts, nrm, f)
    state = jw.WaterState.rest(mesh)
    v = mesh.n_vertices
    n_jax = max(20, int(4e7 // (v * (k + 2))))
    t0 = time.perf_counter()
    jax.block_until_ready(jw.rollout(params, mesh, state, pushes, n_jax)[0].displacement)
    first = time.perf_counter() - t0
    t_jax = median_time(
        lambda: jax.block_until_ready(
            jw.rollout(params, mesh, state, pushes, n_jax)[0].displacement
        )
    )
    compile_s = max(first - t_jax, 0.0)
    rest = np.asarray(mesh.rest, np.float32)
    u = np.zeros_like(rest)
    vel = np.zeros_like(rest)
    n_np = max(3, int(2e6 // (v * (k + 2))))
    p32, n32, f32 = pts.astype(np.float32), nrm.astype(np.float32), f.astype(np.float32)
    t_np = median_time(
        lambda: reference.water_rollout(rest, u, vel, p32, n32, f32, 20.0, 5.0, 1.0, 0.02, n_np),
        repeats=max(3, REPEATS // 2),
    )
    return {
        "vertices": v,
        "jax_steps_s": n_jax / t_jax,
        "numpy_steps_s": n_np / t_np,
        "compile_s": compile_s,
    }


def bench_wave_term(n: int = 256, k: int = 4, courant: float = 0.3, n_steps: int = 50) -> dict:
    """Rollout steps/s with c = 0 (the paper's rule) and with the wave term, in one run,
    interleaved so that all see the same machine load; medians and best of the repeats.

    Every row is `rollout` (the whole mesh scanned step by step), so the ratio is the wave
    term's own cost."""

    mesh, pts, nrm, f = _case((float(n - 1), float(n - 1)), 1.0, k)
    pushes = jw.Pushes(pts, nrm, f)
    state = jw.WaterState.rest(mesh)
    c = courant * mesh.spacing / 0.02
    paper = jw.WaterParams()
    cases = {
        "c = 0 (the paper's rule)": lambda: jw.rollout(paper, mesh, state, pushes, n_steps)[0],
        "reflecting": lambda: jw.rollout(
            jw.WaterParams(wave_speed=c), mesh, state, pushes, n_steps
        )[0],
        "absorbing": lambda: jw.rollout(
            jw.WaterParams(wave_speed=c, walls="absorbing"), mesh, state, pushes, n_steps
        )[0],
    }
    for fn in cases.values():
        jax.block_until_ready(fn())  # compile
    times = {name: [] for name in cases}
    for _ in range(4 * REPEATS):
        for name, fn in cases.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            times[name].append(time.perf_counter() - t0)
    return {
        "grid": f"{n}x{n}",
        "K": k,
        "courant": courant,
        "median_s": {name: statistics.median(t) / n_steps for name, t in times.items()},
        "best_s": {name: min(t) / n_steps for name, t in times.items()},
    }


def main_waves() -> dict:
    r = bench_wave_term()
    med, best = r["median_s"], r["best_s"]
    base = "c = 0 (the paper's rule)"
    print(f"\n## Wave term ({r['grid']}, K = {r['K']}, Courant {r['courant']})\n")
    print("| step | median ms/step | vs c = 0 | best ms/step | vs c = 0 |")
    print("|---|---:|---:|---:|---:|")
    for name in med:
        print(
            f"| {name} | {1e3 * med[name]:.3f} | {100 * (med[name] / med[base] - 1):+.0f}% | "
            f"{1e3 * best[name]:.3f} | {100 * (best[name] / best[base] - 1):+.0f}% |",
            flush=True,
        )
    return r


def main() -> list[dict]:
    main_waves()
    bw = memory_bandwidth()
    # Bytes a step must move at least: read and write u, v (6 floats) and read rest (3): 60 B.
    bytes_per_vertex_step = 60
    print(
        f"\n## Water rollout (jax {jax.__version__}, {jax.devices()[0].platform}, "
        f"{os.cpu_count()} cores); memory bandwidth (NumPy a += b): {bw / 1e9:.2f} GB/s\n"
    )
    print(
        "| grid | K | jax steps/s | jax Mvertex-steps/s | NumPy steps/s | jax / NumPy | "
        "% of bandwidth | compile s |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    rows = []
    for name, size, spacing in GRIDS:
        for k in PUSHES:
            r = bench_case(size, spacing, k)
            vs = r["jax_steps_s"] * r["vertices"]
            frac = vs * bytes_per_vertex_step / bw
            ratio = r["jax_steps_s"] / r["numpy_steps_s"]
            print(
                f"| {name} | {k} | {r['jax_steps_s']:,.0f} | {vs / 1e6:,.1f} | "
                f"{r['numpy_steps_s']:,.1f} | {ratio:,.1f}x | {100 * frac:.0f}% | "
                f"{r['compile_s']:.2f} |",
                flush=True,
            )
            rows.append({"grid": name, "K": k, **r, "ratio": ratio, "bandwidth_fraction": frac})
    return rows


if __name__ == "__main__":
    main()
