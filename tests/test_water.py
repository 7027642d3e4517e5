"""The water solver against the NumPy reference, closed forms and finite differences."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwater as jw
from jaxwater import reference


def _random_case(rng, mesh, k):
    pts = np.column_stack([rng.uniform(-3, 3, k), rng.uniform(-0.5, 0.2, k), rng.uniform(-4, 4, k)])
    nrm = rng.normal(size=(k, 3)) * 0.3 + [0, 1, 0]
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    forces = rng.uniform(0, 30, k)
    return pts, nrm, forces


@pytest.mark.parametrize("use_x64", [False, True], ids=["float32", "float64"])
def test_step_matches_numpy_reference(use_x64):
    rng = np.random.default_rng(0)
    with jax.enable_x64(use_x64):
        mesh = jw.grid_mesh((6.0, 8.0), 0.5)
        rest = np.asarray(mesh.rest, dtype=np.float64)
        worst = 0.0
        step = jax.jit(jw.step)
        for trial in range(3):
            spring = rng.uniform(5, 60)
            damping = rng.uniform(0, 10)
            offset = rng.uniform(0.2, 1.5)
            dt = 0.5 * jw.largest_stable_dt(spring, damping)
            params = jw.WaterParams(spring, damping, offset, dt)
            k = (1, 4, 7)[trial]
            pts, nrm, f = _random_case(rng, mesh, k)
            pushes = jw.Pushes(pts, nrm, f)
            state = jw.WaterState.rest(mesh)
            u = np.zeros_like(rest)
            v = np.zeros_like(rest)
            for _ in range(120):
                state = step(params, mesh, state, pushes)
                u, v = reference.water_step(rest, u, v, pts, nrm, f, spring, damping, offset, dt)
            scale = max(np.abs(u).max(), 1e-9)
            err = max(
                np.abs(np.asarray(state.displacement) - u).max(),
                np.abs(np.asarray(state.velocity) - v).max() * dt,
            )
            worst = max(worst, err / scale)
        assert state.displacement.dtype == (jnp.float64 if use_x64 else jnp.float32)
    print(f"max relative |jax - numpy| over 120 steps ({'f64' if use_x64 else 'f32'}): {worst:.3g}")
    assert worst < (1e-11 if use_x64 else 2e-5)


def test_rollout_equals_repeated_steps_and_records():
    mesh = jw.grid_mesh((4.0, 4.0), 0.5)
    params = jw.WaterParams(spring=20, damping=2)
    rng = np.random.default_rng(1)
    pts, nrm, f = _random_case(rng, mesh, 3)
    timed = jw.Pushes(
        np.repeat(pts[None], 40, 0) + rng.normal(size=(40, 3, 3)) * 0.1,
        np.repeat(nrm[None], 40, 0),
        np.repeat(f[None], 40, 0) * rng.uniform(0, 1, (40, 3)),
    )
    state = jw.WaterState.rest(mesh)
    by_hand = state
    for i in range(40):
        p_i = jw.Pushes(timed.points[i], timed.normals[i], timed.forces[i])
        by_hand = jw.step(params, mesh, by_hand, p_i)
    final, traj = jw.rollout(params, mesh, state, timed, record="state", every=4)
    np.testing.assert_allclose(final.displacement, by_hand.displacement, rtol=1e-5, atol=1e-7)
    assert traj.displacement.shape == (10, mesh.n_vertices, 3)
    np.testing.assert_allclose(traj.displacement[-1], final.displacement)
    idx = [0, 5, 12]
    _, probe = jw.rollout(params, mesh, state, timed, record=jw.probe(idx), every=4)
    np.testing.assert_allclose(probe, traj.displacement[:, idx, 1], rtol=1e-6, atol=1e-8)
    _, fn = jw.rollout(params, mesh, state, timed, record=lambda s: s.velocity.sum(), every=4)
    np.testing.assert_allclose(fn, traj.velocity.sum(axis=(1, 2)), rtol=1e-4, atol=1e-6)


def test_zero_pushes_keep_rest_and_decay():
    mesh = jw.grid_mesh((3.0, 3.0), 0.5)
    params = jw.WaterParams()
    s, _ = jw.rollout(params, mesh, jw.WaterState.rest(mesh), jw.Pushes.none(), 50)
    assert float(jnp.abs(s.displacement).max()) == 0.0
    s0 = jw.WaterState(jnp.ones_like(mesh.rest) * 0.1, jnp.zeros_like(mesh.rest))
    s1 = jw.step(params, mesh, s0, jw.Pushes.none())
    assert float(jnp.abs(s1.displacement).max()) < 0.1


def _one_vertex_map(params):
    """The linear per-vertex map (u, v) -> (u', v') of a push-free step, from the solver."""
    mesh = jw.grid_mesh((1.0, 1.0), 1.0)  # 2 x 2 vertices; each vertex is independent
    cols = []
    for u0, v0 in ((1.0, 0.0), (0.0, 1.0)):
        st = jw.WaterState(
            jnp.zeros_like(mesh.rest).at[0, 1].set(u0), jnp.zeros_like(mesh.rest).at[0, 1].set(v0)
        )
        s1 = jw.step(params, mesh, st, jw.Pushes.none())
        cols.append([float(s1.displacement[0, 1]), float(s1.velocity[0, 1])])
    return np.array(cols).T


@pytest.mark.parametrize(("spring", "damping", "dt"), [(20, 5, 0.02), (40, 1, 0.05), (10, 0, 0.1)])
def test_one_vertex_is_a_damped_oscillator(x64, spring, damping, dt):
    params = jw.WaterParams(spring, damping, 1.0, dt)
    m = _one_vertex_map(params)
    a = 1 - damping * dt
    # Derived from v' = a (v - k dt u), u' = u + dt v': det = a, trace = 1 + a - a k dt^2.
    np.testing.assert_allclose(np.linalg.det(m), a, rtol=1e-12)
    np.testing.assert_allclose(np.trace(m), 1 + a - a * spring * dt**2, rtol=1e-12)
    lam = np.linalg.eigvals(m)
    np.testing.assert_allclose(np.abs(lam) ** 2, a, rtol=1e-10)  # |lambda|^2 = 1 - damping dt
    # The same decay over a long rollout: the determinant of two trajectories shrinks by a^n.
    mesh = jw.grid_mesh((1.0, 1.0), 1.0)
    u0 = jnp.zeros_like(mesh.rest).at[0, 1].set(1.0).at[1, 1].set(0.0)
    v0 = jnp.zeros_like(mesh.rest).at[0, 1].set(0.0).at[1, 1].set(1.0)
    n = 200
    s, _ = jw.rollout(params, mesh, jw.WaterState(u0, v0), jw.Pushes.none(), n)
    det = s.displacement[0, 1] * s.velocity[1, 1] - s.displacement[1, 1] * s.velocity[0, 1]
    np.testing.assert_allclose(float(det), a**n, rtol=1e-9, atol=1e-300)
    # Continuous-time constants of the per-vertex oscillator.
    np.testing.assert_allclose(float(params.omega), math.sqrt(spring))
    np.testing.assert_allclose(float(params.zeta), damping / (2 * math.sqrt(spring)))


@pytest.mark.parametrize(("spring", "offset"), [(20.0, 1.0), (40.0, 0.5), (10.0, 2.0)])
def test_resting_sag_closed_form(x64, spring, offset):
    mesh = jw.grid_mesh((4.0, 4.0), 0.5)
    centre = mesh.nearest_vertex(0.0, 0.0)
    params = jw.WaterParams(spring, 5.0, offset, 0.02)
    # A weak push: the vertex barely moves, so d stays = offset and sag = F / (k (1 + o^2)).
    f = 1e-3
    s, _ = jw.rollout(params, mesh, jw.WaterState.rest(mesh), jw.Pushes.at([[0, 0, 0]], [f]), 1500)
    sag = -float(s.displacement[centre, 1])
    np.testing.assert_allclose(sag, f / (spring * (1 + offset**2)), rtol=2e-3)
    # A strong push: the exact rest is the root of k u = F / (1 + (o + u)^2).
    f = 30.0
    s, _ = jw.rollout(params, mesh, jw.WaterState.rest(mesh), jw.Pushes.at([[0, 0, 0]], [f]), 1500)
    sag = -float(s.displacement[centre, 1])
    from scipy.optimize import brentq

    exact = brentq(lambda u: spring * u - f / (1 + (offset + u) ** 2), 0, f / spring)
    np.testing.assert_allclose(sag, exact, rtol=1e-8)
    assert abs(float(s.velocity[centre, 1])) < 1e-8


def test_energy_bounded_without_damping_and_falling_with_it(x64):
    mesh = jw.grid_mesh((2.0, 2.0), 0.5)
    rng = np.random.default_rng(3)
    u0 = jnp.asarray(rng.normal(size=mesh.rest.shape) * 0.2)
    v0 = jnp.asarray(rng.normal(size=mesh.rest.shape))
    state = jw.WaterState(u0, v0)
    e0 = float(jw.energy(jw.WaterParams(20.0, 0.0), state))
    p0 = jw.WaterParams(spring=20.0, damping=0.0, dt=0.02)
    _, e = jw.rollout(p0, mesh, state, jw.Pushes.none(), 10_000, record=lambda s: jw.energy(p0, s))
    e = np.asarray(e)
    # Symplectic Euler: the energy oscillates within omega dt of e0 and never drifts ...
    band = math.sqrt(20.0) * 0.02
    assert np.all(np.abs(e / e0 - 1) < band), (e.min() / e0, e.max() / e0)
    assert abs(e[-1000:].mean() / e0 - 1) < 0.5 * band

    # ... because it conserves the modified energy sum v^2 + k u^2 - k dt u . v exactly.
    def modified(s):
        u, v = s.displacement, s.velocity
        return jnp.sum(v * v) + 20.0 * jnp.sum(u * u) - 20.0 * 0.02 * jnp.sum(u * v)

    _, q = jw.rollout(p0, mesh, state, jw.Pushes.none(), 10_000, record=modified, every=100)
    q0 = float(modified(state))
    np.testing.assert_allclose(np.asarray(q) / q0, 1.0, atol=1e-10)
    p1 = jw.WaterParams(spring=20.0, damping=2.0, dt=0.02)
    _, e1 = jw.rollout(p1, mesh, state, jw.Pushes.none(), 2000, record=lambda s: jw.energy(p1, s))
    e1 = np.asarray(e1)
    assert e1[-1] < 1e-6 * e0
    window = e1.reshape(20, 100).max(axis=1)  # falls from window to window
    assert np.all(np.diff(window) < 0)


def test_gradients_match_finite_differences(x64):
    mesh = jw.grid_mesh((3.0, 3.0), 0.5)
    pushes = jw.Pushes.at([[0.3, 0.0, -0.2], [-0.5, 0.1, 0.4]], [12.0, 5.0])
    idx = jnp.array([mesh.nearest_vertex(0, 0), mesh.nearest_vertex(1, 1)])

    def loss(theta):
        p = jw.WaterParams(theta[0], theta[1], theta[2], theta[3])
        _, h = jw.rollout(p, mesh, jw.WaterState.rest(mesh), pushes, 150, record=jw.probe(idx))
        return jnp.sum(h**2) + jnp.sum(h[-1])

    theta = jnp.array([20.0, 5.0, 1.0, 0.02])
    g = jax.grad(loss)(theta)
    for i, h in enumerate([1e-4, 1e-4, 1e-5, 1e-7]):
        e = jnp.zeros(4).at[i].set(h)
        fd = (loss(theta + e) - loss(theta - e)) / (2 * h)
        np.testing.assert_allclose(float(g[i]), float(fd), rtol=1e-5, err_msg=f"parameter {i}")


def test_jit_vmap_grad_and_determinism():
    mesh = jw.grid_mesh((4.0, 4.0), 0.5)
    pushes = jw.Pushes.at([[0, 0, 0]], [19.62])
    springs = jnp.array([10.0, 20.0, 40.0])
    batch = jw.WaterParams(springs, 5.0 * jnp.ones(3), jnp.ones(3), 0.02 * jnp.ones(3))
    run = jax.jit(lambda p: jw.rollout(p, mesh, jw.WaterState.rest(mesh), pushes, 100)[0])
    out = jax.vmap(run)(batch)
    for i, k in enumerate([10.0, 20.0, 40.0]):
        single = run(jw.WaterParams(k, 5.0, 1.0, 0.02))
        np.testing.assert_allclose(out.displacement[i], single.displacement, rtol=1e-5, atol=1e-7)
    # vmap over pushes and over states
    many = jw.Pushes(
        jnp.zeros((2, 1, 3)),
        jnp.tile(jnp.array([[[0.0, 1, 0]]]), (2, 1, 1)),
        jnp.array([[5.0], [10.0]]),
    )
    st = jax.vmap(lambda p: jw.step(jw.WaterParams(), mesh, jw.WaterState.rest(mesh), p))(many)
    assert st.displacement.shape == (2, mesh.n_vertices, 3)
    np.testing.assert_allclose(st.velocity[1], 2 * st.velocity[0], rtol=1e-5, atol=1e-8)
    states = jax.vmap(lambda s: jw.step(jw.WaterParams(), mesh, s, pushes))(st)
    assert states.velocity.shape == (2, mesh.n_vertices, 3)
    # grad wrt spring through jit
    g = jax.grad(lambda k: run(jw.WaterParams(k, 5.0, 1.0, 0.02)).displacement[:, 1].sum())(20.0)
    assert np.isfinite(float(g)) and float(g) > 0  # stiffer -> shallower (less negative) dent
    a = np.asarray(run(jw.WaterParams()).displacement)
    b = np.asarray(run(jw.WaterParams()).displacement)
    assert np.array_equal(a, b)


def test_push_direction_and_degenerate_case():
    mesh = jw.grid_mesh((2.0, 2.0), 1.0)  # vertices at -1, 0, 1
    params = jw.WaterParams(force_offset=0.0, damping=0.0)
    centre = mesh.nearest_vertex(0, 0)
    # The push sits exactly on the centre vertex: |d| = 0, so the rule pushes along -normal.
    s = jw.step(params, mesh, jw.WaterState.rest(mesh), jw.Pushes.at([[0, 0, 0]], [10.0]))
    np.testing.assert_allclose(s.velocity[centre], [0, -10.0 * 0.02 * (1 - 0), 0], atol=1e-6)
    assert np.all(np.isfinite(np.asarray(s.velocity)))
    # Other vertices move away from the point, with F / (1 + d^2).
    corner = mesh.nearest_vertex(1, 1)
    d = np.array([1.0, 0.0, 1.0])
    expect = d / np.linalg.norm(d) * 10.0 / (1 + 2.0) * 0.02
    np.testing.assert_allclose(s.velocity[corner], expect, rtol=1e-5)


# --------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"spring": -1.0}, "spring must be finite and > 0"),
        ({"spring": float("nan")}, "spring must be finite and > 0"),
        ({"spring": float("inf")}, "spring must be finite and > 0"),
        ({"dt": 0.0}, "dt must be finite and > 0"),
        ({"dt": float("nan")}, "dt must be finite and > 0"),
        ({"damping": -0.5}, "damping must be finite and >= 0"),
        ({"damping": float("inf")}, "damping must be finite and >= 0"),
        ({"force_offset": float("nan")}, "force_offset must be finite"),
        ({"damping": 60.0}, r"damping \* dt must be < 1.*largest stable dt .* is 0.0166667"),
        (
            {"spring": 20_000.0, "damping": 0.0},
            r"dt \* sqrt\(spring\) must be < 2.*largest stable dt .* 0.0141421",
        ),
    ],
)
def test_bad_params_concrete(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jw.WaterParams(**kwargs)


@pytest.mark.parametrize(
    ("theta", "match"),
    [
        ([-1.0, 5.0, 1.0, 0.02], "spring must be finite and > 0"),
        ([20.0, -1.0, 1.0, 0.02], "damping must be finite and >= 0"),
        ([20.0, 5.0, jnp.nan, 0.02], "force_offset must be finite"),
        ([20.0, 5.0, 1.0, 0.0], "dt must be finite and > 0"),
        ([20.0, 60.0, 1.0, 0.02], r"damping \* dt must be < 1"),
        ([20_000.0, 0.0, 1.0, 0.02], r"dt \* sqrt\(spring\) must be < 2"),
    ],
)
def test_bad_params_traced_raise_inside_jit(theta, match):
    mesh = jw.grid_mesh((2.0, 2.0), 0.5)

    @jax.jit
    def run(t):
        p = jw.WaterParams(t[0], t[1], t[2], t[3])
        return jw.rollout(p, mesh, jw.WaterState.rest(mesh), jw.Pushes.none(), 3)[0].displacement

    with pytest.raises(Exception, match=match):
        jax.block_until_ready(run(jnp.array(theta)))
    with pytest.raises(Exception, match=match):
        p = jax.jit(
            lambda t: jw.step(jw.WaterParams(*t), mesh, jw.WaterState.rest(mesh), jw.Pushes.none())
        )
        jax.block_until_ready(p(jnp.array(theta)))


def test_bad_pushes():
    with pytest.raises(ValueError, match=r"points must be \(K, 3\)"):
        jw.Pushes(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros(2))
    with pytest.raises(ValueError, match="normals must have the shape of points"):
        jw.Pushes(np.zeros((2, 3)), np.zeros((3, 3)), np.zeros(2))
    with pytest.raises(ValueError, match=r"forces must be \(2,\)"):
        jw.Pushes(np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(3))
    with pytest.raises(ValueError, match="Pushes.points must be finite"):
        jw.Pushes(np.full((1, 3), np.nan), np.zeros((1, 3)), np.zeros(1))
    with pytest.raises(ValueError, match="Pushes.forces must be finite"):
        jw.Pushes(np.zeros((1, 3)), np.zeros((1, 3)), [np.inf])
    mesh = jw.grid_mesh((2.0, 2.0), 0.5)

    @jax.jit
    def run(f):
        p = jw.Pushes(jnp.zeros((1, 3)), jnp.array([[0.0, 1, 0]]), f)
        return jw.step(jw.WaterParams(), mesh, jw.WaterState.rest(mesh), p).velocity

    with pytest.raises(Exception, match="must be finite"):
        jax.block_until_ready(run(jnp.array([jnp.nan])))
    timed = jw.Pushes(np.zeros((5, 1, 3)), np.tile([0.0, 1, 0], (5, 1, 1)), np.zeros((5, 1)))
    with pytest.raises(ValueError, match=r"n_steps \(4\) must equal the time axis"):
        jw.rollout(jw.WaterParams(), mesh, jw.WaterState.rest(mesh), timed, 4)
    with pytest.raises(ValueError, match="step takes the pushes of one step"):
        jw.step(jw.WaterParams(), mesh, jw.WaterState.rest(mesh), timed)
    with pytest.raises(ValueError, match="n_steps must be an int >= 0"):
        jw.rollout(jw.WaterParams(), mesh, jw.WaterState.rest(mesh), jw.Pushes.none(), -1)
    with pytest.raises(ValueError, match=r"multiple of every"):
        jw.rollout(jw.WaterParams(), mesh, jw.WaterState.rest(mesh), jw.Pushes.none(), 10, every=3)
    with pytest.raises(ValueError, match=r"WaterState.displacement must be \(25, 3\)"):
        jw.step(
            jw.WaterParams(),
            mesh,
            jw.WaterState.rest(jw.grid_mesh((1.0, 1.0), 0.5)),
            jw.Pushes.none(),
        )


def test_rollout_on_a_large_mesh_equals_step_by_step():
    # 100 x 100 vertices: the recorded trajectory and probes of `rollout` are `step`'s.
    mesh = jw.grid_mesh((99.0, 99.0), 1.0)
    rng = np.random.default_rng(5)
    pts, nrm, f = _random_case(rng, mesh, 3)
    pushes = jw.Pushes(pts * 10, nrm, f)
    params = jw.WaterParams(spring=30.0, damping=3.0)
    idx = [0, 4095, 4096, 8191, 9999]
    final, traj = jw.rollout(
        params, mesh, jw.WaterState.rest(mesh), pushes, 24, record="state", every=6
    )
    _, pr = jw.rollout(
        params, mesh, jw.WaterState.rest(mesh), pushes, 24, record=jw.probe(idx), every=6
    )
    step = jax.jit(jw.step)
    s = jw.WaterState.rest(mesh)
    for i in range(24):
        s = step(params, mesh, s, pushes)
        if i % 6 == 5:
            np.testing.assert_allclose(
                traj.displacement[i // 6], s.displacement, rtol=1e-6, atol=1e-9
            )
            np.testing.assert_allclose(
                pr[i // 6], s.displacement[jnp.array(idx), 1], rtol=1e-6, atol=1e-9
            )
    np.testing.assert_allclose(final.velocity, s.velocity, rtol=1e-6, atol=1e-9)


def test_concrete_bad_values_are_refused_before_compiling():
    import equinox as eqx

    mesh = jw.grid_mesh((2.0, 2.0), 0.5)
    # Built around the constructor (as tree_map or tree_at would), so only rollout sees them.
    bad = eqx.tree_at(lambda p: p.spring, jw.WaterParams(), jnp.asarray(-3.0))
    with pytest.raises(ValueError, match="spring must be finite and > 0"):
        jw.rollout(bad, mesh, jw.WaterState.rest(mesh), jw.Pushes.none(), 5)
    nan_push = eqx.tree_at(
        lambda p: p.forces, jw.Pushes.at([[0, 0, 0]], [1.0]), jnp.array([jnp.nan])
    )
    with pytest.raises(ValueError, match="must be finite"):
        jw.rollout(jw.WaterParams(), mesh, jw.WaterState.rest(mesh), nan_push, 5)
