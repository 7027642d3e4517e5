"""`jaxwater.notebook`: the smoke/backend switches and `PoolWidget` driven in-process (keys,
clicks, sliders, refusals, callbacks from another thread, survival of a pyvista render).

The browser test (test_browser_tutorials.py) drives the same widget through JupyterLab; these check its logic with real numbers, faster.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from jaxwater import notebook


def test_smoke_switch(monkeypatch):
    monkeypatch.delenv(notebook.SMOKE_ENV, raising=False)
    assert notebook.smoke() is False and notebook.size(10, 2) == 10
    monkeypatch.setenv(notebook.SMOKE_ENV, "1")
    assert notebook.smoke() is True and notebook.size(10, 2) == 2
    monkeypatch.setenv(notebook.SMOKE_ENV, "maybe")
    with pytest.raises(ValueError, match="JAXWATER_SMOKE must be one of"):
        notebook.smoke()


def test_backend_switch(monkeypatch):
    monkeypatch.delenv(notebook.BACKEND_ENV, raising=False)
    assert notebook.pyvista_backend() == "trame"
    monkeypatch.setenv(notebook.BACKEND_ENV, "Static")
    assert notebook.pyvista_backend() == "static"
    monkeypatch.setenv(notebook.BACKEND_ENV, "vulkan")
    with pytest.raises(ValueError, match="JAXWATER_PYVISTA_BACKEND must be one of"):
        notebook.pyvista_backend()
    with pytest.raises(ValueError, match="backend must be one of"):
        notebook.setup_pyvista("vulkan")


@pytest.fixture(scope="module")
def pool():
    w = notebook.PoolWidget(width=192, height=108)
    yield w
    w.close()


def _is_pool_picture(frame: np.ndarray) -> bool:
    f = frame.astype(float)
    rough = np.abs(np.diff(f, axis=1)).mean()
    blue = np.mean(f[..., 2] > f[..., 0] + 40)
    return rough < 25 and blue > 0.1


@pytest.mark.gl
def test_keys_move_the_player_on_screen(pool):
    pool.reset()
    pool.tick(5)
    start = pool.player_position
    col0 = pool.renderer.project(start[None], camera=pool.camera)[0, 0]
    before = pool.tick(1)
    pool.press("d")
    pool.tick(12)
    pool.release("d")
    after = pool.tick(1)
    moved = pool.player_position
    col1 = pool.renderer.project(moved[None], camera=pool.camera)[0, 0]
    # D moves the player to the right of the picture, by several world units.
    assert col1 > col0 + 10, (col0, col1)
    assert np.hypot(*(moved - start)[[0, 2]]) > 2.0
    assert _is_pool_picture(before) and _is_pool_picture(after)
    assert np.abs(after.astype(float) - before).mean() > 1.0
    assert not pool.held and pool.last_error is None
    # Up moves it away from the camera: along the camera's forward direction on the ground.
    p0 = pool.player_position
    pool.press("ArrowUp")
    pool.tick(8)
    pool.release("ArrowUp")
    d = (pool.player_position - p0)[[0, 2]]
    fwd = pool.camera.forward[[0, 2]]
    assert d @ fwd / np.linalg.norm(fwd) > 1.0


@pytest.mark.gl
def test_click_pushes_the_water_under_the_pixel(pool):
    pool.reset()
    w, h = pool.renderer.width, pool.renderer.height
    target = pool.screen_to_water(w / 2, h * 0.6)
    assert target is not None and abs(target[1]) < 1e-9
    # The pixel of that world point is the pixel clicked (screen -> water -> screen).
    px = pool.renderer.project(target[None], camera=pool.camera)[0]
    assert np.allclose(px, [w / 2, h * 0.6], atol=0.6)
    i = pool.scene.mesh.nearest_vertex(target[0], target[2])
    pool.tick(2)
    before = float(pool.state.water.displacement[i, 1])
    pool.click(w / 2, h * 0.6)
    pool.tick(2)
    after = float(pool.state.water.displacement[i, 1])
    # The click's push (40 N, Unity's offset 0.1) dents the vertex by ~0.05 in two frames.
    assert after < before - 0.02, (before, after)
    pool.click(1, 1)  # the sky: no water there
    assert pool.pending_click is None and "click the water" in pool.message


@pytest.mark.gl
def test_sliders_act_at_once_and_bad_values_keep_the_last_good_state(pool):
    pool.spring_slider.value = 30.0
    assert float(pool.scene.params.spring) == 30.0
    pool.damping_slider.value = 8.0
    assert float(pool.scene.params.damping) == 8.0
    assert "data-spring='30.0000'" in pool.status.value
    pool.damping_slider.value = 55.0  # damping * dt = 1.1 >= 1: the solver refuses
    assert float(pool.scene.params.damping) == 8.0
    assert "refused" in pool.status.value and "damping * dt must be &lt; 1" in pool.status.value
    assert pool.set_params(spring=-1.0) is False
    assert "spring must be finite and &gt; 0" in pool.status.value
    assert float(pool.scene.params.spring) == 30.0
    frame = pool.tick(2)  # still runs on the last good parameters
    assert _is_pool_picture(frame)
    assert pool.set_params(spring=20.0, damping=5.0)


@pytest.mark.gl
def test_sliders_and_code_stay_in_sync_both_ways(pool):
    from jaxwater.notebook import DAMPING_RANGE, SPRING_RANGE

    # log-scaled, over ranges that reach from soft water to past the damping limit 1 / dt
    assert pool.spring_slider.base == 10 and pool.damping_slider.base == 10
    assert pool.spring_slider.min == pytest.approx(np.log10(SPRING_RANGE[0]))
    assert DAMPING_RANGE[1] * float(pool.scene.params.dt) > 1.0 > DAMPING_RANGE[0] * 0.02
    # code -> slider
    assert pool.set_params(spring=10.0)
    assert pool.spring_slider.value == pytest.approx(10.0)
    # the slider's echo of an older value (rounded by the browser) does not undo the code
    pool.set_params(spring=20.0)
    pool.set_params(spring=10.0)
    pool.spring_slider.value = 19.999999999999996
    assert float(pool.scene.params.spring) == 10.0
    assert pool.spring_slider.value == pytest.approx(10.0)
    # a refused value snaps the slider back, with the message, and no float noise in it
    pool.damping_slider.value = 55.0
    assert pool.damping_slider.value == pytest.approx(5.0)
    assert float(pool.scene.params.damping) == 5.0
    assert "refused" in pool.message and "dt=0.02 " in pool.message, pool.message
    assert "0.0199999" not in pool.message
    # a slider value is taken to 3 significant digits
    pool.spring_slider.value = 31.6227766
    assert float(pool.scene.params.spring) == pytest.approx(31.6)
    assert "data-page-fps=" in pool.status.value and "reach the page" in pool.status.value
    assert pool.set_params(spring=20.0, damping=5.0)


@pytest.mark.gl
def test_bad_events_are_reported_not_raised(pool):
    pool.handle_event({"event_type": "pointer_down"})  # no x, y
    assert pool.last_error and "KeyError" in pool.last_error
    assert "error:" in pool.status.value
    pool.last_error = None
    pool.handle_event({"event_type": "key_down", "key": "q"})  # not a control key
    assert not pool.held and pool.last_error is None


def test_constructor_checks():
    with pytest.raises(ValueError, match="steps_per_frame must be an int in"):
        notebook.PoolWidget(steps_per_frame=0)
    for bad in (-1.0, float("nan"), 1e10):  # the one click limit (jaxwater._checks)
        with pytest.raises(ValueError, match=r"click_force must be in \[0, 1000\] newtons"):
            notebook.PoolWidget(click_force=bad)


@pytest.mark.gl
def test_callbacks_from_another_thread(pool):
    """JupyterLab 4.6 may run widget callbacks on another kernel thread: keys and frames from
    a second thread work and the shared state stays consistent."""
    pool.reset()
    p0 = pool.player_position
    out = {}

    def worker():
        pool.press("a")
        out["frame"] = pool.tick(6)
        pool.release("a")

    threads = [threading.Thread(target=worker) for _ in range(2)]
    for t in threads:
        t.start()
    pool.tick(3)  # the main thread at the same time
    for t in threads:
        t.join(60)
    assert _is_pool_picture(out["frame"])
    assert np.hypot(*(pool.player_position - p0)[[0, 2]]) > 1.0
    assert pool.steps % pool.steps_per_frame == 0 and pool.last_error is None


@pytest.mark.gl
def test_frames_survive_a_pyvista_render(pool, monkeypatch):
    """VTK shares the EGL display and terminates it when a window closes; the widget notices
    its lost context and rebuilds its renderer instead of sending noise."""
    import pyvista as pv

    monkeypatch.delenv("DISPLAY", raising=False)
    notebook.setup_pyvista("static")
    sphere = pv.Sphere()
    p = pv.Plotter(window_size=(64, 64))
    p.add_mesh(sphere, scalars=np.arange(sphere.n_points))
    p.screenshot()
    p.close()
    pool.running = False
    rebuilds = pool.rebuilds
    frame = pool.tick(1)
    assert _is_pool_picture(frame)
    assert pool.rebuilds == rebuilds + 1  # the context was lost and rebuilt
    assert np.array_equal(frame, pool.tick(1))  # paused: the same picture again
    pool.running = True


def test_missing_opengl_gives_the_renderers_error(monkeypatch):
    from jaxwater.render import _renderer

    def no_gl():
        raise _renderer.OpenGLUnavailableError("no EGL here (test)")

    monkeypatch.setattr(_renderer, "create_context", no_gl)
    with pytest.raises(_renderer.OpenGLUnavailableError, match="no EGL here"):
        notebook.PoolWidget(width=64, height=36)


@pytest.mark.gl
def test_waves_toggle_and_the_v_key_switch_the_wave_term_without_a_recompile(pool):
    from jaxwater import scene as S
    from jaxwater.play._physics import POOL_DEPTH

    pool.tick(1)
    traces = S._ADVANCE_TRACES
    assert not pool.waves_on and float(pool.scene.params.wave_speed) == 0.0
    pool.handle_event({"event_type": "key_down", "key": "v"})
    assert pool.waves_on and pool.waves_toggle.value  # the button follows the key
    c = float(pool.scene.params.wave_speed)
    assert c == pytest.approx(np.sqrt(9.81 * POOL_DEPTH), rel=1e-6)
    pool.handle_event({"event_type": "key_up", "key": "v"})  # only a press toggles
    assert pool.waves_on
    pool.tick(2)
    assert S._ADVANCE_TRACES == traces  # c is a leaf: the same executable
    pool.waves_toggle.value = False  # the button, as a click in the page sets it
    assert not pool.waves_on and "waves off" in pool.status.value
