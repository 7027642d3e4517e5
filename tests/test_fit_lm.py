"""The fit's solver parts: the LAPACK-free small QR, the Levenberg-Marquardt stop when the
Gauss-Newton step can gain nothing more, and a second process's light start-up."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
import pytest

from jaxwater.fit._fit import levenberg_marquardt
from jaxwater.fit._small_qr import householder, lstsq, min_norm, small_qr_solver


@pytest.mark.parametrize("shape", [(7, 1), (12, 2), (503, 3), (40, 4), (4, 4)])
def test_small_qr_matches_numpy(x64, shape):
    rng = np.random.default_rng(shape[0] * 10 + shape[1])
    a = rng.standard_normal(shape) * np.logspace(0, 3, shape[1])  # columns of unlike scale
    b = rng.standard_normal(shape[0])
    x = np.asarray(lstsq(jnp.asarray(a), jnp.asarray(b)))
    np.testing.assert_allclose(x, np.linalg.lstsq(a, b, rcond=None)[0], rtol=1e-10, atol=1e-12)
    c = rng.standard_normal(shape[1])
    y = np.asarray(min_norm(jnp.asarray(a), jnp.asarray(c)))
    np.testing.assert_allclose(y, np.linalg.pinv(a.T) @ c, rtol=1e-9, atol=1e-12)
    vs, r = householder(jnp.asarray(a))
    q_t_a = np.asarray(a)
    for v in vs:
        v = np.asarray(v)
        q_t_a = q_t_a - 2.0 * np.outer(v, v @ q_t_a)
    np.testing.assert_allclose(q_t_a[: shape[1]], np.asarray(r), atol=1e-9 * np.abs(a).max())
    np.testing.assert_allclose(q_t_a[shape[1] :], 0.0, atol=1e-9 * np.abs(a).max())


def test_small_qr_zero_column_and_bad_shape(x64):
    a = np.array([[1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])
    x = np.asarray(lstsq(jnp.asarray(a), jnp.asarray([1.0, 2.0, 3.0])))
    np.testing.assert_allclose(x, [1.0, 0.0], atol=1e-12)  # the zero column's unknown is 0
    with pytest.raises(ValueError, match="tall"):
        householder(jnp.ones((2, 3)))


def test_small_qr_as_a_lineax_solver(x64):
    rng = np.random.default_rng(3)
    a = rng.standard_normal((30, 3))
    b = rng.standard_normal(30)
    op = lx.MatrixLinearOperator(jnp.asarray(a))
    sol = lx.linear_solve(op, jnp.asarray(b), small_qr_solver())
    ref = lx.linear_solve(op, jnp.asarray(b), lx.QR())
    np.testing.assert_allclose(np.asarray(sol.value), np.asarray(ref.value), rtol=1e-10)
    # The transposed (wide) system: least-norm solution, as lineax's QR gives it.
    c = jnp.asarray(rng.standard_normal(3))
    sol_t = lx.linear_solve(op.T, c, small_qr_solver())
    ref_t = lx.linear_solve(op.T, c, lx.QR())
    np.testing.assert_allclose(np.asarray(sol_t.value), np.asarray(ref_t.value), rtol=1e-9)
    # And it differentiates (lineax's linear_solve JVP uses the transpose).
    g = jax.grad(lambda s: jnp.sum(lx.linear_solve(op, s * b, small_qr_solver()).value))(1.0)
    np.testing.assert_allclose(float(g), float(np.sum(np.linalg.lstsq(a, b, rcond=None)[0])))


def _decay_problem(noise, seed=0):
    t = jnp.linspace(0.0, 4.0, 200)
    truth = jnp.array([1.5, 0.8])
    rng = np.random.default_rng(seed)
    y = truth[0] * jnp.exp(-truth[1] * t) * jnp.cos(3.0 * t)
    y = y + noise * jnp.asarray(rng.standard_normal(t.shape), y.dtype)

    def res(p, _):
        return p[0] * jnp.exp(-p[1] * t) * jnp.cos(3.0 * t) - y

    return res


@pytest.mark.parametrize("start", [(0.3, 0.1), (4.0, 3.0), (1.0, 2.0)])
def test_lm_gain_stop_ends_at_the_same_optimum_in_fewer_steps(start):
    """A fit whose optimum keeps a residual (noise): optimistix's own stop chases round-off;
    the gain stop ends as soon as no step can lower the loss, at the same optimum."""
    res = _decay_problem(0.05)
    y0 = jnp.asarray(start, jnp.float32)
    ours = optx.least_squares(res, levenberg_marquardt(), y0, max_steps=200, throw=False)
    plain = optx.least_squares(
        res, optx.LevenbergMarquardt(rtol=1e-5, atol=1e-6), y0, max_steps=200, throw=False
    )
    assert ours.result == optx.RESULTS.successful
    np.testing.assert_allclose(np.asarray(ours.value), np.asarray(plain.value), rtol=2e-4)
    assert int(ours.stats["num_steps"]) <= int(plain.stats["num_steps"])
    # At the stop no Gauss-Newton step gains more than float32 resolves (NumPy, float64),
    # and the loss is the plain LM's to 1e-6.
    f = np.asarray(res(ours.value, None), float)
    jac = np.asarray(jax.jacfwd(lambda p: res(p, None))(ours.value), float)
    step = np.linalg.lstsq(jac, f, rcond=None)[0]
    assert np.sum((jac @ step) ** 2) <= 1e-5 * np.sum(f * f)
    f_plain = np.asarray(res(plain.value, None), float)
    assert np.sum(f * f) <= np.sum(f_plain * f_plain) * (1 + 1e-6)


def test_lm_gain_stop_does_not_stop_short_of_an_exact_fit(x64):
    """Zero-residual optimum: the Gauss-Newton model promises all of the loss until the
    fit is exact, so the gain stop never ends it early; it reaches the truth."""
    res = _decay_problem(0.0)
    sol = optx.least_squares(
        res, levenberg_marquardt(), jnp.asarray([0.3, 0.1]), max_steps=200, throw=False
    )
    assert sol.result == optx.RESULTS.successful
    np.testing.assert_allclose(np.asarray(sol.value), [1.5, 0.8], rtol=1e-8)


_SECOND = textwrap.dedent(
    """
    import sys
    import jaxwater.fit as jf
    jf.enable_compilation_cache(sys.argv[1])
    tg = jf.target_from_dict({
        "test": {"kind": "landing", "mass": 2.0, "duration": 3.0,
                 "pool": [4.0, 4.0], "spacing": 0.5},
        "target": {"overshoot": 0.1, "settling_time": 1.0},
        "free": {"spring": [5.0, 100.0], "damping": [0.5, 30.0]},
    })
    r = jf.fit(tg, progress=False)
    from jaxwater.fit import _cache
    heavy = sorted(m for m in ("optimistix", "lineax", "scipy.linalg") if m in sys.modules)
    print(repr((r.params["spring"], r.params["damping"], _cache.STATS["traced"], heavy)))
    """
)


def test_second_process_loads_the_fit_without_tracing_or_heavy_imports(tmp_path):
    """The start-up cache end to end, in real processes: the first fills it; the second
    traces nothing and imports neither optimistix nor scipy.linalg (the exported programs
    hold no custom calls, so JAX's LAPACK set-up is skipped), and fits the same."""
    import ast

    outs = []
    for _ in range(2):
        p = subprocess.run(
            [sys.executable, "-c", _SECOND, str(tmp_path)],
            capture_output=True,
            text=True,
            check=True,
            timeout=600,
        )
        outs.append(ast.literal_eval(p.stdout.strip().splitlines()[-1]))
    (s1, d1, traced1, _), (s2, d2, traced2, heavy2) = outs
    assert traced1 >= 2 and traced2 == 0
    assert heavy2 == []
    assert (s2, d2) == (s1, d1)
