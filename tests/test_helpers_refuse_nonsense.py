"""Public helpers refuse nonsense by name ("Hardening, third round").

Each case of the hostile-user probe gets a one-line ValueError (IndexError for an index out
of range) naming the parameter, raised on the host where the value enters; next to each, a
valid input still gives the right answer. Two hypothesis properties close the file: any
number given to `largest_stable_dt` or `Mesh.vertex_index` is a clear error or the right,
finite answer.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxwater as jw
from jaxwater import scene as S

NAN = float("nan")
MESH = jw.grid_mesh((4.0, 4.0), 0.5)  # 9 x 9 vertices


# largest_stable_dt


@pytest.mark.parametrize(
    "args, match",
    [
        ((NAN, 5.0), r"spring must be finite and >= 0 .*got nan"),
        ((-20.0, 5.0), r"spring must be finite and >= 0 .*got -20"),
        ((20.0, -5.0), r"damping must be finite and >= 0 .*got -5"),
        ((NAN, NAN), r"spring must be finite and >= 0"),
        ((20.0, 5.0, NAN, 0.5), r"wave_speed must be finite and >= 0"),
        ((20.0, 5.0, 1.0, -0.5), r"spacing must be finite and > 0"),
        ((1e39, 5.0), r"spring .*overflows float32"),
    ],
)
def test_largest_stable_dt_refuses_nonsense(args, match):
    with pytest.raises(ValueError, match=match):
        jw.largest_stable_dt(*args)


def test_largest_stable_dt_is_the_closed_form():
    assert jw.largest_stable_dt(20.0, 5.0) == pytest.approx(min(1 / 5.0, 2 / math.sqrt(20.0)))
    assert jw.largest_stable_dt(400.0, 0.0) == pytest.approx(0.1)
    h, c = 0.5, 2.0  # with no spring: the CFL limit spacing / (sqrt(2) c)
    assert jw.largest_stable_dt(0.0, 0.0, c, h) == pytest.approx(h / (math.sqrt(2) * c))
    assert jw.largest_stable_dt(0.0, 0.0) == math.inf  # nothing limits dt


# Mesh.vertex_index


@pytest.mark.parametrize(
    "ix, iz, match",
    [(100, 0, r"ix must be in \[0, 9\); got 100"), (0, 20, r"iz must be in \[0, 9\); got 20")]
    + [(-1, 5, r"ix must be in \[0, 9\); got -1")],
)
def test_vertex_index_refuses_out_of_range(ix, iz, match):
    with pytest.raises(IndexError, match=match):
        MESH.vertex_index(ix, iz)


def test_vertex_index_of_a_real_vertex():
    assert MESH.shape == (9, 9)
    assert MESH.vertex_index(2, 2) == 20
    assert MESH.vertex_index(8, 8) == 80
    i = MESH.vertex_index(3, 7)
    x0, z0 = MESH.origin
    assert np.allclose(np.asarray(MESH.rest)[i], [x0 + 3 * 0.5, 0.0, z0 + 7 * 0.5])
    with pytest.raises(TypeError, match="ix must be integers"):
        MESH.vertex_index(2.5, 0)


# Controls.with_click


@pytest.mark.parametrize(
    "step, n, err, match",
    [
        (1000, 1, IndexError, r"step must be in \[0, 10\); got 1000"),
        (-1, 1, IndexError, r"step must be in \[0, 10\); got -1"),
        (8, 5, ValueError, r"n must be in \[1, 2\]"),
        (3, 0, ValueError, r"n must be an int >= 1"),
    ],
)
def test_with_click_refuses_clicks_outside_the_controls(step, n, err, match):
    with pytest.raises(err, match=match):
        S.Controls.idle(10).with_click(step, (0.0, 0.0, 0.0), 5.0, n=n)


def test_with_click_adds_the_click():
    c = S.Controls.idle(10).with_click(8, (1.0, 0.0, 2.0), 5.0, n=2)
    assert np.asarray(c.click_forces).tolist() == [0.0] * 8 + [5.0, 5.0]
    assert np.asarray(c.click_points)[9].tolist() == [1.0, 0.0, 2.0]
    with pytest.raises(ValueError, match=r"point must be 3 numbers"):
        S.Controls.idle(10).with_click(0, (1.0, 2.0), 5.0)


# Waves


def test_waves_refuses_amplitude_that_overflows():
    with pytest.raises(ValueError, match=r"Waves.amplitude = 1e\+39 .*overflows float32"):
        jw.Waves(amplitude=[1e39], kx=[1.0], kz=[1.0], omega=[1.0])
    with pytest.raises(ValueError, match=r"sum of \|Waves.amplitude\| .*overflows float32"):
        jw.Waves(amplitude=[3e38, 3e38], kx=[1.0, 1.0], kz=[1.0, 1.0], omega=[1.0, 1.0])


def test_waves_height_is_the_sum_of_sines():
    w = jw.Waves.paper()
    h = float(jw.wave_height(w, 0.3, 0.2, 0.1))
    assert h == pytest.approx(0.34 * math.sin(0.3 + 0.2 + 0.1), rel=1e-6)


# unity_pool


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"extent": (-1.0, -1.0)}, r"extent\[0\] must be finite and > 0"),
        ({"extent": (15.0, NAN)}, r"extent\[1\] must be finite and > 0"),
        ({"thickness": 0.0}, r"thickness must be finite and > 0"),
        ({"floor_y": NAN}, r"floor_y must be finite"),
    ],
)
def test_unity_pool_refuses_extent(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jw.unity_pool(**kwargs)


def test_unity_pool_boxes():
    pool = jw.unity_pool(extent=(15.0, 20.0))
    assert pool.names == ("left wall", "right wall", "far wall", "floor")
    lo, hi = np.asarray(pool.lo), np.asarray(pool.hi)
    assert hi[0, 0] == pytest.approx(-6.73) and lo[1, 0] == pytest.approx(5.44)
    assert hi[3, 1] == pytest.approx(-3.7)  # floor top
    assert lo[3, 0] == pytest.approx(-(7.5 + 10.0)) and hi[3, 0] == pytest.approx(7.5 + 10.0)


# energy


def test_energy_refuses_mismatched_state():
    state = jw.WaterState(jnp.zeros((5, 3)), jnp.zeros((7, 3)))
    with pytest.raises(ValueError, match=r"WaterState.velocity must be \(5, 3\)"):
        jw.energy(jw.WaterParams(), state)
    with pytest.raises(ValueError, match=r"WaterState.displacement must be \(81, 3\)"):
        jw.energy(jw.WaterParams(), jw.WaterState(jnp.zeros((5, 3)), jnp.zeros((5, 3))), MESH)


def test_energy_of_a_state():
    u = jnp.zeros((MESH.n_vertices, 3)).at[4, 1].set(0.5)
    v = jnp.zeros((MESH.n_vertices, 3)).at[7, 0].set(2.0)
    p = jw.WaterParams(spring=20.0, damping=1.0)
    e = 0.5 * 2.0**2 + 0.5 * 20.0 * 0.5**2
    assert float(jw.energy(p, jw.WaterState(u, v))) == pytest.approx(e)
    assert float(jax.jit(jw.energy)(p, jw.WaterState(u, v))) == pytest.approx(e)  # traced


# flipped_triangles


def test_flipped_triangles_refuses_nan_positions():
    pos = np.array(MESH.rest)
    pos[3, 1] = NAN
    with pytest.raises(ValueError, match=r"positions must be finite; vertex 3"):
        jw.flipped_triangles(MESH, pos)
    with pytest.raises(ValueError, match=r"positions must be \(81, 3\)"):
        jw.flipped_triangles(MESH, pos[:5])
    # traced, a NaN triangle counts as flipped (it is not upward)
    assert int(jax.jit(jw.flipped_triangles)(MESH, jnp.asarray(pos))) > 0


def test_flipped_triangles_counts():
    assert int(jw.flipped_triangles(MESH, MESH.rest)) == 0
    upside_down = MESH.rest * jnp.asarray([1.0, 1.0, -1.0])
    assert int(jw.flipped_triangles(MESH, upside_down)) == MESH.triangles.shape[0]


# vertex_normals


def test_vertex_normals_refuses_wrong_vertex_count():
    with pytest.raises(ValueError, match=r"positions must be \(81, 3\) for this mesh"):
        jw.vertex_normals(MESH, jnp.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"positions must be \(81, 3\) for this mesh"):
        jax.jit(jw.vertex_normals)(MESH, jnp.zeros((5, 3)))


def test_vertex_normals_of_the_rest_grid_point_up():
    n = np.asarray(jw.vertex_normals(MESH, MESH.rest))
    assert np.allclose(n, [0.0, 1.0, 0.0], atol=1e-6)


# key_move


def test_key_move_refuses_nan_forward():
    with pytest.raises(ValueError, match=r"forward_xz must be 2 finite numbers"):
        S.key_move(["w"], forward_xz=(NAN, 0.0))
    with pytest.raises(ValueError, match=r"forward_xz must be 2 finite numbers"):
        S.key_move(["w"], forward_xz=(1.0, 0.0, 0.0))


def test_key_move_follows_the_camera():
    assert np.allclose(S.key_move(["w"], forward_xz=(1.0, 0.0)), [1.0, 0.0])
    assert np.allclose(S.key_move(["w"], forward_xz=(0.0, -3.0)), [0.0, -1.0])
    assert np.allclose(S.key_move(["d"], forward_xz=(0.0, -1.0)), [1.0, 0.0])  # the default view
    assert np.allclose(S.key_move(["w"], forward_xz=(0.0, 0.0)), [0.0, -1.0])  # no view: default


# properties

SETTINGS = settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)
FLOAT = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-1e3, max_value=1e3),
    st.sampled_from([0.0, -0.0, 1e-50, 1e-40, 1e-30, 1e30, 1e39, 1e300, -1.0, 0.5, 20.0]),
)


def _clear(e: Exception, names) -> None:
    msg = str(e)
    assert "\n" not in msg, msg
    assert any(n in msg for n in names), f"{type(e).__name__} names none of {names}: {msg}"


@SETTINGS
@given(spring=FLOAT, damping=FLOAT, wave_speed=FLOAT, spacing=st.one_of(st.none(), FLOAT))
def test_largest_stable_dt_is_a_clear_error_or_the_closed_form(
    spring, damping, wave_speed, spacing
):
    try:
        dt = jw.largest_stable_dt(spring, damping, wave_speed, spacing)
    except ValueError as e:
        _clear(e, ("spring", "damping", "wave_speed", "spacing"))
        return
    assert min(spring, damping, wave_speed) >= 0
    stiff = spring + (8.0 * (wave_speed / spacing) ** 2 if wave_speed else 0.0)
    limits = ([2.0 / math.sqrt(stiff)] if stiff > 0 else []) + ([1 / damping] if damping else [])
    if not limits:
        assert dt == math.inf and spring == damping == wave_speed == 0
        return
    assert math.isfinite(dt) and dt > 0
    assert dt == pytest.approx(min(limits), rel=1e-12)


@SETTINGS
@given(
    ix=st.one_of(st.integers(-(10**30), 10**30), st.integers(-2, 10), FLOAT),
    iz=st.one_of(st.integers(-(10**30), 10**30), st.integers(-2, 10), FLOAT),
)
def test_vertex_index_is_a_clear_error_or_the_vertex(ix, iz):
    try:
        i = MESH.vertex_index(ix, iz)
    except IndexError as e:  # an integer out of range
        _clear(e, ("ix", "iz"))
        assert not (0 <= ix < 9 and 0 <= iz < 9)
        return
    except TypeError as e:  # a float is no index
        _clear(e, ("ix", "iz"))
        assert isinstance(ix, float) or isinstance(iz, float)
        return
    assert isinstance(i, int) and 0 <= ix < 9 and 0 <= iz < 9
    assert i == ix * 9 + iz
