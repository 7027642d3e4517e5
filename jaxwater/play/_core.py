"""The window-independent core of `jaxwater play`: fixed-step clock, controls, key scripts, rays.

Part of `jaxwater.play` (owned by the play helper). Nothing here opens a window or a GL
context, so all of it is unit-tested directly; `_game.py` drives physics and drawing with it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..scene import MOVE_KEYS, key_move

__all__ = [
    "ACTIONS",
    "DAMPING_RANGE",
    "MOVE_KEYS",
    "SPRING_RANGE",
    "FixedStepClock",
    "HeldKeys",
    "KeyScript",
    "clamp_param",
    "parse_keys",
    "ray_plane",
    "screen_ray",
]

# Live-tunable ranges. Both keep the update stable at dt = 0.02 s (damping * dt < 1 and
# dt * sqrt(spring) < 2, docs/architecture.md), with margin, so a keypress can never blow it up.
SPRING_RANGE = (0.5, 1000.0)  # 1/s^2
DAMPING_RANGE = (0.0, 45.0)  # 1/s
SPRING_STEP = 2.0  # per press of ] or [
DAMPING_STEP = 0.5  # per press of = or -

# Keys that act once per press.
ACTIONS: dict[str, str] = {
    "space": "drop",
    "r": "reset",
    "f12": "screenshot",
    "esc": "quit",
    "]": "spring_up",
    "[": "spring_down",
    "=": "damping_up",
    "-": "damping_down",
    "v": "waves",
}
KEY_ALIASES = {
    "escape": "esc",
    "bracketright": "]",
    "bracketleft": "[",
    "equal": "=",
    "plus": "=",
    "minus": "-",
    "return": "enter",
    " ": "space",
}
KNOWN_KEYS = frozenset(MOVE_KEYS) | frozenset(ACTIONS)


def clamp_param(name: str, value: float) -> float:
    """Clamp a live spring or damping value into its allowed range."""
    lo, hi = SPRING_RANGE if name == "spring" else DAMPING_RANGE
    return float(min(max(value, lo), hi))


class FixedStepClock:
    """Turns wall-clock frame times into whole physics steps of ``dt`` (fixed 50 Hz physics).

    The classic accumulator: each frame adds its elapsed time and takes as many whole steps
    as fit; the remainder carries over, so the simulated time tracks the wall clock exactly
    at any frame rate. When a frame would need more than ``max_steps`` (a stall, a compile),
    the backlog is dropped rather than caught up (no spiral of death); ``dropped`` counts it.

    Args:
        dt: physics step in seconds (> 0).
        max_steps: the most steps one frame may take (>= 1).
    """

    def __init__(self, dt: float = 0.02, max_steps: int = 8):
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be finite and > 0 (seconds); got {dt}")
        if int(max_steps) < 1:
            raise ValueError(f"max_steps must be >= 1; got {max_steps}")
        self.dt = float(dt)
        self.max_steps = int(max_steps)
        self.accumulator = 0.0
        self.steps = 0
        self.dropped = 0.0  # seconds of wall time skipped after stalls

    def tick(self, elapsed: float) -> int:
        """Add ``elapsed`` seconds of wall time; return the whole steps to take now."""
        if not (elapsed >= 0 and math.isfinite(elapsed)):
            raise ValueError(f"elapsed must be finite and >= 0 (seconds); got {elapsed}")
        self.accumulator += elapsed
        # A tiny tolerance so that e.g. 0.06 s at dt 0.02 gives 3 steps despite rounding.
        n = int(math.floor(self.accumulator / self.dt + 1e-9))
        if n > self.max_steps:
            self.dropped += (n - self.max_steps) * self.dt
            n = self.max_steps
            self.accumulator = 0.0
        else:
            self.accumulator = max(self.accumulator - n * self.dt, 0.0)
        self.steps += n
        return n

    @property
    def alpha(self) -> float:
        """How far (0..1) the wall clock is between the last physics step and the next."""
        return min(self.accumulator / self.dt, 1.0)

    def reset(self) -> None:
        self.accumulator = 0.0


@dataclass
class HeldKeys:
    """Which keys are held, and the player's move direction they give (what becomes the
    ``move`` of `jaxwater.scene.advance`; not `jaxwater.scene.Controls`, a scripted run's
    per-step controls).

    ``move(forward_xz)`` maps the held keys to a world (x, z) direction: W/up goes along the
    camera's forward direction projected on the water, D/right to its right, so the keys
    follow the screen whatever the camera.
    """

    held: set[str] = field(default_factory=set)

    def press(self, key: str) -> None:
        self.held.add(key)

    def release(self, key: str) -> None:
        self.held.discard(key)

    def clear(self) -> None:
        self.held.clear()

    def move(self, forward_xz=(0.0, -1.0)) -> np.ndarray:
        """The (2,) world (x, z) direction of the held keys, unit length or zero."""
        return key_move(self.held, forward_xz)


@dataclass(frozen=True)
class ScriptStep:
    """One entry of a key script: keys held (and an optional click) for ``frames`` frames."""

    keys: tuple[str, ...]
    frames: int
    click: tuple[float, float] | None = None  # window pixel (x, y), origin top-left


@dataclass
class KeyScript:
    """A scripted key sequence for headless recording and benchmarks."""

    steps: list[ScriptStep]

    @property
    def n_frames(self) -> int:
        return sum(s.frames for s in self.steps)

    def at(self, frame: int) -> ScriptStep | None:
        """The step active at ``frame`` (None past the end)."""
        i = 0
        for s in self.steps:
            if frame < i + s.frames:
                return s
            i += s.frames
        return None

    def starts_at(self, frame: int) -> bool:
        """True when a step begins at ``frame`` (one-shot keys fire then)."""
        i = 0
        for s in self.steps:
            if frame == i:
                return True
            i += s.frames
            if i > frame:
                return False
        return False


def normalise_key(name: str) -> str:
    k = name.strip().lower()
    return KEY_ALIASES.get(k, k)


def parse_keys(text: str) -> KeyScript:
    """Parse a key script like ``"d:30,w+d:20,space,_:10,click@640/360:5"``.

    Each comma-separated entry is ``KEYS[:FRAMES]`` (FRAMES defaults to 1): KEYS is one key or
    several joined by ``+``, held together for FRAMES frames; ``_`` holds nothing (idle).
    Move keys: w a s d up down left right. One-shot keys (they act on the entry's first
    frame): space (drop a body), r (reset), f12 (screenshot), esc (quit), ] [ (spring up,
    down), = - (damping up, down). ``click@X/Y`` presses the mouse at window pixel (X, Y).

    Raises:
        ValueError: naming the bad entry and what is allowed.
    """
    if not isinstance(text, str):
        raise TypeError(f"--keys must be a string; got {type(text).__name__}")
    steps: list[ScriptStep] = []
    if not text.strip():
        return KeyScript(steps)
    allowed = "w a s d up down left right space r f12 esc ] [ = - _ click@X/Y"
    for raw in text.split(","):
        entry = raw.strip()
        if not entry:
            raise ValueError(f"--keys: empty entry in {text!r}; entries are KEYS[:FRAMES]")
        # A trailing ":N" is the count, but "-:3" / "=:2" keep their key.
        head, sep, tail = entry.rpartition(":")
        if sep and tail.strip().isdigit():
            keys_part, frames = head, int(tail)
        else:
            keys_part, frames = entry, 1
        if frames < 1 or frames > 1_000_000:
            raise ValueError(f"--keys: frame count in {entry!r} must be 1..1000000; got {frames}")
        keys: list[str] = []
        click = None
        for part in keys_part.split("+"):
            k = normalise_key(part)
            if k == "_":
                continue
            if k.startswith("click@"):
                try:
                    xs, ys = k[len("click@") :].split("/")
                    click = (float(xs), float(ys))
                except ValueError:
                    raise ValueError(
                        f"--keys: {entry!r}: a click is click@X/Y in window pixels, e.g. click@640/360"
                    ) from None
                if not all(math.isfinite(c) and c >= 0 for c in click):
                    raise ValueError(f"--keys: {entry!r}: click pixel must be finite and >= 0")
                continue
            if k not in KNOWN_KEYS:
                raise ValueError(
                    f"--keys: unknown key {part.strip()!r} in {entry!r}; allowed: {allowed}"
                )
            keys.append(k)
        steps.append(ScriptStep(tuple(keys), frames, click))
    return KeyScript(steps)


# ----------------------------------------------------------------------------- camera rays


def screen_ray(
    view_proj: np.ndarray, px: float, py: float, width: int, height: int
) -> tuple[np.ndarray, np.ndarray]:
    """The world ray under window pixel (px, py) (origin top-left): (origin, unit direction).

    Args:
        view_proj: (4, 4) projection @ view matrix (column vectors, OpenGL clip space).
        px, py: pixel column and row as a mouse reports them (pixel (0, 0) is the top-left
            pixel, its centre at (0.5, 0.5) of the image plane); the same convention as
            `jaxwater.render.Renderer.project`. Fractions are allowed.
        width, height: the viewport in pixels.
    """
    m = np.asarray(view_proj, dtype=np.float64)
    inv = np.linalg.inv(m)
    x = 2.0 * (px + 0.5) / width - 1.0
    y = 1.0 - 2.0 * (py + 0.5) / height
    near = inv @ np.array([x, y, -1.0, 1.0])
    far = inv @ np.array([x, y, 1.0, 1.0])
    near, far = near[:3] / near[3], far[:3] / far[3]
    d = far - near
    return near, d / np.linalg.norm(d)


def ray_plane(origin, direction, height: float = 0.0) -> np.ndarray | None:
    """Where the ray meets the horizontal plane y = height, or None when it does not (ahead)."""
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    if abs(d[1]) < 1e-12:
        return None
    s = (height - o[1]) / d[1]
    if s <= 0:
        return None
    return o + s * d
