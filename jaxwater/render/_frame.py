"""One frame's inputs (`Frame`) and the wave sum in NumPy where the renderer needs heights.

The renderer takes arrays, never solver objects: a `Frame` holds the water vertices
(without waves), the grid they belong to, the time, the waves, the body arrays and the
ripple particles that follow the bodies. ``jaxwater.figures.frame(scene, state)`` makes one
from a simulation.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._waves import wave_height_np

__all__ = ["Frame", "wave_arrays", "wave_height_np"]

_WAVE_FIELDS = ("amplitude", "kx", "kz", "omega", "phase")


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """One frame's inputs.

    Attributes:
        vertices: (V, 3) deformed water positions (rest + displacement, world units),
            WITHOUT waves: the shader adds the wave sum at each vertex's (x, z) and t.
        mesh: the `jaxwater.Mesh` the vertices belong to (None: the renderer's last mesh,
            or the paper's 31 x 41 pool).
        t: time in seconds (waves, scrolling noise, ripples).
        waves: a `jaxwater.Waves`, or a dict of its ``as_arrays()`` (None: flat water).
        bodies: the body arrays (`jaxwater.scene.body_arrays`; see `_bodies`) or None.
        ripples: a `Ripples` the renderer updates with these bodies at t and draws, or None.
    """

    vertices: np.ndarray
    mesh: object = None
    t: float = 0.0
    waves: object = None
    bodies: dict | None = None
    ripples: object = None

    @classmethod
    def of(cls, frame, **fields) -> Frame:
        """``frame`` if it is a Frame (with ``fields`` replaced), else a Frame of these
        fields with ``frame`` as its vertices (or a dict of fields)."""
        if isinstance(frame, Frame):
            return dataclasses.replace(frame, **fields) if fields else frame
        if isinstance(frame, dict):
            return cls(**{**frame, **fields})
        return cls(frame, **fields)


def wave_arrays(waves) -> dict[str, np.ndarray]:
    """The components of a `Waves` (or of a dict of its arrays) as float32 arrays; {} for None."""
    if waves is None:
        return {}
    a = waves if isinstance(waves, dict) else waves.as_arrays()
    return {k: np.asarray(a[k], np.float32).reshape(-1) for k in _WAVE_FIELDS}


def check_time(t) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"t must be finite (seconds); got {t}")
    return t
