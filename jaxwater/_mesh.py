"""The grid-plane mesh of the paper: rest positions, triangles, normals, surface queries.

Physics module (no rendering imports). The mesh topology is static; everything that moves
lives in `WaterState` (see `_water.py`). Public names are re-exported from `jaxwater`.

Layout: vertex (ix, iz) has index ``ix * nz + iz``, so ``rest.reshape(nx, nz, 3)`` is the
grid. The plane lies at y = 0, centred on the origin, x across ``size[0]`` and z across
``size[1]`` world units. y is up.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ._checks import check_index, check_memory, in_dtype

__all__ = [
    "Mesh",
    "check_positive_finite",
    "face_normals",
    "flipped_triangles",
    "float_dtype",
    "floats_on_device",
    "grid_mesh",
    "grid_shape",
    "surface_at",
    "vertex_normals",
]


def float_dtype():
    """The default float dtype: float32, or float64 when ``jax_enable_x64`` is on."""
    return jax.dtypes.canonicalize_dtype(jnp.float64)


def floats_on_device(x) -> jax.Array:
    """``x`` (numbers, a list or a NumPy array) as a JAX array of `float_dtype`, converted on
    the host and placed with `jax.device_put`: ``jnp.asarray`` of a NumPy array runs a small
    compiled program per shape and dtype, which a new process must trace, lower and load."""
    return jax.device_put(np.asarray(x, float_dtype()))


class Mesh(eqx.Module):
    """A regular grid plane.

    Attributes:
        rest: (V, 3) float, rest positions (world units).
        triangles: (T, 3) int32, counter-clockwise seen from above (normals point +y).
        shape: (nx, nz) vertex counts along x and z (static).
        spacing: distance between neighbouring vertices (static, world units).
        origin: (x0, z0) of vertex (0, 0) (static, world units).
    """

    rest: Float[Array, "V 3"]
    triangles: Int[Array, "T 3"]
    shape: tuple[int, int] = eqx.field(static=True)
    spacing: float = eqx.field(static=True)
    origin: tuple[float, float] = eqx.field(static=True)

    @property
    def n_vertices(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def extent(self) -> tuple[float, float]:
        """World size actually covered: ((nx - 1) * spacing, (nz - 1) * spacing)."""
        return ((self.shape[0] - 1) * self.spacing, (self.shape[1] - 1) * self.spacing)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, z_min, z_max) of the rest grid."""
        ex, ez = self.extent
        return (self.origin[0], self.origin[0] + ex, self.origin[1], self.origin[1] + ez)

    def vertex_index(self, ix: int, iz: int) -> int:
        """Index of grid vertex (ix, iz): ``ix * nz + iz``, for integers 0 <= ix < nx and
        0 <= iz < nz (integer arrays give an array of indices).

        Raises:
            IndexError naming ix or iz when it is out of range; TypeError when not integers.
        """
        nx, nz = self.shape
        out = check_index("ix", ix, nx) * nz + check_index("iz", iz, nz)
        return int(out) if out.ndim == 0 else out

    def nearest_vertex(self, x: float, z: float) -> int:
        """Index of the rest vertex nearest to (x, z), clamped to the grid."""
        ix = int(np.clip(round((x - self.origin[0]) / self.spacing), 0, self.shape[0] - 1))
        iz = int(np.clip(round((z - self.origin[1]) / self.spacing), 0, self.shape[1] - 1))
        return self.vertex_index(ix, iz)


MAX_VERTICES = 50_000_000
# Bytes per vertex a grid needs while it is built and first stepped (NumPy's float64 build
# arrays, the mesh, a state and a rollout's rows): measured about 220 (a 2001 x 2001 grid).
BYTES_PER_VERTEX = 256


def check_positive_finite(name: str, value: float, allowed: str = "> 0") -> float:
    """``value`` as a float, or a TypeError/ValueError naming ``name`` and the allowed range;
    checked in the dtype that runs (`float_dtype`). Shared by the mesh, the bodies and the
    pool's boxes (an internal interface: no underscore)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number ({allowed}); got {value!r}") from None
    if not math.isfinite(v) or v <= 0.0:
        raise ValueError(f"{name} must be finite and {allowed}; got {value!r}")
    in_dtype(name, v, float_dtype())  # the value that runs: not inf or 0 in float32
    return v


def grid_shape(size: tuple[float, float], spacing: float) -> tuple[int, int]:
    """The (nx, nz) vertex counts `grid_mesh` would build, checked, without building it.

    Raises:
        TypeError/ValueError naming ``size`` or ``spacing``: not numbers, not finite and > 0,
        smaller than one cell, more than MAX_VERTICES vertices, or more than the memory
        available (about BYTES_PER_VERTEX bytes a vertex).
    """
    spacing = check_positive_finite("spacing", spacing, "> 0 (world units)")
    try:
        sx, sz = size
    except (TypeError, ValueError):
        raise TypeError(f"size must be a pair (size_x, size_z); got {size!r}") from None
    sx = check_positive_finite("size[0]", sx, f">= spacing ({spacing})")
    sz = check_positive_finite("size[1]", sz, f">= spacing ({spacing})")
    for name, s in (("size[0]", sx), ("size[1]", sz)):
        if s < spacing * (1 - 1e-9):
            raise ValueError(f"{name} must be at least one cell (>= spacing = {spacing}); got {s}")
    cells = (sx / spacing, sz / spacing)  # may be inf: size 1e300 at spacing 1e-300
    if not all(c < MAX_VERTICES for c in cells):
        raise ValueError(
            f"size / spacing gives {cells[0]:.3g} x {cells[1]:.3g} cells; at most "
            f"{MAX_VERTICES:.0e} vertices are allowed (spacing={spacing!r}, size={size!r})"
        )
    nx = int(math.floor(cells[0] + 1e-9)) + 1
    nz = int(math.floor(cells[1] + 1e-9)) + 1
    if nx * nz > MAX_VERTICES:
        raise ValueError(
            f"size / spacing gives {nx} x {nz} vertices; at most {MAX_VERTICES:.0e} are allowed"
        )
    check_memory(
        nx * nz * BYTES_PER_VERTEX,
        f"grid_mesh(size={size!r}, spacing={spacing!r}) ({nx} x {nz} vertices)",
        "choose a larger spacing or a smaller size",
    )
    return nx, nz


def grid_mesh(size: tuple[float, float] = (15.0, 20.0), spacing: float = 0.5) -> Mesh:
    """A grid plane of ``size`` world units with vertices every ``spacing``, centred on 0.

    The paper's pool, ``grid_mesh((15, 20), 0.5)``, has 31 x 41 vertices. When a size is not
    a whole number of cells, the grid covers the largest whole number of cells that fits.

    Args:
        size: (size_x, size_z) in world units, each >= spacing.
        spacing: vertex spacing in world units, > 0.

    Returns:
        A `Mesh` with ``rest`` (V, 3), ``triangles`` (T, 3) int32, ``shape`` (nx, nz).
    """
    nx, nz = grid_shape(size, spacing)
    spacing = float(spacing)
    x0 = -0.5 * (nx - 1) * spacing
    z0 = -0.5 * (nz - 1) * spacing
    ix, iz = np.meshgrid(np.arange(nx), np.arange(nz), indexing="ij")
    rest = np.stack(
        [x0 + ix * spacing, np.zeros_like(ix, dtype=float), z0 + iz * spacing], axis=-1
    ).reshape(-1, 3)
    # Cell (ix, iz) with corners a=(ix,iz), b=(ix+1,iz), c=(ix,iz+1), d=(ix+1,iz+1).
    # (a, c, b) and (b, c, d) have (c-a) x (b-a) = +y: upward normals, one winding.
    cx, cz = np.meshgrid(np.arange(nx - 1), np.arange(nz - 1), indexing="ij")
    a = (cx * nz + cz).ravel()
    b = a + nz
    c = a + 1
    d = b + 1
    tris = np.empty((2 * a.size, 3), dtype=np.int32)
    tris[0::2] = np.stack([a, c, b], axis=-1)
    tris[1::2] = np.stack([b, c, d], axis=-1)
    return Mesh(
        rest=jnp.asarray(rest, dtype=float_dtype()),
        triangles=jnp.asarray(tris, dtype=jnp.int32),
        shape=(nx, nz),
        spacing=spacing,
        origin=(float(x0), float(z0)),
    )


def _check_positions(mesh: Mesh, positions) -> None:
    """``positions`` must be (V, 3) for ``mesh`` (a static shape: checked under jit too); JAX
    clamps the triangles' indices into a shorter array, which would answer silently."""
    shp = jnp.shape(positions)
    if shp != (mesh.n_vertices, 3):
        raise ValueError(f"positions must be ({mesh.n_vertices}, 3) for this mesh; got {shp}")


def face_normals(mesh: Mesh, positions: Float[Array, "V 3"]) -> Float[Array, "T 3"]:
    """Unit normals of the triangles of ``positions`` (V, 3); upward for the rest grid."""
    _check_positions(mesh, positions)
    p = positions[mesh.triangles]  # (T, 3, 3)
    n = jnp.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return n / jnp.maximum(jnp.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


def vertex_normals(mesh: Mesh, positions: Float[Array, "V 3"]) -> Float[Array, "V 3"]:
    """Area-weighted unit vertex normals of the deformed mesh ``positions`` (V, 3)."""
    _check_positions(mesh, positions)
    p = positions[mesh.triangles]
    n = jnp.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])  # length = 2 * area
    acc = jnp.zeros_like(positions)
    for corner in range(3):
        acc = acc.at[mesh.triangles[:, corner]].add(n)
    return acc / jnp.maximum(jnp.linalg.norm(acc, axis=-1, keepdims=True), 1e-12)


def flipped_triangles(mesh: Mesh, positions: Float[Array, "V 3"]) -> Int[Array, ""]:
    """How many triangles of ``positions`` face downward (normal . y <= 0): inverted mesh.

    Raises:
        ValueError: ``positions`` is not (V, 3) for the mesh, or (when concrete, not traced)
        holds NaN or inf, where no triangle could be counted (traced, a triangle with a
        NaN or inf corner counts as flipped).
    """
    _check_positions(mesh, positions)
    if not isinstance(positions, jax.core.Tracer):
        a = np.asarray(positions)
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argwhere(bad)[0, 0])
            raise ValueError(f"positions must be finite; vertex {i} is {a[i].tolist()}")
    p = positions[mesh.triangles]
    ny = jnp.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])[:, 1]
    broken = ~jnp.all(jnp.isfinite(p), axis=(1, 2))  # traced: NaN or inf, counted as flipped
    return jnp.sum((ny <= 0.0) | broken)


def surface_at(
    mesh: Mesh,
    positions: Float[Array, "V 3"],
    x: Float[Array, ...],
    z: Float[Array, ...],
    window: int = 3,
) -> tuple[Float[Array, ...], Float[Array, "... 3"]]:
    """Height and unit face normal of the deformed surface straight below (x, z), seen from
    above: an exact ray cast straight down (`jaxwater._collider.raycast_down`), the first
    front-facing triangle it hits.

    Args:
        mesh: the grid.
        positions: (V, 3) deformed vertex positions (rest + displacement, plus waves if any).
        x, z: query coordinates, any matching shape (world units).
        window: half-width in cells of the triangles searched around each query's rest cell;
            exact while every vertex has moved sideways by less than window * spacing.

    Returns:
        (height, normal): height with the shape of x (NaN where the ray hits nothing: off
        the grid, or only inverted triangles there), normal with a trailing axis of 3.
    """
    from ._collider import raycast_down

    x = jnp.asarray(x, dtype=positions.dtype)
    z = jnp.asarray(z, dtype=positions.dtype)
    shape = jnp.broadcast_shapes(x.shape, z.shape)
    xf = jnp.broadcast_to(x, shape).ravel()
    zf = jnp.broadcast_to(z, shape).ravel()
    hit = raycast_down(mesh, positions, xf, zf, jnp.full_like(xf, 1e6), window=window)
    h = jnp.where(hit.hit, hit.point[:, 1], jnp.nan)
    return h.reshape(shape), hit.normal.reshape(shape + (3,))
