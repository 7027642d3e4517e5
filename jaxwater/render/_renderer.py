"""The water renderer: moderngl, headless (EGL) or inside an existing context.

Rendering module: takes arrays (water vertices, body dicts), never solver objects. Passes:
  1. ripples: ring particles, top-down orthographic, into their own float texture;
  2. opaque: the pool floor and the bodies, into three colour targets and a depth buffer
     at once: the frame, a copy of it and the eye depth. The floor is drawn once per camera
     into its own set; each frame the frame's colour and depth are blitted from it, and the
     copy and eye depth are put back only inside the rectangles the last frame's bodies could
     cover (elsewhere they still hold the floor);
  3. water: drawn over the frame, depth-tested against it, sampling the copy and the eye
     depth (depth fade, foam, refraction) and the ripple layer; nothing is copied and
     nothing waits between the two passes. llvmpipe runs both sides of every shader
     branch, so the water shader is compiled in #define variants and each triangle is drawn
     with the cheapest one that gives its pixels exactly (no foam term far from every opaque
     surface, no ripple read away from the rings: `_cull`).
Per frame only the water vertices (one float texture), the body instances and the ripple
instances are written, and `render` reads the frame back once. llvmpipe (Mesa's CPU
rasteriser) sets up triangles on one thread, so the static geometry is kept low-poly.
`render_frames` pipelines a sequence: frame k + 1's inputs, opaque and ripple passes go into
a second set of frame and ripple targets while frame k's water pass is still rasterising on
llvmpipe's threads; frame k is read back only then, and frame k + 1's water pass is drawn and
flushed before frame k goes to the caller. Above 640x360 every other frame goes to a helper
process instead (`_parallel`), whose rasteriser works beside this one's.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import functools
import inspect
import itertools
import math
import os
import re
from collections.abc import Iterable, Iterator
from importlib import resources

import numpy as np

from ._bodies import BOX, CAPSULE, SPHERE, check_bodies, rotation_matrices
from ._camera import Camera
from ._cull import FOAM, RIPPLES, water_classes
from ._geometry import Floor, box_mesh, capsule_mesh, floor_mesh, noise_texture, sphere_mesh

__all__ = ["MAX_SIZE", "OpenGLUnavailableError", "Renderer", "Style", "create_context"]

MAX_SIZE = 8192  # pixels per side
_MAX_WAVES = 8
_SYSTEM_PACKAGES = "libegl1 and libgl1-mesa-dri"
AMBIENT_SKY = (0.36, 0.4, 0.46)
AMBIENT_GROUND = (0.22, 0.2, 0.19)
_END = object()  # the end of an iterator (next's default)


class OpenGLUnavailableError(RuntimeError):
    """No usable OpenGL 3.3 context (headless EGL) could be created."""


def create_context():
    """A standalone headless OpenGL context through EGL (Mesa's llvmpipe works without a GPU).

    Raises:
        OpenGLUnavailableError: naming what failed and the system packages that provide it.
    """
    try:
        import moderngl
    except ImportError as e:  # pragma: no cover - moderngl is a dependency
        raise OpenGLUnavailableError(f"jaxwater.render needs the moderngl package: {e}") from e
    try:
        ctx = moderngl.create_standalone_context(backend="egl")
    except Exception as e:
        raise OpenGLUnavailableError(
            "jaxwater.render could not create a headless OpenGL context through EGL "
            f"({type(e).__name__}: {e}). It needs the EGL library (libEGL.so.1) and an OpenGL "
            f"driver such as Mesa's (swrast_dri.so / llvmpipe works without a GPU); on "
            f"Debian/Ubuntu install the system packages {_SYSTEM_PACKAGES}: "
            "sudo apt-get install libegl1 libgl1-mesa-dri"
        ) from e
    if ctx.version_code < 330:
        version = ctx.info.get("GL_VERSION", "?")
        ctx.release()
        raise OpenGLUnavailableError(
            f"jaxwater.render needs OpenGL 3.3 or newer; the EGL context offers {version}. "
            f"Install Mesa's drivers ({_SYSTEM_PACKAGES})."
        )
    return ctx


def _color(name, v):
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"Style.{name} must be 3 finite numbers; got {v!r}")
    return tuple(float(x) for x in a)


@dataclasses.dataclass(frozen=True)
class Style:
    """The shader's look. Defaults follow the paper's Unity project (DESIGN.md).

    Colours are RGB in [0, 1]; distances in world units; scroll speeds in world units per s.
    ``foam_tile`` / ``normal_tile`` are the world size of one noise tile (16 / 8 noise cells):
    Unity's gradient noise at scale 100 over the plane's UVs, adapted to world units so the
    foam lines are a few pixels wide at typical views.
    """

    shallow_color: tuple = (0.22, 0.87, 1.0)
    deep_color: tuple = (0.02, 0.28, 0.63)
    depth_distance: float = 10.0
    shallow_alpha: float = 0.55
    deep_alpha: float = 0.92
    foam_color: tuple = (1.0, 1.0, 1.0)
    foam_distance: float = 0.5
    foam_amount: float = 1.1
    foam_tile: float = 6.0
    foam_scroll: tuple = (0.06, 0.15)
    normal_tile: float = 10.0
    normal_scroll: tuple = (0.25, 0.12)
    refraction: float = 0.012
    normal_strength: float = 0.18
    sky_color: tuple = (0.78, 0.9, 1.0)
    sun_dir: tuple = (0.45, 0.8, -0.2)
    sun_color: tuple = (0.85, 0.82, 0.76)
    specular: float = 0.7
    shininess: float = 160.0
    ripple_cutoff: float = 0.85
    floor_color: tuple = (0.8, 0.74, 0.56)
    rim_color: tuple = (0.74, 0.71, 0.64)
    background: tuple = (0.72, 0.86, 0.96)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple) and f.name.endswith(("color", "background")):
                object.__setattr__(self, f.name, _color(f.name, v))
            elif isinstance(v, tuple):
                a = np.asarray(v, float)
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"Style.{f.name} must be finite; got {v!r}")
            elif not math.isfinite(float(v)):
                raise ValueError(f"Style.{f.name} must be finite; got {v!r}")
        for name in ("depth_distance", "foam_distance", "foam_tile", "normal_tile", "shininess"):
            if getattr(self, name) <= 0:
                raise ValueError(f"Style.{name} must be > 0; got {getattr(self, name)}")
        if not 0.5 < self.ripple_cutoff <= 1.0:
            raise ValueError(f"Style.ripple_cutoff must be in (0.5, 1]; got {self.ripple_cutoff}")
        sd = np.asarray(self.sun_dir, float)
        if sd.shape != (3,) or np.linalg.norm(sd) < 1e-9:
            raise ValueError(f"Style.sun_dir must be a non-zero 3-vector; got {self.sun_dir}")

    def replace(self, **changes) -> Style:
        return dataclasses.replace(self, **changes)


def _shader_source(name: str, defines: dict | None = None) -> str:
    """A GLSL file from jaxwater/render/shaders, with `#include "x.glsl"` lines expanded and
    ``#define NAME value`` lines for ``defines`` put after its #version line."""
    root = resources.files("jaxwater.render").joinpath("shaders")
    text = root.joinpath(name).read_text(encoding="utf-8")
    text = re.sub(
        r'^#include "([\w.]+)"\s*$',
        lambda m: root.joinpath(m.group(1)).read_text(encoding="utf-8"),
        text,
        flags=re.M,
    )
    if defines:
        head, rest = text.split("\n", 1)
        text = "\n".join([head, *(f"#define {k} {int(v)}" for k, v in defines.items()), rest])
    return text


class _Member:
    def __init__(self, owner, name):
        self._owner, self._name = owner, name

    @property
    def value(self):
        return self._owner._values[self._name][1]

    @value.setter
    def value(self, v):
        self._owner._set(self._name, "value", v)

    def write(self, data: bytes) -> None:
        self._owner._set(self._name, "write", data)


class _Variants:
    """One program compiled in #define variants and set as one: uniform values are kept and
    given to every variant, including those built later (on first use).

    Args:
        build: function(defines dict) -> moderngl Program.
    """

    def __init__(self, build):
        self._build = build
        self._progs: dict = {}
        self._values: dict = {}

    def get(self, **defines):
        key = tuple(sorted(defines.items()))
        if key not in self._progs:
            prog = self._build(defines)
            for name, (how, v) in self._values.items():
                self._apply(prog, name, how, v)
            self._progs[key] = prog
        return self._progs[key]

    @staticmethod
    def _apply(prog, name, how, v):
        if name in prog:  # a variant may have optimised a uniform away
            if how == "write":
                prog[name].write(v)
            else:
                prog[name].value = v

    def _set(self, name, how, v):
        self._values[name] = (how, v)
        for prog in self._progs.values():
            self._apply(prog, name, how, v)

    def __contains__(self, name) -> bool:
        return True

    def __getitem__(self, name) -> _Member:
        return _Member(self, name)

    def programs(self) -> list:
        return list(self._progs.values())


# Frames of at most this many pixels skip the per-frame shader-variant sort of the water
# triangles (`Renderer._variant_ranges`); measured on llvmpipe: at 640x360 the full variant
# everywhere is 0.6 ms faster per frame, at 1280x720 the sort saves 2.5 ms.
_CULL_MIN_PIXELS = 640 * 360
# the corners of the cube [-1, 1]^3 (bodies' bounding boxes, see Renderer._bodies_rects)
_CUBE = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], np.float64)
_NO_WAVES: dict = {}  # the wave arrays of waves=None (one object: the uniforms are kept for it)


def _check_size(name: str, v) -> int:
    if isinstance(v, bool) or not isinstance(v, int | np.integer):
        raise TypeError(f"{name} must be an int number of pixels; got {v!r}")
    if not 1 <= int(v) <= MAX_SIZE:
        raise ValueError(f"{name} must be in 1..{MAX_SIZE} pixels; got {v}")
    return int(v)


def _mat(m: np.ndarray) -> bytes:
    return np.ascontiguousarray(m.T, dtype=np.float32).tobytes()  # OpenGL is column-major


def _eye_texture(ctx, size):
    """A one-channel float32 colour texture: the opaque pass's eye depth."""
    return ctx.texture(size, 1, dtype="f4")


@functools.cache
def _gl_flush():
    """glFlush of the GL library (libglvnd dispatches it to the current context, EGL or GLX),
    or None where no such library loads. moderngl has no flush."""
    for name in ("libOpenGL.so.0", "libGL.so.1", ctypes.util.find_library("GL")):
        if not name:
            continue
        try:
            fn = ctypes.CDLL(name).glFlush
        except (OSError, AttributeError):
            continue
        fn.restype, fn.argtypes = None, []
        return fn
    return None


@functools.cache
def _gl_copy_image():
    """glCopyImageSubData (OpenGL 4.3) of the GL library, or None where it does not load.
    On llvmpipe it is a memcpy on the calling thread; moderngl has no copy of a texture
    rectangle."""
    for name in ("libOpenGL.so.0", "libGL.so.1", ctypes.util.find_library("GL")):
        if not name:
            continue
        try:
            fn = ctypes.CDLL(name).glCopyImageSubData
        except (OSError, AttributeError):
            continue
        u, i = ctypes.c_uint, ctypes.c_int
        fn.restype, fn.argtypes = None, [u, u, i, i, i, i, u, u, i, i, i, i, i, i, i]
        return fn
    return None


_GL_TEXTURE_2D = 0x0DE1


def _copy_texels(fn, src, dst, rect) -> None:
    """Copy the (x, y, w, h) rectangle of texture src to the same place in dst (mip 0)."""
    x, y, w, h = (int(v) for v in rect)
    fn(src.glo, _GL_TEXTURE_2D, 0, x, y, 0, dst.glo, _GL_TEXTURE_2D, 0, x, y, 0, w, h, 1)


def _flush(ctx) -> None:
    """Send the commands issued so far to the rasteriser without waiting for them (glFlush):
    llvmpipe starts rasterising a framebuffer's commands only at a flush, a framebuffer
    change or a read."""
    fn = _gl_flush()
    if fn is not None:
        fn()
    else:  # binding and clearing another framebuffer flushes on Mesa too
        fbo = getattr(ctx, "_jaxwater_flush_fbo", None)
        if fbo is None:
            fbo = ctx.framebuffer([ctx.renderbuffer((1, 1))])
            ctx._jaxwater_flush_fbo = fbo
        fbo.use()  # (every pass binds its own framebuffer: nothing to restore)
        fbo.clear()


def _current(method):
    """Make a Renderer's own (standalone) context current before the method runs, and leave
    it current (so raw ``renderer.ctx`` calls after it work): several headless renderers
    in one process each draw into their own context."""

    @functools.wraps(method)
    def wrapper(self, *args, **kwargs):
        if self.ctx is None:
            raise RuntimeError("this Renderer was released; create a new one")
        if self._sequence:
            raise RuntimeError(
                f"Renderer.{method.__name__}: this Renderer is rendering a sequence "
                "(render_frames); finish the sequence or close its generator first"
            )
        if self._own_ctx:  # a borrowed (window) context is the window's to make current
            self.ctx.__enter__()
        return method(self, *args, **kwargs)

    return wrapper


def _paper_pool():
    from .._mesh import grid_mesh

    return grid_mesh((15.0, 20.0), 0.5)


class Renderer:
    """Renders water frames: deformed water vertices + waves, bodies, ripples, floor.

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
        self._cull_bodies = True
        self._sequence = False  # True while a render_frames generator runs
        self._helper = None  # render_frames' helper process (`_parallel.FrameHelper`)
        self._ahead = None  # draw_ahead's frame, until finish_ahead
        self._shown = None  # the slot of the last frame finish_ahead finished
        # None, or a callable given each pass's name as the pass is issued (for timing)
        self._pass_mark = None
        self._flip = True  # set per frame by _camera_uniforms (render: True, draw: False)
        self._camera_key = None  # (camera, flip) the programs' camera uniforms were set for
        self._camera_named = None  # ((name, pool), the Camera it resolved to)
        self._waves_seen = self._waves_arrs = self._waves_set = None
        limit = min(self.ctx.info.get("GL_MAX_TEXTURE_SIZE", MAX_SIZE), MAX_SIZE)
        if self.width > limit or self.height > limit:
            raise ValueError(
                f"width and height must be <= {limit} on this OpenGL; got {width}x{height}"
            )
        self._build()

    # ---- set-up -------------------------------------------------------------------------
    def _program(self, vert: str, frag: str | None = None, varyings=(), defines=None):
        kw = {"vertex_shader": _shader_source(vert)}
        if frag is not None:
            kw["fragment_shader"] = _shader_source(frag, defines)
        if varyings:
            kw["varyings"] = list(varyings)
        return self.ctx.program(**kw)

    def _build(self) -> None:
        ctx = self.ctx
        self._p_floor = self._program("floor.vert.glsl", "floor.frag.glsl")
        self._p_body = self._program("body.vert.glsl", "body.frag.glsl")
        # the water shader's variants (FOAM, RIPPLES), compiled on first use
        self._p_water = _Variants(
            lambda d: self._program("water.vert.glsl", "water.frag.glsl", defines=d)
        )
        self._p_capture = self._program("water.vert.glsl", varyings=["v_world"])
        self._p_comp = self._program("composite.vert.glsl", "composite.frag.glsl")
        self._p_restore = self._program("composite.vert.glsl", "restore.frag.glsl")
        self._p_ripple = self._program("ripple.vert.glsl", "ripple.frag.glsl")

        # 8-bit noise: llvmpipe filters unorm8 textures much faster than float ones
        noise = (noise_texture(256) * 255 + 0.5).astype(np.uint8)
        # the foam noise's largest value (+ one step for the filter's rounding): water whose
        # foam cut-off is above it shows no foam (see _cull)
        self._foam_max = (int(noise[..., 0].max()) + 1) / 255.0
        self._noise = ctx.texture((256, 256), 1, np.ascontiguousarray(noise[..., 0]).tobytes())
        self._noise.build_mipmaps()
        import moderngl

        self._noise.filter = (moderngl.LINEAR_MIPMAP_NEAREST, moderngl.LINEAR)
        self._normal_noise = ctx.texture(
            (256, 256), 2, np.ascontiguousarray(noise[..., 2:4]).tobytes()
        )
        for tex in (self._noise, self._normal_noise):
            tex.repeat_x = tex.repeat_y = True

        # unit body meshes, one VAO each, with a growable per-instance buffer
        self._body = {}
        for kind, (verts, tris) in (
            (SPHERE, sphere_mesh(12, 20)),
            (CAPSULE, capsule_mesh(12, 20)),
            (BOX, box_mesh()),
        ):
            vbo = ctx.buffer(verts.tobytes())
            ibo = ctx.buffer(tris.tobytes())
            inst = ctx.buffer(reserve=14 * 4 * 8, dynamic=True)
            vao = ctx.vertex_array(
                self._p_body,
                [
                    (vbo, "3f 3f 1f", "in_pos", "in_normal", "in_side"),
                    (
                        inst,
                        "3f 4f 3f 3f 1f/i",
                        "i_position",
                        "i_quat",
                        "i_size",
                        "i_color",
                        "i_kind",
                    ),
                ],
                index_buffer=ibo,
                index_element_size=4,
            )
            self._body[kind] = [vao, inst, vbo, ibo]

        self._comp_vao = ctx.vertex_array(self._p_comp, [])
        self._restore_vao = ctx.vertex_array(self._p_restore, [])
        quad = np.array([[-1, -1], [1, -1], [-1, 1], [1, 1]], np.float32)
        self._quad = ctx.buffer(quad.tobytes())
        self._ripple_inst = ctx.buffer(reserve=5 * 4 * 64, dynamic=True)
        self._ripple_vao = ctx.vertex_array(
            self._p_ripple,
            [
                (self._quad, "2f", "in_corner"),
                (
                    self._ripple_inst,
                    "2f 1f 1f 1f/i",
                    "i_center",
                    "i_radius",
                    "i_width",
                    "i_intensity",
                ),
            ],
        )

        size = (self.width, self.height)
        # the frame's targets, per slot (see _use_slot): `render` uses slot 0, `render_frames`
        # and `draw_ahead` alternate two, so that one frame is drawn while the other is
        # rasterised
        self._slots: list[dict] = []
        self._ripple_tex = self._ripple_fbo = None
        self._mesh_key = None
        self._use_slot(0)
        # the floor never moves: drawn once per camera into its own targets (the opaque
        # pass's three, see _use_slot), from which each frame starts (see _opaque_pass;
        # a full-screen pass saved per frame)
        floor_color, floor_eye = ctx.texture(size, 4), _eye_texture(ctx, size)
        self._floor_targets = (floor_color, ctx.texture(size, 4), floor_eye)
        self._floor_depth = ctx.depth_texture(size)
        self._floor_fbo = ctx.framebuffer(list(self._floor_targets), self._floor_depth)
        # what a frame copies from it: the frame's colour and depth, all of them (the water
        # redraws most of it); the colour copy and eye depth only where they last changed
        self._floor_frame_fbo = ctx.framebuffer([floor_color], self._floor_depth)
        self._floor_scene_fbo = ctx.framebuffer([floor_color, floor_eye])
        self._floor_key = None
        self._vp = None  # the frame's view-projection (numpy, as drawn)

        # texture units, fixed for the life of the renderer
        for prog, unit in (
            (self._p_water, {"scene_color": 0, "scene_eye": 1, "foam_noise": 2, "ripple_tex": 3}),
            (self._p_water, {"positions": 4, "normal_noise": 5}),
            (self._p_capture, {"positions": 4}),
            (self._p_comp, {"frame": 0}),
            (self._p_restore, {"floor_color": 6, "floor_eye": 7}),
        ):
            for name, u in unit.items():
                self._set_uniform(prog, name, u)
        self._set_style_uniforms()
        self._mesh_key = None

    def _use_slot(self, i: int) -> None:
        """Point the per-frame targets the passes draw with (_scene_color, _scene_eye,
        _opaque_fbo, _final_fbo, and the ripple layer once a mesh is set) at slot i, making
        it on first use. (Reading and presenting take a slot's targets from _slots.)"""
        import moderngl

        ctx = self.ctx
        while len(self._slots) <= i:
            size = (self.width, self.height)
            color, depth = ctx.texture(size, 4), ctx.depth_texture(size)
            # The opaque pass draws into three targets at once (multiple render targets): the
            # frame, which the water is then drawn over; a copy the water samples for its
            # refraction (a texture cannot be sampled where it is drawn); and the eye depth
            # the water measures its thickness against (the depth buffer goes on taking the
            # water's own depth, so crests hide the water behind them). So nothing is copied,
            # and nothing waits for the rasteriser, between the opaque and water passes.
            scene, eye = ctx.texture(size, 4), _eye_texture(ctx, size)
            for tex in (scene, eye):
                tex.repeat_x = tex.repeat_y = False
                # nearest: the refraction offset needs no filtering, and llvmpipe samples
                # it faster
                tex.filter = (moderngl.NEAREST, moderngl.NEAREST)
            self._slots.append(
                dict(
                    color=color,
                    depth=depth,
                    scene=scene,
                    eye=eye,
                    opaque=ctx.framebuffer([color, scene, eye], depth),
                    final=ctx.framebuffer([color], depth),
                    scene_fbo=ctx.framebuffer([scene, eye]),
                    # the floor these targets were last filled from, and the pixel rectangles
                    # [(x, y, w, h)] where bodies have been drawn into the copy and eye depth
                    # since (None: nowhere)
                    floor_key=None,
                    dirty=None,
                    # colour only: `draw` blits this to the caller's framebuffer (a blit
                    # with depth needs matching depth formats, which a window's need not have)
                    present=ctx.framebuffer([color]),
                    ripple=None,
                )
            )
        slot = self._slots[i]
        if slot["ripple"] is None and self._mesh_key is not None:
            slot["ripple"] = self._ripple_target()
        self._slot = i
        self._scene_color, self._scene_eye = slot["scene"], slot["eye"]
        self._opaque_fbo, self._final_fbo = slot["opaque"], slot["final"]
        if slot["ripple"] is not None:
            self._ripple_tex, self._ripple_fbo = slot["ripple"]

    def _ripple_target(self):
        """A (texture, framebuffer) pair for the ripple layer of the current mesh."""
        tex = self.ctx.texture(self._ripple_size, 1)  # unorm8: additive blending clamps at 1
        tex.repeat_x = tex.repeat_y = False
        return tex, self.ctx.framebuffer([tex])

    def _set_uniform(self, prog, name, value):
        if name in prog:
            prog[name].value = value

    def _set_style_uniforms(self) -> None:
        s = self.style
        sun = tuple(np.asarray(s.sun_dir, float) / np.linalg.norm(s.sun_dir))
        for prog in (self._p_body, self._p_water):
            self._set_uniform(prog, "sun_dir", sun)
            self._set_uniform(prog, "sun_color", s.sun_color)
            self._set_uniform(prog, "ambient_sky", AMBIENT_SKY)
            self._set_uniform(prog, "ambient_ground", AMBIENT_GROUND)
        w = self._p_water
        for name in (
            "shallow_color",
            "deep_color",
            "depth_distance",
            "shallow_alpha",
            "deep_alpha",
            "foam_color",
            "foam_distance",
            "foam_amount",
            "foam_tile",
            "normal_tile",
            "refraction",
            "normal_strength",
            "sky_color",
            "specular",
            "shininess",
            "ripple_cutoff",
        ):
            self._set_uniform(w, name, getattr(s, name))
        self._set_uniform(w, "foam_scroll", tuple(float(x) for x in s.foam_scroll))
        self._set_uniform(w, "normal_scroll", tuple(float(x) for x in s.normal_scroll))

    def _prepare_mesh(self, mesh) -> None:
        key = (tuple(mesh.shape), float(mesh.spacing), tuple(mesh.origin))
        if key == self._mesh_key:
            return
        for vao in getattr(self, "_water_vaos", {}).values():
            vao.release()
        self._water_vaos = {}
        for name in (
            "_positions",
            "_water_ibo",
            "_capture_vao",
            "_floor_vbo",
            "_floor_ibo",
            "_floor_vao",
        ):
            obj = getattr(self, name, None)
            if obj is not None:
                obj.release()
        ctx = self.ctx
        nx, nz = mesh.shape
        limit = ctx.info.get("GL_MAX_TEXTURE_SIZE", 16384)
        if nx > limit or nz > limit:
            raise ValueError(f"mesh.shape {mesh.shape}: each side must be <= {limit} vertices here")
        self._positions = ctx.texture((nz, nx), 3, dtype="f4")
        import moderngl

        self._positions.filter = (moderngl.NEAREST, moderngl.NEAREST)
        tris = np.ascontiguousarray(np.asarray(mesh.triangles), dtype=np.int32)
        self._tris = tris
        self._tri_cols = [np.ascontiguousarray(tris[:, j], dtype=np.intp) for j in range(3)]
        # rewritten every frame: the triangles sorted by shader variant (see _water_pass)
        self._water_ibo = ctx.buffer(tris.tobytes(), dynamic=True)
        self._water_sorted = False  # False: the buffer holds the triangles in mesh order
        self._capture_vao = ctx.vertex_array(self._p_capture, [])
        self._n_indices = tris.size
        self._n_vertices = nx * nz
        for prog in (self._p_water, self._p_capture):
            prog["grid"].value = (nx, nz)
        self.bounds = tuple(float(b) for b in mesh.bounds)
        fv, ft = floor_mesh(self.floor, self.bounds)
        fv = np.concatenate([fv[:, :3], self._floor_colors(fv)], 1).astype(np.float32)
        self._floor_vbo = ctx.buffer(fv.tobytes())
        self._floor_ibo = ctx.buffer(ft.tobytes())
        self._floor_vao = ctx.vertex_array(
            self._p_floor,
            [(self._floor_vbo, "3f 3f", "in_pos", "in_color")],
            index_buffer=self._floor_ibo,
            index_element_size=4,
        )
        # ripple layer over the pool plus a margin, texels square in world units
        x0, x1, z0, z1 = self.bounds
        pad = 1.0
        rect = (x0 - pad, z0 - pad, x1 - x0 + 2 * pad, z1 - z0 + 2 * pad)
        res = self.ripple_resolution
        scale = res / max(rect[2], rect[3])
        rsize = (max(8, round(rect[2] * scale)), max(8, round(rect[3] * scale)))
        for slot in self._slots:  # each slot's layer, made again for this mesh's size
            if slot["ripple"] is not None:
                tex, fbo = slot["ripple"]
                fbo.release()
                tex.release()
                slot["ripple"] = None
        self._ripple_size = rsize
        self._ripple_rect = rect
        # world size of one ripple texel: the layer is bilinear, so it reads non-zero up to
        # a texel beyond the rings' quads
        self._ripple_texel = max(rect[2] / rsize[0], rect[3] / rsize[1])
        self._p_ripple["pool"].value = rect
        self._p_water["pool"].value = rect
        self._mesh_key = key
        self._mesh = mesh
        self._use_slot(self._slot)

    def _floor_colors(self, fv: np.ndarray) -> np.ndarray:
        """Lit colour per floor vertex (flat faces, a fixed sun): the same Lambert + hemisphere
        ambient as the bodies' shader (lighting.glsl), the rim's faces in the rim colour."""
        s = self.style
        n = fv[:, 3:6].astype(np.float64)
        sun = np.asarray(s.sun_dir, float) / np.linalg.norm(s.sun_dir)
        tri_y = fv[:, 1].reshape(-1, 3).mean(1)
        rim = np.repeat(tri_y >= self.floor.rim_height - 1e-4, 3)
        albedo = np.where(rim[:, None], s.rim_color, s.floor_color)
        sky, ground = np.asarray(AMBIENT_SKY), np.asarray(AMBIENT_GROUND)
        amb = ground + (sky - ground) * (0.5 + 0.5 * n[:, 1:2])
        light = amb + np.asarray(s.sun_color) * np.maximum(n @ sun, 0.0)[:, None]
        return albedo * light

    # ---- per-frame inputs ---------------------------------------------------------------
    def _inputs(self, vertices, mesh, waves, t):
        if mesh is None:
            mesh = _paper_pool() if self._mesh_key is None else self._mesh
        if not hasattr(mesh, "shape") or not hasattr(mesh, "triangles"):
            raise TypeError(
                f"mesh must be a jaxwater Mesh (jw.grid_mesh); got {type(mesh).__name__}"
            )
        v = np.asarray(vertices, dtype=np.float32)
        n = mesh.shape[0] * mesh.shape[1]
        if v.shape != (n, 3):
            raise ValueError(
                f"vertices must have shape (V, 3) = ({n}, 3) for a mesh of shape {mesh.shape}; "
                f"got {v.shape} (pass mesh= for another grid)"
            )
        if not np.all(np.isfinite(v)):
            bad = int(np.count_nonzero(~np.isfinite(v).all(axis=1)))
            raise ValueError(f"vertices must be finite; {bad} of {n} vertices are NaN or inf")
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite (seconds); got {t}")
        self._prepare_mesh(mesh)
        self._set_waves(waves, t)
        return np.ascontiguousarray(v), t

    def _wave_arrays(self, waves) -> dict[str, np.ndarray]:
        """``waves.as_arrays()``, kept for the last Waves seen (a Waves holds immutable JAX
        arrays, so the same object has the same components; a scene passes the same one
        every frame, and its device-to-host copies were a measurable share of a frame)."""
        if waves is None:
            return _NO_WAVES
        if waves is not self._waves_seen:
            self._waves_seen, self._waves_arrs = waves, waves.as_arrays()
        return self._waves_arrs

    def _set_waves(self, waves, t) -> None:
        arrs = self._wave_arrays(waves)
        w = len(arrs.get("amplitude", ()))
        if w > _MAX_WAVES:
            raise ValueError(f"waves: at most {_MAX_WAVES} components; got {w}")
        progs = (self._p_water, self._p_capture)
        for prog in progs:
            prog["time"].value = t
        if arrs is self._waves_set:  # the programs hold these components already
            return
        for prog in progs:
            prog["n_waves"].value = w
            for name in ("amplitude", "kx", "kz", "omega", "phase"):
                buf = np.zeros(_MAX_WAVES, np.float32)
                if w:
                    buf[:w] = arrs[name]
                if f"wave_{name}" in prog:
                    prog[f"wave_{name}"].write(buf.tobytes())
        self._waves_set = arrs

    def _surface_under(self, v, waves, t, xz):
        """Water height under each body (nearest vertex + waves), for the ripples' contact test."""
        m = self._mesh
        nx, nz = m.shape
        ix = np.clip(np.round((xz[:, 0] - m.origin[0]) / m.spacing), 0, nx - 1).astype(int)
        iz = np.clip(np.round((xz[:, 1] - m.origin[1]) / m.spacing), 0, nz - 1).astype(int)
        p = v[ix * nz + iz]
        h = p[:, 1].astype(np.float64)
        if waves is not None:
            a = self._wave_arrays(waves)
            arg = (
                np.outer(p[:, 0], a["kx"])
                + np.outer(p[:, 2], a["kz"])
                + a["omega"] * t
                + a["phase"]
            )
            h = h + (a["amplitude"] * np.sin(arg)).sum(-1)
        return h

    # ---- passes ---------------------------------------------------------------------------
    def _ripple_update(self, ripples, bodies, v, waves, t) -> dict:
        """Advance the ripples to t with these (checked) bodies; returns their particles."""
        if bodies is not None and len(bodies["kind"]):
            surf = self._surface_under(v, waves, t, bodies["position"][:, [0, 2]])
            ripples.update(t, bodies, surface=surf)
        else:
            ripples.update(t, bodies)
        return ripples.particles(t)

    def _ripple_pass(self, ripples, bodies, v, waves, t):
        """Update and draw the ripple layer; returns the live particles, or None."""
        if ripples is None:
            return None
        parts = self._ripple_update(ripples, bodies, v, waves, t)
        self._ripple_fbo.use()
        self._ripple_fbo.clear(0.0, 0.0, 0.0, 0.0)
        k = len(parts["radius"])
        if k:
            data = np.empty((k, 5), np.float32)
            data[:, 0:2] = parts["center"]
            data[:, 2] = parts["radius"]
            data[:, 3] = parts["width"]
            data[:, 4] = parts["intensity"]
            if data.nbytes > self._ripple_inst.size:
                self._ripple_inst.orphan(2 * data.nbytes)
            self._ripple_inst.write(data.tobytes())
            import moderngl

            self.ctx.disable(moderngl.DEPTH_TEST)
            self.ctx.enable(moderngl.BLEND)
            self.ctx.blend_func = (moderngl.ONE, moderngl.ONE)
            self._ripple_vao.render(moderngl.TRIANGLE_STRIP, vertices=4, instances=k)
            self.ctx.disable(moderngl.BLEND)
        return parts if k else None  # no live rings: no triangle reads the layer

    def _resolve_camera(self, camera) -> Camera:
        """`Camera.resolve` for this frame's pool, kept while the name and pool stay."""
        if not isinstance(camera, str):
            return Camera.resolve(camera, self.bounds, self.width / self.height)
        key = (camera, self.bounds)  # (the frame size is the renderer's own, fixed)
        if self._camera_named is None or self._camera_named[0] != key:
            cam = Camera.resolve(camera, self.bounds, self.width / self.height)
            self._camera_named = (key, cam)
        return self._camera_named[1]

    def _camera_uniforms(self, cam: Camera, flip: bool):
        self._flip = flip
        if (cam, flip) == self._camera_key:  # the programs hold this camera's uniforms
            return
        view = cam.view_matrix()
        proj = cam.projection_matrix(self.width / self.height)
        if flip:  # rows come back top first from `read`, so no copy to flip the image
            proj = np.diag([1.0, -1.0, 1.0, 1.0]) @ proj
        self._vp = proj @ view
        vp = _mat(self._vp)
        self._view_proj = vp
        for prog in (self._p_floor, self._p_body, self._p_water):
            prog["view_proj"].write(vp)
            prog["view"].write(_mat(view))
        for prog in (self._p_body, self._p_water):
            prog["eye"].value = cam.eye
            prog["view_forward"].value = tuple(cam.forward)
            prog["ortho"].value = int(cam.ortho)
        self._p_water["viewport"].value = (float(self.width), float(self.height))
        self._p_water["screen_flip"].value = -1.0 if flip else 1.0
        self._camera_key = (cam, flip)

    def _opaque_pass(self, bodies) -> None:
        import moderngl

        ctx = self.ctx
        key = (self._view_proj, self._mesh_key)
        if key != self._floor_key:  # a new camera or floor: draw the floor once
            self._floor_fbo.use()
            ctx.viewport = (0, 0, self.width, self.height)
            self._floor_fbo.clear(*self.style.background, 1.0, depth=1.0)
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.depth_func = "<"
            self._floor_vao.render(moderngl.TRIANGLES)
            self._floor_key = key
        slot = self._slots[self._slot]
        ctx.copy_framebuffer(self._final_fbo, self._floor_frame_fbo)  # colour and depth
        if slot["floor_key"] != key:  # a new floor (or slot): all of the copy and eye depth
            ctx.copy_framebuffer(slot["scene_fbo"], self._floor_scene_fbo)
            slot["floor_key"] = key
        elif slot["dirty"] is not None:  # only where the last frame's bodies were
            copy = _gl_copy_image() if ctx.version_code >= 430 else None
            if copy is not None:  # texel copies: a memcpy here, no pass for the rasteriser
                for rect in slot["dirty"]:
                    _copy_texels(copy, self._floor_targets[0], slot["scene"], rect)
                    _copy_texels(copy, self._floor_targets[2], slot["eye"], rect)
            else:  # a scissored full-screen triangle per rectangle
                slot["scene_fbo"].use()
                ctx.viewport = (0, 0, self.width, self.height)
                ctx.disable(moderngl.DEPTH_TEST)
                self._floor_targets[0].use(6)
                self._floor_targets[2].use(7)
                for rect in slot["dirty"]:
                    ctx.scissor = rect
                    self._restore_vao.render(moderngl.TRIANGLES, vertices=3)
                ctx.scissor = None
        slot["dirty"] = None
        self._opaque_fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        if bodies is None:
            return
        # the body meshes are closed and wound counter-clockwise seen from outside; a frame
        # rendered upside down (for a top-row-first readback) mirrors the winding
        if self._cull_bodies:  # (off only in the test that checks it changes no pixel)
            ctx.enable(moderngl.CULL_FACE)
            ctx.front_face = "cw" if self._flip else "ccw"
        sel = bodies["active"]
        for kind, (vao, inst, *_rest) in self._body.items():
            m = sel & (bodies["kind"] == kind)
            k = int(m.sum())
            if not k:
                continue
            data = np.zeros((k, 14), np.float32)
            data[:, 0:3] = bodies["position"][m]
            data[:, 3:7] = bodies["quaternion"][m]
            data[:, 7:10] = bodies["size"][m]
            data[:, 10:13] = np.clip(bodies["color"][m], 0.0, 1.0)
            data[:, 13] = kind
            if data.nbytes > inst.size:
                inst.orphan(2 * data.nbytes)
            inst.write(data.tobytes())
            vao.render(moderngl.TRIANGLES, instances=k)
        ctx.disable(moderngl.CULL_FACE)
        # start rasterising the opaque pass now (llvmpipe would wait for the next framebuffer
        # change): the water's draws wait for it, and the rest of the frame's CPU work
        # (these rectangles, the ripples, the triangle sort) can run beside it
        _flush(ctx)
        slot["dirty"] = self._bodies_rects(bodies)

    def _bodies_rects(self, bodies):
        """Framebuffer rectangles (x, y, w, h), one per active body on screen, that hold
        every pixel the body can cover in this frame (the corners of its oriented bounding
        box projected, plus a margin); the whole frame when a corner is not in front of the
        camera; or None when no body is drawn."""
        sel = np.asarray(bodies["active"], bool)
        if not sel.any():
            return None
        c = np.asarray(bodies["position"], np.float64)[sel]
        size = np.abs(np.asarray(bodies["size"], np.float64)[sel])
        kind = np.asarray(bodies["kind"])[sel]
        # half extents along the body's own axes: sphere r; capsule r + half-length along x
        r = size[:, 0]
        half = np.where(
            (kind == BOX)[:, None],
            size,
            np.stack([r + np.where(kind == CAPSULE, size[:, 1], 0.0), r, r], -1),
        )
        rot = rotation_matrices(np.asarray(bodies["quaternion"], np.float64)[sel])
        q = np.einsum("nij,nkj->nki", rot, _CUBE[None] * half[:, None])  # (N, 8, 3)
        corners = (c[:, None, :] + q).reshape(-1, 3)  # the oriented boxes' corners
        w = corners @ self._vp[3, :3] + self._vp[3, 3]
        if not (w > 1e-6).all():
            return [(0, 0, self.width, self.height)]
        ndc = ((corners @ self._vp[:2, :3].T + self._vp[:2, 3]) / w[:, None]).reshape(-1, 8, 2)
        size = np.array([self.width, self.height])
        lo = np.maximum(np.floor((ndc.min(1) + 1) * 0.5 * size) - 2, 0).astype(int)
        hi = np.minimum(np.ceil((ndc.max(1) + 1) * 0.5 * size) + 2, size).astype(int)
        rects = [(*a, *(b - a)) for a, b in zip(lo, hi, strict=True) if (b > a).all()]
        return rects or None  # (all of them off screen: nothing drawn)

    def _water_heights(self, v, waves, t) -> np.ndarray:
        """(V, 3) float64 water positions as the vertex shader draws them (waves added)."""
        p = v.astype(np.float64)
        if waves is not None:
            a = self._wave_arrays(waves)
            if len(a["amplitude"]):
                arg = np.outer(p[:, 0], a["kx"]) + np.outer(p[:, 2], a["kz"])
                p[:, 1] += (a["amplitude"] * np.sin(arg + (a["omega"] * t + a["phase"]))).sum(-1)
        return p

    def _variant_ranges(self, v, waves, t, bodies, cam, parts):
        """Sort the water triangles by shader variant; returns [(foam, ripples, first index,
        index count)] and the index buffer's new contents (None: keep them) (see _cull for
        why it is exact).

        Small frames (up to `_CULL_MIN_PIXELS`) draw every triangle with the full variant
        instead: the same pixels (a variant only leaves out terms that are 0 there), and the
        sorting's CPU time (~1 ms) is more than the shading it saves at that size."""
        if self.width * self.height <= _CULL_MIN_PIXELS:
            # (mesh order, written only when the buffer holds a sorted one)
            data = np.ascontiguousarray(self._tris) if self._water_sorted else None
            # without live rings the ripple layer may not have been cleared: no RIPPLES
            return [(True, parts is not None, 0, 3 * len(self._tris))], data
        s = self.style
        # the thickness below which foam can show, plus a margin for depth precision
        thin = s.foam_distance * self._foam_max / s.foam_amount
        p = self._water_heights(v, waves, t)
        if self._foam_max >= s.foam_amount:
            reach = math.inf
        elif cam.ortho:  # every ray is the view axis
            reach = thin * 1.05 + 0.05
        else:  # each triangle's most oblique corner ray (see _cull)
            d = p - np.asarray(cam.eye, np.float64)
            cos_v = (d @ np.asarray(cam.forward, np.float64)) / np.maximum(
                np.linalg.norm(d, axis=1), 1e-12
            )
            tri = self._tri_cols
            cos_t = np.minimum(np.minimum(cos_v[tri[0]], cos_v[tri[1]]), cos_v[tri[2]])
            reach = np.where(cos_t > 1e-3, thin / np.maximum(cos_t, 1e-3) * 1.05 + 0.05, np.inf)
        rings = grid = None
        if parts is not None:
            e = parts["radius"] + 3.0 * parts["width"] + 2.0 * self._ripple_texel
            c = parts["center"].astype(np.float64)
            rings = np.concatenate([c - e[:, None], c + e[:, None]], axis=1)
            x0, z0, sx, sz = self._ripple_rect
            cell = max(sx, sz) / 64.0
            grid = (np.array([x0, z0]), cell, (int(sx / cell) + 1, int(sz / cell) + 1))
        cls = water_classes(
            p,
            self._tris,
            reach=reach,
            floor=self.floor,
            bounds=self.bounds,
            bodies=bodies,
            rings=rings,
            ring_grid=grid,
        )
        order = np.argsort(cls, kind="stable")
        counts = np.bincount(cls, minlength=4)
        out, first = [], 0
        for c in range(4):
            if counts[c]:
                out.append((bool(c & FOAM), bool(c & RIPPLES), first, 3 * int(counts[c])))
                first += 3 * int(counts[c])
        # the variants that read the ripple layer first: the first draw that samples a
        # texture a queued pass still renders into makes llvmpipe flush and wait for every
        # command before it; the ripple pass is queued right after the opaque pass, which the
        # first water draw waits for anyway, so drawn first they add no wait (drawn last,
        # they waited for the rest of the water to be rasterised: ~3 ms of the main thread)
        out.sort(key=lambda r: not r[1])
        return out, np.ascontiguousarray(self._tris[order])

    def _water_vao(self, foam: bool, ripples: bool):
        key = (foam, ripples)
        if key not in self._water_vaos:
            prog = self._p_water.get(FOAM=foam, RIPPLES=ripples)
            self._water_vaos[key] = self.ctx.vertex_array(
                prog, [], index_buffer=self._water_ibo, index_element_size=4
            )
        return self._water_vaos[key]

    def _water_pass(self, v, ranges, indices, flush_each: bool = False) -> None:
        """The water's draws, a variant each. ``flush_each``: send each draw to the rasteriser
        as soon as it is issued, so rasterising starts while the rest are set up; for a
        frame drawn on its own (render, draw). A pipelined frame (render_frames, draw_ahead)
        flushes once at the end: llvmpipe keeps only a few command batches (scenes) in
        flight and blocks when they are used up, and there the previous frame holds some."""
        import moderngl

        ctx = self.ctx
        if indices is not None:
            self._water_ibo.write(indices.tobytes())
            self._water_sorted = indices is not self._tris  # (mesh order: the same array)
        # the water samples the opaque pass's colour copy and eye depth (drawn beside the
        # frame, see _use_slot) and depth-tests against, and writes, the frame's depth
        self._final_fbo.use()
        ctx.viewport = (0, 0, self.width, self.height)
        self._scene_color.use(0)
        self._scene_eye.use(1)
        ctx.enable(moderngl.DEPTH_TEST)
        ctx.depth_func = "<"
        self._noise.use(2)
        if self._ripple_tex is not None:
            self._ripple_tex.use(3)
        self._positions.write(v)
        self._positions.use(4)
        self._normal_noise.use(5)
        for foam, ripples, first, count in ranges:
            vao = self._water_vao(foam, ripples)
            vao.render(moderngl.TRIANGLES, vertices=count, first=first)
            if flush_each:
                _flush(ctx)

    def _front(self, flip, vertices, mesh, t, waves, bodies, camera, ripples):
        """A frame's work up to its water pass: the inputs, the opaque and ripple passes
        (drawn into the current slot) and the water's triangle sort. It touches nothing the
        previous frame's water pass reads, so `render_frames` runs it while that frame is
        still being rasterised. Returns what `_back` needs."""
        mark = self._pass_mark  # benchmarks/bench_render.py times the passes with it
        v, t = self._inputs(vertices, mesh, waves, t)
        b = check_bodies(bodies)
        cam = self._resolve_camera(camera)
        if mark:
            mark("inputs")
        self._camera_uniforms(cam, flip)
        self._opaque_pass(b)
        if mark:
            mark("opaque (floor blit + bodies)")
        # the ripple pass binds another framebuffer, which sends the opaque pass to the
        # rasteriser's threads (llvmpipe); its CPU work and the water's triangle sort then run
        # beside them
        parts = self._ripple_pass(ripples, b, v, waves, t)
        if mark:
            mark("ripples")
        ranges, indices = self._variant_ranges(v, waves, t, b, cam, parts)
        return v, ranges, indices

    def _back(self, front, flush_each: bool = False) -> None:
        """The water pass of a frame `_front` prepared (in the same slot)."""
        self._water_pass(*front, flush_each=flush_each)
        if self._pass_mark:
            self._pass_mark("water")

    def _frame(self, flip, vertices, mesh, t, waves, bodies, camera, ripples):
        # (a frame on its own: nothing else in flight, see _water_pass)
        self._back(self._front(flip, vertices, mesh, t, waves, bodies, camera, ripples), True)

    # ---- public ---------------------------------------------------------------------------
    @_current
    def render(
        self,
        vertices,
        mesh=None,
        t=0.0,
        waves=None,
        bodies=None,
        camera="three_quarter",
        ripples=None,
    ) -> np.ndarray:
        """One frame as an (height, width, 3) uint8 RGB array, top row first.

        The array is a view of the RGBA readback with the alpha left out (no copy); use
        ``np.ascontiguousarray`` where a library needs packed RGB rows.

        Args:
            vertices: (V, 3) deformed water positions (rest + displacement, world units),
                WITHOUT waves: the shader adds the wave sum at each vertex's (x, z) and t.
            mesh: the grid the vertices belong to (default: the paper's 31 x 41 pool).
            t: time in seconds (waves, scrolling noise, ripples).
            waves: a `jaxwater.Waves` (None: flat water).
            bodies: the body dict (see `jaxwater.render._bodies`) or None.
            camera: "three_quarter", "top" or a `Camera`.
            ripples: a `Ripples` to update with these bodies at t and draw, or None.
        """
        self._shown = self._ahead = None
        self._use_slot(0)
        self._frame(True, vertices, mesh, t, waves, bodies, camera, ripples)
        return self._read(0)

    def _read(self, slot: int) -> np.ndarray:
        # read as RGBA and drop the alpha in a view: Mesa packs RGBA rows with a copy, RGB ones
        # pixel by pixel (0.4 against 1.5 ms at 1280x720)
        rgba = np.empty((self.height, self.width, 4), np.uint8)
        self._slots[slot]["present"].read_into(rgba, components=4, alignment=1)
        if self._pass_mark:
            self._pass_mark("readback")
        return rgba[..., :3]

    def render_frames(
        self, frames: Iterable[dict], processes: int | None = None
    ) -> Iterator[np.ndarray]:
        """Render a sequence of frames; yields each as `render` returns it, in order.

        ``frames`` yields dicts of `render`'s arguments (``vertices`` and any of ``mesh``,
        ``t``, ``waves``, ``bodies``, ``camera``, ``ripples``). The frames are the same,
        pixel for pixel, as one `render` call each, but come faster: each frame is prepared
        and drawn up to its water pass while the one before is still being rasterised (Mesa's
        llvmpipe rasterises on worker threads), and it is rasterised while the caller works on
        the frame before it (encoding a video, say). ``frames`` is read up to three frames
        ahead of the one given back, and what the renderer keeps of a frame it has read is
        a copy: a generator may refill the same arrays for every frame. Don't call the
        renderer's other methods until the sequence is done (or the generator closed): they
        raise RuntimeError.

        Args:
            frames: the frames' arguments, one dict each.
            processes: 2 renders every other frame in a helper process (its own renderer and
                EGL context, started on first use and kept until `release`): llvmpipe
                rasterises one process's contexts with one set of threads, and a second
                process fills the cores that one leaves idle. 1 keeps to this process. None
                (the default): 2 for a headless renderer larger than 640x360 on a machine
                with two or more cores, else 1 (smaller frames cost a few ms each, and the
                helper takes a few seconds to start).
        """
        if processes is None:
            big = self.width * self.height > _CULL_MIN_PIXELS
            processes = 2 if big and self._own_ctx and (os.cpu_count() or 1) >= 2 else 1
        if processes not in (1, 2):
            raise ValueError(f"processes must be 1, 2 or None (automatic); got {processes!r}")
        if self.ctx is None:
            raise RuntimeError("this Renderer was released; create a new one")
        if self._sequence:
            raise RuntimeError("this Renderer is already rendering a sequence (render_frames)")
        if self._ahead is not None:
            raise RuntimeError("render_frames: a draw_ahead frame is not finished (finish_ahead)")
        self._shown = None
        return self._frames_iter(frames, processes)

    def _frames_iter(self, frames, processes: int = 1):
        if self._sequence:  # (two generators made before either started)
            raise RuntimeError("this Renderer is already rendering a sequence (render_frames)")
        self._sequence = True
        try:
            if processes == 2:
                yield from self._frames_two_processes(frames)
                return
            pending = None  # the slot of the frame drawn but not read yet
            for k, f in enumerate(frames):
                kw = self._frame_args(f, k)
                if self.ctx is None:
                    raise RuntimeError("this Renderer was released during render_frames")
                if self._own_ctx:  # the caller may have drawn with another context meanwhile
                    self.ctx.__enter__()
                self._use_slot(0 if pending is None else 1 - pending)
                front = self._front(True, **kw)
                out = None if pending is None else self._read(pending)
                self._back(front)
                _flush(self.ctx)  # start rasterising this frame while the caller has the last
                pending = self._slot
                if out is not None:
                    yield out
            if pending is not None:
                if self._own_ctx:
                    self.ctx.__enter__()
                yield self._read(pending)
        finally:
            self._sequence = False
            if self.ctx is not None:
                self._use_slot(0)

    def _frames_two_processes(self, frames):
        """render_frames with the helper process (see `_parallel`): frames k + 1, k + 3, ...
        are rendered there while this process renders k, k + 2, ...; the ripples advance
        here, in order, and the helper gets each of its frames' particles. The next pair is
        prepared (and the helper's frame of it queued) while this process's frame of the
        pair before rasterises, so neither process waits for the other between frames."""
        from ._parallel import FixedRipples, FrameHelper

        if self._helper is None or not self._helper.alive:
            self._helper = FrameHelper(
                dict(
                    width=self.width,
                    height=self.height,
                    floor=self.floor,
                    style=self.style,
                    ripple_resolution=self.ripple_resolution,
                )
            )
        helper = self._helper
        it = iter(frames)
        count = itertools.count()

        def prepared():
            """The next frame's arguments, checked, as copies (a caller may refill its arrays
            for the frame after), or None at the end."""
            f = next(it, _END)
            if f is _END:
                return None
            kw = self._frame_args(f, next(count))
            if self._own_ctx:  # (the caller may have drawn with another context meanwhile)
                self.ctx.__enter__()
            # checked here, so a bad frame raises here whichever process renders it
            v, t = self._inputs(kw["vertices"], kw["mesh"], kw["waves"], kw["t"])
            b = check_bodies(kw["bodies"])
            self._resolve_camera(kw["camera"])
            if b is not None:
                b = {name: np.array(a) for name, a in b.items()}
            kw.update(vertices=np.array(v), t=t, mesh=self._mesh, bodies=b)
            if kw["ripples"] is not None:
                kw["ripples"] = FixedRipples(
                    self._ripple_update(kw["ripples"], b, v, kw["waves"], t)
                )
            return kw

        def pair():
            mine = prepared()
            theirs = None if mine is None else prepared()
            if theirs is not None:
                helper.submit(theirs)
            return mine, theirs

        try:
            mine, theirs = pair()
            while mine is not None:
                self._use_slot(0)
                self._frame(True, **mine)
                # (while it rasterises; the helper has its next frame before it ends this one)
                after = pair() if theirs is not None else (None, None)
                yield self._read(0)
                if theirs is not None:
                    yield helper.result()
                mine, theirs = after
        finally:
            helper.drain()
            if self.ctx is not None and self._own_ctx:
                self.ctx.__enter__()

    @staticmethod
    def _frame_args(f, k: int) -> dict:
        if not isinstance(f, dict):
            raise TypeError(
                f"render_frames: frame {k} must be a dict of render() arguments; got "
                f"{type(f).__name__}"
            )
        unknown = set(f) - set(_FRAME_DEFAULTS) - {"vertices"}
        if unknown or "vertices" not in f:
            raise TypeError(
                f"render_frames: frame {k} needs 'vertices' and takes only "
                f"{sorted({'vertices', *_FRAME_DEFAULTS})}; got {sorted(f)}"
            )
        return {**_FRAME_DEFAULTS, **f}

    @_current
    def draw(
        self,
        vertices,
        mesh=None,
        t=0.0,
        waves=None,
        bodies=None,
        camera="three_quarter",
        ripples=None,
        framebuffer=None,
    ) -> None:
        """Draw one frame into ``framebuffer`` (default: the one bound now, e.g. a window's),
        without reading it back. Same arguments as `render`. A framebuffer of another size
        than the renderer's gets the frame stretched over all of it (linear filtering), as
        `jaxwater.play` does for dynamic resolution."""
        target = self.ctx.detect_framebuffer() if framebuffer is None else framebuffer
        self._shown = self._ahead = None
        self._use_slot(0)
        self._frame(False, vertices, mesh, t, waves, bodies, camera, ripples)
        self._present(target, 0)

    # A real-time loop (jaxwater.play) draws frames ahead: the frame of this turn up to its
    # water pass (draw_ahead) while the last turn's is still rasterising, then shows the last
    # turn's (present), then sends this turn's water pass to the rasteriser (finish_ahead),
    # which rasterises it while the loop runs the next turn's physics. One frame of latency,
    # in exchange for a machine whose cores are kept busy.
    @_current
    def draw_ahead(
        self,
        vertices,
        mesh=None,
        t=0.0,
        waves=None,
        bodies=None,
        camera="three_quarter",
        ripples=None,
    ) -> None:
        """Start a frame for `present` (same arguments as `draw`): its inputs, opaque and
        ripple passes go into the targets the last finished frame does not hold. Call
        `finish_ahead` after `present`-ing the frame before."""
        if self._ahead is not None:
            raise RuntimeError("draw_ahead: the frame before was not finished (finish_ahead)")
        self._use_slot(0 if self._shown is None else 1 - self._shown)
        self._ahead = self._front(False, vertices, mesh, t, waves, bodies, camera, ripples)

    @_current
    def finish_ahead(self) -> None:
        """Issue the water pass of the frame `draw_ahead` started and flush it to the
        rasteriser; it becomes the frame `present` shows."""
        if self._ahead is None:
            raise RuntimeError("finish_ahead: no frame started (draw_ahead)")
        front, self._ahead = self._ahead, None
        self._back(front)
        _flush(self.ctx)
        self._shown = self._slot

    @property
    def has_frame(self) -> bool:
        """Whether `present` has a finished frame to show."""
        return self._shown is not None

    @_current
    def present(self, framebuffer=None) -> None:
        """Show the last frame `finish_ahead` finished in ``framebuffer`` (default: the one
        bound now), stretched as in `draw`; waits for its rasterising."""
        if self._shown is None:
            raise RuntimeError("present: no finished frame (draw_ahead, then finish_ahead)")
        target = self.ctx.detect_framebuffer() if framebuffer is None else framebuffer
        self._present(target, self._shown)

    def _present(self, target, slot: int) -> None:
        import moderngl

        s = self._slots[slot]
        target.use()
        self.ctx.viewport = (0, 0, self.width, self.height)
        if tuple(target.size) == (self.width, self.height):
            # a blit is a copy on llvmpipe; the full-screen shader pass cost ~5 ms of CPU
            self.ctx.copy_framebuffer(target, s["present"])
            return
        # another size (dynamic resolution): a full-screen pass samples the frame with linear
        # filtering. (A scaled glBlitFramebuffer gives the same pixels but is no faster on
        # llvmpipe: both ~5-6 ms from 320x180 to 1280x720, the blit up to 2 ms slower from
        # larger frames, in one interleaved run.)
        self.ctx.viewport = (0, 0, *target.size)  # all of the target, not our size
        self.ctx.disable(moderngl.DEPTH_TEST)
        s["color"].use(0)
        self._comp_vao.render(moderngl.TRIANGLES, vertices=3)

    @_current
    def water_positions(self, vertices, mesh=None, t=0.0, waves=None) -> np.ndarray:
        """(V, 3) float32 world positions the water vertex shader produces (read back by
        transform feedback): the vertices plus the shader's wave sum."""
        v, t = self._inputs(vertices, mesh, waves, t)
        self._positions.write(v)
        self._positions.use(4)
        out = self.ctx.buffer(reserve=self._n_vertices * 12)
        # a draw needs a complete framebuffer bound, even with rasterisation off (a fresh
        # surfaceless EGL context has none): bind ours, then put the caller's back
        prev = self.ctx.detect_framebuffer()
        self._final_fbo.use()
        try:
            import moderngl

            self._capture_vao.transform(out, moderngl.POINTS, vertices=self._n_vertices)
            return np.frombuffer(out.read(), np.float32).reshape(-1, 3).copy()
        finally:
            out.release()
            prev.use()

    def project(self, points, camera="three_quarter", mesh=None) -> np.ndarray:
        """Pixel coordinates (N, 2) as (column, row), row 0 at the top, of world points (N, 3)
        in a `render` frame from ``camera`` (presets are fitted to ``mesh`` or the last mesh)."""
        p = np.asarray(points, dtype=float).reshape(-1, 3)
        if mesh is not None:
            bounds = mesh.bounds
        elif self._mesh_key is not None:
            bounds = self.bounds
        else:
            bounds = _paper_pool().bounds
        cam = Camera.resolve(camera, bounds, self.width / self.height)
        m = cam.projection_matrix(self.width / self.height) @ cam.view_matrix()
        clip = np.c_[p, np.ones(len(p))] @ m.T
        ndc = clip[:, :2] / clip[:, 3:4]
        col = (ndc[:, 0] + 1) / 2 * self.width - 0.5
        row = (1 - ndc[:, 1]) / 2 * self.height - 0.5
        return np.stack([col, row], -1)

    @_current
    def ripple_layer(self) -> np.ndarray:
        """The last ripple layer, (rows along z, columns along x) float32, before the cutoff.

        Row 0 is z = ``ripple_rect[1]``; the layer covers ``ripple_rect`` = (x0, z0, size_x, size_z).
        """
        if self._ripple_tex is None:
            raise RuntimeError("no ripple layer yet: render a frame with ripples= first")
        w, h = self._ripple_tex.size
        data = np.frombuffer(self._ripple_tex.read(), np.uint8).reshape(h, w)
        return data.astype(np.float32) / 255.0

    @property
    def ripple_rect(self) -> tuple[float, float, float, float]:
        return self._ripple_rect

    def release(self) -> None:
        """Free the GL objects (and the context, when this renderer created it), and stop
        the render_frames helper process if one runs."""
        if self._helper is not None:
            self._helper.close()
            self._helper = None
        if self.ctx is None:
            return
        if self._own_ctx:
            self.ctx.release()
        else:  # a borrowed context (a window's) lives on: free only what this renderer made
            import moderngl

            kinds = (
                moderngl.VertexArray,
                moderngl.Framebuffer,
                moderngl.Program,
                moderngl.Texture,
                moderngl.Buffer,
            )
            objs = [o for o in vars(self).values() if isinstance(o, kinds)]
            objs += [*self._water_vaos.values(), *self._p_water.programs()]
            for vao, inst, vbo, ibo in self._body.values():
                objs += [vao, inst, vbo, ibo]
            for slot in self._slots:
                objs += [v for k, v in slot.items() if k not in ("ripple", "floor_key", "dirty")]
                objs += list(slot["ripple"] or ())
            objs = list({id(o): o for o in objs}.values())  # (the slot pointers: once each)
            for kind in kinds:  # vertex arrays and framebuffers before what they use
                for o in objs:
                    if isinstance(o, kind):
                        o.release()
        self.ctx = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


# A frame of `Renderer.render_frames`: render's arguments, its defaults for all but vertices.
_FRAME_DEFAULTS = {
    name: p.default
    for name, p in inspect.signature(Renderer.render).parameters.items()
    if name not in ("self", "vertices")
}
