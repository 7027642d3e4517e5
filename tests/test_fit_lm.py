"""The fit's solver parts: optimistix's Levenberg-Marquardt with the fit's stopping rule, and
JAX's persistent compilation cache across processes."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
import pytest

import jaxwater as jw
from jaxwater.fit._solve import levenberg_marquardt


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
def test_lm_stop_ends_at_the_tight_optimum(start):
    """A fit whose optimum keeps a residual (noise), in float32: the fit's tolerances end at
    the optimum of tight ones, in no more steps, where no step can gain any more."""
    res = _decay_problem(0.05)
    y0 = jnp.asarray(start, jnp.float32)
    ours = optx.least_squares(res, levenberg_marquardt(), y0, max_steps=200, throw=False)
    tight = optx.least_squares(
        res, levenberg_marquardt(rtol=1e-5, atol=1e-6), y0, max_steps=200, throw=False
    )
    assert ours.result == optx.RESULTS.successful
    np.testing.assert_allclose(np.asarray(ours.value), np.asarray(tight.value), rtol=2e-4)
    assert int(ours.stats["num_steps"]) <= int(tight.stats["num_steps"])
    # At the stop no Gauss-Newton step gains more than float32 resolves (NumPy, float64),
    # and the loss is the tight fit's to 1e-6.
    f = np.asarray(res(ours.value, None), float)
    jac = np.asarray(jax.jacfwd(lambda p: res(p, None))(ours.value), float)
    step = np.linalg.lstsq(jac, f, rcond=None)[0]
    assert np.sum((jac @ step) ** 2) <= 1e-5 * np.sum(f * f)
    f_tight = np.asarray(res(tight.value, None), float)
    assert np.sum(f * f) <= np.sum(f_tight * f_tight) * (1 + 1e-6)


@pytest.mark.parametrize("push", ["fixed", "recast"])
def test_lm_stop_on_a_noisy_settling_curve_saves_the_steps_that_chase_round_off(push):
    """The fit's own problem (a landing curve with 2 % noise, float32, bounded transform):
    with the push at a fixed point, tolerances of 1e-5 / 1e-6 take about twice the steps to
    the same optimum; under the pool's rule (re-cast, the default) they reach it in the same
    number of steps, so the fit's tolerances cost nothing there either."""
    import equinox as eqx

    from jaxwater._water import _params_from
    from jaxwater.fit import SettlingTest, probe_curve, probe_curve_np
    from jaxwater.fit._solve import one_pass_jacobian

    test = SettlingTest(kind="landing", mass=2.0, duration=10.0, pool=(4.0, 4.0), push=push)
    mesh = test.mesh()
    _, y = probe_curve_np(test, jw.WaterParams(30.0, 4.0, 1.0, 0.02))
    y = y + 0.02 * np.max(np.abs(y)) * np.random.default_rng(4).standard_normal(y.shape)
    lo, hi = jnp.array([5.0, 0.5]), jnp.array([100.0, 30.0])

    def theta(z):
        return lo * (hi / lo) ** jax.nn.sigmoid(z)

    def res(z, _):
        s, c = theta(z)
        p = _params_from(s, c, jnp.float32(1.0), jnp.float32(0.02))
        depth = probe_curve(test, p, mesh, len(y) - 1, checked=False)[1]
        return (depth - jnp.asarray(y, jnp.float32)) / float(np.max(np.abs(y)))

    res = one_pass_jacobian(res)
    f = np.log(np.array([12.0, 10.0]) / np.array([5.0, 0.5])) / np.log(np.array([20.0, 60.0]))
    z0 = jnp.asarray(np.log(f / (1 - f)), jnp.float32)

    def solve(solver):
        run = eqx.filter_jit(lambda z: optx.least_squares(res, solver, z, max_steps=100))
        sol = run(z0)
        r = np.asarray(res(sol.value, None), float)
        return np.asarray(theta(sol.value)), int(sol.stats["num_steps"]), np.sum(r * r)

    p, n, loss = solve(levenberg_marquardt())
    p_tight, n_tight, loss_tight = solve(levenberg_marquardt(rtol=1e-5, atol=1e-6))
    np.testing.assert_allclose(p, p_tight, rtol=1e-5)
    assert loss <= loss_tight * (1 + 1e-6)
    assert n <= (0.7 if push == "fixed" else 1.0) * n_tight, (n, n_tight)


def test_lm_stop_does_not_stop_short_of_an_exact_fit(x64):
    """Zero-residual optimum: the fit's tolerances still reach the truth."""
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
    print(repr((r.params["spring"], r.params["damping"], r.success)))
    """
)


def test_second_process_finds_every_fit_program_in_the_persistent_cache(tmp_path):
    """JAX's persistent compilation cache end to end, in real processes: the first fills it;
    the second compiles nothing new (it adds no entry) and fits the same."""
    import ast

    outs, entries = [], []
    for _ in range(2):
        p = subprocess.run(
            [sys.executable, "-c", _SECOND, str(tmp_path)],
            capture_output=True,
            text=True,
            check=True,
            timeout=600,
        )
        outs.append(ast.literal_eval(p.stdout.strip().splitlines()[-1]))
        entries.append(sorted(f.name for f in tmp_path.rglob("*") if f.is_file()))
    assert len(entries[0]) >= 3  # the solver, the fresh-rollout check, ...
    assert entries[1] == entries[0]
    assert outs[1] == outs[0] and outs[0][2] is True


def test_nm_stop_resolves_the_metrics_far_inside_their_tolerances(monkeypatch):
    """The polish's stopping rule (`NM_RTOL`, `NM_ATOL`: a thousandth of the loss, whose unit
    is one tolerance squared, and of the parameters' logits): it ends where a tight rule
    (1e-6) ends, to a small fraction of each metric's tolerance, in fewer steps."""
    import jaxwater.fit as jf
    from jaxwater.fit import _solve

    tg = jf.target_from_dict(
        {
            "test": {"kind": "landing", "mass": 2.0, "duration": 3.0, "pool": [4.0, 4.0]},
            "target": {"overshoot": 0.1, "settling_time": 1.0},
            "free": {"spring": [5.0, 100.0], "damping": [0.5, 30.0]},
        }
    )
    ours = jf.fit(tg, progress=False)
    # The compiled solver is kept per spec, not per tolerance: drop it around the tight fit.
    _solve._solver.cache_clear()
    monkeypatch.setattr(_solve, "NM_RTOL", 1e-6)
    monkeypatch.setattr(_solve, "NM_ATOL", 1e-6)
    try:
        tight = jf.fit(tg, progress=False)
    finally:
        _solve._solver.cache_clear()
    assert ours.success and tight.success
    for k in tg.metrics:
        gap = abs(tg.error(k, ours.metrics[k]) - tg.error(k, tight.metrics[k]))
        assert gap <= 0.05 * tg.tolerance(k), (k, ours.metrics[k], tight.metrics[k])
    for k in tg.free:
        assert ours.params[k] == pytest.approx(tight.params[k], rel=2e-3), k
    assert ours.solver["nm_steps"] < tight.solver["nm_steps"]
