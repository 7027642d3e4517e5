"""The guards: bad input refused by name in the dtype that runs, limits and memory checked up
front, the non-finite guard of rollout / simulate / advance, chunks that change nothing (bit
for bit) and a long rollout that Ctrl-C stops."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
import tomllib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxwater as jw
from jaxwater import _checks, _water
from jaxwater import bodies as B
from jaxwater import scene as S
from jaxwater.render._writers import save_png

SMALL = jw.grid_mesh((4.0, 4.0), 0.5)  # 9 x 9 vertices
REST = jw.WaterState.rest(SMALL)
NONE = jw.Pushes.none()


@pytest.fixture(scope="module")
def tiny():
    """A scene small enough to compile quickly: one sphere on a 5 x 5 grid, no player."""
    return S.Scene(
        [B.sphere(1.0, 0.3, (0.0, 0.5, 0.0))],
        jw.grid_mesh((2.0, 2.0), 0.5),
        jw.WaterParams(),
        player=None,
        iterations=1,
    )


def _nan_state(mesh):
    u = np.zeros((mesh.n_vertices, 3), np.float32)
    u[3, 1] = np.nan
    return jw.WaterState(jnp.asarray(u), jnp.zeros_like(jnp.asarray(u)))


@pytest.mark.parametrize(
    ("make", "match"),
    [
        # values that are finite in float64 but not in the float32 that runs
        (lambda: jw.WaterParams(force_offset=1e39), r"force_offset .*= 1e\+39 overflows float32"),
        (lambda: jw.WaterParams(spring=1e39, dt=1e-25), r"spring .*overflows float32"),
        (lambda: jw.WaterParams(dt=1e-50), r"dt .*= 1e-50 underflows float32"),
        (lambda: jw.WaterParams(dt=1e-40), r"dt .*underflows float32"),  # a subnormal
        (lambda: jw.WaterParams(dt=1e-9), r"dt must be >= 1e-06 seconds"),
        (lambda: B.sphere(1e39), r"mass .*overflows float32"),
        (lambda: B.sphere(1.0, 1e39), r"size .*overflows float32"),
        # batches are checked when built, element by element
        (lambda: jw.WaterParams(spring=jnp.array([-1.0])), r"spring must be finite and > 0 .*-1"),
        (
            lambda: jw.WaterParams(spring=jnp.array([20.0, 1.1e4])),
            r"dt \* sqrt\(spring\) must be < 2.*batch index 1",
        ),
        # limits
        (lambda: B.sphere(1e30), r"mass must be in \(0, 10000\] kg"),
        (lambda: jw.Pushes.at([[0, 0, 0]], [1e7]), r"Pushes.forces must be at most 1e\+06"),
        (
            lambda: S.Controls.idle(3).with_click(0, (0, 0, 0), 1e10),
            r"Controls.click_forces must be in \[0, 1000\] newtons",
        ),
        (lambda: jw.grid_mesh((1e300, 1e300), 1e-300), r"spacing = 1e-300 underflows float32"),
        (lambda: jw.grid_mesh((1e30, 1e30), 1e-30), r"1e\+60 x 1e\+60 cells; at most 5e\+07"),
        (
            lambda: jw.rollout(jw.WaterParams(), SMALL, REST, NONE, 2**31),
            r"n_steps must be at most 1e\+09",
        ),
        # indices, states, normals, frames
        (lambda: jw.probe(-5), r"probe indices must be in \[0, "),
        (
            lambda: jw.rollout(jw.WaterParams(), SMALL, REST, NONE, 4, record=jw.probe(10**6)),
            r"probe indices must be in \[0, 81\); got 1000000",
        ),
        (
            lambda: jw.rollout(jw.WaterParams(), SMALL, _nan_state(SMALL), NONE, 4),
            r"WaterState.displacement must be finite; vertex 3",
        ),
        (
            lambda: jw.Pushes.at([[0, 0, 0]], [1.0], normals=[[0.0, 0.0, 0.0]]),
            r"Pushes.normals must be unit vectors.*length 0",
        ),
        (lambda: S.Scene([]), r"at least one Body"),
    ],
)
def test_bad_input_is_refused_by_name(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_the_same_click_limit_everywhere(tiny):
    from jaxwater.notebook import _check_pool_args

    st = tiny.initial_state()
    with pytest.raises(ValueError, match=r"click_force must be in \[0, 1000\] newtons"):
        S.advance(tiny, st, (0.0, 0.0), 2, click_point=(0, 0, 0), click_force=1e10)
    with pytest.raises(ValueError, match=r"click_force must be in \[0, 1000\]"):
        S.step(tiny, st, click_point=(0, 0, 0), click_force=1e10)
    with pytest.raises(ValueError, match=r"click_force must be in \[0, 1000\]"):
        _check_pool_args(2, 1001.0)
    assert _checks.MAX_CLICK_FORCE == 1000.0
    bad = S.SceneState(water=_nan_state(tiny.mesh), bodies=st.bodies, t=st.t)
    with pytest.raises(ValueError, match=r"state.water.displacement must be finite"):
        S.advance(tiny, bad, (0.0, 0.0), 1)


def test_memory_is_checked_up_front(monkeypatch):
    monkeypatch.setattr(_checks, "available_memory", lambda: 2**30)
    pool = jw.grid_mesh((15.0, 20.0), 0.5)
    with pytest.raises(
        ValueError, match=r"record='state'.*needs about 85.2 GiB of memory, and 1.0 GiB"
    ):
        jw.rollout(
            jw.WaterParams(), pool, jw.WaterState.rest(pool), NONE, 3_000_000, record="state"
        )
    with pytest.raises(ValueError, match=r"5001 x 6667 vertices\) needs about 7.9 GiB"):
        jw.grid_mesh((15.0, 20.0), 0.003)


def test_a_scene_record_is_checked_up_front(monkeypatch):
    """The README's promise, for `scene.simulate` too: a record that would not fit in memory
    is refused before any step, with the amount it needs (the hostile-user probe found
    simulate(pool, Controls.idle(10**6)) failing after 34 s with RESOURCE_EXHAUSTED: 28.5 GiB
    of records). The size is the record's own (`jax.eval_shape`), whatever its kind."""
    monkeypatch.setattr(_checks, "available_memory", lambda: 2**30)
    pool = S.paper_pool()
    with pytest.raises(
        ValueError, match=r"record='state', record_every=1\) needs about 28\.\d GiB of memory"
    ):
        S.simulate(pool, S.Controls.idle(10**6))
    with pytest.raises(ValueError, match=r"record=<function>.*needs about 1\.4 GiB.*every k-th"):
        S.simulate(pool, S.Controls.idle(10**5), record=lambda sc, st: st.water.displacement)
    # what fits runs: every 1000th state of 2000 steps is 2 records
    _, rec = S.simulate(pool, S.Controls.idle(2000), record_every=1000)
    assert rec.water.displacement.shape == (2, pool.mesh.n_vertices, 3)


def test_a_nan_frame_is_not_written(tmp_path):
    frame = np.full((8, 8, 3), 0.5)
    frame[2, 3, 1] = np.nan
    with pytest.raises(ValueError, match=r"frame holds 1 NaN or inf values"):
        save_png(tmp_path / "f.png", frame)
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------------------- the guard


def _blowing_state(mesh, u0=1e35):
    # spring 9999 at dt 0.02 is stable (dt sqrt(spring) = 1.9999), but its oscillation
    # amplifies a start of 1e35 past float32's range within a few steps
    u = np.zeros((mesh.n_vertices, 3), np.float32)
    u[7, 1] = u0
    return jw.WaterState(jnp.asarray(u), jnp.zeros_like(jnp.asarray(u)))


STIFF = jw.WaterParams(spring=9999.0, damping=0.0, dt=0.02)


def test_rollout_names_the_first_non_finite_step(monkeypatch):
    # the trajectory of the plain scan (no guard, no chunks): its first state not finite
    _, traj = _water._rollout(STIFF, SMALL, _blowing_state(SMALL), NONE, 40, "state", 1, False)
    ok = np.isfinite(np.asarray(traj.displacement)).all((1, 2))
    ok &= np.isfinite(np.asarray(traj.velocity)).all((1, 2))
    first = int(np.argmin(ok)) + 1 if not ok.all() else None
    assert first is not None and first > 4
    for chunk_steps in (1000, 4):  # one chunk, and the bad step in the third chunk
        monkeypatch.setattr(_water, "_CHUNK_WORK", SMALL.n_vertices * chunk_steps)
        with pytest.raises(jw.NonFiniteError, match=rf"at step {first} of 40") as e:
            jw.rollout(STIFF, SMALL, _blowing_state(SMALL), NONE, 40, record=jw.probe([7]))
        assert e.value.step == first
        assert "likely cause" in str(e.value)


def test_rollout_in_chunks_is_bit_identical(monkeypatch):
    rng = np.random.default_rng(3)
    n = 60
    pts = np.column_stack([rng.uniform(-2, 2, (n, 2))[:, 0], np.zeros(n), rng.uniform(-2, 2, n)])
    timed = jw.Pushes(pts[:, None], np.tile([0.0, 1, 0], (n, 1, 1)), rng.uniform(0, 30, (n, 1)))
    fixed = jw.Pushes.at([[0.3, 0.0, -0.2]], [12.0])
    params = jw.WaterParams(spring=30.0, damping=2.0)
    for pushes in (timed, fixed):
        one = jw.rollout(params, SMALL, REST, pushes, n, record="state", every=3)
        monkeypatch.setattr(_water, "_CHUNK_WORK", SMALL.n_vertices * 9)  # 9-step chunks
        assert _water._chunk_steps(SMALL.n_vertices, 3) == 9
        many = jw.rollout(params, SMALL, REST, pushes, n, record="state", every=3)
        monkeypatch.undo()
        for a, b in zip(jax.tree_util.tree_leaves(one), jax.tree_util.tree_leaves(many)):
            assert a.shape == b.shape
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_simulate_in_chunks_is_bit_identical_and_guarded(tiny, monkeypatch):
    ctrl = S.Controls.idle(20).with_click(3, (0.2, 0.0, 0.1), 30.0, 5)
    one_final, one = S.simulate(tiny, ctrl, record_every=2)
    monkeypatch.setattr(S, "_SCENE_CHUNK", 6)  # chunks of 6, 6, 6 and a padded, masked 2
    many_final, many = S.simulate(tiny, ctrl, record_every=2)
    monkeypatch.undo()
    pairs = zip(
        jax.tree_util.tree_leaves((one_final, one)), jax.tree_util.tree_leaves((many_final, many))
    )
    for a, b in pairs:
        assert a.shape == b.shape
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(one.water.displacement[:, :, 1].min()) < -1e-3  # the click moved the water
    # The same compiled run from a state that overflows float32: refused, naming the step.
    stiff = tiny.replace(params=STIFF)
    st = tiny.initial_state()
    start = S.SceneState(water=_blowing_state(tiny.mesh, 1e37), bodies=st.bodies, t=st.t)
    with pytest.raises(_checks.NonFiniteError, match=r"simulate: the scene became non-finite"):
        S.simulate(stiff, ctrl, state=start, record_every=2)
    # advance: the same guard; the caller's state is untouched, so a loop keeps it.
    with pytest.raises(_checks.NonFiniteError, match=r"advance: .*at step 1 of 3") as e:
        S.advance(stiff, start, (0.0, 0.0), 3)
    assert e.value.step == 1
    assert float(start.water.displacement[7, 1]) == pytest.approx(1e37)


def test_ctrl_c_stops_a_long_rollout():
    code = textwrap.dedent(
        """
        import jaxwater as jw
        m = jw.grid_mesh((4.0, 4.0), 0.5)
        print("start", flush=True)
        jw.rollout(jw.WaterParams(), m, jw.WaterState.rest(m), jw.Pushes.none(), 10**9)
        print("finished", flush=True)
        """
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    p = subprocess.Popen(
        [sys.executable, "-c", code],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
    )
    try:
        assert p.stdout.readline().strip() == "start"
        time.sleep(3.0)  # compiled and inside the chunk loop (10^9 steps take hours)
        assert p.poll() is None
        t0 = time.perf_counter()
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=30)
        waited = time.perf_counter() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert "KeyboardInterrupt" in err and "finished" not in out
    assert waited < 10.0, waited
    print(f"stopped {waited:.2f} s after SIGINT")


@settings(max_examples=25, deadline=None, database=None)
@given(
    move=st.one_of(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), st.just((2.0, 0.0)), st.none()),
    n=st.one_of(st.integers(-1, 70), st.floats(0, 3), st.just(True)),
    point=st.one_of(st.none(), st.tuples(st.floats(-3, 3), st.just(0.0), st.floats(-3, 3))),
    force=st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(0, 1000)),
)
def test_advance_arguments(tiny, move, n, point, force):
    """Every argument of advance: a clear error naming it, or a finite state."""
    names = ("move", "n_steps", "click_point", "click_force")
    try:
        out = S.advance(tiny, tiny.initial_state(), move, n, click_point=point, click_force=force)
    except (ValueError, TypeError) as e:
        assert any(k in str(e) for k in names), str(e)
        return
    leaves = jax.tree_util.tree_leaves(out)
    assert all(np.isfinite(np.asarray(a)).all() for a in leaves if np.asarray(a).dtype.kind == "f")


def test_play_keeps_the_last_good_state(monkeypatch):
    """play's physics keeps the state it had when the scene's guard finds a non-finite step."""
    from jaxwater import scene as S
    from jaxwater.play._physics import ScenePhysics

    phys = ScenePhysics(drop_slots=0)
    before = phys.state

    def blows_up(*args, **kwargs):
        raise _checks.NonFiniteError("advance: non-finite at step 1", step=1)

    monkeypatch.setattr(S, "advance", blows_up)
    assert phys.advance((0.0, 0.0), 2) is False
    assert phys.state is before


def test_fit_toml_messages_name_the_file_and_key(tmp_path, monkeypatch):
    from jaxwater.fit import _solve, _targets

    monkeypatch.setattr(_checks, "available_memory", lambda: 16 * 2**30)

    base = (
        '[test]\nkind = "landing"\nmass = 2.0\nduration = 6.0\n\n[target]\nsag = 0.6\n\n'
        "[free]\nspring = [2.0, 100.0]\n"
    )

    def load(name, text):
        path = tmp_path / f"{name}.toml"
        path.write_bytes(text if isinstance(text, bytes) else text.encode())
        with pytest.raises(ValueError) as e:
            _targets.load_target(path)
        assert str(path) in str(e.value)
        return str(e.value)

    assert "is not UTF-8 text" in load("latin", b'name = "\x82"\n' + base.encode())
    msg = load("coarse", base.replace("duration = 6.0", "duration = 6.0\nspacing = 100.0"))
    assert "[test] spacing (line 5)" in msg and "at least one cell" in msg
    msg = load("fine", base.replace("duration = 6.0", "duration = 6.0\nspacing = 0.003"))
    assert "[test] spacing" in msg and "GiB of memory" in msg
    msg = load("long", base.replace("duration = 6.0", "duration = 1e7"))
    assert "[test] duration" in msg
    assert "[fixed] dt" in load("unstable", base + "\n[fixed]\ndt = 0.5\n")
    assert "[free] spring" in load("stiff", base.replace("100.0]", "1e6]"))
    msg = load("start", base + "\n[start]\nspring = 1e9\n")
    assert "start 1000000000.0 is outside the bound [2.0, 100.0] of [free] spring" in msg
    # the same rule for a start given to the fit (the CLI's --start)
    target = _targets.target_from_dict(tomllib.loads(base))
    with pytest.raises(ValueError, match=r"start 1000000000.0 is outside the bound \[2.0, 100.0\]"):
        _solve.fit_batch([target], [{"spring": 1e9}], progress=False)
