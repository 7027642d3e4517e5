"""The collider's exact downward ray cast against the brute-force oracle.

`jaxwater._collider.raycast_down` searches a window of cells around each ray; the oracle
`jaxwater.reference.raycast_down` (itself tested against closed forms in
`test_reference_raycast.py`) tries every triangle. Meshes here are 9 x 11 vertices at spacing
0.5, sheared and displaced by up to two cells sideways and one unit down, so `WINDOW` = 3
cells covers every triangle a ray can hit.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwater as jw
from jaxwater import reference
from jaxwater._collider import raycast_down

SIZE, SPACING = (4.0, 5.0), 0.5  # 9 x 11 vertices
WINDOW = 3
N_RAYS = 256
# Agreement required (world units), and how far outside a triangle's edges (barycentric) a
# hit may lie: room for an implementation's own edge tolerance, far below `atol`.
ATOL64, FUZZ64 = 1e-5, 1e-6
ATOL32, FUZZ32 = 2e-4, 1e-4


# ---------------------------------------------------------------- surfaces and rays


def _smooth(rng, xz, wavenumbers, n_modes=4):
    """A sum of random plane sinusoids over (V, 2) points, scaled to max |.| = 1."""
    out = np.zeros(len(xz))
    for _ in range(n_modes):
        k = rng.normal(size=2)
        k *= rng.uniform(*wavenumbers) / np.linalg.norm(k)
        out += rng.normal() * np.sin(xz @ k + rng.uniform(0.0, 2.0 * np.pi))
    return out / np.abs(out).max()


def _displaced(mesh, seed, sideways=2.0, down=1.0, wavenumbers=(0.5, 2.0), waves=False):
    """(V, 3) float64 surface: rest + a global shear and smooth fields.

    The sideways displacement reaches ``sideways`` cells (just under), the downward one
    ``down`` units; ``waves`` adds the paper's wave height sin(x + z + t) * 0.34 in y.
    """
    rng = np.random.default_rng(seed)
    rest = np.asarray(mesh.rest, dtype=np.float64)
    xz = rest[:, [0, 2]]
    shear = rng.uniform(-1.0, 1.0, size=2)
    side = np.stack(
        [
            shear[0] * xz[:, 1] + _smooth(rng, xz, wavenumbers),
            shear[1] * xz[:, 0] + _smooth(rng, xz, wavenumbers),
        ],
        axis=-1,
    )
    side *= 0.999 * sideways * SPACING / np.linalg.norm(side, axis=-1).max()
    dy = -0.5 * down * (1.0 + _smooth(rng, xz, wavenumbers))
    surface = rest + np.stack([side[:, 0], dy, side[:, 1]], axis=-1)
    if waves:
        surface[:, 1] += 0.34 * np.sin(rest[:, 0] + rest[:, 2] + rng.uniform(0.0, 10.0))
    return surface


def _random_rays(mesh, seed, n=N_RAYS):
    """(n, 3) origins: most over the grid from above, some up to three cells past its edges
    (where displaced triangles can still be hit) and some starting between or below layers."""
    rng = np.random.default_rng(seed + 1000)
    x_min, x_max, z_min, z_max = mesh.bounds
    m = np.where(rng.uniform(size=n) < 0.8, 0.0, 3 * SPACING)
    x = rng.uniform(x_min - m, x_max + m)
    z = rng.uniform(z_min - m, z_max + m)
    y0 = np.where(rng.uniform(size=n) < 0.85, rng.uniform(0.5, 2.0, n), rng.uniform(-1.3, 0.2, n))
    return np.stack([x, y0, z], axis=-1)


def _face_y(mesh, surface):
    c = surface[np.asarray(mesh.triangles)]
    return np.cross(c[:, 1] - c[:, 0], c[:, 2] - c[:, 0])[:, 1]


def _rays_through_back_faces(mesh, surface, origins):
    """How many rays meet an inverted triangle first (below the origin, above any front
    face, or with no front face below at all)."""
    corners = surface[np.asarray(mesh.triangles)]
    inverted = corners[_face_y(mesh, surface) <= 0][:, ::-1]  # winding flipped: now front
    front = reference.raycast_down(corners, origins)
    back = reference.raycast_down(inverted, origins)
    return int((back[0] & (~front[0] | (back[1][:, 1] > front[1][:, 1]))).sum())


# Compiled once per shape: eager JAX compiles each operation anew for every ray count, some
# seconds a call on two cores. So every test here runs the ray cast compiled, on ray counts
# padded to a multiple of 128 (copies of the first ray, dropped again) to share compilations.
_raycast_jit = jax.jit(raycast_down, static_argnames="window")


def _cast(mesh, surface, origins, dtype, window=WINDOW):
    """The ray cast of (R, 3) ``origins`` as a dict of NumPy arrays, computed in ``dtype``."""
    n = len(origins)
    padded = np.concatenate([origins, np.repeat(origins[:1], -n % 128, axis=0)])
    s = jnp.asarray(surface, dtype=dtype)
    o = jnp.asarray(padded, dtype=dtype)
    res = _raycast_jit(mesh, s, o[:, 0], o[:, 2], o[:, 1], window=window)
    assert res.point.dtype == dtype and res.normal.dtype == dtype and res.bary.dtype == dtype
    return {k: v[:n] for k, v in _numpy(res).items()}


def _numpy(res):
    return {k: np.asarray(getattr(res, k)) for k in ("hit", "point", "normal", "triangle", "bary")}


# ---------------------------------------------------------------- the comparison


def _cast_each(corners, origins, tol):
    """The oracle for ray i against triangle i alone: (hit, point, normal) per ray."""
    one = [reference.raycast_down(c[None], o[None], tol=tol) for c, o in zip(corners, origins)]
    if not one:
        return np.zeros(0, bool), np.zeros((0, 3)), np.zeros((0, 3))
    return tuple(np.concatenate([r[k] for r in one]) for k in range(3))


def _check_hits(mesh, surface, origins, got, atol, bary_tol):
    """Shape, finiteness and self-consistency of a result, whatever the oracle says.

    Each hit triangle must really be met by its ray at the reported point (within
    ``bary_tol`` of its edges), face up, with ``normal`` its unit face normal and
    ``point = bary @ corners``.
    """
    n = len(origins)
    corners = surface[np.asarray(mesh.triangles)]
    assert got["hit"].shape == (n,) and got["hit"].dtype == bool
    assert got["point"].shape == (n, 3) and got["normal"].shape == (n, 3)
    assert got["triangle"].shape == (n,) and got["bary"].shape == (n, 3)
    assert np.issubdtype(got["triangle"].dtype, np.integer)
    for k in ("point", "normal", "bary"):
        assert np.isfinite(got[k]).all(), f"{k} is not finite (misses included)"
    h = got["hit"]
    np.testing.assert_array_equal(got["triangle"][~h], -1)
    assert ((got["triangle"][h] >= 0) & (got["triangle"][h] < len(corners))).all()
    tri = got["triangle"][h]
    one_hit, one_point, one_normal = _cast_each(corners[tri], origins[h], bary_tol)
    assert one_hit.all(), "a reported triangle is not met by its ray (or faces down)"
    np.testing.assert_allclose(one_point, got["point"][h], atol=atol)
    np.testing.assert_allclose(got["normal"][h], one_normal, atol=atol)
    assert (got["normal"][h][:, 1] > 0).all()
    b = got["bary"][h]
    np.testing.assert_allclose(b.sum(axis=-1), 1.0, atol=atol)
    assert (b >= -bary_tol).all()
    np.testing.assert_allclose(np.einsum("rk,rkj->rj", b, corners[tri]), got["point"][h], atol=atol)


def _check_against_oracle(mesh, surface, origins, got, atol, fuzz):
    """The result agrees with the brute-force oracle ray by ray.

    A ray within ``fuzz`` (barycentric) of a silhouette edge is ambiguous at the working
    precision: there the oracle is run with triangles grown and shrunk by ``fuzz``, and the
    result must agree with one of the two. Elsewhere hit and point must agree with the
    oracle; the triangle may be another one the ray meets at the same point (a shared edge
    or vertex), with that triangle's normal. Returns the number of ambiguous rays.
    """
    _check_hits(mesh, surface, origins, got, atol, bary_tol=fuzz)
    corners = surface[np.asarray(mesh.triangles)]
    loose = reference.raycast_down(corners, origins, tol=fuzz)
    strict = reference.raycast_down(corners, origins, tol=-fuzz)
    ambiguous = (loose[0] != strict[0]) | (np.abs(loose[1] - strict[1]).max(axis=-1) > atol)
    clear = ~ambiguous
    np.testing.assert_array_equal(got["hit"][clear], loose[0][clear])
    h = clear & loose[0]
    np.testing.assert_allclose(got["point"][h], loose[1][h], atol=atol)
    same = got["triangle"][h] == loose[3][h]
    np.testing.assert_allclose(got["normal"][h][same], loose[2][h][same], atol=atol)
    for i in np.flatnonzero(ambiguous):
        ok = [
            got["hit"][i] == r[0][i]
            and (not r[0][i] or np.abs(got["point"][i] - r[1][i]).max() <= atol)
            for r in (loose, strict)
        ]
        assert any(ok), f"ray {i} at {origins[i]} agrees with neither bound of the oracle"
    return int(ambiguous.sum())


# ---------------------------------------------------------------- the tests


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("kind", ["smooth", "folded"])
def test_random_displaced_meshes_match_the_oracle_in_float64(x64, seed, kind):
    mesh = jw.grid_mesh(SIZE, SPACING)
    wavenumbers = (0.5, 2.0) if kind == "smooth" else (5.0, 8.0)
    surface = _displaced(mesh, seed, wavenumbers=wavenumbers, waves=seed % 2 == 1)
    side = np.linalg.norm((surface - np.asarray(mesh.rest))[:, [0, 2]], axis=-1).max()
    assert 1.99 * SPACING < side < 2.0 * SPACING
    origins = _random_rays(mesh, seed)
    if kind == "folded":
        # Seen from above, a sheet that does not pass through itself shows a front face
        # first; back faces come first for rays that start inside a fold. Start some there:
        # just above inverted triangles.
        corners = surface[np.asarray(mesh.triangles)]
        inverted = corners[_face_y(mesh, surface) <= 0]
        assert len(inverted) >= 10
        above = np.resize(inverted.mean(axis=1), (N_RAYS // 8, 3)) + [0.0, 1e-3, 0.0]
        origins = np.concatenate([origins[: N_RAYS - len(above)], above])
        assert _rays_through_back_faces(mesh, surface, origins) >= 10
    got = _cast(mesh, surface, origins, jnp.float64)
    ambiguous = _check_against_oracle(mesh, surface, origins, got, ATOL64, FUZZ64)
    assert ambiguous <= 2
    assert 0.5 * N_RAYS < got["hit"].sum() < N_RAYS  # hits and misses both tested


@pytest.mark.parametrize("seed", range(3))
def test_float32_matches_the_oracle_at_a_looser_tolerance(seed):
    mesh = jw.grid_mesh(SIZE, SPACING)
    assert mesh.rest.dtype == jnp.float32
    surface = _displaced(mesh, seed, waves=True).astype(np.float32).astype(np.float64)
    origins = _random_rays(mesh, seed).astype(np.float32).astype(np.float64)
    got = _cast(mesh, surface, origins, jnp.float32)
    ambiguous = _check_against_oracle(mesh, surface, origins, got, ATOL32, FUZZ32)
    assert ambiguous <= 0.02 * N_RAYS


def test_rays_that_miss(x64):
    mesh = jw.grid_mesh(SIZE, SPACING)
    surface = _displaced(mesh, 7)
    x_min, x_max, z_min, z_max = mesh.bounds
    m = 2.2 * SPACING  # past anything two cells of displacement can reach
    rng = np.random.default_rng(7)
    z = rng.uniform(z_min, z_max, 20)
    x = rng.uniform(x_min, x_max, 20)
    outside = np.concatenate(
        [
            np.stack([np.full(20, x_min - m), np.full(20, 2.0), z], axis=-1),
            np.stack([np.full(20, x_max + m), np.full(20, 2.0), z], axis=-1),
            np.stack([x, np.full(20, 2.0), np.full(20, z_min - m)], axis=-1),
            np.stack([x, np.full(20, 2.0), np.full(20, z_max + 100.0)], axis=-1),
        ]
    )
    below = np.stack([x, np.full(20, surface[:, 1].min() - 0.01), z], axis=-1)
    origins = np.concatenate([outside, below])
    assert not reference.raycast_down(surface[np.asarray(mesh.triangles)], origins)[0].any()
    got = _cast(mesh, surface, origins, jnp.float64)
    _check_hits(mesh, surface, origins, got, ATOL64, FUZZ64)
    assert not got["hit"].any()
    np.testing.assert_array_equal(got["triangle"], -1)


def _vertex_and_edge_targets(mesh, surface):
    """Every vertex of ``surface`` and the midpoint of every edge: (N, 3) points, and (N,)
    whether each lies on the mesh's outer boundary (one triangle there, not two)."""
    nx, nz = mesh.shape
    ix, iz = np.divmod(np.arange(nx * nz), nz)
    side = np.stack([ix == 0, ix == nx - 1, iz == 0, iz == nz - 1], axis=-1)  # (V, 4)
    tris = np.asarray(mesh.triangles)
    edges = np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    targets = np.concatenate([surface, surface[edges].mean(axis=1)])
    on_side = (side[edges[:, 0]] & side[edges[:, 1]]).any(axis=-1)
    return targets, np.concatenate([side.any(axis=-1), on_side])


@pytest.mark.parametrize("dtype", ["float64", "float32"])
@pytest.mark.parametrize("displaced", [False, True])
def test_rays_through_vertices_and_edge_midpoints_hit(request, dtype, displaced):
    """Shared edges and vertices are inside both triangles: no ray slips through a crack.

    In float32 a displaced boundary edge's midpoint rounds to either side of the edge, where
    even the oracle may miss; those rays are left to the float64 case.
    """
    if dtype == "float64":
        request.getfixturevalue("x64")
    mesh = jw.grid_mesh(SIZE, SPACING)
    rest = np.asarray(mesh.rest, dtype=np.float64)
    if displaced:  # sideways a little, so the surface stays a height field: no folds
        surface = _displaced(mesh, 3, sideways=0.4, wavenumbers=(0.5, 1.0), waves=True)
        assert (_face_y(mesh, surface) > 0).all()
    else:
        surface = rest + [0.0, 0.3, 0.0]
    surface = surface.astype(dtype).astype(np.float64)
    targets, boundary = _vertex_and_edge_targets(mesh, surface)
    if dtype == "float32" and displaced:
        targets = targets[~boundary]
    assert len(targets) > 250
    origins = (targets + [0.0, 2.0, 0.0]).astype(dtype).astype(np.float64)
    atol, bary_tol = (ATOL64, FUZZ64) if dtype == "float64" else (ATOL32, FUZZ32)
    got = _cast(mesh, surface, origins, dtype)
    missed = (~got["hit"]).sum()
    assert missed == 0, f"{missed} of {len(origins)} rays through vertices and edges miss"
    np.testing.assert_allclose(got["point"], targets, atol=atol)
    _check_hits(mesh, surface, origins, got, atol, bary_tol)


def _fold(mesh, k=4):
    """A z-independent fold: column k moved 1.5 cells to +x and down 0.2, column k + 2 down 1.

    The strip of columns (k, k + 1) is then inverted and lies on top over
    x in (x_{k+1}, x_{k+1} + s / 2); below it are strip A (columns k - 1, k, from y = 0 to
    -0.2) and strip C (columns k + 1, k + 2, from y = 0 to -1).
    """
    nx, nz = mesh.shape
    surface = np.asarray(mesh.rest, dtype=np.float64).reshape(nx, nz, 3).copy()
    surface[k, :, 0] += 1.5 * SPACING
    surface[k, :, 1] = -0.2
    surface[k + 2, :, 1] = -1.0
    return surface.reshape(-1, 3)


def test_inverted_strip_on_top_is_passed_through(x64):
    mesh = jw.grid_mesh(SIZE, SPACING)
    k, s = 4, SPACING
    surface = _fold(mesh, k)
    nz = mesh.shape[1]
    strip = np.arange(2 * (nz - 1)) + 2 * k * (nz - 1)  # the triangles of columns (k, k + 1)
    assert (_face_y(mesh, surface)[strip] < 0).all()
    assert (np.delete(_face_y(mesh, surface), strip) > 0).all()
    rng = np.random.default_rng(0)
    x0 = mesh.origin[0]
    xk1 = x0 + (k + 1) * s
    f = rng.uniform(0.02, 0.98, 64)
    x = xk1 + f * 0.5 * s
    z = rng.uniform(mesh.bounds[2], mesh.bounds[3], 64)
    origins = np.stack([x, np.full(64, 1.0), z], axis=-1)
    y_b = -0.2 * f  # the inverted strip, on top
    y_a = -0.2 * (x - (x0 + (k - 1) * s)) / (2.5 * s)
    y_c = -(x - xk1) / s
    assert (y_b > np.maximum(y_a, y_c)).all()
    got = _cast(mesh, surface, origins, jnp.float64)
    assert got["hit"].all()
    np.testing.assert_allclose(got["point"][:, 1], np.maximum(y_a, y_c), atol=ATOL64)
    n_a = np.array([0.2 / (2.5 * s), 1.0, 0.0]) / np.hypot(0.2 / (2.5 * s), 1.0)
    n_c = np.array([1.0 / s, 1.0, 0.0]) / np.hypot(1.0 / s, 1.0)
    expected = np.where((y_a > y_c)[:, None], n_a, n_c)
    np.testing.assert_allclose(got["normal"], expected, atol=ATOL64)
    assert not np.isin(got["triangle"], strip).any()
    # Started between the inverted strip and what lies below, the ray hits the same.
    between = origins.copy()
    between[:, 1] = 0.5 * (y_b + np.maximum(y_a, y_c))
    got_between = _cast(mesh, surface, between, jnp.float64)
    np.testing.assert_allclose(got_between["point"][:, 1], np.maximum(y_a, y_c), atol=ATOL64)
    _check_against_oracle(mesh, surface, origins, got, ATOL64, FUZZ64)


def test_a_mirrored_mesh_is_all_back_faces_and_never_hit(x64):
    mesh = jw.grid_mesh(SIZE, SPACING)
    surface = np.asarray(mesh.rest, dtype=np.float64) * [-1.0, 1.0, 1.0] + [0.0, -0.3, 0.0]
    assert (_face_y(mesh, surface) < 0).all()
    origins = _random_rays(mesh, 0)
    got = _cast(mesh, surface, origins, jnp.float64)
    _check_hits(mesh, surface, origins, got, ATOL64, FUZZ64)
    assert not got["hit"].any()


@pytest.mark.parametrize("seed", range(2))
@pytest.mark.parametrize("window", [1, 2])
def test_exact_up_to_the_window_bound(x64, seed, window):
    """Exact while every vertex has moved sideways by less than ``window`` cells: a vertex
    of a cell k cells away from the ray's rest cell reaches the ray from (k - 1) cells."""
    mesh = jw.grid_mesh(SIZE, SPACING)
    surface = _displaced(mesh, 20 + seed, sideways=window - 0.01, wavenumbers=(2.0, 6.0))
    origins = _random_rays(mesh, 20 + seed)
    got = _cast(mesh, surface, origins, jnp.float64, window=window)
    assert _check_against_oracle(mesh, surface, origins, got, ATOL64, FUZZ64) <= 2


def test_a_larger_window_changes_nothing(x64):
    mesh = jw.grid_mesh(SIZE, SPACING)
    surface = _displaced(mesh, 11, wavenumbers=(3.0, 6.0))
    origins = _random_rays(mesh, 11)
    a = _cast(mesh, surface, origins, jnp.float64)
    b = _cast(mesh, surface, origins, jnp.float64, window=WINDOW + 2)
    np.testing.assert_array_equal(a["hit"], b["hit"])
    np.testing.assert_allclose(a["point"], b["point"], atol=1e-12)


def test_jit_and_vmap_over_surfaces_give_the_same_answers(x64):
    mesh = jw.grid_mesh(SIZE, SPACING)
    surfaces = jnp.asarray(np.stack([_displaced(mesh, s, waves=True) for s in range(2)]))
    origins = jnp.asarray(_random_rays(mesh, 5))
    x, y0, z = origins[:, 0], origins[:, 1], origins[:, 2]
    cast = lambda s, x, z, y0: raycast_down(mesh, s, x, z, y0, window=WINDOW)
    jitted = [_numpy(jax.jit(cast)(s, x, z, y0)) for s in surfaces]
    batched = _numpy(jax.jit(jax.vmap(cast, in_axes=(0, None, None, None)))(surfaces, x, z, y0))
    rays = [jnp.stack([a, a[::-1]]) for a in (x, z, y0)]  # other rays for the second surface
    batched_rays = _numpy(jax.jit(jax.vmap(cast))(surfaces, *rays))
    second = _numpy(jax.jit(cast)(surfaces[1], x[::-1], z[::-1], y0[::-1]))
    pairs = [({k: v[i] for k, v in batched.items()}, jitted[i]) for i in range(2)]
    pairs += [({k: v[0] for k, v in batched_rays.items()}, jitted[0])]
    pairs += [({k: v[1] for k, v in batched_rays.items()}, second)]
    for got, expected in pairs:
        np.testing.assert_array_equal(got["hit"], expected["hit"])
        np.testing.assert_array_equal(got["triangle"], expected["triangle"])
        for k in ("point", "normal", "bary"):
            np.testing.assert_allclose(got[k], expected[k], atol=1e-12)
    assert not np.array_equal(jitted[0]["hit"], jitted[1]["hit"])  # the batch is not one case


def _bary_xz(c, p):
    """(R, 3) barycentric weights of points p (R, 3) in triangles c (R, 3, 3), in the xz plane."""
    a, b, d = c[:, 0][:, [0, 2]], c[:, 1][:, [0, 2]], c[:, 2][:, [0, 2]]
    m = np.stack([b - a, d - a], axis=-1)  # (R, 2, 2)
    uv = np.linalg.solve(m, (p[:, [0, 2]] - a)[..., None])[..., 0]
    return np.stack([1.0 - uv[:, 0] - uv[:, 1], uv[:, 0], uv[:, 1]], axis=-1)


def test_gradient_of_the_hit_height_matches_finite_differences(x64):
    mesh = jw.grid_mesh(SIZE, SPACING)
    surface = _displaced(mesh, 2, sideways=1.0, wavenumbers=(0.5, 1.0), waves=True)
    assert (_face_y(mesh, surface) > 0).all()  # a height field: one layer, no switching
    corners = surface[np.asarray(mesh.triangles)]
    candidates = _random_rays(mesh, 2, n=400)
    candidates[:, 1] = 2.0
    hit, point, _, tri = reference.raycast_down(corners, candidates)
    bary = np.where(hit[:, None], _bary_xz(corners[np.maximum(tri, 0)], point), 0.0)
    interior = hit & (bary.min(axis=-1) > 0.05)  # far from edges: a smooth function there
    origins = np.concatenate([candidates[interior][:12], candidates[~hit][:4]])
    assert interior.sum() >= 12 and (~hit).sum() >= 4
    weights = jnp.asarray(np.random.default_rng(3).uniform(0.5, 1.5, len(origins)))
    o = jnp.asarray(origins)

    def height(s):
        r = raycast_down(mesh, s, o[:, 0], o[:, 2], o[:, 1], window=WINDOW)
        return jnp.sum(weights * jnp.where(r.hit, r.point[:, 1], 0.0))

    s0 = jnp.asarray(surface)
    value_and_grad = jax.jit(jax.value_and_grad(height))
    f = lambda s: value_and_grad(s)[0]
    grad = np.asarray(value_and_grad(s0)[1])
    assert np.isfinite(grad).all()
    # Closed form: at fixed (x, z) the height is bary . corner heights, bary fixed under y moves.
    expected_y = np.zeros(len(surface))
    tri_hit = np.asarray(mesh.triangles)[tri[interior][:12]]
    np.add.at(expected_y, tri_hit, np.asarray(weights[:12])[:, None] * bary[interior][:12])
    np.testing.assert_allclose(grad[:, 1], expected_y, atol=1e-9)
    # Finite differences along random directions move x and z too.
    rng = np.random.default_rng(4)
    eps = 1e-6
    for _ in range(4):
        direction = rng.normal(size=surface.shape)
        fd = (f(s0 + eps * direction) - f(s0 - eps * direction)) / (2 * eps)
        assert float(fd) == pytest.approx(float(np.sum(grad * direction)), rel=1e-6, abs=1e-8)
