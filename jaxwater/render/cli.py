"""`jaxwater render experiments`: the paper's Figures 3-5, a six-way montage with an SSIM
table between springs, and a short MP4 of the spring 20 pool, into ``--out`` (renders/).

Rendering CLI module. The frames come from `jaxwater.experiments.experiment_frames` (the
six experiments of the paper); where that module is not available it falls back to a
stand-in scene built from the water solver's NumPy reference (`_scenes.pool_frames`) and
says so in the index.
"""

from __future__ import annotations

import collections
import inspect
import math
import re
import time
from pathlib import Path

import numpy as np

FIGURES = (("fig3_spring20", 20.0, 3), ("fig4_spring40", 40.0, 4), ("fig5_spring10", 10.0, 5))


def register(parser) -> None:
    parser.add_argument("what", choices=["experiments"], help="what to render")
    parser.add_argument("--out", default="renders", help="output folder (default: renders)")
    parser.add_argument("--width", type=int, default=480, help="frame width in pixels")
    parser.add_argument("--height", type=int, default=270, help="frame height in pixels")
    parser.add_argument(
        "--time", type=float, default=2.2, help="the matching moment of every still (s)"
    )
    parser.add_argument("--mp4-seconds", type=float, default=3.0, help="length of the MP4 (s)")
    parser.add_argument("--fps", type=float, default=20.0, help="MP4 frames per second")
    parser.add_argument("--colors", type=int, default=256, help="palette size of the PNGs")


def main(args) -> int:
    render_experiments(
        Path(args.out),
        width=args.width,
        height=args.height,
        moment=args.time,
        mp4_seconds=args.mp4_seconds,
        fps=args.fps,
        colors=args.colors,
    )
    return 0


# ---- the six experiments ------------------------------------------------------------------
def _spec_value(spec, *names):
    for n in names:
        if isinstance(spec, dict) and n in spec:
            return spec[n]
        if hasattr(spec, n):
            return getattr(spec, n)
    return None


def experiments():
    """[(name, spring, large), ...] of the paper's six experiments and a frames function
    ``frames(name, times) -> (mesh, waves, [(vertices, bodies, t), ...])``, plus the source."""
    try:
        from jaxwater import experiments as ex

        table, frames_fn = ex.EXPERIMENTS, ex.experiment_frames
    except (ImportError, AttributeError):
        return _standin()
    out = []
    names = list(table.keys()) if isinstance(table, dict) else list(table)
    for name in names:
        spec = table[name] if isinstance(table, dict) else name
        label = str(_spec_value(spec, "name") or name)
        spring = _spec_value(spec, "spring")
        if spring is None:
            m = re.search(r"(\d+(?:\.\d+)?)", label)
            spring = float(m.group(1)) if m else math.nan
        mass = _spec_value(spec, "mass", "body_mass")
        large = "large" in label.lower() or (mass is not None and float(mass) >= 2)
        out.append((name, float(spring), bool(large)))

    def frames(name, times):
        import jaxwater as jw

        mesh, waves = jw.grid_mesh((15.0, 20.0), 0.5), jw.Waves.paper()
        # the paper's figures show the pool with its waves on
        kw = {"waves": True} if "waves" in inspect.signature(frames_fn).parameters else {}
        scene_fn = getattr(ex, "experiment_scene", None)
        if scene_fn is not None:
            sc = scene_fn(name, **kw)
            mesh, waves = getattr(sc, "mesh", mesh), getattr(sc, "waves", waves)
        return mesh, waves, list(frames_fn(name, list(times), **kw))

    return out, frames, "jaxwater.experiments"


def _standin():
    from ._scenes import pool_frames

    table = [
        (f"spring{int(s)}_{'large' if big else 'small'}", s, big)
        for s in (20.0, 40.0, 10.0)
        for big in (False, True)
    ]
    lookup = {name: (s, big) for name, s, big in table}

    def frames(name, times):
        s, big = lookup[name]
        return pool_frames(s, big, times)

    return table, frames, "stand-in (jaxwater.render._scenes.pool_frames)"


# ---- rendering ----------------------------------------------------------------------------
def _still(renderer, frames_fn, name, moment, history=1.5, step=0.1):
    """The frame at ``moment`` with ripples fed over the ``history`` seconds before it."""
    from ._ripples import Ripples

    n = int(round(history / step))
    times = [moment - history + k * step for k in range(n)]
    times = sorted({t for t in times if t > 1e-6} | {moment})  # experiment times are > 0
    mesh, waves, frames = frames_fn(name, times)
    rip = Ripples(seed=0)
    seq = (
        dict(vertices=v, mesh=mesh, t=t, waves=waves, bodies=b, ripples=rip) for v, b, t in frames
    )
    # the earlier frames only feed the ripples: keep the last
    return collections.deque(renderer.render_frames(seq), maxlen=1)[0]


def render_experiments(
    out: Path,
    width: int = 480,
    height: int = 270,
    moment: float = 2.2,
    mp4_seconds: float = 3.0,
    fps: float = 20.0,
    colors: int | None = 256,
    quiet: bool = False,
) -> dict:
    """Render the figures, the six-way montage + SSIM table, the MP4 and the index into ``out``.

    Returns a dict with the file paths, the SSIM matrix and the labels.
    """
    from tqdm.auto import tqdm

    from .. import compare
    from .._io import write_text
    from . import Renderer, save_mp4, save_png
    from ._ripples import Ripples

    if not (math.isfinite(moment) and moment >= 0):
        raise ValueError(f"--time must be >= 0 seconds; got {moment}")
    if not (math.isfinite(mp4_seconds) and 0 < mp4_seconds <= 60):
        raise ValueError(f"--mp4-seconds must be in (0, 60]; got {mp4_seconds}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table, frames_fn, source = experiments()
    t0 = time.perf_counter()
    stills = {}
    with Renderer(width, height) as r:
        for name, spring, large in tqdm(table, desc="experiments", unit="still", disable=quiet):
            stills[name] = (spring, large, _still(r, frames_fn, name, moment))
        files = {}
        by = {(s, big): img for s, big, img in stills.values()}
        for stem, spring, fig in FIGURES:
            pair = [by[(spring, False)], by[(spring, True)]]
            m = compare.montage(
                pair,
                ["(a) small body, m = 1", "(b) large body, m = 2"],
                title=f"Figure {fig}: spring {spring:g}, t = {moment:g} s",
            )
            files[stem] = save_png(out / f"{stem}.png", m, colors=colors)
        order = [(s, big) for big in (False, True) for s in (10.0, 20.0, 40.0)]
        labels = [f"spring {s:g}, {'large' if big else 'small'}" for s, big in order]
        six = [by[k] for k in order]
        files["all_six"] = save_png(
            out / "all_six.png",
            compare.montage(
                six, labels, grid=(2, 3), title=f"All six experiments, t = {moment:g} s"
            ),
            colors=colors,
        )
        ssim = compare.ssim_matrix(six)
        # the MP4: the spring 20 pool with the large body, from the start
        name20 = next(n for n, s, big in table if s == 20.0 and big)
        n = max(2, int(round(mp4_seconds * fps)))
        times = [(k + 1) / fps for k in range(n)]
        mesh, waves, frames = frames_fn(name20, times)
        rip = Ripples(seed=0)
        video = r.render_frames(
            dict(vertices=v, mesh=mesh, t=t, waves=waves, bodies=b, ripples=rip)
            for v, b, t in frames
        )
        files["pool_spring20"] = save_mp4(out / "pool_spring20.mp4", video, fps=fps, total=n)
    seconds = time.perf_counter() - t0
    table_md = compare.ssim_table(ssim, labels)
    files["readme"] = write_text(
        out / "README.md",
        _index(files, table_md, ssim, source, moment, width, height, mp4_seconds, fps),
    )
    if not quiet:
        print(f"rendered {len(stills)} experiments with {source} in {seconds:.1f} s")
        print(table_md)
        for k, p in files.items():
            print(f"{k:>14}: {p}  ({Path(p).stat().st_size / 1024:.0f} KiB)")
    return {"files": files, "ssim": ssim, "labels": labels, "source": source}


def _ssim_summary(ssim) -> str:
    """One sentence on the SSIM matrix of the six stills (order: small 10/20/40, large 10/20/40)."""
    m = np.asarray(ssim)
    same = lambda rows: [m[i, j] for i in rows for j in rows if i < j]
    small, large = same(range(3)), same(range(3, 6))
    cross = [m[i, j] for i in range(3) for j in range(3, 6)]
    rng = lambda x: f"{min(x):.3f}-{max(x):.3f}"
    return (
        f"Same body, another spring: {rng(small)} (small body), {rng(large)} (large body); "
        f"small against large body: {rng(cross)}."
    )


def _index(files, table_md, ssim, source, moment, width, height, mp4_seconds, fps) -> str:
    size = lambda k: f"{Path(files[k]).stat().st_size / 1024:.0f} KiB"
    return f"""# renders/

Frames of the paper's six experiments (spring 20, 40, 10, each with a small body of mass 1
and a large body of mass 2, pushed across the pool by the purple player sphere), rendered
headless by `jaxwater.render` (the water shader: depth colour, foam lines, refraction,
fresnel and specular, ripple rings) with the paper's waves on. Every still is taken at the
same moment of the same scripted player path, t = {moment:g} s, at {width} x {height} pixels
(palette PNGs, to keep them small). Made by

```bash
jaxwater render experiments --out renders/
```

Frames from: {source}. The measured sag, settling time and flipped triangles of each
experiment are in the output of `jaxwater experiments`.

| file | what it shows | size |
|---|---|---|
| [fig3_spring20.png](fig3_spring20.png) | Figure 3, spring 20: (a) the small pink sphere, (b) the large pink capsule (scale 3), each being pushed by the player. Foam lines follow the water line around the bodies and the pool walls; ripple rings trail the moving bodies. | {size("fig3_spring20")} |
| [fig4_spring40.png](fig4_spring40.png) | Figure 4, spring 40 (twice as stiff), the same moment. | {size("fig4_spring40")} |
| [fig5_spring10.png](fig5_spring10.png) | Figure 5, spring 10 (half as stiff): the large body's weight, 2 x 9.81 N, is more than this spring holds back near its push points (the paper's case of an inverting mesh). | {size("fig5_spring10")} |
| [all_six.png](all_six.png) | All six side by side: columns spring 10, 20, 40; rows small, large body. | {size("all_six")} |
| [pool_spring20.mp4](pool_spring20.mp4) | The first {mp4_seconds:g} s of the spring 20 pool with the large body, {fps:g} fps, with ripples. | {size("pool_spring20")} |

## SSIM between the six stills

Structural similarity (scikit-image, RGB, 1 = identical) of every pair of stills in
`all_six.png`. {_ssim_summary(ssim)} The bodies' paths differ between springs (the water
they ride differs), so the frames differ in where the bodies are as well as in the water.

{table_md}
"""


def demo(out_dir: Path) -> None:
    """`make demo` step: the experiments' renders at a small size into ``out_dir/renders``."""
    res = render_experiments(
        Path(out_dir) / "renders", width=320, height=180, mp4_seconds=2.0, fps=15.0, quiet=True
    )
    from .. import compare

    print(f"frames from {res['source']}; stills at 320 x 180, t = 2.2 s")
    print(compare.ssim_table(res["ssim"], res["labels"]))
    for k, p in res["files"].items():
        print(f"{k:>14}: {p}  ({Path(p).stat().st_size / 1024:.0f} KiB)")
