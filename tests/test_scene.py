"""The scene's water is jaxwater.step's rule: with the bodies in the air, a scene with a click
evolves its water like `jaxwater.rollout` with the same two pushes (player and click)."""

from __future__ import annotations

import numpy as np

import jaxwater as jw
from jaxwater import scene as S


def test_scene_water_equals_rollout_for_a_click(x64):
    # Bodies start high above the pool: in the paper's push rule a body pushes only from its
    # first contact on, so for these few steps the click is the only push.
    scene = S.paper_pool(
        spring=17.0,
        damping=3.0,
        waves=False,
        player_position=(0.0, 500.0, -6.0),
        body_position=(0.0, 500.0, -3.0),
    )
    state = S.reset(scene)
    n = 3
    point = np.array([1.0, 0.0, 2.0])
    out = S.advance(scene, state, np.zeros(2), n, click_point=point, click_force=30.0)
    got = np.asarray(out.water.displacement)
    assert np.abs(got).max() > 1e-4  # the click did push the water
    # The click is re-cast on the surface and pushed at offset CLICK_OFFSET along its normal;
    # on water that stays nearly flat that is the point itself with the normal +y.
    prm = scene.params
    # The player pushes from the start (it is driven, not dropped): m g straight down under it.
    m = float(scene.bodies.mass[scene.player])
    pushes = jw.Pushes.at(
        [[0.0, 0.0, -6.0], point + [0, S.CLICK_OFFSET - float(prm.force_offset), 0]],
        [m * float(scene.gravity), 30.0],
    )
    want, _ = jw.rollout(prm, scene.mesh, jw.WaterState.rest(scene.mesh), pushes, n)
    want = np.asarray(want.displacement)
    # The scene re-casts both push points on the (slightly dented) surface every step; the
    # fixed points of the rollout differ from that by a few percent of the dent.
    err = np.linalg.norm(got - want) / np.linalg.norm(want)
    assert err < 0.05, err


def test_advance_checks_params_in_python_and_its_program_has_no_callback():
    """`advance` checks the parameters before the compiled call, so its program carries no
    error callback (which would keep it out of JAX's persistent compilation cache)."""
    import equinox as eqx
    import pytest

    scene = S.paper_pool(20.0, 5.0)
    st = scene.initial_state()
    f = np.float32
    ctrl = (np.zeros(2, f), np.zeros(3, f), np.asarray(0.0, f), np.asarray(1, np.int32))
    assert "callback" not in S._advance.lower(scene, st, *ctrl).as_text()
    # The checks still fire, in Python: an unstable spring set behind the constructor's back.
    bad = eqx.tree_at(lambda s: s.params.spring, scene, np.float32(1e5))
    with pytest.raises(ValueError, match="dt \\* sqrt\\(spring\\) must be < 2"):
        S.advance(bad, st, (0.0, 0.0), 1)


def test_concrete_simulate_checks_params_in_python_and_its_program_has_no_callback():
    """A concrete `simulate` checks the parameters before the compiled call, so its program
    (what the experiments and the figures run) stays in JAX's persistent compilation cache;
    a traced one keeps the checks inside."""
    import equinox as eqx
    import pytest

    scene = S.paper_pool(20.0, 5.0)
    st = scene.initial_state()
    ctrl = S.Controls.idle(4)
    lowered = S._simulate.lower(scene, ctrl, st, 4, 4, None, traced_checks=False)
    assert "callback" not in lowered.as_text()
    assert "callback" in S._simulate.lower(scene, ctrl, st, 4, 4, None).as_text()
    bad = eqx.tree_at(lambda s: s.params.spring, scene, np.float32(1e5))
    with pytest.raises(ValueError, match="dt \\* sqrt\\(spring\\) must be < 2"):
        S.simulate(bad, ctrl, record=None)
