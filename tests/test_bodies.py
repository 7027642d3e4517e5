"""Rigid bodies on the water: closed-form sag, bounce, momentum, waves, leaving the
pool, buoyancy and the sink rule, gradients, and every bad-input check.

Scenes are built so that many tests share one compiled `simulate` (same structure, different
array values: masses, radii, springs, wave amplitudes and starting states are pytree leaves).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwater as jw
from jaxwater import bodies as B
from jaxwater import scene as S
from jaxwater._collider import closest_point_triangle

G = 9.81
N_REST = 400  # 8 s: a body lands and the water settles (damping 5: e^-2.5t)


def one_sphere(mass=1.0, radius=0.5, spring=20.0, damping=5.0, amplitude=0.0, **kw):
    """One sphere at the pool centre, no player; one wave component (amplitude may be 0)."""
    waves = jw.Waves([amplitude], [1.0], [1.0], [1.0], [0.0])
    y = max(amplitude, 0.0) + radius + 0.01
    body = B.sphere(mass, radius, kw.pop("position", (0.0, y, 0.0)), **kw.pop("body_kw", {}))
    params = jw.WaterParams(spring=spring, damping=damping, force_offset=1.0, dt=0.02)
    return S.Scene([body], jw.grid_mesh((15.0, 20.0), 0.5), params, waves, player=None, **kw)


def depth_under(scene, state, x=0.0, z=0.0):
    """Depth of the rest + displacement surface under (x, z) (positive = down)."""
    p = scene.mesh.rest + state.water.displacement
    h, _ = jw.surface_at(scene.mesh, p, jnp.asarray(x), jnp.asarray(z))
    return -float(h)


# ----------------------------------------------------------------------------- closed forms
# (the resting sag over masses and springs is in tests/test_pipeline.py)


def test_bounce_on_stiff_water_reaches_restitution_squared():
    e, h0 = 0.8, 2.0
    scene = one_sphere(
        mass=1.0,
        spring=2000.0,
        damping=40.0,
        substeps=4,
        position=(0.0, 0.5 + h0, 0.0),
        body_kw={"restitution": e},
    )
    _, traj = S.simulate(scene, S.Controls.idle(150), record="bodies")
    y = np.asarray(traj[0].position[:, 0, 1], dtype=float) - 0.5  # height of the bottom
    vy = np.asarray(traj[0].velocity[:, 0, 1], dtype=float)
    first = int(np.argmax(vy > 0))  # first step moving up: the bounce
    apex = float(np.max(y[first:]))
    assert apex == pytest.approx(e * e * h0, rel=0.05)


def test_head_on_collision_conserves_momentum():
    """Two equal spheres in the air (no water, gravity along y only) meet head-on."""
    bodies = [
        B.sphere(1.0, 0.5, (-1.5, 4.0, 0.0), velocity=(4.0, 0.0, 0.0), restitution=0.5),
        B.sphere(1.0, 0.5, (1.5, 4.0, 0.0), velocity=(-1.0, 0.0, 0.0), restitution=0.5),
    ]
    scene = S.Scene(bodies, player=None)
    final, _ = S.simulate(scene, S.Controls.idle(40))
    v = np.asarray(final.bodies.velocity, dtype=float)
    assert v[0, 0] + v[1, 0] == pytest.approx(3.0, abs=1e-4)
    # restitution 0.5: the relative speed 5 comes back as 2.5, reversed.
    assert v[1, 0] - v[0, 0] == pytest.approx(2.5, abs=0.02)


# ----------------------------------------------------------------------------- waves, pool


def test_waves_carry_a_body_and_calm_water_leaves_it_put():
    calm = one_sphere(amplitude=0.0)
    f_calm, tr_calm = S.simulate(calm, S.Controls.idle(N_REST), record="bodies")
    p_calm = np.asarray(tr_calm[0].position[:, 0], dtype=float)
    # No waves, no push: after landing (2 s) it stays put.
    assert np.max(np.linalg.norm(p_calm[100:] - p_calm[100], axis=-1)) < 0.01
    assert np.linalg.norm(p_calm[-1, [0, 2]]) < 0.05
    wavy = one_sphere(amplitude=0.34)
    _, tr = S.simulate(wavy, S.Controls.idle(N_REST), record="bodies")
    p = np.asarray(tr[0].position[:, 0], dtype=float)
    # sin(x + z + t) travels along -(1, 1) at omega / |k| = 1 / sqrt(2) units/s: the body
    # slides into a trough and is carried along with it at the wave's speed.
    d = (p[-1] - p[150])[[0, 2]]
    speed = np.linalg.norm(d) / ((N_REST - 1 - 150) * 0.02)
    assert speed == pytest.approx(1 / math.sqrt(2), rel=0.15)
    assert np.dot(d, [-1.0, -1.0]) / np.linalg.norm(d) / math.sqrt(2) > 0.95
    del f_calm


def test_body_that_leaves_the_pool_falls_and_is_deactivated():
    scene = one_sphere()
    st = scene.initial_state()
    # Start near the +x edge, sliding out at 5 units/s.
    st = S.drop(scene, st, 0, (7.0, 0.52, 0.0), velocity=(5.0, 0.0, 0.0))
    final, traj = S.simulate(scene, S.Controls.idle(N_REST), state=st, record="bodies")
    active = np.asarray(traj[0].active[:, 0])
    assert active[0] and not active[-1]
    gone = int(np.argmin(active))
    pos = np.asarray(traj[0].position[:, 0], dtype=float)
    assert pos[gone, 0] > scene.bounds[1] and pos[gone, 1] < scene.floor_y
    assert np.allclose(pos[gone:], pos[gone])  # frozen once inactive
    # It pushes the water no more: the water returns to rest.
    assert float(jnp.max(jnp.abs(final.water.displacement))) < 1e-3
    assert S.body_arrays(scene, final)["active"].tolist() == [False]


# ----------------------------------------------------------------------------- future work


def test_buoyancy_floats_half_submerged_and_pops_back_up():
    r = 0.5
    vol = 4.0 / 3.0 * math.pi * r**3
    scene = one_sphere(mass=0.5 * vol, buoyancy=True, spring=20.0)
    final, tr = S.simulate(scene, S.Controls.idle(N_REST), record="bodies")
    x, y, z = np.asarray(final.bodies.position[0], dtype=float)
    surface = -depth_under(scene, final, x, z)
    h = float(np.clip(surface - (y - r), 0.0, 2 * r))  # submerged height of the cap
    submerged = math.pi * h * h * (3 * r - h) / 3.0 / vol
    assert submerged == pytest.approx(0.5, abs=0.03)
    # Pushed under by a click on the body for 1 s, then released: it comes back up.
    push = S.Controls.idle(300).with_click(0, (x, 0.0, z), 6.0, n=50)
    _, tr2 = S.simulate(scene, push, state=final, record="bodies")
    yy = np.asarray(tr2[0].position[:, 0, 1], dtype=float)
    assert yy[49] < y - 0.4  # under: the centre went down by most of a radius
    assert yy[-1] == pytest.approx(y, abs=0.03)  # floats again at its height
    del tr


def test_sink_rule_heavy_body_sinks_light_one_floats():
    light = B.sphere(1.0, 0.5, (-3.0, 0.52, 0.0))  # m g = 9.81 < spring 20
    heavy = B.sphere(3.0, 0.5, (3.0, 0.52, 0.0))  # m g = 29.4 > spring 20
    scene = S.Scene([light, heavy], player=None, sink=True, floor_y=-3.0)
    final, _ = S.simulate(scene, S.Controls.idle(N_REST))
    y = np.asarray(final.bodies.position[:, 1], dtype=float)
    assert y[0] == pytest.approx(0.5 - 9.81 / 40.0, abs=0.02)  # floats at the sag
    assert y[1] == pytest.approx(-3.0 + 0.5, abs=0.02)  # rests on the floor
    # The sinking body does not push: only the light one's sag is in the water.
    assert depth_under(scene, final, 3.0, 0.0) < 0.02


def test_contact_mode_rests_at_the_same_sag_as_paper_mode():
    scene = one_sphere(mass=1.0, push_mode="contact")
    final, _ = S.simulate(scene, S.Controls.idle(N_REST))
    x, _, z = np.asarray(final.bodies.position[0])
    # The contact force at rest is m g; its contact point is on the surface, so the push
    # point is offset along the normal just like the paper's ray hit.
    assert depth_under(scene, final, x, z) == pytest.approx(9.81 / 40.0, rel=0.05)


# ----------------------------------------------------------------------------- gradients


def test_gradient_of_sag_wrt_spring_matches_finite_difference():
    scene = one_sphere(mass=1.0, position=(0.0, 0.4, 0.0))
    n = 60

    def depth(spring):
        sc = scene.replace(params=scene.params.replace(spring=spring))
        final, _ = S.simulate(sc, S.Controls.idle(n), record=None)
        return -jnp.min(final.water.displacement[:, 1])

    # Forward mode (a JVP) compiles in a fraction of reverse mode's time; both go through
    # the same differentiable step (reverse mode is exercised by the fitting module).
    _, g = jax.jvp(depth, (jnp.float32(20.0),), (jnp.float32(1.0),))
    g = float(g)
    h = 0.5
    fd = (float(depth(20.0 + h)) - float(depth(20.0 - h))) / (2 * h)
    assert np.isfinite(g) and g < 0  # stiffer water, shallower sag
    assert g == pytest.approx(fd, rel=0.05)


# ----------------------------------------------------------------------------- shapes


def test_shapes_volume_inertia_and_spheres():
    s = B.sphere(2.0, 0.5)
    assert s.volume == pytest.approx(4 / 3 * math.pi * 0.125)
    assert s.inertia == pytest.approx((0.2, 0.2, 0.2))
    b = B.box(3.0, (0.5, 1.0, 1.5))
    assert b.inertia[0] == pytest.approx(3.0 * (1.0 + 2.25) / 3)
    assert b.volume == pytest.approx(6.0)
    c = B.capsule(2.0, 1.5, 1.5)
    assert c.push_scale == 3.0  # Unity scale 3: three push points
    assert c.volume == pytest.approx(math.pi * 2.25 * 3.0 + 4 / 3 * math.pi * 3.375)
    d = B.sphere(radius=0.5, density=0.5)
    assert d.mass == pytest.approx(0.5 * s.volume)
    bodies, _ = B.make_bodies([s, c, b])
    assert bodies.p == 8 and bodies.push_slots[1:4] == ((1, 0.0), (1, 2.0), (1, -2.0))
    # A box resting flat on calm water settles level (its corner spheres share the load).
    scene = S.Scene([B.box(1.0, (0.5, 0.3, 0.5), (0.0, 0.32, 0.0))], player=None)
    final, _ = S.simulate(scene, S.Controls.idle(200))
    up = B.quat_rotate(final.bodies.orientation[0], jnp.array([0.0, 1.0, 0.0]))
    assert float(up[1]) > 0.99


def test_closest_point_triangle_against_brute_force():
    rng = np.random.default_rng(0)
    tri = rng.normal(size=(200, 3, 3))
    p = rng.normal(size=(200, 3)) * 2
    cp, bary = closest_point_triangle(jnp.asarray(p), *(jnp.asarray(tri[:, k]) for k in range(3)))
    # Brute force: the best of a dense barycentric sample.
    u = np.linspace(0, 1, 121)
    uu, vv = np.meshgrid(u, u)
    keep = uu + vv <= 1
    w = np.stack([1 - uu[keep] - vv[keep], uu[keep], vv[keep]], -1)  # (S, 3)
    pts = np.einsum("sk,nkd->nsd", w, tri)
    best = np.min(np.linalg.norm(pts - p[:, None], axis=-1), axis=1)
    got = np.linalg.norm(np.asarray(cp) - p, axis=-1)
    assert np.all(got <= best + 1e-5)
    assert np.all(got >= best - 0.02 * np.linalg.norm(tri[:, 1] - tri[:, 0], axis=-1))
    assert np.allclose(np.asarray(bary).sum(-1), 1.0, atol=1e-5)


# ----------------------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: B.sphere(0.0), "mass"),
        (lambda: B.sphere(-1.0), "mass"),
        (lambda: B.sphere(float("nan")), "mass"),
        (lambda: B.sphere(1.0, 0.0), "radius"),
        (lambda: B.sphere(1.0, float("inf")), "size"),
        (lambda: B.capsule(1.0, 0.5, -1.0), "half_length"),
        (lambda: B.box(1.0, (0.5, 0.0, 0.5)), "half_extents"),
        (lambda: B.sphere(radius=0.5, density=0.0), "density"),
        (lambda: B.sphere(1.0, density=1.0), "mass or density"),
        (lambda: B.Body("cone", 1.0, (1.0, 0.0, 0.0)), "kind"),
        (lambda: B.sphere(1.0, restitution=1.5), "restitution"),
        (lambda: B.sphere(1.0, friction=-0.1), "friction"),
        (lambda: B.sphere(1.0, color=(2.0, 0.0, 0.0)), "color"),
        (lambda: B.sphere(1.0, position=(0.0, 0.0)), "position"),
    ],
)
def test_bad_bodies_are_refused(make, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make()


def test_bad_scenes_are_refused():
    with pytest.raises(ValueError, match="outside the pool"):
        S.Scene([B.sphere(1.0, 0.5, (20.0, 1.0, 0.0))])
    with pytest.raises(ValueError, match="inside the pool's floor"):
        S.Scene([B.sphere(1.0, 0.5, (0.0, -2.8, 0.0))], floor_y=-3.0)
    with pytest.raises(ValueError, match="outside the walls.*left wall"):
        S.paper_pool(body_position=(-7.0, 0.5, 0.0))
    with pytest.raises(ValueError, match="push_normal"):
        S.Scene([B.sphere(1.0)], push_normal="smooth")
    with pytest.raises(ValueError, match="collider_window"):
        S.Scene([B.sphere(1.0)], collider_window=0)
    with pytest.raises(ValueError, match="bounce_threshold"):
        S.Scene([B.sphere(1.0)], bounce_threshold=float("nan"))
    with pytest.raises(ValueError, match="wet_drag"):
        S.Scene([B.sphere(1.0)], wet_drag=-1.0)
    with pytest.raises(ValueError, match="player_climb"):
        S.Scene([B.sphere(1.0)], player_climb=-0.5)
    with pytest.raises(ValueError, match="hi > lo"):
        jw.Boxes([(0, 0, 0)], [(1, 0, 1)])
    with pytest.raises(ValueError, match="finite"):
        jw.Boxes([(0, float("nan"), 0)], [(1, 1, 1)])
    with pytest.raises(ValueError, match="push_mode"):
        S.Scene([B.sphere(1.0)], push_mode="magic")
    with pytest.raises(ValueError, match="player"):
        S.Scene([B.sphere(1.0)], player=3)
    with pytest.raises(TypeError, match="Body"):
        S.Scene([{"kind": "sphere"}])
    with pytest.raises(ValueError, match="floor_y"):
        S.Scene([B.sphere(1.0)], floor_y=1.0)
    with pytest.raises(ValueError, match="substeps"):
        S.Scene([B.sphere(1.0)], substeps=0)
    with pytest.raises(ValueError, match="water_density"):
        S.Scene([B.sphere(1.0)], water_density=-1.0)
    with pytest.raises(ValueError, match="body"):
        S.paper_pool(body="huge")


def test_bad_controls_are_refused():
    scene = one_sphere()
    with pytest.raises(ValueError, match="move"):
        S.Controls(np.zeros((5, 3)))
    with pytest.raises(ValueError, match="length <= 1"):
        S.Controls(np.full((5, 2), 1.0))
    with pytest.raises(ValueError, match="click_points"):
        S.Controls(np.zeros((5, 2)), click_points=np.zeros((4, 3)))
    with pytest.raises(ValueError, match="click_forces"):
        S.Controls(np.zeros((5, 2)), click_forces=np.zeros((5, 1)))
    with pytest.raises(ValueError, match="finite"):
        S.Controls(np.full((5, 2), np.nan))
    with pytest.raises(ValueError, match="controls have 5 steps"):
        S.simulate(scene, S.Controls.idle(5), 6)
    with pytest.raises(ValueError, match="record_every"):
        S.simulate(scene, S.Controls.idle(6), record_every=4)
    with pytest.raises(ValueError, match="unknown key"):
        S.Controls.from_keys(["wq"])
    with pytest.raises(ValueError, match="n_steps"):
        S.advance(scene, scene.initial_state(), (0.0, 0.0), 0)
    with pytest.raises(ValueError, match="move"):
        S.advance(scene, scene.initial_state(), (0.0, 2.0), 1)
    with pytest.raises(ValueError, match="index"):
        S.drop(scene, scene.initial_state(), 5, (0.0, 1.0, 0.0))
    with pytest.raises(ValueError, match="outside the pool"):
        S.drop(scene, scene.initial_state(), 0, (50.0, 1.0, 0.0))
    keys = S.Controls.from_keys(["w", "wd", "", "left"])
    assert np.allclose(keys.move, [[0, 1], [1 / math.sqrt(2), 1 / math.sqrt(2)], [0, 0], [-1, 0]])


def test_unstable_water_is_refused_inside_jit():
    scene = one_sphere()

    # A traced spring that breaks dt * sqrt(spring) < 2 fails inside the compiled run.
    def run(spring):
        p = jw.WaterParams(spring=spring, damping=5.0, force_offset=1.0, dt=0.02)
        return S.simulate(scene.replace(params=p), S.Controls.idle(2), record=None)[0].t

    with pytest.raises(Exception, match="sqrt"):
        jax.jit(run)(jnp.float32(20000.0))
