"""What the finite-state guard and the chunks cost: a guarded, chunked run against one scan.

`jaxwater.rollout` and `jaxwater.scene.simulate` run a concrete long run in chunks (one
compiled call each, checked finite between them, so that Ctrl-C stops it). Here the same
runs are timed both ways, interleaved, in one process: the ratio is chunked / one scan
(1.00 = free). Medians of repeats. Run: python benchmarks/bench_guard.py
"""

from __future__ import annotations

import statistics
import time

import jax

import jaxwater as jw
from jaxwater import _water
from jaxwater import scene as S

try:
    from _timing import REPEATS, Steal
except ImportError:  # run from elsewhere
    REPEATS, Steal = 5, None


def _pair(a, b, repeats):
    """Interleaved medians (seconds) of a() and b()."""
    ta, tb = [], []
    for _ in range(repeats):
        for fn, out in ((a, ta), (b, tb)):
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            out.append(time.perf_counter() - t0)
    return statistics.median(ta), statistics.median(tb)


def _rollout_case(name, size, spacing, n, record):
    mesh = jw.grid_mesh(size, spacing)
    params = jw.WaterParams(spring=20.0, damping=5.0)
    state = jw.WaterState.rest(mesh)
    pushes = jw.Pushes.at([[0.3, 0.0, -0.2]], [19.62])
    rec = jw.probe([mesh.nearest_vertex(0.3, -0.2)]) if record == "probe" else None
    chunk = _water._chunk_steps(mesh.n_vertices, 1)

    def one():  # the plain scan: one compiled call, no guard
        return _water._rollout(params, mesh, state, pushes, n, rec, 1, False)

    def chunked():
        return jw.rollout(params, mesh, state, pushes, n, record=rec)

    one(), chunked()  # compile both
    t1, tc = _pair(one, chunked, REPEATS)
    chunks = -(-n // chunk)
    return f"| rollout {name}, {record} | {n} | {chunks} x {chunk} | {t1:.3f} | {tc:.3f} | {tc / t1:.3f} |"


def _simulate_case(n):
    scene = S.paper_pool()
    ctrl = S.Controls.idle(n)
    old = S._SCENE_CHUNK

    def run(chunk):
        S._SCENE_CHUNK = chunk
        try:
            return S.simulate(scene, ctrl, record="bodies")
        finally:
            S._SCENE_CHUNK = old

    def one():
        return run(n)  # one chunk of all: the one-scan program

    def chunked():
        return run(old)

    one(), chunked()
    t1, tc = _pair(one, chunked, max(3, REPEATS // 2))
    chunks = -(-n // old)
    return f"| simulate paper pool, bodies | {n} | {chunks} x {old} | {t1:.3f} | {tc:.3f} | {tc / t1:.3f} |"


def main() -> None:
    print("\n## The finite-state guard and chunked runs (chunked / one scan; 1.00 = free)\n")
    print("| run | steps | chunks x steps | one scan (s) | chunked + guard (s) | ratio |")
    print("|---|---|---|---|---|---|")
    steal = Steal() if Steal else None
    if steal:
        steal.__enter__()
    rows = [
        _rollout_case("paper pool 31x41", (15.0, 20.0), 0.5, 200_000, "none"),
        _rollout_case("paper pool 31x41", (15.0, 20.0), 0.5, 200_000, "probe"),
        _rollout_case("256x256", (255.0, 255.0), 1.0, 4_000, "none"),
        _simulate_case(4096),
    ]
    for r in rows:
        print(r, flush=True)
    if steal:
        steal.__exit__(None, None, None)
        print(f"\nMedians of interleaved repeats in one process {steal}.")


if __name__ == "__main__":
    main()
