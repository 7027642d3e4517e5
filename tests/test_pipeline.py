"""The scene step's stages, each against a closed form or the NumPy oracle; the resting sag
over a sweep of masses and springs (and where the closed form ends, and why); the pool's
walls; jit, vmap and grad of the step."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwater as jw
from jaxwater import _pipeline as P
from jaxwater import bodies as B
from jaxwater import reference
from jaxwater import scene as S
from jaxwater._collider import raycast_down
from jaxwater._water import _rest_rows, _to_rows

G = 9.81


def flat_scene(bodies, **kw):
    kw.setdefault("player", None)
    params = jw.WaterParams(spring=kw.pop("spring", 20.0), damping=5.0, force_offset=1.0, dt=0.02)
    return S.Scene(bodies, jw.grid_mesh((15.0, 20.0), 0.5), params, kw.pop("waves", None), **kw)


def carry_of(scene, state):
    rest = _rest_rows(scene.mesh, state.water.displacement.dtype)
    return rest, (_to_rows(state.water), state.bodies, state.t)


# ----------------------------------------------------------------------------- the stages


def test_collider_stage_is_mesh_plus_the_wave_sum():
    waves = jw.Waves([0.3, 0.1], [1.0, 0.5], [1.0, -2.0], [1.0, 3.0], [0.0, 1.0])
    scene = flat_scene([B.sphere(1.0, 0.5, (0.0, 2.0, 0.0))], waves=waves)
    rng = np.random.default_rng(1)
    disp = rng.normal(scale=0.1, size=(scene.mesh.n_vertices, 3))
    vel = rng.normal(scale=0.1, size=(scene.mesh.n_vertices, 3))
    state = S.SceneState(
        water=jw.WaterState(jnp.asarray(disp, jnp.float32), jnp.asarray(vel, jnp.float32)),
        bodies=scene.initial,
        t=jnp.float32(0.7),
    )
    rest, (rows, _, t) = carry_of(scene, state)
    feat = np.asarray(P.collider(scene, rest, rows, t))
    p = np.asarray(scene.mesh.rest) + disp
    a = waves.as_arrays()
    arg = a["kx"] * p[:, :1] + a["kz"] * p[:, 2:] + a["omega"] * 0.7 + a["phase"]
    hw = (a["amplitude"] * np.sin(arg)).sum(-1)
    dh = (a["amplitude"] * a["omega"] * np.cos(arg)).sum(-1)
    np.testing.assert_allclose(feat[:, 0], p[:, 0], atol=1e-5)
    np.testing.assert_allclose(feat[:, 1], p[:, 1] + hw, atol=1e-5)
    np.testing.assert_allclose(feat[:, 4], vel[:, 1] + dh, atol=1e-5)
    np.testing.assert_allclose(feat[:, 6], hw, atol=1e-5)


def test_drive_player_is_unitys_clamped_velocity_change():
    scene = flat_scene([B.sphere(2.0, 0.5, (0.0, 0.6, 0.0), velocity=(3.0, -1.0, -12.0))], player=0)
    bs = P.drive_player(scene, scene.initial, jnp.asarray([1.0, 1.0]) / math.sqrt(2))
    target = 10.0 / math.sqrt(2)
    v = np.asarray(bs.velocity[0])
    assert v[0] == pytest.approx(target, abs=1e-5)  # change 4.07: within the clamp
    assert v[1] == pytest.approx(-1.0)  # y untouched
    assert v[2] == pytest.approx(-12.0 + 10.0, abs=1e-5)  # change 19.07 clamped to 10


def test_click_presses_the_topmost_body_under_it_else_the_water():
    scene = flat_scene([B.sphere(1.0, 0.5, (1.0, 0.6, 0.0)), B.sphere(1.0, 0.5, (1.0, 2.0, 0.0))])
    press, water = P.click(scene, scene.initial, jnp.asarray([1.2, 0.0, 0.1]), 7.0)
    assert np.asarray(press).tolist() == [[0, 0, 0], [0, -7.0, 0]] and float(water) == 0.0
    press, water = P.click(scene, scene.initial, jnp.asarray([4.0, 0.0, 0.0]), 7.0)
    assert not np.any(np.asarray(press)) and float(water) == 7.0


def test_rigid_bodies_in_free_fall_follow_semi_implicit_euler():
    scene = flat_scene([B.sphere(1.0, 0.5, (0.0, 3.0, 0.0), velocity=(1.0, 2.0, 0.0))])
    rest, (rows, bs, t) = carry_of(scene, scene.initial_state())
    feat = P.collider(scene, rest, rows, t)
    bs2, wet = P.rigid_bodies(scene, feat, bs, jnp.zeros((1, 3)))
    h = 0.02 / scene.substeps
    # substeps of v += g h; x += v h (no drag on the linear motion: Unity's drag 0)
    v, y = 2.0, 3.0
    for _ in range(scene.substeps):
        v -= G * h
        y += v * h
    assert float(bs2.velocity[0, 1]) == pytest.approx(v, abs=1e-5)
    assert float(bs2.position[0, 1]) == pytest.approx(y, abs=1e-5)
    assert float(bs2.position[0, 0]) == pytest.approx(0.02, abs=1e-6)
    assert not bool(bs2.touched[0]) and not bool(wet["wet"][0])


def test_body_pushes_cast_down_to_the_water_unless_a_wall_is_first():
    ball = B.sphere(1.5, 0.5, (1.0, 0.7, 2.0))
    on_wall = B.sphere(1.0, 0.3, (-7.2, 1.6, 0.0), active=True)
    scene = flat_scene([ball, B.sphere(2.0, 0.5, (3.0, 0.6, -1.0))], pool="unity", player=1)
    rest, (rows, bs, t) = carry_of(scene, scene.initial_state())
    feat = P.collider(scene, rest, rows, t)
    bs = B.BodyState(
        **{
            **{k: getattr(bs, k) for k in bs.__dataclass_fields__},
            "touched": jnp.asarray([True, False]),
        }
    )
    wet = {
        "sinking": jnp.zeros(2, bool),
        "approach": jnp.zeros(2),
        "new_contact": jnp.zeros(2, bool),
    }
    pushes = P.body_pushes(scene, feat, bs, wet, jnp.asarray([0.0, 0.0, 5.0]), jnp.float32(4.0))
    pts, nrm, f = (np.asarray(a) for a in (pushes.points, pushes.normals, pushes.forces))
    # Flat water: the rays hit (x, 0, z) with the face normal +y; F = m g (Eq. 2); the
    # player pushes untouched; the click at offset 0.1 (the water step adds force_offset).
    np.testing.assert_allclose(pts[:2], [[1.0, 0.0, 2.0], [3.0, 0.0, -1.0]], atol=1e-6)
    np.testing.assert_allclose(nrm[:2], [[0, 1, 0], [0, 1, 0]], atol=1e-6)
    np.testing.assert_allclose(f, [1.5 * G, 2.0 * G, 4.0], rtol=1e-6)
    np.testing.assert_allclose(pts[2], [0.0, -(1.0 - P.CLICK_OFFSET), 5.0], atol=1e-6)
    # Over the left wall (its top at 1.2 above the water) the ray's first hit is the wall.
    with pytest.raises(ValueError, match="left wall"):
        flat_scene([on_wall], pool="unity")
    moved = B.BodyState(
        **{
            **{k: getattr(bs, k) for k in bs.__dataclass_fields__},
            "position": bs.position.at[0].set(jnp.asarray([-7.2, 1.6, 0.0])),
        }
    )
    pushes = P.body_pushes(scene, feat, moved, wet, jnp.asarray([0.0, 0.0, 5.0]), jnp.float32(0))
    assert float(pushes.forces[0]) == 0.0 and float(pushes.forces[1]) == pytest.approx(2 * G)
    # Another body under the ray is hit first: the upper body's ray pushes nothing.
    stacked = B.BodyState(
        **{
            **{k: getattr(bs, k) for k in bs.__dataclass_fields__},
            "position": bs.position.at[0].set(jnp.asarray([3.0, 1.7, -1.0])),
        }
    )
    pushes = P.body_pushes(scene, feat, stacked, wet, jnp.asarray([0.0, 0.0, 5.0]), 0.0)
    assert float(pushes.forces[0]) == 0.0 and float(pushes.forces[1]) == pytest.approx(2 * G)


def test_the_water_stage_is_the_numpy_oracles_step(x64):
    """One whole scene step: the water part equals `reference.water_step` with the pushes
    the step reports (the bodies' rays and the click)."""
    scene = S.paper_pool(spring=17.0, damping=3.0, body="both", waves=True)
    state, _ = S.simulate(scene, S.Controls.segments([((0.0, 1.0), 0.4)]))
    rest, carry = carry_of(scene, state)
    ctrl = (jnp.asarray([0.0, 1.0]), jnp.asarray([1.0, 0.0, 2.0]), jnp.asarray(30.0))
    (rows, _, _), pushes, _ = P.step(scene, rest, carry, ctrl)
    u, v = reference.water_step(
        np.asarray(scene.mesh.rest),
        np.asarray(state.water.displacement),
        np.asarray(state.water.velocity),
        np.asarray(pushes.points),
        np.asarray(pushes.normals),
        np.asarray(pushes.forces),
        17.0,
        3.0,
        1.0,
        0.02,
    )
    assert np.count_nonzero(np.asarray(pushes.forces)) >= 3
    np.testing.assert_allclose(np.stack(rows[:3], -1), u, atol=1e-12)
    np.testing.assert_allclose(np.stack(rows[3:], -1), v, atol=1e-12)


def test_the_pushes_are_the_exact_ray_casts(x64):
    """The paper-mode push points are brute-force ray casts of the collider (rest +
    displacement + waves) from the bodies' centres, minus the wave height; the normals are
    the hit triangles' face normals."""
    scene = S.paper_pool(spring=10.0, body="large", waves=True)
    state, _ = S.simulate(scene, S.Controls.segments([((0.0, 1.0), 0.6), ((0.0, 0.3), 0.6)]))
    rest, carry = carry_of(scene, state)
    feat = P.collider(scene, rest, carry[0], carry[2])
    zero = (jnp.zeros(2), jnp.zeros(3), jnp.zeros(()))
    (_, bs, _), pushes, _ = P.step(scene, rest, carry, zero)
    tri = np.asarray(scene.mesh.triangles)
    corners = np.asarray(feat[:, :3])[tri]
    x = np.asarray(bs.position)  # the rays start where the bodies moved to in this step
    offs = np.array([o for _, o in scene.bodies.push_slots])
    bi = np.array([i for i, _ in scene.bodies.push_slots])
    origins = np.stack([x[bi, 0] + offs, x[bi, 1], x[bi, 2]], -1)
    hit, point, normal, tri_hit = reference.raycast_down(corners, origins)
    assert hit.all()
    # the wave height at the hit, interpolated over the hit triangle (the collider is linear)
    c = corners[tri_hit]  # (R, 3 corners, 3)
    hw_c = np.asarray(feat[:, 6])[tri[tri_hit]]

    def orient(a, b, px, pz):
        return (b[:, 2] - a[:, 2]) * (px - a[:, 0]) - (b[:, 0] - a[:, 0]) * (pz - a[:, 2])

    ny = orient(c[:, 0], c[:, 1], c[:, 2, 0], c[:, 2, 2])
    w0 = orient(c[:, 1], c[:, 2], point[:, 0], point[:, 2]) / ny
    w1 = orient(c[:, 2], c[:, 0], point[:, 0], point[:, 2]) / ny
    hw = w0 * hw_c[:, 0] + w1 * hw_c[:, 1] + (1 - w0 - w1) * hw_c[:, 2]
    got = np.asarray(pushes.points[: len(bi)])
    np.testing.assert_allclose(got[:, [0, 2]], point[:, [0, 2]], atol=1e-9)
    np.testing.assert_allclose(got[:, 1], point[:, 1] - hw, atol=1e-9)
    np.testing.assert_allclose(np.asarray(pushes.normals[: len(bi)]), normal, atol=1e-9)


# ----------------------------------------------------------------------------- resting sag


def resting(mass, spring, push_normal="face", steps=600, last=50):
    """(sag, cos, moved) of a body left on flat water: the deepest vertex's depth and the
    y of the face normal the body's ray hits, each the mean over the ``last`` steps (1 s),
    and the range of the body's position over them.

    Means, not the last step's values: the body still wobbles on its contacts by ~0.01, and
    in a deep dent its ray passes from one tilted face to its neighbour as it does, so the
    face normal at one instant is decided by the last bits of rounding (measured, the body
    left at m = 1.5, spring 10: 0.863 with AVX-512 against 0.929 with SSE4_2 at the last
    step)."""
    body = B.sphere(mass, 0.5, (0.0, 0.51, 0.0))
    scene = flat_scene(
        [body], spring=spring, push_normal=push_normal, waves=jw.Waves([0.0], [1.0], [1.0], [1.0])
    )

    def probe(scene, state):
        p = state.bodies.position[0]
        surf = scene.mesh.rest + state.water.displacement
        hit = raycast_down(scene.mesh, surf, p[0:1], p[2:3], p[1:2], window=3)
        deepest = -jnp.min(state.water.displacement[:, 1])
        return jnp.concatenate([jnp.stack([deepest, hit.normal[0, 1]]), p])

    _, rec = S.simulate(scene, S.Controls.idle(steps), record=probe)
    rec = np.asarray(rec, dtype=float)[-last:]
    return float(rec[:, 0].mean()), float(rec[:, 1].mean()), np.ptp(rec[:, 2:], axis=0)


@pytest.mark.parametrize(
    ("mass", "spring"),
    [(0.5, 20.0), (1.0, 20.0), (1.2, 20.0), (0.5, 10.0), (1.0, 40.0), (2.5, 40.0)],
)
def test_resting_sag_matches_the_closed_form(mass, spring):
    """The push is re-cast on the surface every step at hit point + normal * offset, so the
    vertex under a resting body sees |d| = offset: sag = F_w / (spring (1 + offset^2)).
    Measured to hold within 2 % up to F_w / spring ~ 0.6 (-1.4 % at 0.61, -2.0 % at 0.74; the
    next test says why it ends)."""
    sag, _, moved = resting(mass, spring)
    assert sag == pytest.approx(mass * G / (spring * 2.0), rel=0.02)
    assert moved[1] < 2e-3 and max(moved[0], moved[2]) < 1e-2  # at rest


@pytest.mark.parametrize(("mass", "spring"), [(1.0, 10.0), (2.5, 20.0), (1.5, 10.0)])
def test_deeper_dents_sag_less_by_the_tilt_of_the_hit_face(mass, spring):
    """Beyond F_w / spring ~ 0.7 the closed form ends, and why: Unity pushes along the hit
    triangle's *face* normal. In a deep, narrow dent the triangle under the body tilts by
    theta, so the vertex under it gets F_w / (1 + offset^2) along the tilted normal and sinks
    by F_w cos(theta) / (spring (1 + offset^2)): measured within 0.4 % for F_w / spring of
    0.98, 1.23 and 1.47, the body at rest (means over its last second, with AVX-512 and with
    SSE4_2; 1 % is asked)."""
    sag, cos, moved = resting(mass, spring)
    closed = mass * G / (spring * 2.0)
    assert sag < closed * 0.98  # the plain closed form no longer holds
    assert sag == pytest.approx(closed * cos, rel=0.01)
    assert moved[1] < 1e-2 and max(moved[0], moved[2]) < 2e-2  # at rest


@pytest.mark.parametrize("mass", [2.0, 2.5, 3.0])
def test_past_f_over_spring_two_the_resting_state_ends(mass):
    """From F_w / spring ~ 2 (measured: m = 2, 2.5 and 3 at spring 10; F_w / spring 1.96, 2.45,
    2.94) no resting state follows either form: the dent is as deep as the body is wide, the
    faces under it tilt more as it deepens, and the vertical share of the push falls as fast
    as the weight grows. The sag saturates near 0.6 whatever the mass (0.98 and more by the
    linear rule; measured 0.60 to 0.64 for m = 2 to 3) and misses even the tilted form by more
    than 3 %. So m = 2 at spring 10 does not rest at the closed form: it sits 0.64 deep."""
    sag, cos, _ = resting(mass, 10.0)
    closed = mass * G / 20.0
    assert sag < 0.7
    assert abs(sag / (closed * cos) - 1.0) > 0.03


def test_interpolated_normals_are_an_option_that_keeps_the_linear_sag():
    """``push_normal="interpolated"`` (jaxwater's): at the bottom of a symmetric dent the
    interpolated vertex normal is vertical, so the linear closed form holds where the face
    normal's does not (m = 2 at spring 10)."""
    sag, _, _ = resting(2.0, 10.0, push_normal="interpolated")
    assert sag == pytest.approx(2.0 * G / 20.0, rel=0.02)


# ----------------------------------------------------------------------------- walls


def test_open_bounds_are_the_water_between_the_walls():
    assert S.paper_pool().open_bounds == pytest.approx((-6.73, 5.44, -10.0, 9.72))
    assert flat_scene([B.sphere(1.0, 0.5, (0, 1, 0))]).open_bounds == pytest.approx(
        (-7.5, 7.5, -10, 10)
    )


def test_a_body_pushed_at_full_speed_into_the_walls_stays_in_the_pool():
    scene = S.paper_pool(
        body="small", waves=False, body_position=(-5.0, 0.5, 7.0), player_position=(-3.0, 0.5, 5.0)
    )
    # the player drives at speed 10 into the left wall, then the far wall, then the corner
    moves = S.Controls.segments([((-1.0, 0.0), 1.0), ((0.0, 1.0), 1.0), ((-0.7, 0.7), 1.0)])
    _, traj = S.simulate(scene, moves, record="bodies")
    x = np.asarray(traj[0].position, dtype=float)
    r = 0.5
    # Contacts are found once a step (Unity's discrete collision at 50 Hz): a body arriving at
    # speed 10 overlaps the wall by up to one step's travel less the gap it had (measured:
    # 0.126 for the player), then the correction pushes it back out. It never gets through.
    assert np.all(x[:, :, 0] > -6.73 + r - 0.2)  # the walls' inner faces
    assert np.all(x[:, :, 2] < 9.72 - r + 0.2)
    assert np.all(x[-1, :, 0] > -6.73 + r - 0.02)  # pushed back out while still driven
    assert np.all(np.asarray(traj[0].active))


@pytest.mark.parametrize("restitution", [0.0, 1.0])
def test_a_body_thrown_at_a_wall_gains_no_energy(restitution):
    ball = B.sphere(1.0, 0.3, (3.0, 0.9, 0.0), velocity=(10.0, 0.0, 0.0), restitution=restitution)
    scene = S.Scene([ball], player=None, pool="unity")
    _, traj = S.simulate(scene, S.Controls.idle(25), record="bodies")
    v = np.asarray(traj[0].velocity[:, 0], dtype=float)
    y = np.asarray(traj[0].position[:, 0, 1], dtype=float)
    e = 0.5 * np.sum(v * v, -1) + G * y
    assert np.max(e) <= (0.5 * 100.0 + G * 0.9) * 1.001
    assert np.max(np.asarray(traj[0].position[:, 0, 0])) < 5.44  # it did not pass the wall
    assert v[-1, 0] <= 0.0  # it was stopped (restitution 0) or sent back (1)


# ----------------------------------------------------------------------------- transforms


def test_the_step_jits_vmaps_over_parameters_and_differentiates():
    scene = S.paper_pool(body="small", waves=False)
    state = scene.initial_state()

    def depth_after(spring, n=3):
        sc = scene.replace(params=scene.params.replace(spring=spring))
        st = state
        for _ in range(n):
            st = S.step(sc, st, jnp.asarray([0.0, 0.5]))
        return -jnp.min(st.water.displacement[:, 1])

    springs = jnp.asarray([10.0, 20.0, 40.0])
    batched = jax.jit(jax.vmap(depth_after))(springs)
    one = jax.jit(depth_after)
    one_by_one = [float(one(s)) for s in springs]
    np.testing.assert_allclose(np.asarray(batched), one_by_one, rtol=1e-5)
    g = float(jax.jit(jax.grad(depth_after))(jnp.float32(20.0)))
    fd = (float(one(jnp.float32(20.5))) - float(one(jnp.float32(19.5)))) / 1.0
    assert np.isfinite(g) and g == pytest.approx(fd, rel=0.05)


def test_a_run_past_the_collider_window_is_refused():
    body = B.sphere(30.0, 0.5, (0.0, 0.51, 0.0))  # heavy: its dent pushes vertices far aside
    scene = flat_scene([body], spring=10.0, collider_window=1)
    with pytest.raises(ValueError, match="collider_window"):
        S.simulate(scene, S.Controls.idle(200), record=None)


def test_bad_rays_boxes_and_starts_are_refused():
    mesh = jw.grid_mesh((4.0, 4.0), 0.5)
    ok = jnp.zeros(2)
    for kw, match in (
        ({"x": jnp.asarray([0.0, jnp.nan])}, "x must be finite"),
        ({"z": jnp.asarray([jnp.inf, 0.0])}, "z must be finite"),
        ({"y0": jnp.asarray([jnp.nan, 1.0])}, "y0 must not be NaN"),
        ({"x": jnp.zeros(3)}, "one length"),
        ({"surface": mesh.rest.at[0, 1].set(jnp.nan)}, "surface must be finite"),
        ({"surface": mesh.rest[:-1]}, "surface must be"),
        ({"window": 0}, "window"),
        ({"window": 1.5}, "window"),
    ):
        args = {"surface": mesh.rest, "x": ok, "z": ok, "y0": ok + 1.0, "window": 2} | kw
        with pytest.raises(ValueError, match=match):
            jw.raycast_down(mesh, args.pop("surface"), args.pop("x"), args.pop("z"), **args)
    # a ray straight down from above everything may start at +inf
    hit = jw.raycast_down(mesh, mesh.rest, ok, ok, jnp.full(2, jnp.inf), window=2)
    assert bool(jnp.all(hit.hit))
    with pytest.raises(ValueError, match="Boxes: every box needs hi > lo"):
        jw.Boxes([(0.0, 0.0, 0.0)], [(1.0, 1.0, 0.0)])
    with pytest.raises(ValueError, match="walls_x"):
        jw.unity_pool(walls_x=(3.0, -3.0))
    with pytest.raises(ValueError, match="starts outside the walls"):
        S.paper_pool(player_position=(6.0, 0.5, 0.0))
    with pytest.raises(ValueError, match="starts outside the walls"):
        S.paper_pool(body_position=(0.0, 0.5, 9.9))
    with pytest.raises(ValueError, match="inside the pool's far wall"):
        S.paper_pool(body_position=(0.0, 0.5, 9.5))
    scene = S.paper_pool(waves=False)
    with pytest.raises(ValueError, match="drop: the body would start outside the walls"):
        S.drop(scene, scene.initial_state(), 1, (-7.0, 1.0, 0.0))


# ----------------------------------------------------------------------------- the study's switches


def test_unitys_per_frame_forces_add_up_over_the_frames_of_a_physics_step():
    """CharacterControl runs once per rendered frame: at 300 fps six velocity changes, each
    computed from the same physics velocity and clamped to 10, reach one physics step."""
    body = B.sphere(2.0, 0.5, (0.0, 0.6, 0.0))
    for rate, per_frame, want in ((300.0, True, 60.0), (300.0, False, 10.0), (50.0, True, 10.0)):
        scene = flat_scene([body], player=0, frame_rate=rate, player_per_frame=per_frame)
        bs = P.drive_player(scene, scene.initial, jnp.asarray([1.0, 0.0]))
        assert float(bs.velocity[0, 0]) == pytest.approx(want)
    with pytest.raises(ValueError, match="frame_rate must be a whole multiple"):
        flat_scene([body], frame_rate=60.0)
    with pytest.raises(ValueError, match="impact_push"):
        flat_scene([body], impact_push="sometimes")


def test_the_deformer_at_a_higher_frame_rate_steps_the_water_per_frame(x64):
    """frame_rate = 150 (3 frames per physics step): the water takes three steps of dt / 3,
    each with the click re-cast on it (the rollout with the click fixed differs by the
    re-cast, a few percent of the dent)."""
    body = B.sphere(1.0, 0.5, (0.0, 500.0, 0.0))  # far above the water: it pushes nothing
    scene = flat_scene([body], frame_rate=150.0)
    state = scene.initial_state()
    out = S.step(scene, state, click_point=jnp.asarray([1.0, 0.0, 2.0]), click_force=30.0)
    prm = jw.WaterParams(spring=20.0, damping=5.0, force_offset=1.0, dt=0.02 / 3)
    pushes = jw.Pushes.at([[1.0, P.CLICK_OFFSET - 1.0, 2.0]], [30.0])
    want, _ = jw.rollout(prm, scene.mesh, jw.WaterState.rest(scene.mesh), pushes, 3)
    got = np.asarray(out.water.displacement)
    err = np.linalg.norm(got - np.asarray(want.displacement)) / np.linalg.norm(want.displacement)
    assert err < 0.05
    one = S.step(
        flat_scene([body]), state, click_point=jnp.asarray([1.0, 0.0, 2.0]), click_force=30.0
    )
    assert np.abs(got - np.asarray(one.water.displacement)).max() > 1e-4  # not the 50 Hz step


def test_airborne_pushes_and_falling_through_are_switches():
    ball = B.sphere(1.0, 0.5, (0.0, 3.0, 0.0))
    for airborne, want in ((True, G), (False, 0.0)):
        scene = flat_scene([ball], push_airborne=airborne)
        rest, (rows, bs, t) = carry_of(scene, scene.initial_state())
        feat = P.collider(scene, rest, rows, t)
        bs = B.BodyState(
            **{
                **{k: getattr(bs, k) for k in bs.__dataclass_fields__},
                "touched": jnp.asarray([True]),
            }
        )
        wet = {
            "sinking": jnp.zeros(1, bool),
            "approach": jnp.zeros(1),
            "new_contact": jnp.zeros(1, bool),
            "first_contact": jnp.zeros(1, bool),
        }
        pushes = P.body_pushes(scene, feat, bs, wet, jnp.zeros(3), 0.0)
        assert float(pushes.forces[0]) == pytest.approx(want)
    # a sphere whose centre is under the surface: pushed back up, or (fall_through) through
    sunk = B.sphere(1.0, 0.5, (0.0, -0.2, 0.0))
    for through, solid in ((False, True), (True, False)):
        scene = flat_scene([sunk], fall_through=through)
        rest, (rows, bs, t) = carry_of(scene, scene.initial_state())
        feat = P.collider(scene, rest, rows, t)
        c, r = P.contact_spheres(scene, bs.position, bs.orientation)
        wc = P.water_contacts(scene, feat, c, r)
        assert (float(wc["pen"][0]) > 0) == solid
