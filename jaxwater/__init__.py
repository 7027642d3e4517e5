"""jaxwater: interactive mesh-based water in JAX (Melgaré's deformable-mesh method).

The public API, re-exported explicitly. Physics lives in `_mesh`, `_water`, `_waves`;
rendering and visualisation are separate subpackages that take arrays.
"""

from importlib.metadata import PackageNotFoundError, version

# First: sets jaxwater's XLA CPU default before anything starts JAX's backend (see _xla).
from . import _xla  # noqa: F401
from ._checks import NonFiniteError as NonFiniteError
from ._collider import Boxes as Boxes
from ._collider import RayHit as RayHit
from ._collider import raycast_down as raycast_down
from ._collider import unity_pool as unity_pool
from ._mesh import Mesh as Mesh
from ._mesh import face_normals as face_normals
from ._mesh import flipped_triangles as flipped_triangles
from ._mesh import float_dtype as float_dtype
from ._mesh import grid_mesh as grid_mesh
from ._mesh import surface_at as surface_at
from ._mesh import vertex_normals as vertex_normals
from ._water import Pushes as Pushes
from ._water import WaterParams as WaterParams
from ._water import WaterState as WaterState
from ._water import energy as energy
from ._water import largest_stable_dt as largest_stable_dt
from ._water import positions as positions
from ._water import probe as probe
from ._water import rollout as rollout
from ._water import step as step
from ._waves import Waves as Waves
from ._waves import wave_gradient as wave_gradient
from ._waves import wave_height as wave_height
from ._waves import wave_rate as wave_rate

try:
    __version__ = version("jaxwater")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

# Subpackages and modules that pull in more (bodies, fit, render, viz, ...) load on first use:
# ``jw.render`` imports moderngl only when asked for; physics never imports rendering.
_LAZY = {
    "metrics",
    "reference",
    "bodies",
    "scene",
    "experiments",
    "fit",
    "render",
    "viz",
    "compare",
    "notebook",
    "play",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
