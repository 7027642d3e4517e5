"""Benchmark of jaxwater.render: frames per second, headless (EGL; llvmpipe on a CPU-only machine).

Rows: the paper pool (31 x 41 vertices) with three bodies and ripples, all passes (ripples,
opaque, water) at 1280 x 720 and 640 x 360 with the readback, one `render` call a frame; the
same pool from the "close_up" camera (following the last body) with the paper's look and
with `Style.close_up()` (relief shading and the grid's wireframe, the latter a per-pixel
term in a shader variant of its own); a 256 x 256 vertex mesh with the same bodies at 1280 x 720; a pyvista off-screen screenshot
of that mesh; then the paper pool's frame split into its passes. Medians over repeats; CPU
ms per frame counts all threads (llvmpipe rasterises on every core), and is the steadier
figure on a shared machine.

``python benchmarks/bench_render.py --baseline DIR`` also times the paper pool at 1280 x 720
with the jaxwater of another source tree (say ``git worktree add DIR <commit>``), in
separate processes alternating with this tree's, so that both see the same machine: the
before / after of a change in one run. The frame is the stored reference frame of the
image tests, which both trees can draw.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
FRAMES = ROOT / "tests" / "images" / "pool_frames.npz"


def _cpu() -> float:
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime


def _time_frames(fn, n_frames: int, repeats: int = 5):
    """Median (wall, CPU all threads, main thread) seconds per call of fn(k)."""
    fn(0)
    fn(1)  # warm: the first frame of a mesh uploads it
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


def _pool_frame():
    """The paper pool's stored frame: (vertices, bodies, t) and the mesh."""
    import jaxwater as jw

    d = np.load(FRAMES)
    bodies = {n.rsplit("/", 1)[1]: d[n] for n in d.files if n.startswith("spring20/bodies/")}
    return d["spring20/vertices"], bodies, float(d["spring20/t"]), jw.grid_mesh((15.0, 20.0), 0.5)


def _moving(bodies, k):
    """The bodies moved a little every frame, so that the ripples keep spawning."""
    return dict(bodies, position=bodies["position"] + np.float32([0.02 * (k % 50), 0, 0]))


def _renderer_case(
    width, height, vertices, mesh, bodies, t0, n_frames, camera="three_quarter", style=None
):
    import jaxwater as jw
    from jaxwater import render as R

    waves = jw.Waves.paper()
    with R.Renderer(width, height, style=style) as r:
        rip = R.Ripples(seed=0)

        def frame(k):
            f = R.Frame(vertices, mesh, t0 + 0.02 * k, waves, _moving(bodies, k), rip)
            r.render(f, camera)

        return _time_frames(frame, n_frames)


def _pass_breakdown(width, height, n_frames=40):
    """Median wall and CPU ms of each pass of a frame (glFinish after each, so a pass's
    rasterising is counted in it; the sum is a little over a plain frame's time)."""
    import jaxwater as jw
    from jaxwater import render as R
    from jaxwater.render import _passes

    v, bodies, t0, mesh = _pool_frame()
    names = {"RipplePass": "ripples", "OpaquePass": "opaque", "WaterPass": "water"}
    times = {n: [] for n in [*names.values(), "frame (inputs, uniforms, variant sort, readback)"]}
    with R.Renderer(width, height) as r:
        originals = {n: getattr(_passes, n).draw for n in names}

        def timed(cls_name):
            draw = originals[cls_name]

            def run(*args, **kwargs):
                r.ctx.finish()
                w0, c0 = time.perf_counter(), _cpu()
                draw(*args, **kwargs)
                r.ctx.finish()
                times[names[cls_name]].append((time.perf_counter() - w0, _cpu() - c0))

            return run

        for n in names:
            getattr(_passes, n).draw = timed(n)
        try:
            rip = R.Ripples(seed=0)
            for k in range(n_frames + 2):
                w0, c0 = time.perf_counter(), _cpu()
                r.render(R.Frame(v, mesh, t0 + 0.02 * k, jw.Waves.paper(), _moving(bodies, k), rip))
                w, c = time.perf_counter() - w0, _cpu() - c0
                passes = [times[x][-1] for x in names.values()]
                times["frame (inputs, uniforms, variant sort, readback)"].append(
                    (w - sum(p[0] for p in passes), c - sum(p[1] for p in passes))
                )
        finally:
            for n, draw in originals.items():
                getattr(_passes, n).draw = draw
    return [(n, *np.median(x[2:], axis=0)) for n, x in times.items()]


def _pyvista_case(width, height, vertices, mesh, bodies, n_frames):
    from jaxwater import viz

    p = viz.scene(mesh, vertices, bodies, window_size=(width, height), off_screen=True)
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


# One process timing render() of the paper pool at 1280x720 with the jaxwater it imports
# (this tree's or a baseline's, whose render() may take the older positional arguments).
_PROCESS = """
import json, resource, sys, time, numpy as np
import jaxwater as jw
from jaxwater import render as R
d = np.load({frames!r})
mesh, waves = jw.grid_mesh((15.0, 20.0), 0.5), jw.Waves.paper()
b0 = {{n.rsplit("/", 1)[1]: d[n] for n in d.files if n.startswith("spring20/bodies/")}}
v, t0 = d["spring20/vertices"], float(d["spring20/t"])
r, rip = R.Renderer(1280, 720), R.Ripples(seed=0)
def frame(k):
    b = dict(b0, position=b0["position"] + np.float32([0.02 * (k % 50), 0, 0]))
    if hasattr(R, "Frame"):
        return r.render(R.Frame(v, mesh, t0 + 0.02 * k, waves, b, rip))
    return r.render(v, mesh, t0 + 0.02 * k, waves, b, ripples=rip)
def cpu():
    u = resource.getrusage(resource.RUSAGE_SELF)
    return u.ru_utime + u.ru_stime
for k in range(5):
    frame(k)
out = []
for block in range({blocks}):
    t, c = time.perf_counter(), cpu()
    for k in range({n}):
        frame(5 + block * {n} + k)
    out.append(((time.perf_counter() - t) / {n}, (cpu() - c) / {n}))
print(json.dumps([jw.__file__, out]))
"""


def _before_after(baseline: Path, rounds: int = 6, n: int = 15, blocks: int = 3):
    """Median (wall, CPU) seconds per render() of the paper pool at 1280x720 for the
    baseline tree and this one, in processes alternating between them."""
    code = _PROCESS.format(frames=str(FRAMES), blocks=blocks, n=n)
    res = {"before": [], "after": []}
    for i in range(rounds):
        order = [("before", baseline), ("after", ROOT)]
        for name, tree in order if i % 2 == 0 else order[::-1]:
            env = {**os.environ, "PYTHONPATH": str(tree)}
            out = subprocess.run(
                [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
            )
            path, times = json.loads(out.stdout.strip().splitlines()[-1])
            assert Path(path).resolve().is_relative_to(tree.resolve()), (path, tree)
            res[name] += times
    return {k: tuple(float(x) for x in np.median(v, axis=0)) for k, v in res.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, help="a source tree of jaxwater to compare")
    args, _ = parser.parse_known_args()  # run.py passes benchmark names
    from _timing import Steal

    v, bodies, t0, mesh = _pool_frame()
    import jaxwater as jw

    big = jw.grid_mesh((25.5, 25.5), 0.1)
    assert big.shape == (256, 256)
    rest = np.asarray(big.rest, np.float32)
    big_v = rest + np.float32([0, 1, 0]) * 0.2 * np.sin(rest[:, :1]) * np.cos(rest[:, 2:])
    with Steal() as steal:
        rows = [
            ("paper pool 31x41, 3 bodies, all passes", "1280x720", 1280, 720, v, mesh, 20),
            ("paper pool 31x41, 3 bodies, all passes", "640x360", 640, 360, v, mesh, 30),
            ("256x256 mesh, 3 bodies, all passes", "1280x720", 1280, 720, big_v, big, 10),
        ]
        rows = [(n, s, *_renderer_case(w, h, x, m, bodies, t0, k)) for n, s, w, h, x, m, k in rows]
        from jaxwater.render import Style

        for name, style in (("paper's look", None), ("Style.close_up()", Style.close_up())):
            t = _renderer_case(1280, 720, v, mesh, bodies, t0, 20, "close_up", style)
            rows.append((f"paper pool, close_up camera, {name}", "1280x720", *t))
        py = _pyvista_case(1280, 720, big_v, big, bodies, 3)
        rows.append(("256x256 mesh, pyvista screenshot", "1280x720", *py))

    import moderngl

    ctx = moderngl.create_standalone_context(backend="egl")
    gl = ctx.info["GL_RENDERER"]
    ctx.release()
    print(f"\n### jaxwater.render: headless frames per second ({gl})\n")
    cores = len(os.sched_getaffinity(0))
    print("| case | size | ms / frame | fps | CPU ms / frame, all threads | main thread |")
    print("|---|---|---:|---:|---:|---:|")
    for name, size, wall, cpu, main in rows:
        print(
            f"| {name} | {size} | {1000 * wall:.1f} | {1 / wall:.1f} | {1000 * cpu:.1f} "
            f"| {1000 * main:.1f} |"
        )
    print(f"\n(load average while measuring: {os.getloadavg()[0]:.1f} on {cores} cores)")
    print(steal)
    passes = _pass_breakdown(1280, 720)
    print("\n#### Per pass, paper pool at 1280x720 (glFinish after each pass; medians)\n")
    print("| pass | wall ms | CPU ms, all threads |")
    print("|---|---:|---:|")
    for name, w, c in passes:
        print(f"| {name} | {1000 * w:.1f} | {1000 * c:.1f} |")
    ratio = rows[-1][2] / rows[2][2]
    print(
        f"\n256^2 mesh at 1280x720: jaxwater.render (all passes) is {ratio:.1f}x the frame rate"
        " of a pyvista screenshot of the same mesh (same run)."
    )
    if args.baseline is not None:
        ba = _before_after(args.baseline)
        print("\n#### render() of the paper pool at 1280x720: baseline tree against this one\n")
        print("| tree | ms / frame | fps | CPU ms / frame, all threads |")
        print("|---|---:|---:|---:|")
        for name, (wall, cpu) in ba.items():
            print(f"| {name} | {1000 * wall:.1f} | {1 / wall:.1f} | {1000 * cpu:.1f} |")
        speed = ba["before"][0] / ba["after"][0]
        print(f"\nthis tree: {speed:.2f}x the baseline's frames per second (same run)")
    print("Target: the paper pool at >= 30 fps at 1280x720 on llvmpipe, >= 0.8x the earlier one.")


if __name__ == "__main__":
    main()
