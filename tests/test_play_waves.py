"""`jaxwater play`'s V key: the wave term on and off without a recompile, and off is the
paper's rule bit for bit."""

from __future__ import annotations

import numpy as np

from jaxwater import WaterParams
from jaxwater import scene as S
from jaxwater.play._core import ACTIONS
from jaxwater.play._physics import ScenePhysics


def test_v_toggles_the_wave_term_without_recompiling():
    assert ACTIONS["v"] == "waves"
    click = np.array([2.0, 0.0, 2.0])
    phys = ScenePhysics(drop_slots=0)
    phys.advance((0.0, 0.0), 10, click, 10.0)
    off = phys.water_vertices().copy()
    traces = S._ADVANCE_TRACES
    phys.reset()
    phys.set_waves(True)
    assert phys.waves_on and float(phys.params.wave_speed) > 6.0
    phys.advance((0.0, 0.0), 10, click, 10.0)
    on = phys.water_vertices().copy()
    phys.reset()
    phys.set_waves(False)
    phys.advance((0.0, 0.0), 10, click, 10.0)
    again = phys.water_vertices()
    assert S._ADVANCE_TRACES == traces  # no recompile for the toggle
    assert np.array_equal(again, off)  # off again: the same bits as before
    assert np.abs(on - off).max() > 1e-3  # on: the water moves differently
    # The scene with the paper's params (no wave term traced at all) gives the same bits.
    plain = ScenePhysics(drop_slots=0)
    plain.scene = plain.scene.replace(params=WaterParams(spring=20.0, damping=5.0))
    plain.reset()
    plain.advance((0.0, 0.0), 10, click, 10.0)
    assert not plain.params.waves
    assert np.array_equal(plain.water_vertices(), off)
