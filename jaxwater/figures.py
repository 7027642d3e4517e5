"""Figures of the paper from simulations: an example frame, the six experiments' stills,
montages with an SSIM table, an MP4, and a close-up of a body's dent at springs 10, 20 and 40
(`jaxwater render experiments`, `jaxwater render close-up`).

Above both the physics (`jaxwater.scene`, `jaxwater.experiments`) and the renderer
(`jaxwater.render`, which only draws arrays): every frame here comes from the scene's
simulation, turned into a `render.Frame` by `frame`.
"""

from __future__ import annotations

import collections
import math
import time
from pathlib import Path

import numpy as np

from . import compare, experiments, scene
from ._io import output_set, write_text
from .render import Camera, CloseUp, Frame, Renderer, Ripples, Style, save_mp4, save_png

__all__ = ["close_up_frame", "example_scene", "frame", "render_close_up", "render_experiments"]

FIGURES = (("fig3_spring20", 20.0, 3), ("fig4_spring40", 40.0, 4), ("fig5_spring10", 10.0, 5))
CLOSE_UP_SPRINGS = (10.0, 20.0, 40.0)
# the player waits in the far corner, inside Unity's walls (x < 5.44, z < 9.72), so the
# body's dent at the centre is the only one in view
CLOSE_UP_PLAYER = (4.5, 0.5, 8.5)


def register(parser) -> None:
    parser.add_argument(
        "what",
        choices=["experiments", "close-up"],
        help="experiments: everything in renders/ and its index; close-up: only the dent's "
        "close-up comparison",
    )
    parser.add_argument("--out", default="renders", help="output folder (default: renders)")
    parser.add_argument("--width", type=int, default=480, help="frame width in pixels")
    parser.add_argument("--height", type=int, default=270, help="frame height in pixels")
    parser.add_argument(
        "--time", type=float, default=2.2, help="the matching moment of every still (s)"
    )
    parser.add_argument("--mp4-seconds", type=float, default=3.0, help="length of the MP4 (s)")
    parser.add_argument("--fps", type=float, default=20.0, help="MP4 frames per second")
    parser.add_argument(
        "--colors",
        type=int,
        default=256,
        help="palette size of the experiments' PNGs (the close-up is full colour)",
    )
    parser.add_argument(
        "--no-close-up",
        action="store_true",
        help="experiments: leave out the close-up comparison (and its simulations)",
    )
    parser.add_argument(
        "--seconds",
        type=float,
        default=5.0,
        help="close-up: simulated time before the still, for the body to come to rest (s)",
    )


def _in_range(option: str, v: float, lo: float, hi: float, unit: str, lo_open=True) -> None:
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        raise ValueError(
            f"{option} must be in {'(' if lo_open else '['}{lo:g}, {hi:g}] {unit}; got {v:g}"
        )


def validate(args) -> None:
    """Check every argument of ``jaxwater render`` before anything is simulated or written."""
    from ._io import check_out_dir
    from .render._renderer import MAX_SIZE

    for option, v in (("--width", args.width), ("--height", args.height)):
        if not 1 <= v <= MAX_SIZE:
            raise ValueError(f"{option} must be in 1..{MAX_SIZE} pixels; got {v}")
    duration = experiments.player_path().n_steps * experiments.DT
    _in_range("--time", args.time, 0.0, duration, "seconds (the experiments' length)")
    _in_range("--mp4-seconds", args.mp4_seconds, 0.0, duration, "seconds (the experiments' length)")
    _in_range("--fps", args.fps, 0.0, 240.0, "frames per second")
    if args.mp4_seconds * args.fps < 2:
        raise ValueError(
            f"--mp4-seconds x --fps must give at least 2 frames; got {args.mp4_seconds:g} x {args.fps:g}"
        )
    if not 2 <= args.colors <= 256:
        raise ValueError(f"--colors must be in 2..256; got {args.colors}")
    _in_range("--seconds", args.seconds, 0.0, 60.0, "seconds")
    check_out_dir(args.out, "--out")


def main(args) -> int:
    validate(args)
    if args.what == "close-up":
        render_close_up(
            Path(args.out),
            width=args.width,
            height=args.height,
            seconds=args.seconds,
        )
        return 0
    render_experiments(
        Path(args.out),
        width=args.width,
        height=args.height,
        moment=args.time,
        mp4_seconds=args.mp4_seconds,
        fps=args.fps,
        colors=args.colors,
        close_up=not args.no_close_up,
        close_up_seconds=args.seconds,
    )
    return 0


# ---- frames of a simulation ----------------------------------------------------------------
def frame(sc: scene.Scene, state, ripples: Ripples | None = None) -> Frame:
    """The renderer's `Frame` of a scene's state (vertices without waves, the body arrays)."""
    return Frame(
        vertices=scene.water_vertices(sc, state),
        mesh=sc.mesh,
        t=float(state.t),
        waves=sc.waves,
        bodies=scene.body_arrays(sc, state),
        ripples=ripples,
    )


def example_scene(spring: float = 20.0, seconds: float = 3.0, waves: bool = True) -> Frame:
    """The paper's pool with both of its bodies after ``seconds`` of the player moving
    along +x at 0.15 of its speed (`scene.paper_pool` and `scene.simulate`), as a Frame.

    Args:
        spring: WaterParams.spring (1 / s^2); the pool's other defaults (damping 5).
        seconds: simulated time (the frame's t).
        waves: the paper's waves (True) or flat water.
    """
    sc = scene.paper_pool(spring, body="both", waves=waves)
    n = max(1, int(round(seconds / float(sc.params.dt))))
    move = np.tile([0.15, 0.0], (n, 1))
    state, _ = scene.simulate(sc, scene.Controls(move), record=None)
    return frame(sc, state)


def close_up_frame(spring: float, seconds: float = 5.0, body: str = "small") -> Frame:
    """The paper's pool (flat water) after a body was set down at its centre and left for
    ``seconds``, the player waiting in the far corner: the still of the close-up comparison.

    Args:
        spring: WaterParams.spring (1 / s^2); damping 5, force offset 1 (`scene.paper_pool`).
        seconds: simulated time, > 0 (the body comes to rest within a few seconds).
        body: "small" (sphere m = 1) or "large" (capsule m = 2).
    """
    if body not in ("small", "large"):
        raise ValueError(f"body must be 'small' or 'large'; got {body!r}")
    if not (math.isfinite(seconds) and 0 < seconds <= 60):
        raise ValueError(f"seconds must be in (0, 60]; got {seconds}")
    r = 0.5 if body == "small" else 1.5
    sc = scene.paper_pool(
        spring,
        body=body,
        waves=False,
        player_position=CLOSE_UP_PLAYER,
        body_position=(0.0, r + 0.1, 0.0),
    )
    n = max(1, int(round(seconds / float(sc.params.dt))))
    state, _ = scene.simulate(sc, scene.Controls.idle(n), record=None)
    return frame(sc, state)


def render_close_up(
    out: Path,
    width: int = 480,
    height: int = 270,
    seconds: float = 5.0,
    body: str = "small",
    colors: int | None = None,
    quiet: bool = False,
) -> dict:
    """The dent close up (camera "close_up", `Style.close_up`: relief shading and the grid's
    wireframe) at springs 10, 20 and 40, the body resting at the same place, into
    ``out/close_up_dent.png``; one camera for the three stills, so only the water (and
    how deep the body sits in it) differs. Full colour by default (``colors=None``): a
    palette bands the relief shading that the figure is there to show.

    Returns a dict with the file, the stills, the SSIM of each pair of them ((10, 40), (20,
    40), (10, 20)), the camera and each spring's body position.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    frames = {s: close_up_frame(s, seconds, body) for s in CLOSE_UP_SPRINGS}
    f20 = frames[20.0]
    # the bodies rest within a few hundredths of a unit of each other: frame them all from
    # the spring 20 body, so that the three stills share a camera
    cam = Camera.resolve(CloseUp(), f20.mesh.bounds, width / height, f20.bodies)
    with Renderer(width, height, style=Style.close_up()) as r:
        stills = {s: r.render(f, cam).copy() for s, f in frames.items()}
    pairs = ((10.0, 40.0), (20.0, 40.0), (10.0, 20.0))
    ssim = {p: compare.ssim(stills[p[0]], stills[p[1]]) for p in pairs}
    k = CloseUp().index(f20.bodies)
    position = {s: np.asarray(f.bodies["position"][k], float) for s, f in frames.items()}
    m = compare.montage(
        [stills[s] for s in CLOSE_UP_SPRINGS],
        [f"spring {s:g}" for s in CLOSE_UP_SPRINGS],
        title=f"The {body} body's dent after {seconds:g} s at rest, camera close_up",
    )
    path = save_png(out / "close_up_dent.png", m, colors=colors)
    if not quiet:
        for (a, b), v in ssim.items():
            print(f"close-up SSIM spring {a:g} vs {b:g}: {v:.3f}")
        print(f"{'close_up_dent':>14}: {path}  ({path.stat().st_size / 1024:.0f} KiB)")
    return {
        "files": {"close_up_dent": path},
        "stills": stills,
        "ssim": ssim,
        "camera": cam,
        "position": position,
        "seconds": seconds,
        "body": body,
    }


def _experiments():
    """[(name, spring, large)] of the paper's six experiments (`jaxwater.experiments`)."""
    out = []
    for name in experiments.EXPERIMENTS:
        spring, body = name.split("_")
        out.append((name, float(spring.removeprefix("spring")), body == "large"))
    return out


def _frames(name: str, times, ripples: Ripples | None = None) -> list[Frame]:
    """The experiment's frames at these times, with the paper's waves on (its figures)."""
    sc = experiments.experiment_scene(name, waves=True)
    return [
        Frame(v, sc.mesh, t, sc.waves, b, ripples)
        for v, b, t in experiments.experiment_frames(name, list(times), waves=True)
    ]


# ---- rendering ----------------------------------------------------------------------------
def _still(renderer, name, moment, history=1.5, step=0.1):
    """The frame at ``moment`` with ripples fed over the ``history`` seconds before it."""
    n = int(round(history / step))
    times = [moment - history + k * step for k in range(n)]
    times = sorted({t for t in times if t > 1e-6} | {moment})  # experiment times are > 0
    frames = _frames(name, times, Ripples(seed=0))
    # the earlier frames only feed the ripples: keep the last
    return collections.deque(renderer.render_frames(frames), maxlen=1)[0]


def render_experiments(
    out: Path,
    width: int = 480,
    height: int = 270,
    moment: float = 2.2,
    mp4_seconds: float = 3.0,
    fps: float = 20.0,
    colors: int | None = 256,
    quiet: bool = False,
    close_up: bool = True,
    close_up_seconds: float = 5.0,
) -> dict:
    """Render the figures, the six-way montage + SSIM table, the MP4, the dent's close-up
    comparison (`render_close_up`, unless ``close_up`` is False) and the index into ``out``.

    Returns a dict with the file paths, the SSIM matrix and the labels (and ``close_up``,
    `render_close_up`'s result, when made).
    """
    from tqdm.auto import tqdm

    if not (math.isfinite(moment) and moment >= 0):
        raise ValueError(f"--time must be >= 0 seconds; got {moment}")
    if not (math.isfinite(mp4_seconds) and 0 < mp4_seconds <= 60):
        raise ValueError(f"--mp4-seconds must be in (0, 60]; got {mp4_seconds}")
    if not (math.isfinite(fps) and 0 < fps <= 240):  # before any PNG is written
        raise ValueError(f"--fps must be in (0, 240] frames per second; got {fps}")
    out = Path(out)
    table, source = _experiments(), "jaxwater.experiments"
    t0 = time.perf_counter()
    stills = {}
    # one set (jaxwater._io.output_set): a killed run leaves the old renders, never a mix
    with output_set(out) as stage, Renderer(width, height) as r:
        for name, spring, large in tqdm(table, desc="experiments", unit="still", disable=quiet):
            stills[name] = (spring, large, _still(r, name, moment))
        files = {}
        by = {(s, big): img for s, big, img in stills.values()}
        for stem, spring, fig in FIGURES:
            pair = [by[(spring, False)], by[(spring, True)]]
            m = compare.montage(
                pair,
                ["(a) small body, m = 1", "(b) large body, m = 2"],
                title=f"Figure {fig}: spring {spring:g}, t = {moment:g} s",
            )
            files[stem] = save_png(stage.path(f"{stem}.png"), m, colors=colors)
        order = [(s, big) for big in (False, True) for s in (10.0, 20.0, 40.0)]
        labels = [f"spring {s:g}, {'large' if big else 'small'}" for s, big in order]
        six = [by[k] for k in order]
        files["all_six"] = save_png(
            stage.path("all_six.png"),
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
        video = r.render_frames(_frames(name20, times, Ripples(seed=0)))
        files["pool_spring20"] = save_mp4(stage.path("pool_spring20.mp4"), video, fps=fps, total=n)
        near = None
        if close_up:
            near = render_close_up(stage.stage, width, height, close_up_seconds, quiet=True)
            stage.path("close_up_dent.png")
            files.update(near["files"])
        seconds = time.perf_counter() - t0
        table_md = compare.ssim_table(ssim, labels)
        files["readme"] = write_text(
            stage.path("README.md"),
            _index(files, table_md, ssim, source, moment, width, height, mp4_seconds, fps, near),
        )
    files = {k: stage.final(p) for k, p in files.items()}
    if near is not None:
        near["files"] = {k: stage.final(p) for k, p in near["files"].items()}
    if not quiet:
        print(f"rendered {len(stills)} experiments with {source} in {seconds:.1f} s")
        print(table_md)
        for k, p in files.items():
            print(f"{k:>14}: {p}  ({Path(p).stat().st_size / 1024:.0f} KiB)")
    res = {"files": files, "ssim": ssim, "labels": labels, "source": source}
    if near is not None:
        res["close_up"] = near
        if not quiet:
            for (a, b), v in near["ssim"].items():
                print(f"close-up SSIM spring {a:g} vs {b:g}: {v:.3f}")
    return res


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


def _close_up_section(near, size) -> str:
    if near is None:
        return ""
    s = near["ssim"]
    pos = np.array(list(near["position"].values()))
    spread = float(np.ptp(pos[:, [0, 2]], axis=0).max())
    depth = ", ".join(f"{y:+.2f}" for y in pos[:, 1])
    return f"""
## The dent, close up

[close_up_dent.png](close_up_dent.png) ({size("close_up_dent")}): the {near["body"]} body set
down at the pool's centre on flat water and left {near["seconds"]:g} s to rest (the player waits
in the far corner), at springs 10, 20 and 40, seen by the `close_up` camera (low, {CloseUp().elevation:g} degrees
above the water, from the pool's open side) with `Style.close_up()`: the water shaded by the
deformed grid's normals (`relief`) and the grid's edges drawn on it (`wireframe`), as in the
paper's Figure 1. The three stills share one camera; the bodies rest within {spread:.3f}
units of each other in x and z, their centres at y = {depth} (spring 10, 20, 40): the
softer the spring, the deeper the dent and the lower the body in it. SSIM between the stills
(the whole frame is the close-up crop): spring 10 vs 40 {s[(10.0, 40.0)]:.3f}, 20 vs 40
{s[(20.0, 40.0)]:.3f}, 10 vs 20 {s[(10.0, 20.0)]:.3f}. `tests/test_render_close_up.py` draws
the same stills from stored frames at 320 x 180 and checks that 10 vs 40 stays below 0.9
and below the other two pairs; and, with the relief shading alone and the camera straight
from the open side, it finds the spring 10 dent's near rim, which hides the wall behind it,
as a luminance edge within 4 pixels of the row where the view ray grazes the grid (flat
water under the same body shows no edge there). Full colour PNG: a palette bands the shading.
"""


def _index(files, table_md, ssim, source, moment, width, height, mp4_seconds, fps, near) -> str:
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
{_close_up_section(near, size)}"""


def demo(out_dir: Path) -> None:
    """`make demo` step: the experiments' renders at a small size into ``out_dir/renders``."""
    res = render_experiments(
        Path(out_dir) / "renders",
        width=320,
        height=180,
        mp4_seconds=2.0,
        fps=15.0,
        quiet=True,
        close_up=False,
    )
    print(f"frames from {res['source']}; stills at 320 x 180, t = 2.2 s")
    print(compare.ssim_table(res["ssim"], res["labels"]))
    for k, p in res["files"].items():
        print(f"{k:>14}: {p}  ({Path(p).stat().st_size / 1024:.0f} KiB)")
