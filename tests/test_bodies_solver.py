"""The contact solver (`bodies.solve_velocities`, projected Jacobi on the contacts' dense
Jacobian) against its plain NumPy oracle (`reference.solve_contacts`), and the conservation
of momentum on body pairs."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxwater import bodies as B
from jaxwater import reference


def _contacts(rng, n_bodies: int, n_world: int, n_pairs: int):
    a_w = rng.integers(0, n_bodies, n_world)
    pa = rng.integers(0, n_bodies - 1, n_pairs)
    pb = pa + 1 + rng.integers(0, n_bodies - 1 - pa)  # a different, later body
    a = np.concatenate([a_w, pa]).astype(np.int32)
    b = np.concatenate([np.full(n_world, n_bodies), pb]).astype(np.int32)
    c = a.size
    nrm = rng.normal(size=(c, 3)) + np.array([0.0, 2.0, 0.0])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    vs = rng.normal(size=(c, 3))
    vs[n_world:] = 0.0
    return {
        "a": a,
        "b": b,
        "ra": jnp.asarray(rng.normal(size=(c, 3)) * 0.5),
        "rb": jnp.asarray(rng.normal(size=(c, 3)) * 0.5 * (b < n_bodies)[:, None]),
        "n": jnp.asarray(nrm),
        "vs": jnp.asarray(vs),
        "target": jnp.asarray(np.abs(rng.normal(size=c))),
        "on": jnp.asarray(rng.random(c) < 0.8),
        "mu": jnp.asarray(rng.random(c)),
    }


def _bodies(rng, n):
    v = jnp.asarray(rng.normal(size=(n, 3)))
    w = jnp.asarray(rng.normal(size=(n, 3)))
    inv_m = jnp.asarray(1.0 / rng.uniform(0.5, 2.0, n))
    r = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    inv_i = jnp.asarray(r @ (np.eye(3) * rng.uniform(0.5, 2.0, (n, 1, 3))) @ np.swapaxes(r, 1, 2))
    return v, w, inv_m, inv_i


@pytest.mark.parametrize(
    ("n_bodies", "n_world", "n_pairs", "iterations"), [(3, 7, 11, 4), (8, 20, 30, 4), (3, 5, 4, 1)]
)
def test_solver_is_the_numpy_oracles_rule(x64, n_bodies, n_world, n_pairs, iterations):
    rng = np.random.default_rng(n_bodies + iterations)
    con = _contacts(rng, n_bodies, n_world, n_pairs)
    v, w, inv_m, inv_i = _bodies(rng, n_bodies)
    got = B.solve_velocities(v, w, inv_m, inv_i, con, iterations)
    want = reference.solve_contacts(v, w, inv_m, inv_i, con, iterations)
    for x, y in zip(got, want, strict=True):
        np.testing.assert_allclose(np.asarray(x), y, rtol=1e-10, atol=1e-12)
    assert float(jnp.max(jnp.abs(got[0] - v))) > 1e-3  # the impulses did something


def test_impulses_conserve_momentum_and_stay_in_the_friction_cone(x64):
    rng = np.random.default_rng(7)
    n = 16
    con = _contacts(rng, n, 0, 200)  # body pairs only: total momentum is conserved
    v, w, inv_m, inv_i = _bodies(rng, n)
    v1, _, lam = B.solve_velocities(v, w, inv_m, inv_i, con, 4)
    p0 = np.sum(np.asarray(v) / np.asarray(inv_m)[:, None], 0)
    p1 = np.sum(np.asarray(v1) / np.asarray(inv_m)[:, None], 0)
    np.testing.assert_allclose(p1, p0, atol=1e-10)
    assert float(jnp.max(lam)) > 0.0 and float(jnp.min(lam)) >= 0.0


def test_a_resting_contact_stops_the_approach_exactly(x64):
    """One body falling onto the world at speed 2 with target 0: one sweep stops it along
    the normal (closed form: the impulse is m * 2)."""
    con = {
        "a": np.array([0], np.int32),
        "b": np.array([1], np.int32),
        "ra": jnp.zeros((1, 3)),
        "rb": jnp.zeros((1, 3)),
        "n": jnp.asarray([[0.0, 1.0, 0.0]]),
        "vs": jnp.zeros((1, 3)),
        "target": jnp.zeros(1),
        "on": jnp.ones(1, bool),
        "mu": jnp.zeros(1),
    }
    v, _, lam = B.solve_velocities(
        jnp.asarray([[0.5, -2.0, 0.0]]),
        jnp.zeros((1, 3)),
        jnp.asarray([0.5]),
        jnp.eye(3)[None],
        con,
        1,
    )
    np.testing.assert_allclose(np.asarray(v), [[0.5, 0.0, 0.0]], atol=1e-12)
    assert float(lam[0]) == pytest.approx(4.0)  # m = 2
