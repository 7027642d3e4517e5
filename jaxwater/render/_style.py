"""The water shader's look (`Style`): colours, distances and the sun, from the paper's Unity
material (the project's architecture notes list its values)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ["AMBIENT_GROUND", "AMBIENT_SKY", "Style"]

AMBIENT_SKY = (0.36, 0.4, 0.46)
AMBIENT_GROUND = (0.22, 0.2, 0.19)


def three_numbers(what: str, v, unit: str = "") -> tuple[float, float, float]:
    """``v`` as 3 floats; a ValueError naming ``what`` (``Style.deep``) when it is not 3 finite
    numbers. For colours here and the camera's points."""
    a = np.asarray(v, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{what} must be 3 finite numbers{unit}; got {v!r}")
    return tuple(float(x) for x in a)


@dataclasses.dataclass(frozen=True)
class Style:
    """The shader's look. Defaults follow the paper's Unity project.

    Colours are RGB in [0, 1]; distances in world units; scroll speeds in world units per s.
    ``foam_tile`` / ``normal_tile`` are the world size of one noise tile (16 / 8 noise cells):
    Unity's gradient noise at scale 100 over the plane's UVs, adapted to world units so the
    foam lines are a few pixels wide at typical views.

    Two options make the surface's shape read, both off by default (the paper's look):
    ``relief`` shades the water by the deformed grid's normal, ``1 + relief * (n . sun -
    sun.y)`` (flat water unchanged; slopes towards the sun brighter, away darker), and
    ``wireframe`` (line opacity, 0..1) draws the grid's edges on the surface, the quads and
    (at half the opacity) each cell's diagonal, ``wireframe_width`` pixels wide, as in the
    paper's Figure 1. `Style.close_up` turns both on.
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
    relief: float = 0.0
    wireframe: float = 0.0
    wireframe_color: tuple = (0.05, 0.12, 0.22)
    wireframe_width: float = 1.2

    @classmethod
    def close_up(cls, **changes) -> Style:
        """The look of the close-up views (camera "close_up"): relief shading and the grid's
        wireframe on, the paper's colours otherwise; ``changes`` as for `replace`."""
        return cls(**{"relief": 2.5, "wireframe": 0.45, **changes})

    def __post_init__(self):
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple) and f.name.endswith(("color", "background")):
                object.__setattr__(self, f.name, three_numbers(f"Style.{f.name}", v))
            elif isinstance(v, tuple):
                a = np.asarray(v, float)
                if not np.all(np.isfinite(a)):
                    raise ValueError(f"Style.{f.name} must be finite; got {v!r}")
            elif not math.isfinite(float(v)):
                raise ValueError(f"Style.{f.name} must be finite; got {v!r}")
        for name in (
            "depth_distance",
            "foam_distance",
            "foam_tile",
            "normal_tile",
            "shininess",
            "wireframe_width",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"Style.{name} must be > 0; got {getattr(self, name)}")
        if self.relief < 0:
            raise ValueError(f"Style.relief must be >= 0; got {self.relief}")
        if not 0.0 <= self.wireframe <= 1.0:
            raise ValueError(f"Style.wireframe must be an opacity in [0, 1]; got {self.wireframe}")
        if not 0.5 < self.ripple_cutoff <= 1.0:
            raise ValueError(f"Style.ripple_cutoff must be in (0.5, 1]; got {self.ripple_cutoff}")
        sd = np.asarray(self.sun_dir, float)
        if sd.shape != (3,) or np.linalg.norm(sd) < 1e-9:
            raise ValueError(f"Style.sun_dir must be a non-zero 3-vector; got {self.sun_dir}")

    def replace(self, **changes) -> Style:
        return dataclasses.replace(self, **changes)

    @property
    def sun(self) -> tuple[float, float, float]:
        """``sun_dir`` as a unit vector."""
        d = np.asarray(self.sun_dir, float)
        return tuple(float(x) for x in d / np.linalg.norm(d))

    def lighting(self) -> dict:
        """The uniforms of lighting.glsl (the opaque pass and the water share them)."""
        return dict(
            sun_dir=self.sun,
            sun_color=self.sun_color,
            ambient_sky=AMBIENT_SKY,
            ambient_ground=AMBIENT_GROUND,
        )

    def water(self) -> dict:
        """The water shader's uniforms of this style."""
        names = (
            "shallow_color deep_color depth_distance shallow_alpha deep_alpha foam_color "
            "foam_distance foam_amount foam_tile normal_tile refraction normal_strength "
            "sky_color specular shininess ripple_cutoff relief wireframe wireframe_color "
            "wireframe_width"
        ).split()
        out = {n: getattr(self, n) for n in names}
        out["foam_scroll"] = tuple(float(x) for x in self.foam_scroll)
        out["normal_scroll"] = tuple(float(x) for x in self.normal_scroll)
        return {**self.lighting(), **out}
