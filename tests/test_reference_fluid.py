"""The shallow-water reference against its closed forms: ring speed, a mode's dispersion,
the settled dent under a body, and its stability check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from jaxwater import reference_fluid as rf


def test_ring_runs_at_sqrt_g_depth():
    n, h = 161, 0.1
    sw = rf.ShallowWater((n, n), h, depth=0.1, damping=0.0, dt=0.01)  # c = 0.99, Courant 0.1
    x = (np.arange(n) - n // 2) * h
    r2 = x[:, None] ** 2 + x[None, :] ** 2
    eta = sw.run(500, eta0=0.05 * np.exp(-r2 / (2 * 0.3**2)), every=125)
    times = np.array([2.5, 3.75, 5.0])
    radii = []
    for k in (1, 2, 3):
        row = eta[k].reshape(n, n)[n // 2 :, n // 2]
        i = int(np.argmax(row[2:-1])) + 2
        a, b, c = row[i - 1 : i + 2]
        radii.append((i + 0.5 * (a - c) / (a - 2 * b + c)) * h)
    speed = np.polyfit(times, radii, 1)[0]
    assert abs(speed / sw.c - 1) < 0.03, (speed, sw.c)


@pytest.mark.parametrize("damping", [0.0, 0.4])
def test_a_wall_mode_rings_and_decays_as_its_closed_form(damping):
    n, h, m = 40, 0.25, 3
    sw = rf.ShallowWater((n, 3), h, depth=1.0, damping=damping, dt=0.002)
    i = np.arange(n)
    shape = np.cos(math.pi * m * (i + 0.5) / n)
    eta0 = np.repeat(shape[:, None], 3, axis=1)
    steps = 2000
    eta = sw.run(steps, eta0=eta0)[:, : 3 * n : 3] @ shape / (shape @ shape)  # mode amplitude
    t = sw.dt * np.arange(1, steps + 1)
    omega, decay = rf.mode(n, m, h, 1.0, damping)
    # Started from rest at amplitude 1: a(t) = e^{-decay t} (cos wt + decay / w sin wt).
    want = np.exp(-decay * t) * (np.cos(omega * t) + decay / omega * np.sin(omega * t))
    assert np.abs(eta - want).max() < 0.02, np.abs(eta - want).max()


def test_a_held_sphere_settles_to_its_submerged_column():
    n, h = 41, 0.25
    sw = rf.ShallowWater((n, n), h, depth=1.0, damping=2.0, dt=0.02)
    x = (np.arange(n) - n // 2) * h
    xx, zz = np.meshgrid(x, x, indexing="ij")
    head = rf.sphere_head(xx, zz, (0.0, 0.0, 0.0), 0.5)  # half submerged
    fine = np.linspace(-0.6, 0.6, 601)
    fx, fz = np.meshgrid(fine, fine, indexing="ij")
    vol = rf.sphere_head(fx, fz, (0.0, 0.0, 0.0), 0.5).sum() * (fine[1] - fine[0]) ** 2
    assert abs(vol / (2 / 3 * math.pi * 0.5**3) - 1) < 1e-3  # the half sphere's volume
    eta = sw.run(1500, head=head)[-1].reshape(n, n)
    np.testing.assert_allclose(eta, -head + head.mean(), atol=1e-6)  # mass is conserved
    assert abs(eta.sum()) < 1e-9


def test_refuses_unstable_and_bad_settings():
    with pytest.raises(ValueError, match=r"CFL.*largest stable dt is 0.058684 s"):
        rf.ShallowWater((5, 5), 0.5, depth=3.7, dt=0.06)
    with pytest.raises(ValueError, match="ShallowWater.depth must be finite and > 0"):
        rf.ShallowWater((5, 5), 0.5, depth=-1.0)
    with pytest.raises(ValueError, match="ShallowWater.damping"):
        rf.ShallowWater((5, 5), 0.5, damping=-1.0)
