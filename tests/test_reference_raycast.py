"""The ray-cast oracle `reference.raycast_down` against closed forms (NumPy only, no JAX).

`tests/test_collider.py` trusts this oracle; here it earns that trust on planes whose hit
height and normal are known, on stacked and inverted triangles, and on edges and vertices.
"""

from __future__ import annotations

import numpy as np
import pytest

from jaxwater import reference

NX, NZ, SPACING = 9, 11, 0.5
X0, Z0 = -0.5 * (NX - 1) * SPACING, -0.5 * (NZ - 1) * SPACING


def _grid_corners(height):
    """(T, 3, 3) corners of a 9 x 11 grid with y = height(x, z), triangulated as `grid_mesh`."""
    ix, iz = np.meshgrid(np.arange(NX), np.arange(NZ), indexing="ij")
    x = X0 + ix * SPACING
    z = Z0 + iz * SPACING
    verts = np.stack([x, height(x, z), z], axis=-1).reshape(-1, 3)
    cx, cz = np.meshgrid(np.arange(NX - 1), np.arange(NZ - 1), indexing="ij")
    a = (cx * NZ + cz).ravel()
    b, c = a + NZ, a + 1
    tris = np.empty((2 * a.size, 3), dtype=int)
    tris[0::2] = np.stack([a, c, b], axis=-1)
    tris[1::2] = np.stack([b, c, b + 1], axis=-1)
    return verts[tris], verts


def _rays_inside(rng, n, y0):
    x = rng.uniform(X0, -X0, n)
    z = rng.uniform(Z0, -Z0, n)
    return np.stack([x, np.full(n, y0), z], axis=-1)


@pytest.mark.parametrize("h", [0.0, 0.37, -1.2])
def test_flat_plane_hits_at_its_height_with_normal_up(h):
    corners, _ = _grid_corners(lambda x, z: np.full_like(x, h))
    origins = _rays_inside(np.random.default_rng(0), 200, h + 2.0)
    hit, point, normal, tri = reference.raycast_down(corners, origins)
    assert hit.all()
    np.testing.assert_allclose(point[:, 1], h, atol=1e-12)
    np.testing.assert_allclose(point[:, [0, 2]], origins[:, [0, 2]], atol=0)
    np.testing.assert_allclose(normal, np.tile([0.0, 1.0, 0.0], (200, 1)), atol=1e-12)
    # The triangle of `grid_mesh`'s layout: (a, c, b) is the half of the cell with fx + fz < 1.
    fx = (origins[:, 0] - X0) / SPACING
    fz = (origins[:, 2] - Z0) / SPACING
    cx, cz = np.floor(fx).astype(int), np.floor(fz).astype(int)
    upper = (fx - cx) + (fz - cz) > 1.0
    np.testing.assert_array_equal(tri, 2 * (cx * (NZ - 1) + cz) + upper)


@pytest.mark.parametrize("gx, gz", [(0.3, 0.0), (-0.2, 0.45), (1.5, -0.7)])
def test_tilted_plane_hits_at_known_height_and_normal(gx, gz):
    corners, _ = _grid_corners(lambda x, z: 0.25 + gx * x + gz * z)
    origins = _rays_inside(np.random.default_rng(1), 200, 20.0)
    hit, point, normal, _ = reference.raycast_down(corners, origins)
    assert hit.all()
    expected = 0.25 + gx * origins[:, 0] + gz * origins[:, 2]
    np.testing.assert_allclose(point[:, 1], expected, atol=1e-12)
    n = np.array([-gx, 1.0, -gz]) / np.sqrt(1.0 + gx * gx + gz * gz)
    np.testing.assert_allclose(normal, np.tile(n, (200, 1)), atol=1e-12)


def test_misses_outside_below_and_give_the_documented_defaults():
    corners, _ = _grid_corners(lambda x, z: 0.1 * x)
    origins = np.array(
        [
            [-X0 + 0.01, 5.0, 0.0],  # just past the +x edge
            [0.0, 5.0, Z0 - 0.01],  # just past the -z edge
            [0.0, -0.01, 0.0],  # just below the plane (y = 0 at x = 0)
            [1.0, 0.09, 1.0],  # just below (y = 0.1 at x = 1)
        ]
    )
    hit, point, normal, tri = reference.raycast_down(corners, origins)
    assert not hit.any()
    np.testing.assert_array_equal(point, 0.0)
    np.testing.assert_array_equal(normal, np.tile([0.0, 1.0, 0.0], (4, 1)))
    np.testing.assert_array_equal(tri, -1)


def test_first_hit_is_the_highest_not_above_the_origin():
    tri = np.array([[[-1.0, 0.0, -1.0], [-1.0, 0.0, 2.0], [2.0, 0.0, -1.0]]])  # normal +y
    corners = np.concatenate([tri + [0.0, -1.0, 0.0], tri + [0.0, -0.5, 0.0]])
    origins = np.array([[0.0, 1.0, 0.0], [0.0, -0.7, 0.0], [0.0, -0.5, 0.0], [0.0, -2.0, 0.0]])
    hit, point, _, index = reference.raycast_down(corners, origins)
    np.testing.assert_array_equal(hit, [True, True, True, False])
    np.testing.assert_array_equal(index, [1, 0, 1, -1])  # an origin on a face hits it (t = 0)
    np.testing.assert_allclose(point[:3, 1], [-0.5, -1.0, -0.5], atol=1e-15)


def test_inverted_triangles_are_never_hit():
    up = np.array([[-1.0, 0.0, -1.0], [-1.0, 0.0, 2.0], [2.0, 0.0, -1.0]])
    down = up[[0, 2, 1]]  # the same triangle, other winding: normal -y
    vertical = np.array([[0.0, -1.0, -1.0], [0.0, 1.0, -1.0], [0.0, 0.0, 2.0]])  # normal.y = 0
    origin = np.array([[0.0, 1.0, 0.0]])
    assert reference.raycast_down(up[None], origin)[0][0]
    assert not reference.raycast_down(down[None], origin)[0][0]
    assert not reference.raycast_down(vertical[None], origin)[0][0]
    # An inverted triangle above a front one: the ray passes through it.
    hit, point, _, index = reference.raycast_down(np.stack([down, up - [0, 0.3, 0]]), origin)
    assert hit[0] and index[0] == 1 and point[0, 1] == pytest.approx(-0.3)


def test_rays_through_vertices_and_edges_hit():
    corners, verts = _grid_corners(lambda x, z: 0.2 * np.sin(x) * np.cos(z))
    edges = np.concatenate([corners[:, [0, 1]], corners[:, [1, 2]], corners[:, [2, 0]]])
    targets = np.concatenate([verts, edges.mean(axis=1)])
    origins = targets + [0.0, 3.0, 0.0]
    hit, point, _, _ = reference.raycast_down(corners, origins)
    assert hit.all()
    np.testing.assert_allclose(point, targets, atol=1e-12)


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match="corners"):
        reference.raycast_down(np.zeros((4, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="origins"):
        reference.raycast_down(np.zeros((4, 3, 3)), np.zeros((3,)))
