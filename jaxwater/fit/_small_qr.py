"""Least squares with a few columns, in plain JAX ops (no LAPACK custom calls).

Part of `jaxwater.fit`. The fit's Levenberg-Marquardt solves (m + n) x n damped systems
with n <= 4 free parameters. lineax's QR does that with LAPACK's geqrf/ormqr custom calls,
and a program that holds LAPACK calls makes JAX load scipy.linalg (~0.5 s) before it runs:
most of the start-up of a second process whose programs come from the start-up cache
(`_cache`). Householder QR written out for n columns costs nothing measurable here next
to the rollouts, and keeps the fit's programs free of custom calls.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp

__all__ = ["householder", "lstsq", "min_norm", "small_qr_solver"]


def householder(a):
    """Householder QR of a tall (m, n) matrix, n small (unrolled over columns).

    Returns (vs, r): the n unit reflector vectors, each (m,) with zeros above its row,
    and the (n, n) upper-triangular R, so that H_{n-1} ... H_0 a = [R; 0] with
    H_k = I - 2 v_k v_k^T. A zero column gives a zero reflector (H_k = I) and a zero
    diagonal entry in R.
    """
    m, n = a.shape
    if m < n:
        raise ValueError(f"householder needs a tall matrix (m >= n); got {a.shape}")
    rows = jnp.arange(m)
    vs = []
    for k in range(n):
        x = jnp.where(rows >= k, a[:, k], 0.0)
        norm = jnp.sqrt(jnp.sum(x * x))
        alpha = jnp.where(a[k, k] >= 0, -norm, norm)
        v = x.at[k].add(-alpha)
        vnorm = jnp.sqrt(jnp.sum(v * v))
        v = jnp.where(vnorm > 0, v / jnp.where(vnorm > 0, vnorm, 1.0), 0.0)
        a = a - 2.0 * jnp.outer(v, v @ a)
        vs.append(v)
    return vs, jnp.triu(a[:n, :n])


def _apply_qt(vs, b):
    for v in vs:
        b = b - 2.0 * v * (v @ b)
    return b


def _apply_q(vs, b):
    for v in reversed(vs):
        b = b - 2.0 * v * (v @ b)
    return b


def _solve_upper(r, b, transpose: bool):
    """r x = b (or r^T x = b) by substitution; a zero pivot gives 0 for that unknown."""
    n = r.shape[0]
    x = [None] * n
    order = range(n) if transpose else reversed(range(n))
    for i in order:
        others = [(j, r[j, i] if transpose else r[i, j]) for j in range(n) if x[j] is not None]
        s = b[i] - sum((c * x[j] for j, c in others), jnp.zeros((), b.dtype))
        d = r[i, i]
        x[i] = jnp.where(d != 0, s / jnp.where(d != 0, d, 1.0), 0.0)
    return jnp.stack(x)


def lstsq(a, b):
    """argmin_x |a x - b| for a tall, full-rank (m, n) ``a`` (Householder QR)."""
    vs, r = householder(a)
    n = a.shape[1]
    return _solve_upper(r, _apply_qt(vs, b)[:n], transpose=False)


def min_norm(a, b):
    """The least-norm x with a^T x = b, for a tall, full-rank (m, n) ``a`` (b: (n,))."""
    vs, r = householder(a)
    y = _solve_upper(r, b, transpose=True)
    pad = jnp.zeros((a.shape[0],), y.dtype).at[: a.shape[1]].set(y)
    return _apply_q(vs, pad)


@functools.lru_cache(maxsize=1)
def small_qr_solver():
    """A lineax linear solver running `lstsq` / `min_norm` (built on first use, so that
    importing `jaxwater.fit` does not import lineax)."""
    import equinox as eqx
    import lineax as lx
    from lineax._solver.misc import (
        pack_structures,
        ravel_vector,
        transpose_packed_structures,
        unravel_solution,
    )

    class SmallQR(lx.AbstractLinearSolver):
        """Householder QR in plain JAX ops, for operators with few columns (or rows)."""

        def init(self, operator, options):
            del options
            a = operator.as_matrix()
            wide = a.shape[1] > a.shape[0]
            return (a.T if wide else a), eqx.internal.Static(wide), pack_structures(operator)

        def compute(self, state, vector, options):
            del options
            a, wide, packed = state
            b = ravel_vector(vector, packed)
            x = min_norm(a, b) if wide.value else lstsq(a, b)
            return unravel_solution(x, packed), lx.RESULTS.successful, {}

        def transpose(self, state, options):
            a, wide, packed = state
            return (a, eqx.internal.Static(not wide.value), transpose_packed_structures(packed)), {}

        def conj(self, state, options):
            del options
            if jnp.iscomplexobj(state[0]):
                raise NotImplementedError("SmallQR is for real operators")
            return state, {}

        def assume_full_rank(self):
            return True

    return SmallQR()
