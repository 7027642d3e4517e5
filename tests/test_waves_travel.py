"""The wave term: c = 0 is the paper's rule bit for bit, the NumPy twin, the
stability limit, a ring that runs at c, energy, and gradients with respect to c."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwater as jw
from jaxwater import _water, reference


def _bump(mesh, width=0.3, height=0.05):
    """A Gaussian hump of u_y at the centre: (V, 3) displacement."""
    r = np.asarray(mesh.rest, dtype=float)
    u = np.zeros_like(r)
    u[:, 1] = height * np.exp(-(r[:, 0] ** 2 + r[:, 2] ** 2) / (2 * width**2))
    return u


def test_zero_wave_speed_is_the_paper_rule_bit_for_bit():
    mesh = jw.grid_mesh((6.0, 8.0), 0.5)
    rng = np.random.default_rng(1)
    pts = np.column_stack([rng.uniform(-2, 2, 4), np.zeros(4), rng.uniform(-3, 3, 4)])
    pushes = jw.Pushes.at(pts, rng.uniform(5, 20, 4))
    rest = _water._rest_rows(mesh, jnp.float32)
    rows0 = _water._to_rows(
        jw.WaterState(jnp.asarray(_bump(mesh), jnp.float32), jnp.zeros_like(mesh.rest))
    )
    paper = jw.WaterParams()
    assert not paper.waves and not jw.WaterParams(wave_speed=0.0).waves
    # The default's step is the paper's kernel, unchanged: same program, no wave stencil in it.
    jp = jax.make_jaxpr(_water._step_rows)(paper, rest, rows0, pushes)
    jz = jax.make_jaxpr(_water._step_rows)(jw.WaterParams(wave_speed=0.0), rest, rows0, pushes)
    assert str(jp) == str(jz) and "pad" not in str(jp)
    # The wave term computed with c = 0 changes no bit of the paper's step.
    zero_on = _water._params_from(
        paper.spring, paper.damping, paper.force_offset, paper.dt, jnp.float32(0)
    )
    assert zero_on.waves and "pad" in str(
        jax.make_jaxpr(_water._step_rows)(zero_on, rest, rows0, pushes)
    )
    step = jax.jit(_water._step_rows)
    a, b = rows0, rows0
    for _ in range(50):
        a, b = step(paper, rest, a, pushes), step(zero_on, rest, b, pushes)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(np.asarray(x).view(np.uint32), np.asarray(y).view(np.uint32))
    # ... and the NumPy twin with wave_speed = 0 is its plain rule.
    r = np.asarray(mesh.rest, float)
    u0 = _bump(mesh)
    args = (
        r,
        u0,
        np.zeros_like(r),
        pts,
        np.tile([0.0, 1, 0], (4, 1)),
        np.full(4, 9.0),
        20.0,
        5.0,
        1.0,
        0.02,
    )
    for x, y in zip(
        reference.water_step(*args), reference.water_step(*args, wave_speed=0.0), strict=True
    ):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("walls", ["reflecting", "absorbing"])
def test_wave_term_matches_numpy_twin(x64, walls):
    mesh = jw.grid_mesh((3.0, 4.0), 0.25)  # 13 x 17, not square: catches a transposed grid
    rng = np.random.default_rng(2)
    c, dt = 1.5, 0.02
    params = jw.WaterParams(20.0, 1.0, 1.0, dt, wave_speed=c, walls=walls)
    pts = np.array([[0.4, 0.0, -0.6], [-0.8, 0.1, 1.0]])
    nrm = np.tile([0.0, 1.0, 0.0], (2, 1))
    f = np.array([12.0, 6.0])
    r = np.asarray(mesh.rest, float)
    u = _bump(mesh) + rng.normal(size=r.shape) * 0.01
    v = rng.normal(size=r.shape) * 0.1
    state = jw.WaterState(jnp.asarray(u), jnp.asarray(v))
    step = jax.jit(jw.step)
    for _ in range(40):
        state = step(params, mesh, state, jw.Pushes(pts, nrm, f))
        u, v = reference.water_step(
            r, u, v, pts, nrm, f, 20.0, 1.0, 1.0, dt, c, mesh.shape, mesh.spacing, walls
        )
    np.testing.assert_allclose(np.asarray(state.displacement), u, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(state.velocity), v, rtol=0, atol=1e-10)
    _, traj = jw.rollout(
        params,
        mesh,
        jw.WaterState(state.displacement, state.velocity),
        jw.Pushes(pts, nrm, f),
        5,
        record="state",
    )
    st = state
    for i in range(5):
        st = step(params, mesh, st, jw.Pushes(pts, nrm, f))
        np.testing.assert_allclose(
            np.asarray(traj.displacement[i]), np.asarray(st.displacement), atol=1e-13
        )


def test_stability_limit_refused_with_the_stable_dt():
    mesh = jw.grid_mesh((4.0, 4.0), 0.5)
    h, dt = mesh.spacing, 0.02
    c_bad = 0.72 * h / dt  # Courant number 0.72 >= 1/sqrt(2)
    params = jw.WaterParams(wave_speed=c_bad)  # the params alone do not know the spacing
    stable = jw.largest_stable_dt(20.0, 5.0, c_bad, h)
    assert stable < h / (math.sqrt(2) * c_bad)
    match = rf"CFL limit.*largest stable dt .* is {stable:.6g} s"
    state, none = jw.WaterState.rest(mesh), jw.Pushes.none()
    with pytest.raises(ValueError, match=match):
        jw.step(params, mesh, state, none)
    with pytest.raises(ValueError, match=match):
        jw.rollout(params, mesh, state, none, 3)
    # Traced values are refused inside jit.
    run = jax.jit(
        lambda c: jw.rollout(jw.WaterParams(wave_speed=c), mesh, state, none, 3)[0].displacement
    )
    with pytest.raises(Exception, match=r"CFL limit wave_speed \* dt / spacing < 1/sqrt\(2\)"):
        jax.block_until_ready(run(jnp.float32(c_bad)))
    one = jax.jit(lambda c: jw.step(jw.WaterParams(wave_speed=c), mesh, state, none).displacement)
    with pytest.raises(Exception, match=r"CFL limit"):
        jax.block_until_ready(one(jnp.float32(c_bad)))
    jax.block_until_ready(run(jnp.float32(0.5 * c_bad)))  # a stable c passes
    # Just under 1/sqrt(2) the spring tips it over: the check is the combined limit.
    with pytest.raises(ValueError, match=r"dt \* sqrt\(spring \+ 8 wave_speed\^2"):
        jw.step(
            jw.WaterParams(spring=20.0, damping=0.0, wave_speed=0.7069 * h / dt), mesh, state, none
        )
    # Other bad values, named.
    with pytest.raises(ValueError, match="wave_speed must be finite and >= 0"):
        jw.WaterParams(wave_speed=-1.0)
    with pytest.raises(ValueError, match="walls must be one of"):
        jw.WaterParams(walls="open")
    with pytest.raises(Exception, match="wave_speed must be finite and >= 0"):
        jax.block_until_ready(run(jnp.float32(jnp.nan)))
    import equinox as eqx

    off = eqx.tree_at(lambda p: p.wave_speed, jw.WaterParams(), jnp.float32(1.0))
    with pytest.raises(ValueError, match="the wave term is off"):
        jw.step(off, mesh, state, none)
    with pytest.raises(ValueError, match="needs the mesh spacing"):
        jw.largest_stable_dt(20.0, 5.0, 1.0)


def _ring_radius(mesh, uy):
    """Radius of the ring's crest along +x through the centre (parabola through the peak)."""
    nx, nz = mesh.shape
    row = np.asarray(uy).reshape(nx, nz)[nx // 2 :, nz // 2]
    i = int(np.argmax(row[2:-1])) + 2
    a, b, c = row[i - 1], row[i], row[i + 1]
    return (i + 0.5 * (a - c) / (a - 2 * b + c)) * mesh.spacing


def test_a_ring_runs_outward_at_the_wave_speed():
    mesh = jw.grid_mesh((14.0, 14.0), 0.1)  # 141 x 141
    c, dt = 1.0, 0.02  # Courant number 0.2
    params = jw.WaterParams(spring=1e-4, damping=0.0, dt=dt, wave_speed=c)
    state = jw.WaterState(jnp.asarray(_bump(mesh), jnp.float32), jnp.zeros_like(mesh.rest))
    times = np.array([1.5, 3.0, 4.5])
    _, rec = jw.rollout(
        params, mesh, state, jw.Pushes.none(), 225, record=lambda s: s.displacement[:, 1], every=75
    )
    radii = np.array([_ring_radius(mesh, rec[i]) for i in range(3)])
    speed = np.polyfit(times, radii, 1)[0]
    print(f"ring radii {radii} at t = {times}: speed {speed:.4f} (c = {c})")
    assert abs(speed / c - 1) < 0.05
    # With the paper's rule (c = 0) nothing travels: the hump stays where it is.
    _, still = jw.rollout(
        jw.WaterParams(spring=1e-4, damping=0.0, dt=dt),
        mesh,
        state,
        jw.Pushes.none(),
        75,
        record=lambda s: s.displacement[:, 1],
        every=75,
    )
    far = np.abs(np.hypot(np.asarray(mesh.rest[:, 0]), np.asarray(mesh.rest[:, 2])) - 1.5) < 0.3
    before = np.abs(_bump(mesh)[far, 1]).max()
    assert np.abs(np.asarray(still[0])[far]).max() <= before < 0.01 * np.abs(rec[0][far]).max()


def test_energy_bounded_without_damping_and_falling_with_it_or_at_absorbing_walls(x64):
    mesh = jw.grid_mesh((4.0, 4.0), 0.25)
    state = jw.WaterState(jnp.asarray(_bump(mesh, 0.4)), jnp.zeros_like(mesh.rest))

    def energies(params, n):
        _, e = jw.rollout(
            params, mesh, state, jw.Pushes.none(), n, record=lambda s: jw.energy(params, s, mesh)
        )
        return np.asarray(e), float(jw.energy(params, state, mesh))

    e, e0 = energies(jw.WaterParams(spring=5.0, damping=0.0, wave_speed=2.0), 4000)
    band = 0.02 * math.sqrt(5.0 + 8 * 2.0**2 / 0.25**2)  # dt * the highest mode's omega
    assert np.all(np.abs(e / e0 - 1) < band), (e.min() / e0, e.max() / e0)
    assert abs(e[-1000:].mean() / e0 - 1) < 0.1
    e1, _ = energies(jw.WaterParams(spring=5.0, damping=1.0, wave_speed=2.0), 2000)
    window = e1.reshape(20, 100).max(axis=1)
    assert np.all(np.diff(window) < 0) and e1[-1] < 1e-6 * e0
    e2, _ = energies(
        jw.WaterParams(spring=1e-3, damping=0.0, wave_speed=2.0, walls="absorbing"), 400
    )
    assert e2[-1] < 0.1 * e0  # the ring leaves through the walls


def test_jit_vmap_and_gradient_in_wave_speed(x64):
    mesh = jw.grid_mesh((3.0, 3.0), 0.25)
    pushes = jw.Pushes.at([[0.3, 0.0, -0.2]], [12.0])
    idx = jnp.array(
        [mesh.nearest_vertex(0, 0), mesh.nearest_vertex(1, 1), mesh.nearest_vertex(-1, 0.5)]
    )

    def loss(c):
        p = jw.WaterParams(20.0, 2.0, 1.0, 0.02, wave_speed=c)
        _, h = jw.rollout(p, mesh, jw.WaterState.rest(mesh), pushes, 80, record=jw.probe(idx))
        return jnp.sum(h**2) + jnp.sum(h[-1])

    for c in (1.5,):
        g = jax.jit(jax.grad(loss))(c)
        e = 1e-5
        fd = (loss(c + e) - loss(c - e)) / (2 * e)
        np.testing.assert_allclose(float(g), float(fd), rtol=1e-6, err_msg=f"c = {c}")
    cs = jnp.array([0.5, 1.0, 2.0])
    batch = jax.vmap(loss)(cs)
    np.testing.assert_allclose(np.asarray(batch), [float(loss(c)) for c in cs], rtol=1e-12)


def test_the_switch_kept_on_at_zero_and_through_replace():
    on = jw.WaterParams(wave_speed=0.0, waves=True)
    assert on.waves and on.replace(spring=30.0).waves  # replace keeps the switch
    assert not jw.WaterParams().replace(spring=30.0).waves
    assert on.replace(wave_speed=2.0).waves and not on.replace(wave_speed=0.0).waves
    with pytest.raises(ValueError, match="waves=False needs wave_speed = 0"):
        jw.WaterParams(wave_speed=1.0, waves=False)
