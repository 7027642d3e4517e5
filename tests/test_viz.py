"""Tests of jaxwater.viz: pyvista scenes of the same arrays as the renderer, off-screen (VTK EGL)."""

from __future__ import annotations

import numpy as np
import pytest
from _render_frames import pool_frame

import jaxwater as jw
from jaxwater import viz

pytestmark = pytest.mark.gl


def test_water_polydata_carries_displacement_and_waves():
    f = pool_frame()
    mesh, v = f.mesh, f.vertices
    poly = viz.water_polydata(mesh, v)
    rest = np.asarray(mesh.rest)
    assert poly.n_points == mesh.n_vertices and poly.n_cells == len(mesh.triangles)
    np.testing.assert_allclose(poly["displacement"], np.linalg.norm(v - rest, axis=1), rtol=1e-6)
    waved = viz.water_polydata(mesh, v, f.waves, t=1.3)
    want = v[:, 1] + np.asarray(jw.wave_height(f.waves, v[:, 0], v[:, 2], 1.3))
    np.testing.assert_allclose(waved.points[:, 1], want, atol=1e-5)
    with pytest.raises(ValueError, match="finite"):
        viz.water_polydata(mesh, np.full_like(v, np.nan))


def test_body_meshes_are_placed_and_sized():
    bodies = pool_frame().bodies
    meshes = viz.body_meshes(bodies)
    assert len(meshes) == 3
    (sphere, rgb), _, (capsule, _) = meshes
    np.testing.assert_allclose(sphere.center, bodies["position"][0], atol=1e-2)
    assert sphere.bounds[1] - sphere.bounds[0] == pytest.approx(1.0, rel=0.02)  # radius 0.5
    # capsule: radius 0.5 + half-length 2 along x -> 5 units long
    assert capsule.bounds[1] - capsule.bounds[0] == pytest.approx(5.0, rel=0.02)
    assert rgb == pytest.approx(tuple(bodies["color"][0]))


def test_screenshot_shows_the_scene(tmp_path):
    f = pool_frame()
    img = viz.screenshot(
        f.mesh, f.vertices, f.bodies, path=tmp_path / "pv.png", window_size=(320, 200)
    )
    assert img.shape == (200, 320, 3) and img.dtype == np.uint8
    assert (tmp_path / "pv.png").stat().st_size > 1000
    # the mesh covers the middle (viridis colours, not the light background)
    mid = img[80:120, 140:180].reshape(-1, 3).mean(0)
    assert mid.mean() < 200
    # and the pink small sphere is drawn somewhere (red well above green)
    pinkish = (img[..., 0].astype(int) - img[..., 1] > 80) & (img[..., 2] > 120)
    assert pinkish.sum() > 20
