"""The surface fit (`jaxwater.fit.fit_surface`) recovers a hidden wave speed, with spring,
damping and force_offset, from a far start."""

from __future__ import annotations

import numpy as np
import pytest

import jaxwater as jw
from jaxwater.fit import fit_surface


def test_fit_recovers_hidden_wave_speed_from_a_far_start():
    mesh = jw.grid_mesh((6.0, 6.0), 0.5)
    pushes = jw.Pushes.at([[0.3, 0.0, -0.2]], [10.0])
    truth = {"spring": 20.0, "damping": 2.0, "force_offset": 1.0, "wave_speed": 3.0}
    idx = np.arange(0, mesh.n_vertices, 5)  # probes: every fifth vertex
    _, target = jw.rollout(
        jw.WaterParams(**truth),
        mesh,
        jw.WaterState.rest(mesh),
        pushes,
        60,
        record=jw.probe(idx),
        every=2,
    )
    start = {"spring": 5.0, "damping": 0.5, "force_offset": 0.5, "wave_speed": 1.0}
    fit = fit_surface(target, mesh, pushes, every=2, indices=idx, start=start)
    print(fit.params, fit.steps, fit.rms)
    assert fit.result == ""
    assert abs(fit.params["wave_speed"] / truth["wave_speed"] - 1) < 0.02
    for k in ("spring", "damping", "force_offset"):
        assert abs(fit.params[k] / truth[k] - 1) < 0.02, k
    assert fit.rms < 1e-4 * fit.rms_target


def test_fit_surface_refuses_bad_input():
    mesh = jw.grid_mesh((2.0, 2.0), 0.5)
    pushes = jw.Pushes.none()
    with pytest.raises(ValueError, match=r"target must be \(n_out, P\)"):
        fit_surface(np.zeros(3), mesh, pushes)
    with pytest.raises(ValueError, match=r"start wave_speed must be in \(0, 16.25\)"):
        fit_surface(np.zeros((3, 25)), mesh, pushes, start={"wave_speed": 20.0})
    with pytest.raises(ValueError, match="unknown parameters"):
        fit_surface(np.zeros((3, 25)), mesh, pushes, start={"mass": 1.0})
