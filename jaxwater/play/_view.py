"""Drawing the game with `jaxwater.render` at a render scale, with dynamic resolution.

Part of `jaxwater.play`. The renderer draws into its own frame texture, which is copied into
the window's framebuffer at scale 1; below 1 a renderer of (scale x window) pixels draws it,
and it is stretched over the window with bilinear filtering (the HUD is drawn on top at full
resolution). With ``scale="auto"`` the scale follows the frame time, as games do on slow GPUs: every second the
frame rate (frames over seconds) is compared with the target and the scale moves down (or
back up), so a software rasteriser still gets a fluid window.
"""

from __future__ import annotations

import collections
import math

import moderngl

__all__ = ["SCALES", "ScaleController", "View"]

# The steps dynamic resolution moves between (fractions of the window's width and height).
SCALES = (1.0, 0.85, 0.7, 0.6, 0.5, 0.42, 0.35, 0.3, 0.25)


class ScaleController:
    """Chooses the render scale from frame times (dynamic resolution).

    Args:
        scale: a fixed scale in (0, 1], or "auto".
        target_fps: the frame rate auto holds. When a period's frame rate is below
            the target it moves down to the step that rate asks for if all of a frame's time
            grew with its pixels (scale x sqrt(fps / target), rounded up to a step, at least
            one step): part of a frame's time does not shrink with the pixels, so that step
            is never lower than needed, and a window reaches its scale in a few periods
            instead of one step per period. Above 1.6 x target it steps back up one step
            (the gap keeps it from flickering between two steps: one step changes the pixels
            by about 1.4x).
        period: seconds of frames between decisions.
    """

    def __init__(self, scale="auto", target_fps: float = 60.0, period: float = 1.0):
        self.auto = scale == "auto"
        self.index = 0
        self.fixed = 1.0 if self.auto else float(scale)
        self.target_fps = float(target_fps)
        self.period = float(period)
        self._times: collections.deque[float] = collections.deque(maxlen=600)
        self._elapsed = 0.0
        self.changes = 0
        self.decisions = 0  # periods judged so far

    @property
    def scale(self) -> float:
        return SCALES[self.index] if self.auto else self.fixed

    def frame(self, seconds: float) -> bool:
        """Record one frame's duration; returns True when the scale changed."""
        if not self.auto:
            return False
        self._times.append(seconds)
        self._elapsed += seconds
        if self._elapsed < self.period or len(self._times) < 5:
            return False
        # frames over seconds, as the readout and a count of frames per second show (a
        # median frame time hides the slow frames: 68 fps by the median measured 58 frames
        # a second under Xvfb)
        fps = len(self._times) / max(float(sum(self._times)), 1e-9)
        self._elapsed = 0.0
        self._times.clear()
        self.decisions += 1
        old = self.index
        if fps < self.target_fps and self.index < len(SCALES) - 1:
            want = SCALES[self.index] * math.sqrt(fps / self.target_fps)
            new = self.index + 1
            while new < len(SCALES) - 1 and SCALES[new + 1] >= want:
                new += 1
            self.index = new
        elif fps > 1.6 * self.target_fps and self.index > 0:
            self.index -= 1
        if self.index != old:
            self.changes += 1
            return True
        return False


class View:
    """Draws a `Game` with the paper's water shader at the controller's render scale.

    Args:
        ctx: the moderngl context (window or headless).
        game: the `Game` (its physics gives mesh and waves; its config the size and camera).
        camera: the renderer `Camera` (resolved once).
        controller: a `ScaleController`.
    """

    def __init__(self, ctx: moderngl.Context, game, camera, controller: ScaleController):
        from jaxwater.render import Ripples
        from jaxwater.render._ripples import HeightRipples

        self.ctx = ctx
        self.game = game
        self.camera = camera
        self.controller = controller
        self.ripples = Ripples(seed=game.config.seed)
        self.height_ripples = HeightRipples()
        game.on_reset.append(self.ripples.reset)
        self._renderers: dict = {}  # scale -> Renderer

    def _renderer(self, scale: float):
        """The renderer for a scale (window size times scale), built once."""
        if scale not in self._renderers:
            from jaxwater.render import Renderer

            w, h = self.game.config.width, self.game.config.height
            if scale < 1.0:
                w, h = max(int(round(w * scale)), 16), max(int(round(h * scale)), 16)
            self._renderers[scale] = Renderer(w, h, ctx=self.ctx)
        return self._renderers[scale]

    def _frame(self):
        from jaxwater.render import Frame

        g = self.game
        f = g.frame_data()
        phys = g.physics
        # With the wave term on (V) the rings are in the heights: the layer comes from them.
        ripples = self.height_ripples if getattr(phys, "waves_on", False) else self.ripples
        return Frame(f["vertices"], phys.mesh, f["t"], phys.waves, f["bodies"], ripples)

    def draw(self, target: moderngl.Framebuffer) -> None:
        """Draw the current frame into ``target`` (the window's screen or a headless FBO)."""
        renderer = self._renderer(self.controller.scale)
        # below scale 1 the renderer stretches its frame over the window (linear filtering)
        renderer.draw(self._frame(), self.camera, framebuffer=target)
        self._restore(target)

    def _restore(self, target) -> None:
        target.use()
        self.ctx.viewport = (0, 0, self.game.config.width, self.game.config.height)
