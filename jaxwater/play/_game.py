"""The game of `jaxwater play`: input -> fixed 50 Hz physics -> interpolated frame -> drawing.

Part of `jaxwater.play`. `Game` knows nothing of windows: the desktop loop (`_app.run_window`)
and the headless recorder (`_app.run_headless`) both feed it key names, mouse pixels and
elapsed wall time, and ask it to draw into the bound framebuffer. Rendering is decoupled from
physics: each frame takes the whole steps the clock allows (several in one compiled call when
frames are slow, none when they are fast) and draws the state interpolated to the wall clock.
"""

from __future__ import annotations

import collections
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._io import atomic_path
from ._core import (
    ACTIONS,
    DAMPING_STEP,
    MOVE_KEYS,
    SPRING_STEP,
    FixedStepClock,
    HeldKeys,
    clamp_param,
    ray_plane,
    screen_ray,
)

__all__ = ["Game", "PlayConfig", "save_png"]


@dataclass
class PlayConfig:
    """Validated settings of one play session (see `jaxwater.play.register` for the CLI)."""

    preset: str = "paper-pool"
    spring: float = 20.0
    damping: float = 5.0
    width: int = 1280
    height: int = 720
    camera: str = "three_quarter"
    click_force: float = 40.0
    max_steps: int = 8
    shots: Path = Path(".")
    state_file: Path | None = None
    seed: int = 0
    render_scale: float | str = "auto"  # "auto": dynamic resolution aiming at 60 fps


def save_png(path: Path, rgb: np.ndarray) -> Path:
    """Write an (H, W, 3) uint8 image as PNG atomically (temp file beside it, then rename)."""
    from PIL import Image

    with atomic_path(path) as tmp:
        Image.fromarray(np.ascontiguousarray(rgb)).save(tmp, format="PNG")
    return Path(path)


def _traces() -> int:
    from .. import scene

    return scene._ADVANCE_TRACES  # compilations of the scene's advance


class Game:
    """One play session: physics, controls, live parameters and the frame to draw.

    Args:
        config: a `PlayConfig`.
        physics: the physics adapter (`_physics.ScenePhysics`).
        camera_fn: ``camera_fn(name, width, height) -> dict(view_proj=(4, 4), ...)``, the
            camera the drawer uses, so that a mouse click hits what is on screen.
    """

    def __init__(self, config: PlayConfig, physics, camera_fn):
        self.config = config
        self.physics = physics
        self.camera_fn = camera_fn
        self.spring = float(config.spring)
        self.damping = float(config.damping)
        self.clock = FixedStepClock(physics.dt, config.max_steps)
        self.controls = HeldKeys()
        self.rng = np.random.default_rng(config.seed)
        self.click_pixel: tuple[float, float] | None = None
        self.click_point: np.ndarray | None = None
        self.quit = False
        self.frames = 0
        self.shots_taken: list[str] = []
        self.clicks = 0
        self.drops = 0
        self.resets = 0
        self.blowups = 0
        self._good = True  # the last physics call stayed finite
        self.fps = 0.0
        self._frame_times: collections.deque[float] = collections.deque(maxlen=120)
        # Per-frame seconds of the last few thousand frames (the benchmark reads them).
        self.timings: dict[str, collections.deque[float]] = {
            k: collections.deque(maxlen=4000) for k in ("physics", "draw", "swap", "frame")
        }
        self.steps_per_frame: collections.deque[int] = collections.deque(maxlen=4000)
        self.start_position = self.player_position()
        self._snapshot()
        self._prev = self._cur
        self._last_n = 1
        self._cam: dict | None = None
        self.render_scale = lambda: 1.0  # the view replaces this with its controller's scale
        self.on_reset: list = []  # called after R (e.g. the renderer's ripples)

    # ------------------------------------------------------------------ input

    def key(self, name: str, pressed: bool) -> str | None:
        """A key went down or up; returns the one-shot action it fired (or None)."""
        if name in MOVE_KEYS:
            (self.controls.press if pressed else self.controls.release)(name)
            return None
        if not pressed or name not in ACTIONS:
            return None
        action = ACTIONS[name]
        if action == "quit":
            self.quit = True
        elif action == "reset":
            self.reset()
        elif action == "drop":
            if self.physics.drop(self.rng):
                self.drops += 1
        elif action in ("spring_up", "spring_down", "damping_up", "damping_down"):
            sign = 1.0 if action.endswith("up") else -1.0
            if action.startswith("spring"):
                self.spring = clamp_param("spring", self.spring + sign * SPRING_STEP)
            else:
                self.damping = clamp_param("damping", self.damping + sign * DAMPING_STEP)
            self.physics.set_params(self.spring, self.damping)
        elif action == "waves":
            self.physics.set_waves(not self.physics.waves_on)
        return action  # "screenshot" is taken by the caller, which owns the framebuffer

    def mouse(self, px: float | None, py: float | None = None) -> None:
        """Press (or drag) the mouse at window pixel (px, py); ``mouse(None)`` releases it."""
        if px is None:
            self.click_pixel = self.click_point = None
            return
        cam = self._camera()
        origin, direction = screen_ray(
            cam["view_proj"], px, py, self.config.width, self.config.height
        )
        hit = ray_plane(origin, direction, 0.0)
        x0, x1, z0, z1 = self.physics.mesh.bounds
        if hit is None or not (x0 <= hit[0] <= x1 and z0 <= hit[2] <= z1):
            self.click_pixel = self.click_point = None  # off the pool: nothing to push
            return
        if self.click_point is None:
            self.clicks += 1
        self.click_pixel = (float(px), float(py))
        self.click_point = hit

    def _camera(self) -> dict:
        if self._cam is None:
            self._cam = self.camera_fn(self.config.camera, self.config.width, self.config.height)
        return self._cam

    def reset(self) -> None:
        """R: the pool back to its start (the live spring and damping stay)."""
        self.physics.reset()
        self.physics.set_params(self.spring, self.damping)
        self.clock.reset()
        self.resets += 1
        for fn in self.on_reset:
            fn()
        self._snapshot()
        self._prev = self._cur

    # ------------------------------------------------------------------ time

    def forward_xz(self) -> np.ndarray:
        """The camera's viewing direction on the water plane (W moves the player along it)."""
        cam = self._camera()
        view = np.asarray(cam["view"])
        f = -view[2, :3]  # the camera looks down its -z axis
        if np.hypot(f[0], f[2]) < 1e-6:  # straight down: screen up is the camera's up
            f = view[1, :3]
        return np.array([f[0], f[2]])

    def update(self, elapsed: float, now: float | None = None) -> int:
        """Advance by ``elapsed`` wall seconds; returns the physics steps taken (in one call)."""
        now = time.perf_counter() if now is None else now
        self._frame_times.append(now)
        if len(self._frame_times) >= 2 and self._frame_times[-1] > self._frame_times[0]:
            self.fps = (len(self._frame_times) - 1) / (self._frame_times[-1] - self._frame_times[0])
        n = self.clock.tick(elapsed)
        t0 = time.perf_counter()
        if n:
            self._prev = self._cur
            move = self._walled(self.controls.move(self.forward_xz()), n)
            ok = self.physics.advance(
                move,
                n,
                click_point=self.click_point,
                click_force=self.config.click_force if self.click_point is not None else 0.0,
            )
            self._snapshot()
            self._last_n = n
            if not ok and self._good:
                # Extreme live settings can still blow the scene up (a body driven through
                # the mesh): the physics kept its last good state; say so (once, until a
                # step succeeds again) rather than crash in the renderer.
                self.blowups += 1
                print(
                    f"jaxwater play: {n} step(s) at spring {self.spring:g}, damping "
                    f"{self.damping:g} made the simulation non-finite; kept the last good state",
                    file=sys.stderr,
                    flush=True,
                )
            self._good = ok
        self.timings["physics"].append(time.perf_counter() - t0)
        self.steps_per_frame.append(n)
        self.frames += 1
        return n

    def _walled(self, move: np.ndarray, n: int) -> np.ndarray:
        """The player's controls stop at the pool's rim (the scene has no walls: a body that
        leaves the water falls). The outward part of ``move`` is scaled so that ``n`` steps at
        the player's speed end at the rim; along the rim it still slides."""
        from .._pipeline import PLAYER_SPEED

        x0, x1, z0, z1 = (float(b) for b in self.physics.mesh.bounds)
        b = self.physics.bodies()
        i = self.physics.player
        p, r = np.asarray(b["position"][i], float), float(b["size"][i][0])
        reach = PLAYER_SPEED * n * self.physics.dt  # how far a full move goes in this call
        m = np.array(move, dtype=float)
        for k, (c, lo, hi) in enumerate(((p[0], x0 + r, x1 - r), (p[2], z0 + r, z1 - r))):
            room = (hi - c) if m[k] > 0 else (c - lo)
            if m[k] != 0 and abs(m[k]) * reach > room:
                m[k] = np.sign(m[k]) * max(room, 0.0) / reach
        return m

    def _snapshot(self) -> None:
        self._cur = dict(
            vertices=self.physics.water_vertices(),
            bodies=self.physics.bodies(),
            t=float(self.physics.t),
        )

    def frame_data(self) -> dict:
        """The state to draw, interpolated between the last two physics results.

        The drawn state lags the physics by one step so that it can sit exactly at the wall
        clock between two computed states; with k steps in the last call, the fraction
        (k - 1 + alpha) / k of the way from the state before the call to the state after it.
        """
        k = max(self._last_n, 1)
        a = (k - 1 + self.clock.alpha) / k
        p, c = self._prev, self._cur
        pb, cb = p["bodies"], c["bodies"]
        bodies = dict(cb)
        both = np.asarray(pb["active"]) & np.asarray(cb["active"])
        pos = np.where(
            both[:, None], pb["position"] + a * (cb["position"] - pb["position"]), cb["position"]
        )
        bodies["position"] = pos
        q = np.where(
            both[:, None],
            pb["quaternion"] + a * (cb["quaternion"] - pb["quaternion"]),
            cb["quaternion"],
        )
        # nlerp; flip the previous rotation's sign first would matter only for >180 deg per step.
        bodies["quaternion"] = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-12)
        return dict(
            vertices=p["vertices"] + a * (c["vertices"] - p["vertices"]),
            bodies=bodies,
            t=p["t"] + a * (c["t"] - p["t"]),
        )

    # ------------------------------------------------------------------ reading out

    def player_position(self) -> np.ndarray:
        return np.asarray(self.physics.bodies()["position"][self.physics.player], dtype=float)

    def hud_lines(self) -> list[str]:
        """The on-screen readout: parameters, fps, and the keys."""
        return [
            f"spring {self.spring:6.1f}   damping {self.damping:5.2f}   fps {self.fps:5.1f}",
            f"t {self.physics.t:7.2f} s   bodies {int(np.sum(self.physics.bodies()['active']))}"
            f"   render {self.render_scale():.2f}x",
            "WASD/arrows move  click push  [ ] spring  - = damping  V waves "
            + ("on" if getattr(self.physics, "waves_on", False) else "off"),
            "space drop  R reset  F12 screenshot  Esc quit",
        ]

    def _push_near(self, vertices: np.ndarray, point: np.ndarray, radius: float = 1.0) -> float:
        rest = np.asarray(self.physics.mesh.rest, dtype=float)
        near = np.hypot(rest[:, 0] - point[0], rest[:, 2] - point[2]) <= radius
        if not near.any():
            return 0.0
        return float(np.linalg.norm(vertices[near] - rest[near], axis=1).max())

    def next_shot_path(self) -> Path:
        """shots/play_0001.png, play_0002.png, ...: never overwrites an earlier screenshot."""
        d = Path(self.config.shots)
        i = len(self.shots_taken) + 1
        while (d / f"play_{i:04d}.png").exists():
            i += 1
        return d / f"play_{i:04d}.png"

    def dump(self) -> dict:
        """A JSON-ready summary of the session now (what the tests and benchmark read)."""
        b = self.physics.bodies()
        v = self.physics.water_vertices()
        med = {k: float(np.median(x)) * 1e3 if x else None for k, x in self.timings.items()}
        recent = {k: [round(v * 1e3, 3) for v in x] for k, x in self.timings.items()}
        return dict(
            preset=self.config.preset,
            t=float(self.physics.t),
            steps=int(self.clock.steps),
            frames=int(self.frames),
            fps=float(self.fps),
            spring=self.spring,
            damping=self.damping,
            camera=self.config.camera,
            size=[self.config.width, self.config.height],
            player=dict(
                index=int(self.physics.player),
                position=self.player_position().tolist(),
                start=np.asarray(self.start_position).tolist(),
            ),
            bodies=dict(
                active=int(np.sum(b["active"])),
                position=np.asarray(b["position"])[np.asarray(b["active"], bool)].tolist(),
            ),
            water=dict(min_height=float(v[:, 1].min()), max_height=float(v[:, 1].max())),
            clicks=self.clicks,
            click_point=None if self.click_point is None else self.click_point.tolist(),
            # how far the water moved (|displacement|, world units) within 1 unit of the click
            click_push=None if self.click_point is None else self._push_near(v, self.click_point),
            drops=self.drops,
            resets=self.resets,
            blowups=self.blowups,
            physics_traces=_traces(),
            screenshots=list(self.shots_taken),
            dropped_seconds=float(self.clock.dropped),
            render_scale=float(self.render_scale()),
            median_ms=med,
            recent_ms=recent,
            recent_steps=list(self.steps_per_frame),
        )
