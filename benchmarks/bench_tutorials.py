"""Benchmark of the notebook pool widget (tutorial 08): time per frame of `PoolWidget`, split
into the physics (`scene.advance`, steps_per_frame steps) and the render + GL-thread hop, and
the JPEG encoding jupyter-rfb does before sending a frame. Figures, not pass/fail.

Run: ``python benchmarks/bench_tutorials.py``.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

REPEATS = 30


def _median_ms(fn, repeats: int = REPEATS) -> float:
    fn()  # warm (compile, first upload)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000 * statistics.median(times)


def main() -> None:
    from jupyter_rfb._utils import array2compressed

    from jaxwater import scene as sc
    from jaxwater.notebook import PoolWidget

    rows = []
    for w, h in [(480, 270), (640, 360), (960, 540)]:
        pool = PoolWidget(width=w, height=h)
        frame_ms = _median_ms(lambda pool=pool: pool.tick(1))

        def physics(pool=pool):
            st = sc.advance(pool.scene, pool.state, pool.move, pool.steps_per_frame)
            st.water.displacement.block_until_ready()

        physics_ms = _median_ms(physics)
        frame = pool.tick(1)
        jpeg_ms = _median_ms(lambda frame=frame: array2compressed(frame, 80))
        size_kb = len(array2compressed(frame, 80)[1]) / 1024
        pool.close()
        rows.append((w, h, frame_ms, physics_ms, jpeg_ms, size_kb))
    print(f"\n### PoolWidget frames (median of {REPEATS}, steps_per_frame = 2)\n")
    print(
        "| size | frame (ms) | physics (ms) | render + GL thread (ms) | JPEG q80 (ms) | JPEG (KiB) | fps without JPEG | frame / 640x360 |"
    )
    print("|---|---|---|---|---|---|---|---|")
    ref = next(r[2] for r in rows if r[:2] == (640, 360))
    for w, h, f, p, j, kb in rows:
        print(
            f"| {w}x{h} | {f:.1f} | {p:.1f} | {max(f - p, 0.0):.1f} | {j:.1f} | {kb:.0f} | "
            f"{1000 / f:.0f} | {f / ref:.2f} |"
        )
    print(f"\n(numpy {np.__version__}; physics is scene.advance on the paper pool with waves)")


if __name__ == "__main__":
    main()
