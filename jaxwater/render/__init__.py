"""jaxwater.render: the paper's water shader as a moderngl renderer that only draws arrays.

It takes a `Frame` (water vertices, mesh, time, waves, body arrays, ripples) and returns
pixels; it imports nothing of the physics above `jaxwater._mesh` and `jaxwater._waves`
(frames of a simulation come from `jaxwater.figures.frame`). Files, one concept each:
``_frame`` (a frame's inputs), ``_passes`` (ripples, opaque, water, composite),
``_renderer`` (runs the passes), ``_camera`` (presets, and `CloseUp`, which follows a
body), ``_geometry`` (floor, body meshes, noise), ``_bodies`` (the body arrays), ``_ripples``
(ring particles), ``_style`` (the look; `Style.close_up` adds relief shading and the grid's
wireframe), ``_gl`` (context, GLSL loader; the GLSL lives in ``shaders/``), ``_writers``
(PNG, GIF, MP4, all atomic).
"""

from __future__ import annotations

from .._kinds import BOX as BOX
from .._kinds import CAPSULE as CAPSULE
from .._kinds import PINK as PINK
from .._kinds import PURPLE as PURPLE
from .._kinds import SPHERE as SPHERE
from ._bodies import check_bodies as check_bodies
from ._camera import CAMERAS as CAMERAS
from ._camera import FOLLOW_CAMERAS as FOLLOW_CAMERAS
from ._camera import Camera as Camera
from ._camera import CloseUp as CloseUp
from ._frame import Frame as Frame
from ._frame import wave_height_np as wave_height_np
from ._geometry import Floor as Floor
from ._gl import OpenGLUnavailableError as OpenGLUnavailableError
from ._gl import create_context as create_context
from ._renderer import MAX_SIZE as MAX_SIZE
from ._renderer import Renderer as Renderer
from ._ripples import HeightRipples as HeightRipples
from ._ripples import Ripples as Ripples
from ._style import Style as Style
from ._writers import save_gif as save_gif
from ._writers import save_mp4 as save_mp4
from ._writers import save_png as save_png

_DEFAULT: dict = {}


def default_renderer(width: int = 1280, height: int = 720) -> Renderer:
    """The cached headless renderer of this size (created on first use)."""
    key = (int(width), int(height))
    if key not in _DEFAULT:
        _DEFAULT[key] = Renderer(*key)
    return _DEFAULT[key]


def render(frame, camera="three_quarter", width: int = 1280, height: int = 720, **fields):
    """One frame (height, width, 3) uint8 from the cached default renderer; see `Renderer.render`."""
    return default_renderer(width, height).render(frame, camera, **fields)
