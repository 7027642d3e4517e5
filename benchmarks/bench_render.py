"""Benchmark of jaxwater.render: frames per second, headless (EGL; llvmpipe on a CPU-only machine).

Rows: the paper pool (31 x 41 vertices) with three bodies, all passes (ripples, opaque,
water) at 1280 x 720 with the readback, one `render` call a frame and as a sequence
(`render_frames`: every other frame in its helper process, each frame's drawing overlapping
another's rasterising), in alternating blocks; the same at 640 x 360; a 256 x 256 vertex mesh with
the same bodies at 1280 x 720; and a pyvista off-screen screenshot of that 256^2 mesh at
1280 x 720 (update the points, render, read back), all in the same run; then the paper pool's
frame split into its passes. Medians over repeats; CPU ms per frame counts all threads
(llvmpipe rasterises on every core), and is the steadier figure on a shared machine.
"""

from __future__ import annotations

import itertools
import os
import resource
import time

import numpy as np


def _cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def _helper_cpu(renderer) -> float:
    """CPU seconds of a renderer's render_frames helper process so far (0 without one)."""
    h = getattr(renderer, "_helper", None)
    if h is None:
        return 0.0
    try:
        with open(f"/proc/{h._proc.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _time_frames(fn, n_frames: int, repeats: int = 5):
    fn(0)
    fn(1)  # warm: shader variants compile on first use
    walls, cpus, mains = [], [], []
    k = 2
    for _ in range(repeats):
        c0, m0, t0 = _cpu(), time.thread_time(), time.perf_counter()
        for _ in range(n_frames):
            fn(k)
            k += 1
        walls.append((time.perf_counter() - t0) / n_frames)
        cpus.append((_cpu() - c0) / n_frames)
        mains.append((time.thread_time() - m0) / n_frames)
    return float(np.median(walls)), float(np.median(cpus)), float(np.median(mains))


def _renderer_case(width, height, scene, n_frames):
    from jaxwater import render as R

    r = R.Renderer(width, height)
    rip = R.Ripples(seed=0)
    v, mesh, waves, bodies, t0 = (
        scene["vertices"],
        scene["mesh"],
        scene["waves"],
        scene["bodies"],
        scene["t"],
    )

    def frame(k):
        # the bodies move a little every frame so the ripples keep spawning
        b = dict(bodies)
        b["position"] = bodies["position"] + np.array([0.02 * k, 0, 0], np.float32)
        return r.render(v, mesh, t0 + 0.02 * k, waves, b, ripples=rip)

    try:
        return _time_frames(frame, n_frames)
    finally:
        r.release()


def _sequence_vs_single(width, height, scene, n_frames=20, blocks=8):
    """(render() a frame at a time, render_frames): median wall, CPU (both processes for
    render_frames) and main-thread seconds per frame, in alternating blocks of ``n_frames`` on
    one renderer, so that both see the same host. Each block of the sequence is one
    render_frames call (its first frame has nothing to overlap with, as in real use); the
    helper process starts in the warm-up."""
    from jaxwater import render as R

    r = R.Renderer(width, height)
    rip = R.Ripples(seed=0)

    def args(k):
        b = dict(scene["bodies"])
        b["position"] = scene["bodies"]["position"] + np.array([0.02 * k, 0, 0], np.float32)
        return dict(
            vertices=scene["vertices"],
            mesh=scene["mesh"],
            t=scene["t"] + 0.02 * k,
            waves=scene["waves"],
            bodies=b,
            ripples=rip,
        )

    def single(k0):
        for k in range(k0, k0 + n_frames):
            r.render(**args(k))

    def sequence(k0):
        for _ in r.render_frames(args(k) for k in range(k0, k0 + n_frames)):
            pass

    try:
        single(0)
        sequence(0)  # warm: shader variants compile on first use
        times = {single: [], sequence: []}
        for b in range(blocks):
            for fn in (single, sequence) if b % 2 == 0 else (sequence, single):
                c0, h0 = _cpu(), _helper_cpu(r)
                m0, t0 = time.thread_time(), time.perf_counter()
                fn(n_frames * b)
                times[fn].append(
                    (
                        (time.perf_counter() - t0) / n_frames,
                        # (the helper process's CPU time counts too)
                        (_cpu() - c0 + _helper_cpu(r) - h0) / n_frames,
                        (time.thread_time() - m0) / n_frames,
                    )
                )
        return [tuple(float(x) for x in np.median(times[fn], axis=0)) for fn in (single, sequence)]
    finally:
        r.release()


def _pass_breakdown(width, height, scene, n_frames=40):
    """Median wall and CPU ms of each pass of `Renderer.render` (glFinish after each, so
    a pass's rasterising is counted in it; the sum is a little over a plain frame's time).
    The renderer calls the mark itself at the end of each pass (`Renderer._pass_mark`)."""
    from jaxwater import render as R

    r = R.Renderer(width, height)
    rip = R.Ripples(seed=0)
    ctx = r.ctx
    names = ("inputs", "opaque (floor blit + bodies)", "ripples", "water", "readback")
    wall = {n: [] for n in names}
    cpu = {n: [] for n in names}
    marks = []

    def mark(name):
        ctx.finish()
        marks.append((name, time.perf_counter(), _cpu()))

    r._pass_mark = mark
    try:
        for k in range(n_frames + 2):
            b = dict(scene["bodies"])
            b["position"] = scene["bodies"]["position"] + np.array([0.02 * k, 0, 0], np.float32)
            t = scene["t"] + 0.02 * k
            ctx.__enter__()
            ctx.finish()
            marks[:] = [("start", time.perf_counter(), _cpu())]
            r.render(scene["vertices"], scene["mesh"], t, scene["waves"], b, ripples=rip)
            if k < 2:  # warm: shader variants compile on first use
                continue
            assert tuple(m[0] for m in marks[1:]) == names, marks
            for (_, w0, c0), (n, w1, c1) in itertools.pairwise(marks):
                wall[n].append(w1 - w0)
                cpu[n].append(c1 - c0)
    finally:
        r.release()
    return [(n, float(np.median(wall[n])), float(np.median(cpu[n]))) for n in names]


# One process rendering the paper pool at 1280x720 from a shared start moment; prints its
# frames per second over N frames. Run side by side in k processes (`_side_by_side`).
_PROCESS = """
import time, numpy as np
from jaxwater import render as R
pool = R.example_scene()
r = R.Renderer(1280, 720)
rip = R.Ripples(seed=0)
def frame(k):
    b = dict(pool["bodies"])
    b["position"] = pool["bodies"]["position"] + np.array([0.02 * (k % 50), 0, 0], np.float32)
    r.render(pool["vertices"], pool["mesh"], pool["t"] + 0.02 * (k % 50), pool["waves"], b,
             ripples=rip)
frame(0); frame(1)
while time.time() < {start}:
    time.sleep(0.001)
t0 = time.perf_counter()
for k in range(N):
    frame(k)
print(N / (time.perf_counter() - t0))
"""


def _side_by_side(k: int, n_frames: int = 60) -> float:
    """Frames per second of k renderer processes running at once, in total: whether the
    machine has rendering throughput left that a parallel or pipelined renderer could use."""
    from _timing import run_together

    code = f"N = {n_frames}\n" + _PROCESS
    return sum(run_together(code, k, delay=8.0))  # the start: after imports and warm-up


def _pyvista_case(width, height, scene, n_frames):
    from jaxwater import viz

    p = viz.scene(
        scene["mesh"],
        scene["vertices"],
        scene["bodies"],
        window_size=(width, height),
        off_screen=True,
    )
    water = p.meshes[0]
    base = np.asarray(water.points).copy()

    def frame(k):
        water.points = base + np.array([0, 0.001 * (k % 7), 0])
        p.render()  # without it the screenshot returns the previous picture
        return p.screenshot(return_img=True)

    try:
        return _time_frames(frame, n_frames, repeats=2)
    finally:
        p.close()


def main() -> None:
    from _timing import Steal

    from jaxwater import render as R

    pool = R.example_scene()
    big = R.example_scene(size=(25.5, 25.5), spacing=0.1, seconds=1.0)
    assert big["mesh"].shape == (256, 256)
    with Steal() as steal:
        one, seq = _sequence_vs_single(1280, 720, pool)
        rows = [
            ("paper pool 31x41, 3 bodies, all passes, render()", "1280x720", *one),
            ("paper pool 31x41, 3 bodies, all passes, render_frames()", "1280x720", *seq),
            (
                "paper pool 31x41, 3 bodies, all passes",
                "640x360",
                *_renderer_case(640, 360, pool, 30),
            ),
            ("256x256 mesh, 3 bodies, all passes", "1280x720", *_renderer_case(1280, 720, big, 10)),
            ("256x256 mesh, pyvista screenshot", "1280x720", *_pyvista_case(1280, 720, big, 3)),
        ]
    import moderngl

    ctx = moderngl.create_standalone_context(backend="egl")
    gl = ctx.info["GL_RENDERER"]
    ctx.release()
    print(f"\n### jaxwater.render: headless frames per second ({gl})\n")
    cores = len(os.sched_getaffinity(0))
    print(
        "| case | size | ms / frame | fps | CPU ms / frame, all threads | main thread |"
        f" fps if the {cores} cores were idle |"
    )
    print("|---|---|---:|---:|---:|---:|---:|")
    for name, size, wall, cpu, main in rows:
        # an idle machine: the main thread's share is serial, the rest spreads over the cores
        idle = 1 / max(main, cpu / cores)
        print(
            f"| {name} | {size} | {1000 * wall:.1f} | {1 / wall:.1f} | {1000 * cpu:.1f} "
            f"| {1000 * main:.1f} | {idle:.0f} |"
        )
    print(f"\n(load average while measuring: {os.getloadavg()[0]:.1f} on {cores} cores)")
    print(steal)
    passes = _pass_breakdown(1280, 720, pool)
    print("\n#### Per pass, paper pool at 1280x720 (glFinish after each pass; medians)\n")
    print("| pass | wall ms | CPU ms, all threads |")
    print("|---|---:|---:|")
    for name, w, c in passes:
        print(f"| {name} | {1000 * w:.1f} | {1000 * c:.1f} |")
    tw, tc = sum(p[1] for p in passes), sum(p[2] for p in passes)
    print(f"| total | {1000 * tw:.1f} | {1000 * tc:.1f} |")
    together = [(k, float(np.median([_side_by_side(k) for _ in range(2)]))) for k in (1, 2)]
    print("\n#### Renderer processes side by side (paper pool, 1280x720, all passes)\n")
    print("| processes | frames per second, all processes together |")
    print("|---:|---:|")
    for k, fps in together:
        print(f"| {k} | {fps:.1f} |")
    gain = together[1][1] / together[0][1]
    print(
        f"\nTwo renderer processes at once give {gain:.2f}x the frames per second of one "
        "(same run). Near or below 1, one renderer already uses up what the machine can "
        "rasterise, and only less work per frame raises its rate; well above 1, a renderer "
        "that overlaps frames could gain."
    )
    print(
        f"\nrender_frames gives {rows[0][2] / rows[1][2]:.2f}x the frames per second of one "
        "render() call a frame (same run, alternating blocks of 20 frames)."
    )
    ratio = rows[4][2] / rows[3][2]
    print(
        f"\n256^2 mesh at 1280x720: jaxwater.render (all passes) is {ratio:.1f}x the frame rate"
        " of a pyvista screenshot of the same mesh (same run)."
    )
    print("Target: the paper pool at >= 60 fps at 1280x720 on llvmpipe.")


if __name__ == "__main__":
    main()
