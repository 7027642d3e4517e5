"""`Renderer`: runs the passes (`_passes`) over one `Frame` at a time, headless or in a window.

Per frame: the floor and bodies go into the frame and its copy, the ripples advance and are
drawn into their layer, the water over them (in shader variants on large frames, see
`VARIANTS_MIN_PIXELS`); `render` reads the frame back, `draw` puts it into another
framebuffer (a window's). Only the water vertices, the body and ring instances
and a few uniforms are written each frame; everything static is uploaded once per mesh.
"""

from __future__ import annotations

import numpy as np

from ._bodies import check_bodies
from ._camera import Camera
from ._cull import water_variants
from ._frame import Frame, check_time, wave_arrays, wave_height_np
from ._geometry import Floor
from ._gl import OpenGLUnavailableError, create_context, set_uniforms
from ._passes import CompositePass, OpaquePass, RipplePass, WaterPass, camera_uniforms, mat
from ._ripples import HeightRipples
from ._style import Style

__all__ = ["MAX_SIZE", "OpenGLUnavailableError", "Renderer", "create_context"]

MAX_SIZE = 8192  # pixels per side
MAX_WAVES = 8  # the shader's uniform arrays hold this many components
_FLIP = np.diag([1.0, -1.0, 1.0, 1.0])  # upside down: `read` then gives the top row first
# Frames of more pixels than this draw the water in shader variants (`_cull`): measured with
# render() at 1280x720 on llvmpipe, 2 cores, in one interleaved run, 27.4 ms a frame against
# 36.0 ms with the full shader everywhere (1.31x; 1.17x in another run); at 640x360 and
# below the sort costs about what it saves.
VARIANTS_MIN_PIXELS = 640 * 360


def _check_size(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer):
        raise TypeError(f"{name} must be an int number of pixels; got {v!r}")
    if not 1 <= int(v) <= MAX_SIZE:
        raise ValueError(f"{name} must be in 1..{MAX_SIZE} pixels; got {v}")
    return int(v)


def _paper_pool():
    from .._mesh import grid_mesh

    return grid_mesh((15.0, 20.0), 0.5)


class Renderer:
    """Draws frames of the water: its vertices plus waves, the bodies, ripples and the floor.

    Args:
        width, height: frame size in pixels, 1..8192.
        ctx: an existing moderngl context (a moderngl-window window, a notebook widget);
            None creates a headless EGL context (see `create_context`).
        floor: the ground under the water (`Floor`: depth, optional shore).
        style: the shader's colours and constants (`Style`).
        ripple_resolution: texels of the ripple layer along the pool's longer side.
    """

    def __init__(
        self,
        width: int = 1280,
        height: int = 720,
        ctx=None,
        floor: Floor | None = None,
        style: Style | None = None,
        ripple_resolution: int = 256,
    ):
        self.width = _check_size("width", width)
        self.height = _check_size("height", height)
        self.floor = Floor() if floor is None else floor
        self.style = Style() if style is None else style
        if not isinstance(self.floor, Floor):
            raise TypeError(f"floor must be a jaxwater.render.Floor; got {type(floor).__name__}")
        if not isinstance(self.style, Style):
            raise TypeError(f"style must be a jaxwater.render.Style; got {type(style).__name__}")
        self.ripple_resolution = _check_size("ripple_resolution", ripple_resolution)
        self._own_ctx = ctx is None
        self.ctx = create_context() if ctx is None else ctx
        limit = min(self.ctx.info.get("GL_MAX_TEXTURE_SIZE", MAX_SIZE), MAX_SIZE)
        if self.width > limit or self.height > limit:
            raise ValueError(
                f"width and height must be <= {limit} on this OpenGL; got {width}x{height}"
            )
        self._mesh_key = self._mesh = None
        self._passes: tuple = ()  # (ripple, opaque, water, composite), made for the mesh
        self._waves = (None, {})  # the last Waves seen and its arrays (device copies cost)

    # ---- per-mesh set-up --------------------------------------------------------------------
    def _set_mesh(self, mesh) -> None:
        key = (tuple(mesh.shape), float(mesh.spacing), tuple(mesh.origin))
        if key == self._mesh_key:
            return
        nx, nz = mesh.shape
        limit = self.ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384)
        if nx > limit or nz > limit:
            raise ValueError(f"mesh.shape {mesh.shape}: each side must be <= {limit} vertices here")
        for p in self._passes:
            p.release()
        self.bounds = tuple(float(b) for b in mesh.bounds)
        ripple = RipplePass(self.ctx, self.bounds, self.ripple_resolution)
        opaque = OpaquePass(
            self.ctx, (self.width, self.height), self.floor, self.bounds, self.style
        )
        water = WaterPass(self.ctx, mesh, self.style, ripple.rect)
        self._passes = (ripple, opaque, water, CompositePass(self.ctx, opaque.color))
        self._mesh_key, self._mesh = key, mesh

    def _use(self) -> None:
        if self.ctx is None:
            raise RuntimeError("this Renderer was released; create a new one")
        if self._own_ctx:  # several headless renderers: each draws in its own context
            self.ctx.__enter__()

    # ---- a frame ------------------------------------------------------------------------------
    def _inputs(self, frame: Frame):
        """The frame's checked vertices (V, 3) float32, time, wave arrays and bodies."""
        mesh = frame.mesh
        if mesh is None:
            mesh = _paper_pool() if self._mesh is None else self._mesh
        if not hasattr(mesh, "shape") or not hasattr(mesh, "triangles"):
            raise TypeError(
                f"mesh must be a jaxwater Mesh (jw.grid_mesh); got {type(mesh).__name__}"
            )
        v = np.asarray(frame.vertices, dtype=np.float32)
        n = mesh.shape[0] * mesh.shape[1]
        if v.shape != (n, 3):
            raise ValueError(
                f"vertices must have shape (V, 3) = ({n}, 3) for a mesh of shape {mesh.shape}; "
                f"got {v.shape} (pass mesh= for another grid)"
            )
        if not np.all(np.isfinite(v)):
            bad = int(np.count_nonzero(~np.isfinite(v).all(axis=1)))
            raise ValueError(f"vertices must be finite; {bad} of {n} vertices are NaN or inf")
        t = check_time(frame.t)
        if frame.waves is not self._waves[0]:  # (a Waves holds immutable arrays)
            arrs = wave_arrays(frame.waves)
            if len(arrs.get("amplitude", ())) > MAX_WAVES:
                raise ValueError(f"waves: at most {MAX_WAVES} components; got {arrs['amplitude']}")
            self._waves = (frame.waves, arrs)
        self._set_mesh(mesh)
        return np.ascontiguousarray(v), t, self._waves[1], check_bodies(frame.bodies)

    def _particles(self, frame: Frame, v, arrs, t, bodies) -> dict | None:
        """Advance the frame's ripples to t with its bodies; their live rings, or None."""
        if frame.ripples is None or isinstance(frame.ripples, HeightRipples):
            return None  # a height layer is written by `_draw`, after the pass clears
        surface = None
        if bodies is not None and len(bodies["kind"]):  # the water under each body
            m = self._mesh
            xz = bodies["position"][:, [0, 2]]
            ix = np.clip(np.round((xz[:, 0] - m.origin[0]) / m.spacing), 0, m.shape[0] - 1)
            iz = np.clip(np.round((xz[:, 1] - m.origin[1]) / m.spacing), 0, m.shape[1] - 1)
            p = v[ix.astype(int) * m.shape[1] + iz.astype(int)]
            surface = p[:, 1] + wave_height_np(arrs, p[:, 0], p[:, 2], t)
        frame.ripples.update(t, bodies, surface=surface)
        return frame.ripples.particles(t)

    def _draw(self, frame: Frame, camera, flipped: bool) -> None:
        v, t, arrs, bodies = self._inputs(frame)
        ripple, opaque, water, _ = self._passes
        cam = Camera.resolve(camera, self.bounds, self.width / self.height, bodies)
        view = cam.view_matrix()
        proj = cam.projection_matrix(self.width / self.height)
        view_proj = (_FLIP @ proj if flipped else proj) @ view
        for prog in (*opaque.programs, *water.variants):
            camera_uniforms(prog, view, view_proj, cam)
            set_uniforms(prog, viewport=(float(self.width), float(self.height)))
            set_uniforms(prog, screen_flip=-1.0 if flipped else 1.0)
        water.set_waves(arrs, t)
        opaque.draw(bodies, flipped, mat(view_proj))
        # (binding the ripple layer sends the opaque pass to llvmpipe's rasteriser threads:
        # the CPU work after it runs beside them)
        parts = self._particles(frame, v, arrs, t, bodies)
        ripple.draw(parts)
        heights = isinstance(frame.ripples, HeightRipples)
        if heights:  # the layer from the simulated heights (with a wave term) instead of rings
            layer = frame.ripples.layer(self._mesh, v, ripple.rect, ripple.texture.size)
            ripple.texture.write(np.round(255.0 * layer).astype(np.uint8).tobytes())
        classes = None
        if self.width * self.height > VARIANTS_MIN_PIXELS:
            classes = self._classes(v, arrs, t, cam, bodies, parts, heights)
        water.draw(v, opaque, ripple, classes)

    def _classes(self, v, arrs, t, cam, bodies, parts, heights=False) -> np.ndarray:
        """Each water triangle's shader variant (`_cull.water_variants`) in this frame."""
        ripple, _, water, _ = self._passes
        p = v.astype(np.float64)
        p[:, 1] += wave_height_np(arrs, p[:, 0], p[:, 2], t)
        rings = None
        if heights:  # a height layer may be lit anywhere: one box over the whole layer
            x0, z0, sx, sz = ripple.rect
            rings = np.array([[x0, z0, x0 + sx, z0 + sz]])
        if parts is not None and len(parts["radius"]):
            # the layer is bilinear: it reads non-zero up to a texel beyond the rings' quads
            (_, _, sx, sz), (nx, nz) = ripple.rect, ripple.texture.size
            e = parts["radius"] + 3.0 * parts["width"] + 2.0 * max(sx / nx, sz / nz)
            c = parts["center"].astype(np.float64)
            rings = np.concatenate([c - e[:, None], c + e[:, None]], axis=1)
        return water_variants(
            p,
            water.triangles,
            cam,
            self.style,
            water.foam_max,
            self.floor,
            self.bounds,
            bodies,
            rings,
            ripple.rect,
        )

    # ---- public -------------------------------------------------------------------------------
    def render(self, frame, camera="three_quarter", **fields) -> np.ndarray:
        """One frame as an (height, width, 3) uint8 RGB array, top row first.

        The array is a view of the RGBA readback with the alpha left out (no copy); use
        ``np.ascontiguousarray`` where a library needs packed RGB rows.

        Args:
            frame: a `Frame`, or its vertices with the Frame's other fields as keywords
                (``render(vertices, mesh=mesh, t=1.0, waves=waves)``).
            camera: "three_quarter", "top", "close_up" (a `CloseUp` of the frame's last
                active body), a `CloseUp` or a `Camera`.
        """
        self._use()
        self._draw(Frame.of(frame, **fields), camera, flipped=True)
        return self._passes[3].read()

    def render_frames(self, frames, camera="three_quarter"):
        """`render` of each of ``frames`` (Frames, or dicts of a Frame's fields and
        optionally ``camera``), yielded in order."""
        for k, f in enumerate(frames):
            if isinstance(f, dict):
                f = dict(f)
                cam = f.pop("camera", camera)
            elif isinstance(f, Frame):
                cam = camera
            else:
                raise TypeError(f"render_frames: frame {k} must be a Frame or a dict of its fields")
            yield self.render(Frame.of(f), cam)

    def draw(self, frame, camera="three_quarter", framebuffer=None, **fields) -> None:
        """Draw one frame into ``framebuffer`` (default: the one bound now, e.g. a window's),
        without reading it back; arguments as for `render`. A framebuffer of another size
        gets the frame stretched over all of it (linear filtering), as `jaxwater.play` does
        for dynamic resolution."""
        self._use()
        target = self.ctx.detect_framebuffer() if framebuffer is None else framebuffer
        self._draw(Frame.of(frame, **fields), camera, flipped=False)
        self._passes[3].draw(target)

    def water_positions(self, frame, **fields) -> np.ndarray:
        """(V, 3) float32 world positions the water vertex shader produces (read back by
        transform feedback): the vertices plus the shader's wave sum. Arguments as for
        `render` (the vertices, mesh, t and waves count)."""
        self._use()
        v, t, arrs, _ = self._inputs(Frame.of(frame, **fields))
        water, composite = self._passes[2], self._passes[3]
        water.set_waves(arrs, t)
        prev = self.ctx.detect_framebuffer()
        try:
            return water.drawn_positions(v, composite.fbo)
        finally:
            prev.use()

    def project(self, points, camera="three_quarter", mesh=None, bodies=None) -> np.ndarray:
        """Pixel coordinates (N, 2) as (column, row), row 0 at the top, of world points (N, 3)
        in a `render` frame from ``camera`` (presets are fitted to ``mesh`` or the last mesh;
        a close-up to the frame's ``bodies``)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if mesh is not None:
            bounds = mesh.bounds
        elif self._mesh is not None:
            bounds = self.bounds
        else:
            bounds = _paper_pool().bounds
        cam = Camera.resolve(camera, bounds, self.width / self.height, bodies)
        m = cam.projection_matrix(self.width / self.height) @ cam.view_matrix()
        clip = np.c_[p, np.ones(len(p))] @ m.T
        ndc = clip[:, :2] / clip[:, 3:4]
        col = (ndc[:, 0] + 1) / 2 * self.width - 0.5
        row = (1 - ndc[:, 1]) / 2 * self.height - 0.5
        return np.stack([col, row], -1)

    def ripple_layer(self) -> np.ndarray:
        """The last ripple layer, (rows along z, columns along x) float32, before the cutoff.

        Row 0 is z = ``ripple_rect[1]``; the layer covers ``ripple_rect`` = (x0, z0, size_x, size_z).
        """
        if not self._passes:
            raise RuntimeError("no ripple layer yet: render a frame with ripples= first")
        self._use()
        tex = self._passes[0].texture
        w, h = tex.size
        return np.frombuffer(tex.read(), np.uint8).reshape(h, w).astype(np.float32) / 255.0

    @property
    def ripple_rect(self) -> tuple[float, float, float, float]:
        return self._passes[0].rect

    def release(self) -> None:
        """Free the GL objects, and the context when this renderer created it."""
        if self.ctx is None:
            return
        if self._own_ctx:
            self.ctx.release()
        else:  # a borrowed context (a window's) lives on: free only what the passes made
            for p in self._passes:
                p.release()
        self._passes, self.ctx = (), None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()
