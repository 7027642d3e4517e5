"""The ripple layer from the simulated heights (`HeightRipples`): with a wave term the ring
the water carries shows in the layer, where the particles would draw rings only at bodies."""

from __future__ import annotations

import numpy as np
import pytest

import jaxwater as jw
from jaxwater import render as R
from jaxwater.render._ripples import HeightRipples

pytestmark = pytest.mark.gl


def test_height_layer_follows_the_travelling_ring(tmp_path):
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    n = 30
    force = np.zeros((n, 1))
    force[:3] = 40.0
    pebble = jw.Pushes(np.zeros((n, 1, 3)), np.tile([0.0, 1, 0], (n, 1, 1)), force)
    params = jw.WaterParams(damping=1.0, wave_speed=6.0)
    state, _ = jw.rollout(params, mesh, jw.WaterState.rest(mesh), pebble)
    v = np.asarray(jw.positions(mesh, state), np.float32)
    with R.Renderer(320, 240) as r:
        img = r.render(R.Frame(v, mesh, 0.6, None, None, HeightRipples(slope=0.02)), "top")
        layer = r.ripple_layer()
        x0, z0, sx, sz = r.ripple_rect
        R.save_png(tmp_path / "height_ripples.png", img)
    rows, cols = layer.shape
    z = z0 + (np.arange(rows) + 0.5) * sz / rows
    x = x0 + (np.arange(cols) + 0.5) * sx / cols
    rad = np.hypot(*np.meshgrid(x, z))  # (rows, cols)
    # the layer is the slope: bright on the ring (here near r = c t ~ 3.6), dark far outside
    ring = layer[(rad > 2.5) & (rad < 4.5)].mean()
    outside = layer[(rad > 7.0) & (rad < 7.5)].mean()
    print(f"layer on the ring {ring:.3f}, outside {outside:.3f}")
    assert ring > 0.2 and outside < 0.1 * ring
    with pytest.raises(ValueError, match="HeightRipples.slope must be finite and > 0"):
        HeightRipples(slope=0.0)
