"""The grid mesh, its normals and surface queries, and the wave function."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

import jaxwater as jw


def test_paper_pool_grid():
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    assert mesh.shape == (31, 41)
    assert mesh.rest.shape == (31 * 41, 3)
    assert mesh.triangles.shape == (2 * 30 * 40, 3)
    assert mesh.triangles.dtype == jnp.int32
    assert mesh.bounds == (-7.5, 7.5, -10.0, 10.0)
    grid = np.asarray(mesh.rest).reshape(31, 41, 3)
    np.testing.assert_allclose(grid[1, 0] - grid[0, 0], [0.5, 0, 0])
    np.testing.assert_allclose(grid[0, 1] - grid[0, 0], [0, 0, 0.5])
    assert mesh.nearest_vertex(0.0, 0.0) == 15 * 41 + 20
    assert float(jnp.abs(mesh.rest[mesh.nearest_vertex(0.0, 0.0)]).max()) == 0.0


def test_winding_is_consistent_and_upward():
    mesh = jw.grid_mesh((3.0, 2.0), 0.5)
    n = np.asarray(jw.face_normals(mesh, mesh.rest))
    np.testing.assert_allclose(n, np.tile([0, 1, 0], (n.shape[0], 1)), atol=1e-6)
    # Every interior edge appears once in each direction: one consistent orientation.
    edges = {}
    for a, b, c in np.asarray(mesh.triangles):
        for e in ((a, b), (b, c), (c, a)):
            edges[e] = edges.get(e, 0) + 1
    assert all(v == 1 for v in edges.values())
    interior = [e for e in edges if (e[1], e[0]) in edges]
    # 7 x 5 vertices: 6*4 cells, interior edges = horizontal 6*3 + vertical 5*4 + diagonals 24
    assert len(interior) == 2 * (6 * 3 + 5 * 4 + 24)
    assert int(jw.flipped_triangles(mesh, mesh.rest)) == 0
    flipped = mesh.rest.at[:, 1].set(0.0).at[:, 0].multiply(-1.0)  # mirror x: inverts all
    assert int(jw.flipped_triangles(mesh, flipped)) == mesh.triangles.shape[0]


def test_surface_on_a_tilted_plane():
    mesh = jw.grid_mesh((6.0, 6.0), 0.5)
    a, b = 0.2, -0.1
    disp = jnp.zeros_like(mesh.rest).at[:, 1].set(a * mesh.rest[:, 0] + b * mesh.rest[:, 2])
    pos = mesh.rest + disp
    rng = np.random.default_rng(0)
    x, z = rng.uniform(-2.9, 2.9, 50), rng.uniform(-2.9, 2.9, 50)
    h, n = jw.surface_at(mesh, pos, x, z)
    np.testing.assert_allclose(h, a * x + b * z, atol=1e-5)
    expect = np.array([-a, 1.0, -b]) / np.sqrt(1 + a * a + b * b)
    np.testing.assert_allclose(n, np.tile(expect, (50, 1)), atol=1e-5)
    vn = jw.vertex_normals(mesh, pos)
    np.testing.assert_allclose(vn, np.tile(expect, (mesh.n_vertices, 1)), atol=1e-5)


def test_surface_follows_sideways_displacement():
    mesh = jw.grid_mesh((6.0, 6.0), 0.25)
    # A bump whose vertices also slide sideways: x' = x + 0.1 sin(z), height = 0.3 cos(x)
    r = mesh.rest
    disp = jnp.stack([0.1 * jnp.sin(r[:, 2]), 0.3 * jnp.cos(r[:, 0]), jnp.zeros(r.shape[0])], 1)
    pos = r + disp
    xq, zq = 0.7, -0.4
    h, _ = jw.surface_at(mesh, pos, xq, zq)
    # the true surface point above (xq, zq) has rest x0 with x0 + 0.1 sin(zq) = xq; the mesh
    # is linear between vertices 0.25 apart (error <= 0.3 * 0.25^2 / 8 = 2.3e-3)
    x0 = xq - 0.1 * np.sin(zq)
    assert abs(float(h) - 0.3 * np.cos(x0)) < 2.4e-3
    # off the grid the ray meets no water
    h_out, _ = jw.surface_at(mesh, pos, 10.0, 0.0)
    assert np.isnan(float(h_out))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"spacing": 0.0}, "spacing must be finite and > 0"),
        ({"spacing": -1.0}, "spacing must be finite and > 0"),
        ({"spacing": float("nan")}, "spacing must be finite and > 0"),
        ({"size": (0.2, 5.0), "spacing": 0.5}, r"size\[0\] must be at least one cell"),
        ({"size": (5.0, -1.0)}, r"size\[1\] must be finite and >= spacing"),
        ({"size": 5.0}, "size must be a pair"),
    ],
)
def test_grid_mesh_bad_input(kwargs, match):
    with pytest.raises((ValueError, TypeError), match=match):
        jw.grid_mesh(**kwargs)


def test_waves_paper_default_and_gradient():
    w = jw.Waves.paper()
    x, z, t = np.array([0.3, -1.2]), np.array([2.0, 0.5]), 1.7
    np.testing.assert_allclose(jw.wave_height(w, x, z, t), 0.34 * np.sin(x + z + t), rtol=1e-6)
    gx, gz = jw.wave_gradient(w, x, z, t)
    np.testing.assert_allclose(gx, 0.34 * np.cos(x + z + t), rtol=1e-5)
    np.testing.assert_allclose(gz, 0.34 * np.cos(x + z + t), rtol=1e-5)
    assert float(jnp.abs(jw.wave_height(jw.Waves.none(), x, z, t)).max()) == 0.0
    with pytest.raises(ValueError, match=r"Waves.kx must have shape \(2,\)"):
        jw.Waves([0.1, 0.2], [1.0], [1.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="Waves.amplitude must be finite"):
        jw.Waves([np.nan], [1.0], [1.0], [1.0])
