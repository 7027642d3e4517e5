"""`jaxwater play`: the paper's interactive pool in a real-time desktop window.

The command (see `register`): ``jaxwater play [--preset paper-pool] [--spring 20] [--damping 5]
[--size 1280x720]`` opens a window; ``--frames N --out DIR [--keys "d:30,w:20"]`` records
headless PNG frames instead. Package layout: `_core` (clock, controls, key scripts, rays),
`_physics` (the simulation adapter), `_game` (input -> physics -> frame), `_hud` (the
readout), `_app` (window loop and headless recorder). Owned by the play helper.
"""

from __future__ import annotations

import math
from pathlib import Path

from .._checks import MAX_CLICK_FORCE
from ..render._camera import CAMERAS
from ._core import (
    DAMPING_RANGE,
    SPRING_RANGE,
    FixedStepClock,
    HeldKeys,
    KeyScript,
    parse_keys,
    ray_plane,
    screen_ray,
)
from ._game import PlayConfig

__all__ = [
    "PRESETS",
    "FixedStepClock",
    "HeldKeys",
    "KeyScript",
    "PlayConfig",
    "main",
    "parse_keys",
    "ray_plane",
    "register",
    "run",
    "screen_ray",
    "validate",
]

# preset -> the paper's pink body: a small sphere (m 1), the large capsule (m 2, scale 3), both
PRESETS = ("paper-pool", "paper-pool-large", "paper-pool-both")
SIZE_RANGE = ((160, 120), (3840, 2160))


def register(parser) -> None:
    """Add the `play` arguments to an argparse parser."""
    parser.add_argument(
        "--preset", default="paper-pool", help=f"scene preset: {', '.join(PRESETS)}"
    )
    parser.add_argument("--spring", type=float, default=20.0, help="spring F_s (1/s^2), live: [ ]")
    parser.add_argument("--damping", type=float, default=5.0, help="damping (1/s), live: - =")
    parser.add_argument("--size", default="1280x720", help="window size WxH in pixels")
    parser.add_argument("--camera", default="three_quarter", help=f"camera: {', '.join(CAMERAS)}")
    parser.add_argument("--click-force", type=float, default=40.0, help="mouse push force (N)")
    parser.add_argument("--shots", default=".", help="folder for F12 screenshots (default: .)")
    parser.add_argument(
        "--state-file", default=None, help="write a JSON state dump here on F12 and on exit"
    )
    parser.add_argument(
        "--keys", default=None, help='scripted keys, e.g. "d:30,w+d:20,space,click@640/360:5"'
    )
    parser.add_argument(
        "--frames", type=int, default=None, help="headless: record this many frames"
    )
    parser.add_argument(
        "--out", default=None, help="headless: folder for frame PNGs and state.json"
    )
    parser.add_argument(
        "--fps", type=float, default=25.0, help="headless: frames per second of play time"
    )
    parser.add_argument(
        "--quit-after", type=float, default=None, help="window: close after this many seconds"
    )
    parser.add_argument(
        "--no-vsync", action="store_true", help="window: do not wait for the display refresh"
    )
    parser.add_argument(
        "--render-scale",
        default="auto",
        help="draw at this fraction of the window size, in [0.25, 1], or auto (dynamic "
        "resolution aiming at 60 fps; headless: 1)",
    )
    parser.add_argument("--seed", type=int, default=0, help="random seed for dropped bodies")


def _number(name: str, value, lo: float, hi: float, unit: str, lo_open: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(
            f"{name} must be a number in [{lo:g}, {hi:g}] ({unit}); got {value!r}"
        ) from None
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi
    if not ok:
        br = "(" if lo_open else "["
        raise ValueError(f"{name} must be in {br}{lo:g}, {hi:g}] ({unit}); got {value!r}")
    return v


def parse_size(text: str) -> tuple[int, int]:
    """'1280x720' -> (1280, 720), within 160x120 .. 3840x2160."""
    try:
        ws, hs = str(text).lower().split("x")
        w, h = int(ws), int(hs)
    except ValueError:
        raise ValueError(
            f"--size must be WIDTHxHEIGHT in pixels, e.g. 1280x720; got {text!r}"
        ) from None
    (w0, h0), (w1, h1) = SIZE_RANGE
    if not (w0 <= w <= w1 and h0 <= h <= h1):
        raise ValueError(f"--size must be between {w0}x{h0} and {w1}x{h1}; got {text!r}")
    return w, h


def validate(args) -> tuple[PlayConfig, dict]:
    """Check every argument before any window or context opens; returns (config, run options).

    Raises:
        ValueError/TypeError naming the argument and its allowed range or choices.
    """
    if args.preset not in PRESETS:
        raise ValueError(f"unknown --preset {args.preset!r}; choose one of: {', '.join(PRESETS)}")
    if args.camera not in CAMERAS:
        raise ValueError(f"unknown --camera {args.camera!r}; choose one of: {', '.join(CAMERAS)}")
    spring = _number("--spring", args.spring, *SPRING_RANGE, "1/s^2")
    damping = _number("--damping", args.damping, *DAMPING_RANGE, "1/s")
    width, height = parse_size(args.size)
    click = _number("--click-force", args.click_force, 0.0, MAX_CLICK_FORCE, "newtons")
    script = parse_keys(args.keys) if args.keys else None
    scale = args.render_scale
    if scale != "auto":
        try:
            scale = _number("--render-scale", scale, 0.25, 1.0, "fraction of the window, or auto")
        except TypeError:
            raise ValueError(
                f"--render-scale must be auto or a number in [0.25, 1]; got {args.render_scale!r}"
            ) from None
    opts: dict = dict(script=script)
    headless = args.frames is not None or args.out is not None
    if headless:
        if args.frames is None or args.out is None:
            raise ValueError("headless mode needs both --frames N and --out DIR")
        if isinstance(args.frames, bool) or not (1 <= int(args.frames) <= 100_000):
            raise ValueError(f"--frames must be an int in [1, 100000]; got {args.frames!r}")
        opts.update(frames=int(args.frames), out=Path(args.out))
        opts["fps"] = _number("--fps", args.fps, 1.0, 240.0, "frames per second")
        if args.quit_after is not None:
            raise ValueError("--quit-after is for the window; headless mode stops after --frames")
    elif args.quit_after is not None:
        opts["quit_after"] = _number(
            "--quit-after", args.quit_after, 0.0, 86400.0, "seconds", lo_open=True
        )
    opts["headless"] = headless
    if isinstance(args.seed, bool) or not 0 <= int(args.seed) < 2**63:
        raise ValueError(f"--seed must be an int in [0, 2**63); got {args.seed!r}")
    from .._io import check_out_dir, check_out_file

    if headless:
        check_out_dir(args.out, "--out")
    check_out_dir(args.shots, "--shots")
    if args.state_file:
        check_out_file(args.state_file, "--state-file")
    config = PlayConfig(
        preset=args.preset,
        spring=spring,
        damping=damping,
        width=width,
        height=height,
        camera=args.camera,
        click_force=click,
        shots=Path(args.shots),
        state_file=Path(args.state_file) if args.state_file else None,
        seed=int(args.seed),
        render_scale=scale,
    )
    return config, opts


def run(config: PlayConfig, *, headless: bool = False, **opts) -> dict:
    """Run a validated session (window, or headless with frames/out); returns the state dump."""
    from ._app import run_headless, run_window

    if headless:
        return run_headless(
            config,
            opts["frames"],
            opts["out"],
            script=opts.get("script"),
            fps=opts.get("fps", 25.0),
        )
    return run_window(
        config,
        script=opts.get("script"),
        quit_after=opts.get("quit_after"),
        vsync=opts.get("vsync", True),
    )


def main(args) -> int:
    """`jaxwater play`: validate, then open the window (or record headless)."""
    import sys

    from jaxwater.render import OpenGLUnavailableError

    from ..fit._cache import enable_compilation_cache
    from ._app import NoDisplayError

    config, opts = validate(args)
    if opts["headless"]:
        enable_compilation_cache()  # the window enables it itself, after checking the display
    opts["vsync"] = not args.no_vsync
    try:
        d = run(config, **opts)
    except (NoDisplayError, OpenGLUnavailableError) as e:
        # Not bad input but a missing display or OpenGL: exit 3, apart from usage errors (2).
        print(f"jaxwater play: error: {e}", file=sys.stderr)
        return 3
    if opts["headless"]:
        print(
            f"jaxwater play: {d['recorded_frames']} frames in {opts['out']} (state.json beside them)"
        )
    else:
        print(
            f"jaxwater play: {d['frames']} frames in {d['wall_seconds']:.1f} s ({d['mean_fps']:.1f} fps)"
        )
    return 0
