"""The OpenGL context and the GLSL loader of `jaxwater.render`.

`create_context` makes a headless moderngl context through EGL (Mesa's llvmpipe needs no
GPU); `program` builds a moderngl program from the files in ``shaders/``, expanding their
``#include "x.glsl"`` lines.
"""

from __future__ import annotations

import re
from importlib import resources

__all__ = ["OpenGLUnavailableError", "create_context", "program", "shader_source"]

_SYSTEM_PACKAGES = "libegl1 and libgl1-mesa-dri"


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


def shader_source(name: str, defines: dict | None = None) -> str:
    """A GLSL file from ``jaxwater/render/shaders`` with its ``#include`` lines expanded and
    a ``#define NAME value`` line per entry of ``defines`` after its ``#version`` line."""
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


def program(ctx, name: str, fragment: bool = True, defines: dict | None = None, **kwargs):
    """The moderngl program ``shaders/{name}.vert.glsl`` + ``{name}.frag.glsl`` (no fragment
    stage with ``fragment=False``, for transform feedback); ``defines`` go into the fragment
    stage (`shader_source`), kwargs to ``ctx.program``."""
    src = {"vertex_shader": shader_source(f"{name}.vert.glsl")}
    if fragment:
        src["fragment_shader"] = shader_source(f"{name}.frag.glsl", defines)
    return ctx.program(**src, **kwargs)


def set_uniforms(prog, **values) -> None:
    """Set the uniforms a program has (the GLSL compiler drops those a shader never reads)."""
    for name, v in values.items():
        if name in prog:
            prog[name].value = v
