"""Tests of jaxwater.figures: frames of a simulation for the renderer (`scene` -> `Frame`)."""

from __future__ import annotations

import numpy as np
import pytest

from jaxwater import figures, scene
from jaxwater import render as R

pytestmark = pytest.mark.gl


def test_frame_of_a_scene_state_is_its_arrays():
    sc = scene.paper_pool(20.0, body="both")
    state = scene.advance(sc, sc.initial_state(), move=(1.0, 0.0), n_steps=10)
    f = figures.frame(sc, state, ripples=R.Ripples())
    np.testing.assert_array_equal(f.vertices, scene.water_vertices(sc, state))
    for k, a in scene.body_arrays(sc, state).items():
        np.testing.assert_array_equal(f.bodies[k], a)
    assert f.mesh is sc.mesh and f.waves is sc.waves and f.t == pytest.approx(float(state.t))
    assert isinstance(f.ripples, R.Ripples)


def test_example_scene_draws_the_pool_and_its_bodies():
    f = figures.example_scene(spring=20.0, seconds=1.0)
    assert f.t == pytest.approx(1.0)
    assert len(f.bodies["kind"]) >= 2 and np.abs(f.vertices - np.asarray(f.mesh.rest)).max() > 0.05
    with R.Renderer(320, 180) as r:
        img = r.render(f, "top").astype(int)
        plain = r.render(f, "top", bodies=None).astype(int)
        (col, row), *_ = r.project(f.bodies["position"][:1], "top").round().astype(int)
    # the first body is drawn where the camera projects it, in its own colour
    assert np.abs(img - plain).sum(-1).max() > 60
    assert np.abs(img[row, col] - plain[row, col]).sum() > 30
