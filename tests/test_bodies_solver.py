"""The impulse solver's two implementations (issue 3, speed work): one-hot sums for few
contacts x bodies, gathers/scatters above `bodies._ONE_HOT_MAX`; they must agree, and
both must conserve momentum on body pairs."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from jaxwater import bodies as B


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


@pytest.mark.parametrize("n_bodies, n_world, n_pairs", [(3, 7, 11), (8, 20, 30)])
def test_one_hot_and_scatter_solvers_agree(x64, n_bodies, n_world, n_pairs):
    rng = np.random.default_rng(n_bodies)
    con = _contacts(rng, n_bodies, n_world, n_pairs)
    v, w, inv_m, inv_i = _bodies(rng, n_bodies)
    assert con["a"].size * n_bodies <= B._ONE_HOT_MAX  # this call takes the one-hot path
    one_hot = B.solve_velocities(v, w, inv_m, inv_i, con, 4)
    scatter = B._solve_scatter(v, w, inv_m, inv_i, con, 4)
    for x, y in zip(one_hot, scatter, strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-10, atol=1e-12)
    assert float(jnp.max(jnp.abs(one_hot[0] - v))) > 1e-3  # the impulses did something


def test_large_scenes_take_the_scatter_path_and_conserve_momentum(x64):
    rng = np.random.default_rng(7)
    n = 16
    con = _contacts(rng, n, 0, 200)  # body pairs only: total momentum is conserved
    assert con["a"].size * n > B._ONE_HOT_MAX
    v, w, inv_m, inv_i = _bodies(rng, n)
    v1, _, lam = B.solve_velocities(v, w, inv_m, inv_i, con, 4)
    p0 = np.sum(np.asarray(v) / np.asarray(inv_m)[:, None], 0)
    p1 = np.sum(np.asarray(v1) / np.asarray(inv_m)[:, None], 0)
    np.testing.assert_allclose(p1, p0, atol=1e-10)
    assert float(jnp.max(lam)) > 0.0
