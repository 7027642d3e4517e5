"""The two front ends of `jaxwater play`: a desktop window and a headless frame recorder.

Part of `jaxwater.play`. `run_window` opens a moderngl-window (pyglet) window and runs the
real-time loop; `run_headless` drives the same `Game` from a key script into an offscreen EGL
framebuffer and writes PNG frames. Both return the final state dump (a dict).
"""

from __future__ import annotations

import functools
import os
import sys
import time
from pathlib import Path

import numpy as np

from .._io import write_json
from ..fit._cache import enable_compilation_cache
from ._core import KeyScript
from ._game import Game, PlayConfig, save_png

__all__ = [
    "NoDisplayError",
    "camera_for",
    "make_game",
    "make_physics",
    "run_headless",
    "run_window",
    "warm_up",
]

HEADLESS_HINT = (
    "run headless instead: jaxwater play --frames N --out DIR [--keys 'd:30,w:20'], "
    "or start a virtual display (Xvfb :99 & export DISPLAY=:99)"
)


class NoDisplayError(RuntimeError):
    """No display to open a window on (the message names the headless mode)."""


def check_display() -> None:
    """Raise `NoDisplayError` when no X11 display is configured (before importing pyglet)."""
    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        raise NoDisplayError(f"no display: DISPLAY is not set; {HEADLESS_HINT}")


def make_physics(config: PlayConfig):
    """The physics of a config's preset (compiled by `warm_up`, no GL needed)."""
    from ._physics import ScenePhysics

    return ScenePhysics(config.preset, config.spring, config.damping)


@functools.lru_cache(maxsize=16)
def resolve_camera(name: str, width: int, height: int, bounds=(-7.5, 7.5, -10.0, 10.0)):
    """The renderer's `Camera` for a preset name, resolved once (fitting it costs per call)."""
    from jaxwater.render import Camera

    return Camera.resolve(name, tuple(bounds), width / height)


def camera_for(name: str, width: int, height: int, bounds=(-7.5, 7.5, -10.0, 10.0)) -> dict:
    """view, proj, view_proj (4, 4) of the renderer's camera (clicks cast rays with it)."""
    cam = resolve_camera(name, width, height, tuple(bounds))
    view = cam.view_matrix()
    proj = cam.projection_matrix(width / height)
    return dict(view=view, proj=proj, view_proj=proj @ view, eye=np.asarray(cam.eye))


def make_game(config: PlayConfig, physics, ctx, scale="auto"):
    """The `Game` for ``physics`` and its `View` (the renderer) on ``ctx``; returns both."""
    from ._view import ScaleController, View

    bounds = tuple(float(b) for b in physics.mesh.bounds)
    game = Game(config, physics, lambda name, w, h: camera_for(name, w, h, bounds))
    camera = resolve_camera(config.camera, config.width, config.height, bounds)
    view = View(ctx, game, camera, ScaleController(scale))
    game.render_scale = lambda: view.controller.scale
    return game, view


def warm_up(physics) -> None:
    """Compile the physics before the first frame so the clock does not start with a stall."""
    spring, damping = float(physics.params.spring), float(physics.params.damping)
    for n in getattr(physics, "warm_steps", (1,)):
        physics.advance(np.zeros(2), n, click_point=np.zeros(3), click_force=0.0)
    physics.reset()
    physics.set_params(spring, damping)


def _apply_script(game: Game, script: KeyScript | None, frame: int, held: set[str]) -> list[str]:
    """Make the game's held keys match the script at ``frame``; returns one-shot actions fired."""
    if script is None:
        return []
    step = script.at(frame)
    keys = set(step.keys) if step is not None else set()
    fired = []
    for k in held - keys:
        game.key(k, False)
    starts = script.starts_at(frame)
    for k in sorted(keys):
        if k not in held or starts:
            if starts and k in held:
                game.key(k, False)
            a = game.key(k, True)
            if a:
                fired.append(a)
    held.clear()
    held.update(keys)
    if step is not None and step.click is not None:
        game.mouse(*step.click)
    elif game.click_pixel is not None and (step is None or step.click is None):
        game.mouse(None)
    return fired


def _write_state(game: Game, extra: dict | None = None) -> dict:
    d = game.dump()
    if extra:
        d.update(extra)
    if game.config.state_file is not None:
        write_json(game.config.state_file, d)
    return d


# ----------------------------------------------------------------------------- the window


def _key_names():
    from pyglet.window import key

    return {
        key.W: "w",
        key.A: "a",
        key.S: "s",
        key.D: "d",
        key.UP: "up",
        key.DOWN: "down",
        key.LEFT: "left",
        key.RIGHT: "right",
        key.SPACE: "space",
        key.R: "r",
        key.V: "v",
        key.F12: "f12",
        key.ESCAPE: "esc",
        key.BRACKETLEFT: "[",
        key.BRACKETRIGHT: "]",
        key.MINUS: "-",
        key.EQUAL: "=",
        key.PLUS: "=",
        key.NUM_ADD: "=",
        key.NUM_SUBTRACT: "-",
    }


def run_window(
    config: PlayConfig,
    *,
    script: KeyScript | None = None,
    quit_after: float | None = None,
    vsync: bool = True,
    log=print,
) -> dict:
    """Open the play window and run until Esc (or ``quit_after`` seconds); return the dump.

    Args:
        config: validated `PlayConfig`.
        script: optional key script, one entry per frame (benchmarks, smoke tests).
        quit_after: close by itself after this many seconds of play (None: only on Esc).
        vsync: cap the frame rate at the display's refresh (off for benchmarks).
    """
    check_display()
    import pyglet

    try:
        from pyglet.display.xlib import NoSuchDisplayException
    except ImportError:  # not on X11
        NoSuchDisplayException = RuntimeError
    try:
        pyglet.display.get_display()  # connect now: a bad DISPLAY fails before the compile
    except NoSuchDisplayException as e:
        raise NoDisplayError(
            f"no display: cannot connect to DISPLAY={os.environ.get('DISPLAY')!r} ({e}); {HEADLESS_HINT}"
        ) from None
    cache = enable_compilation_cache()
    log(
        "jaxwater play: compiling the physics"
        + (f" (kept in {cache} for the next launch)" if cache else "")
        + " ...",
        flush=True,
    )
    physics = make_physics(config)
    warm_up(physics)
    import moderngl_window as mglw

    wnd = mglw.get_local_window_cls("pyglet")(
        title="jaxwater play",
        size=(config.width, config.height),
        vsync=vsync,
        resizable=False,
        gl_version=(3, 3),
        cursor=True,
    )
    wnd.exit_key = None  # Esc goes through the game, which writes the state file first
    ctx = wnd.ctx
    game, view = make_game(config, physics, ctx, config.render_scale)
    from ._hud import Hud

    hud = Hud(ctx)
    names = _key_names()
    want_shot = []

    def on_key(symbol, action, modifiers):
        name = names.get(symbol)
        if name is None:
            return
        pressed = action == wnd.keys.ACTION_PRESS
        a = game.key(name, pressed)
        if a == "screenshot":
            want_shot.append(True)

    # moderngl-window reports y as height - y_pyglet; pyglet's y counts rows from the bottom
    # from 0, so the row from the top is one less.
    mouse_down = [False]

    def on_press(x, y, button):
        if button == 1:
            mouse_down[0] = True
            game.mouse(x, y - 1)

    def on_drag(x, y, dx, dy):
        if mouse_down[0]:  # dragging from off the pool onto the water starts pushing there
            game.mouse(x, y - 1)

    def on_release(x, y, button):
        if button == 1:
            mouse_down[0] = False
            game.mouse(None)

    wnd.key_event_func = on_key
    wnd.mouse_press_event_func = on_press
    wnd.mouse_drag_event_func = on_drag
    wnd.mouse_release_event_func = on_release

    log(
        f"jaxwater play: {config.preset}, spring {game.spring:g}, damping {game.damping:g}, "
        f"{config.width}x{config.height}; WASD/arrows move, click pushes, [ ] spring, - = damping, "
        "space drops a body, R resets, F12 screenshot, Esc quits (ready)",
        flush=True,
    )
    held: set[str] = set()
    start = last = time.perf_counter()
    cpu0 = time.process_time()  # all of this process's threads (llvmpipe's included)
    frame = 0
    last_hud = -1.0
    while not wnd.is_closing and not game.quit:
        now = time.perf_counter()
        if quit_after is not None and now - start >= quit_after:
            break
        for a in _apply_script(game, script, frame, held):
            if a == "screenshot":
                want_shot.append(True)
        game.update(now - last, now)
        last = now
        t0 = time.perf_counter()
        wnd.use()
        fw, fh = wnd.buffer_size
        view.draw(wnd.fbo)
        if now - last_hud > 0.25:  # the readout changes a few times a second, not per frame
            hud.set_lines(game.hud_lines())
            last_hud = now
        hud.draw(fw, fh)
        if want_shot:
            want_shot.clear()
            rgb = np.frombuffer(wnd.fbo.read(components=3), np.uint8).reshape(fh, fw, 3)[::-1]
            path = save_png(game.next_shot_path(), rgb)
            game.shots_taken.append(str(path))
            _write_state(game)
            log(f"jaxwater play: screenshot {path}", flush=True)
        t1 = time.perf_counter()
        game.timings["draw"].append(t1 - t0)
        wnd.swap_buffers()  # waits for the frame (and the HUD) to be rasterised
        game.timings["swap"].append(time.perf_counter() - t1)
        game.timings["frame"].append(time.perf_counter() - now)
        view.controller.frame(time.perf_counter() - now)
        frame += 1
    elapsed = time.perf_counter() - start
    extra = {"wall_seconds": elapsed, "mean_fps": frame / max(elapsed, 1e-9)}
    # CPU seconds per loop turn: the steadier figure on a shared machine (Xvfb's not included)
    extra["cpu_ms_per_frame"] = 1e3 * (time.process_time() - cpu0) / max(frame, 1)
    dump = _write_state(game, extra)
    hud.release()
    wnd.close()
    wnd.destroy()
    return dump


# ----------------------------------------------------------------------------- headless


def run_headless(
    config: PlayConfig,
    frames: int,
    out: Path,
    *,
    script: KeyScript | None = None,
    fps: float = 25.0,
    progress: bool = True,
) -> dict:
    """Record ``frames`` PNG frames of scripted play into ``out`` (no window, EGL context).

    Each frame advances the wall clock by 1/fps seconds (at 25 fps, two 50 Hz physics steps
    per frame, taken in one compiled call). Writes out/frame_0000.png ... and out/state.json.
    """
    from tqdm import tqdm

    from jaxwater.render import create_context

    from ._hud import Hud

    ctx = create_context()  # first: OpenGLUnavailableError names the missing packages
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    w, h = config.width, config.height
    fbo = ctx.simple_framebuffer((w, h), components=4)
    physics = make_physics(config)
    warm_up(physics)
    # Recordings have no frame-time budget: "auto" draws at full resolution.
    scale = 1.0 if config.render_scale == "auto" else config.render_scale
    game, view = make_game(config, physics, ctx, scale)
    hud = Hud(ctx)
    held: set[str] = set()
    dt = 1.0 / fps
    track = []
    now = 0.0
    for frame in tqdm(range(frames), desc="play frames", unit="frame", disable=not progress):
        fired = _apply_script(game, script, frame, held)
        if game.quit:
            break
        now += dt
        game.update(dt, now)
        fbo.use()
        view.draw(fbo)
        hud.set_lines(game.hud_lines())
        hud.draw(w, h)
        rgb = np.frombuffer(fbo.read(components=3), np.uint8).reshape(h, w, 3)[::-1]
        save_png(out / f"frame_{frame:04d}.png", rgb)
        if "screenshot" in fired:
            p = save_png(game.next_shot_path(), rgb)
            game.shots_taken.append(str(p))
        track.append([float(game.physics.t), *game.player_position().tolist()])
    d = game.dump()
    d["recorded_frames"] = len(track)
    d["player_track"] = track  # (t, x, y, z) per frame
    write_json(out / "state.json", d)
    if config.state_file is not None:
        write_json(config.state_file, d)
    hud.release()
    fbo.release()
    ctx.release()
    return d
