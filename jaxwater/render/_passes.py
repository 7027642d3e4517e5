"""The renderer's passes, each a small object owning its programs, buffers and targets.

A frame runs them in this order (`Renderer`):
  1. `RipplePass`: ring particles, drawn from above into a one-channel layer over the pool;
  2. `OpaquePass`: the floor and the bodies into three colour targets at once (multiple
     render targets): the frame, a copy of it the water refracts (a texture cannot be
     sampled where it is drawn), and the eye depth the water measures its thickness
     against; plus the depth buffer;
  3. `WaterPass`: the water over the frame, depth-tested against it, sampling the copy, the
     eye depth, the noise and the ripple layer;
  4. `CompositePass`: the frame into another framebuffer (a window's), stretched when the
     sizes differ.
Each pass sets the GL state it draws with; none relies on another's.
"""

from __future__ import annotations

import moderngl
import numpy as np

from .._kinds import BOX, CAPSULE, SPHERE
from ._geometry import box_mesh, capsule_mesh, floor_mesh, noise_texture, sphere_mesh
from ._gl import program, set_uniforms
from ._style import AMBIENT_GROUND, AMBIENT_SKY

__all__ = ["CompositePass", "OpaquePass", "RipplePass", "WaterPass", "camera_uniforms", "mat"]


def mat(m: np.ndarray) -> bytes:
    return np.ascontiguousarray(m.T, dtype=np.float32).tobytes()  # OpenGL is column-major


def camera_uniforms(prog, view, view_proj, cam) -> None:
    """The camera's uniforms, for any program that has them."""
    for name, m in (("view", view), ("view_proj", view_proj)):
        if name in prog:
            prog[name].write(mat(m))
    set_uniforms(prog, eye=cam.eye, view_forward=tuple(cam.forward), ortho=int(cam.ortho))


def _instances(buf: moderngl.Buffer, data: np.ndarray) -> None:
    if data.nbytes > buf.size:
        buf.orphan(2 * data.nbytes)
    buf.write(data.tobytes())


class RipplePass:
    """The ripple layer: soft rings added (blend ONE, ONE) into an 8-bit texture that covers
    the pool plus a margin, texels square in world units.

    Args:
        ctx: the moderngl context.
        bounds: the pool (x0, x1, z0, z1), world units.
        resolution: texels along the layer's longer side.
    """

    def __init__(self, ctx, bounds, resolution: int):
        self.ctx = ctx
        x0, x1, z0, z1 = bounds
        pad = 1.0
        self.rect = (x0 - pad, z0 - pad, x1 - x0 + 2 * pad, z1 - z0 + 2 * pad)
        scale = resolution / max(self.rect[2], self.rect[3])
        size = (max(8, round(self.rect[2] * scale)), max(8, round(self.rect[3] * scale)))
        self.program = program(ctx, "ripple")
        self.program["pool"].value = self.rect
        quad = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], np.float32)
        self._quad = ctx.buffer(quad.tobytes())
        self._inst = ctx.buffer(reserve=5 * 4 * 64, dynamic=True)
        self._vao = ctx.vertex_array(
            self.program,
            [
                (self._quad, "2f", "in_corner"),
                (self._inst, "2f 1f 1f 1f/i", "i_center", "i_radius", "i_width", "i_intensity"),
            ],
        )
        self.texture = ctx.texture(size, 1)  # unorm8: additive blending clamps at 1
        self.texture.repeat_x = self.texture.repeat_y = False
        self.fbo = ctx.framebuffer([self.texture])

    def draw(self, particles: dict | None) -> None:
        """Clear the layer and draw these rings (`Ripples.particles`; None: none)."""
        self.fbo.use()
        self.ctx.viewport = (0, 0, *self.texture.size)
        self.fbo.clear(0.0, 0.0, 0.0, 0.0)
        k = 0 if particles is None else len(particles["radius"])
        if not k:
            return
        data = np.empty((k, 5), np.float32)
        data[:, 0:2] = particles["center"]
        data[:, 2] = particles["radius"]
        data[:, 3] = particles["width"]
        data[:, 4] = particles["intensity"]
        _instances(self._inst, data)
        self.ctx.disable(moderngl.DEPTH_TEST)
        self.ctx.enable(moderngl.BLEND)
        self.ctx.blend_func = (moderngl.ONE, moderngl.ONE)
        self._vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=k)
        self.ctx.disable(moderngl.BLEND)

    def release(self) -> None:
        for o in (self._vao, self.fbo, self.texture, self._inst, self._quad, self.program):
            o.release()


class OpaquePass:
    """The floor and the bodies into the frame, its copy, the eye depth and the depth buffer.

    Args:
        ctx: the moderngl context.
        size: (width, height) of the frame, pixels.
        floor: the `Floor`; bounds: the pool it surrounds (x0, x1, z0, z1).
        style: the `Style` (floor colours, background, sun).
    """

    def __init__(self, ctx, size, floor, bounds, style):
        self.ctx, self.style = ctx, style
        self.color, self.depth = ctx.texture(size, 4), ctx.depth_texture(size)
        self.copy, self.eye = ctx.texture(size, 4), ctx.texture(size, 1, dtype="f4")
        for tex in (self.copy, self.eye):
            tex.repeat_x = tex.repeat_y = False
            # nearest: the refraction offset needs no filtering, and llvmpipe samples it faster
            tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.fbo = ctx.framebuffer([self.color, self.copy, self.eye], self.depth)
        # the frame alone (colour and depth), which the water pass draws into
        self.frame = ctx.framebuffer([self.color], self.depth)
        # the floor never moves: drawn once per camera into targets of its own, each frame
        # starts from a copy of them (a memcpy on llvmpipe, not a full-screen pass)
        self._floor_targets = [ctx.texture(size, 4), ctx.texture(size, 4)]
        self._floor_targets += [ctx.texture(size, 1, dtype="f4"), ctx.depth_texture(size)]
        self._floor_fbo = ctx.framebuffer(self._floor_targets[:3], self._floor_targets[3])
        self._floor_view = None  # the view-projection the floor targets hold

        self.floor_program = program(ctx, "floor")
        fv, ft = floor_mesh(floor, bounds)
        fv = np.concatenate([fv[:, :3], _floor_colors(fv, floor, style)], 1).astype(np.float32)
        self._floor_vbo, self._floor_ibo = ctx.buffer(fv.tobytes()), ctx.buffer(ft.tobytes())
        self._floor_vao = ctx.vertex_array(
            self.floor_program,
            [(self._floor_vbo, "3f 3f", "in_pos", "in_color")],
            index_buffer=self._floor_ibo,
            index_element_size=4,
        )

        self.body_program = program(ctx, "body")
        set_uniforms(self.body_program, **style.lighting())
        self._bodies = {}  # kind -> (vertex array, instance buffer, its other buffers)
        for kind, (verts, tris) in (
            (SPHERE, sphere_mesh(12, 20)),
            (CAPSULE, capsule_mesh(12, 20)),
            (BOX, box_mesh()),
        ):
            vbo, ibo = ctx.buffer(verts.tobytes()), ctx.buffer(tris.tobytes())
            inst = ctx.buffer(reserve=14 * 4 * 8, dynamic=True)
            vao = ctx.vertex_array(
                self.body_program,
                [
                    (vbo, "3f 3f 1f", "in_pos", "in_normal", "in_side"),
                    (inst, "3f 4f 3f 3f 1f/i", *"i_position i_quat i_size i_color i_kind".split()),
                ],
                index_buffer=ibo,
                index_element_size=4,
            )
            self._bodies[kind] = (vao, inst, vbo, ibo)

    @property
    def programs(self):
        return (self.floor_program, self.body_program)

    def draw(self, bodies: dict | None, flipped: bool, view_proj: bytes) -> None:
        """Draw the floor and the active bodies (a checked body dict, or None).
        ``flipped``: the frame is drawn upside down (the winding is mirrored);
        ``view_proj``: the camera's matrix as set in the programs (a new one redraws the
        floor)."""
        ctx = self.ctx
        if view_proj != self._floor_view:
            self._floor_fbo.use()
            ctx.viewport = (0, 0, *self.color.size)
            self._floor_fbo.clear(*self.style.background, 1.0, depth=1.0)
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.depth_func = "<"
            self._floor_vao.render(moderngl.TRIANGLES)
            self._floor_view = view_proj
        ctx.copy_framebuffer(self.fbo, self._floor_fbo)  # every colour target and the depth
        self.fbo.use()
        ctx.viewport = (0, 0, *self.color.size)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        if bodies is None:
            return
        # the body meshes are closed and wound counter-clockwise seen from outside
        ctx.enable(moderngl.CULL_FACE)
        ctx.front_face = "cw" if flipped else "ccw"
        for kind, (vao, inst, *_) in self._bodies.items():
            m = bodies["active"] & (bodies["kind"] == kind)
            k = int(m.sum())
            if not k:
                continue
            data = np.zeros((k, 14), np.float32)
            data[:, 0:3] = bodies["position"][m]
            data[:, 3:7] = bodies["quaternion"][m]
            data[:, 7:10] = bodies["size"][m]
            data[:, 10:13] = np.clip(bodies["color"][m], 0.0, 1.0)
            data[:, 13] = kind
            _instances(inst, data)
            vao.render(moderngl.TRIANGLES, instances=k)
        ctx.disable(moderngl.CULL_FACE)

    def release(self) -> None:
        objs = [self._floor_vao, self.fbo, self.frame, self._floor_fbo, *self._floor_targets]
        objs += [self._floor_vbo, self._floor_ibo]
        for b in self._bodies.values():
            objs += b
        objs += [self.color, self.depth, self.copy, self.eye, *self.programs]
        for o in objs:
            o.release()


def _floor_colors(fv: np.ndarray, floor, style) -> np.ndarray:
    """Lit colour per floor vertex (flat faces, a fixed sun): the same Lambert + hemisphere
    ambient as the bodies' shader (lighting.glsl), the rim's faces in the rim colour."""
    n = fv[:, 3:6].astype(np.float64)
    tri_y = fv[:, 1].reshape(-1, 3).mean(1)
    rim = np.repeat(tri_y >= floor.rim_height - 1e-4, 3)
    albedo = np.where(rim[:, None], style.rim_color, style.floor_color)
    sky, ground = np.asarray(AMBIENT_SKY), np.asarray(AMBIENT_GROUND)
    amb = ground + (sky - ground) * (0.5 + 0.5 * n[:, 1:2])
    light = amb + np.asarray(style.sun_color) * np.maximum(n @ np.asarray(style.sun), 0.0)[:, None]
    return albedo * light


# the water's texture units, fixed (WaterPass.draw binds them)
_UNITS = dict(scene_color=0, scene_eye=1, foam_noise=2, ripple_tex=3, positions=4, normal_noise=5)


class WaterPass:
    """The water: the grid's vertices from a float texture, the wave sum and the lighting in
    the vertex stage, the paper's depth colour, refraction, foam and ripples per pixel.

    Args:
        ctx: the moderngl context.
        mesh: the `jaxwater.Mesh` whose vertices are drawn.
        style: the `Style`.
        ripple_rect: the ripple layer's world rectangle (x0, z0, size_x, size_z).
    """

    def __init__(self, ctx, mesh, style, ripple_rect):
        self.ctx = ctx
        nx, nz = mesh.shape
        # by triangle class (_cull: FOAM | RIPPLES bits), the program without the terms left out
        # (the wireframe is compiled in only when the style draws it: no cost otherwise)
        wire = int(style.wireframe > 0)
        self.variants = [
            program(ctx, "water", defines={"FOAM": c & 1, "RIPPLES": c >> 1, "WIREFRAME": wire})
            for c in range(4)
        ]
        self.program = self.variants[3]
        # the same vertex stage, capturing the drawn positions (transform feedback)
        self.capture = program(ctx, "water", fragment=False, varyings=["v_world"])
        for prog in (*self.variants, self.capture):
            set_uniforms(prog, grid=(nx, nz), pool=ripple_rect, **_UNITS, **style.water())
        self.positions = ctx.texture((nz, nx), 3, dtype="f4")  # texel (iz, ix): vertex ix*nz+iz
        self.positions.filter = (moderngl.NEAREST, moderngl.NEAREST)
        self.n_vertices = nx * nz
        tris = np.ascontiguousarray(np.asarray(mesh.triangles), dtype=np.int32)
        self.triangles = tris
        self._ibo = ctx.buffer(tris.tobytes(), dynamic=True)
        self._sorted = False  # whether the index buffer holds the triangles sorted by class
        self._vaos = [
            ctx.vertex_array(p, [], index_buffer=self._ibo, index_element_size=4)
            for p in self.variants
        ]
        self._capture_vao = ctx.vertex_array(self.capture, [])
        # 8-bit noise: llvmpipe filters unorm8 textures much faster than float ones
        noise = (noise_texture(256) * 255 + 0.5).astype(np.uint8)
        # the foam noise's largest value (+ one step for the filter's rounding): water whose
        # foam cut-off is above it shows no foam (_cull)
        self.foam_max = (int(noise[..., 0].max()) + 1) / 255.0
        self.foam_noise = ctx.texture((256, 256), 1, np.ascontiguousarray(noise[..., 0]).tobytes())
        self.foam_noise.build_mipmaps()
        self.foam_noise.filter = (moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR)
        self.normal_noise = ctx.texture(
            (256, 256), 2, np.ascontiguousarray(noise[..., 2:4]).tobytes()
        )
        for tex in (self.foam_noise, self.normal_noise):
            tex.repeat_x = tex.repeat_y = True

    @property
    def programs(self):
        return (*self.variants, self.capture)

    def set_waves(self, arrays: dict, t: float) -> None:
        """The wave components (`wave_arrays`, at most MAX_WAVES) and the time, seconds."""
        w = len(arrays.get("amplitude", ()))
        for prog in self.programs:
            prog["time"].value = t
            prog["n_waves"].value = w
            for name in ("amplitude", "kx", "kz", "omega", "phase"):
                buf = np.zeros(8, np.float32)
                buf[:w] = arrays[name] if w else 0.0
                if f"wave_{name}" in prog:
                    prog[f"wave_{name}"].write(buf.tobytes())

    def draw(self, vertices, opaque: OpaquePass, ripples: RipplePass, classes=None) -> None:
        """Draw the water (vertices (V, 3) float32) into the opaque pass's frame, sampling its
        copy and eye depth and the ripple layer; ``classes``: each triangle's variant
        (None: the full shader everywhere)."""
        ctx = self.ctx
        opaque.frame.use()
        ctx.viewport = (0, 0, *opaque.color.size)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        self.positions.write(vertices)
        for tex, unit in (
            (opaque.copy, 0),
            (opaque.eye, 1),
            (self.foam_noise, 2),
            (ripples.texture, 3),
            (self.positions, 4),
            (self.normal_noise, 5),
        ):
            tex.use(unit)
        if classes is None:
            if self._sorted:
                self._ibo.write(self.triangles.tobytes())
                self._sorted = False
            self._vaos[3].render(moderngl.TRIANGLES)
            return
        self._ibo.write(self.triangles[np.argsort(classes, kind="stable")].tobytes())
        self._sorted = True
        first = 0
        for c, n in enumerate(np.bincount(classes, minlength=4)):
            if n:
                self._vaos[c].render(moderngl.TRIANGLES, vertices=3 * int(n), first=first)
                first += 3 * int(n)

    def drawn_positions(self, vertices: np.ndarray, target) -> np.ndarray:
        """(V, 3) float32 world positions the vertex stage produces (waves added), read back
        by transform feedback. ``target``: any complete framebuffer (a draw needs one bound,
        even with rasterisation off)."""
        self.positions.write(vertices)
        self.positions.use(4)
        out = self.ctx.buffer(reserve=self.n_vertices * 12)
        target.use()
        try:
            self._capture_vao.transform(out, moderngl.POINTS, vertices=self.n_vertices)
            return np.frombuffer(out.read(), np.float32).reshape(-1, 3).copy()
        finally:
            out.release()

    def release(self) -> None:
        for o in (*self._vaos, self._capture_vao, self._ibo, self.positions, self.foam_noise):
            o.release()
        for o in (self.normal_noise, *self.programs):
            o.release()


class CompositePass:
    """The finished frame into another framebuffer: a copy where the sizes match, else a
    full-screen triangle that samples it with linear filtering (dynamic resolution)."""

    def __init__(self, ctx, color):
        self.ctx, self.color = ctx, color
        self.program = program(ctx, "composite")
        self.program["frame"].value = 0
        self._vao = ctx.vertex_array(self.program, [])
        self.fbo = ctx.framebuffer([color])  # colour only: a window's depth format may differ

    def draw(self, target) -> None:
        target.use()
        if tuple(target.size) == tuple(self.color.size):
            self.ctx.copy_framebuffer(target, self.fbo)
            return
        self.ctx.viewport = (0, 0, *target.size)
        self.ctx.disable(moderngl.DEPTH_TEST)
        self.color.use(0)
        self._vao.render(moderngl.TRIANGLES, vertices=3)

    def read(self) -> np.ndarray:
        """The frame as (height, width, 3) uint8, a view of an RGBA readback (Mesa packs
        RGBA rows with a copy, RGB ones pixel by pixel)."""
        w, h = self.color.size
        rgba = np.empty((h, w, 4), np.uint8)
        self.fbo.read_into(rgba, components=4, alignment=1)
        return rgba[..., :3]

    def release(self) -> None:
        for o in (self._vao, self.fbo, self.program):
            o.release()
