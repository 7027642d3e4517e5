"""Notebook helpers for the tutorials: the pyvista backend switch, the smoke-size switch and
`PoolWidget`, the keyboard-driven pool of tutorial 08 (a jupyter-rfb frame buffer).

Physics never imports this module; it imports the
scene and the renderer lazily, inside the widget, so `import jaxwater.notebook` stays light.

Environment variables:
    JAXWATER_PYVISTA_BACKEND: the pyvista Jupyter backend, one of ``PYVISTA_BACKENDS``
        (default ``trame``, interactive for users; CI and the executed tests use ``static``,
        which embeds a rendered PNG and needs no browser).
    JAXWATER_SMOKE: ``1`` shrinks the tutorials (fewer steps, smaller grids) so the whole set
        executes in the tests in a few minutes; ``0`` or unset is the full size.
"""

from __future__ import annotations

import ctypes
import html
import math
import os
import tempfile
import threading
import time
import traceback
from concurrent.futures import ThreadPoolExecutor

import ipywidgets as widgets
import numpy as np
from jupyter_rfb import RemoteFrameBuffer

from ._checks import MAX_CLICK_FORCE, NonFiniteError, env_flag

__all__ = [
    "BACKEND_ENV",
    "PYVISTA_BACKENDS",
    "SMOKE_ENV",
    "PoolWidget",
    "pyvista_backend",
    "setup_pyvista",
    "size",
    "smoke",
]

BACKEND_ENV = "JAXWATER_PYVISTA_BACKEND"
SMOKE_ENV = "JAXWATER_SMOKE"
# "trame" is pyvista's interactive default (vtk.js in the browser, a trame server in the
# kernel); "client"/"server" pick its two halves; "html" is a standalone vtk.js page;
# "static" is a PNG rendered off screen (what CI uses); "none" shows a separate window.
PYVISTA_BACKENDS = ("trame", "client", "server", "html", "static", "none")


def smoke() -> bool:
    """True when the tutorials should run at their small size (``JAXWATER_SMOKE=1``)."""
    return env_flag(SMOKE_ENV, False)


def size(full, small):
    """``small`` under the smoke switch (``JAXWATER_SMOKE=1``), else ``full``."""
    return small if smoke() else full


def pyvista_backend() -> str:
    """The pyvista backend named by ``JAXWATER_PYVISTA_BACKEND`` (default ``trame``)."""
    raw = os.environ.get(BACKEND_ENV, "").strip().lower() or "trame"
    if raw not in PYVISTA_BACKENDS:
        raise ValueError(f"{BACKEND_ENV} must be one of {', '.join(PYVISTA_BACKENDS)}; got {raw!r}")
    return raw


def setup_pyvista(backend: str | None = None) -> str:
    """Choose pyvista's Jupyter backend (the argument, else the environment) and return it.

    Off-screen backends ("static", and "server"/"trame" without a display) render through
    VTK's EGL window, so a headless machine needs no X server.
    """
    name = pyvista_backend() if backend is None else str(backend).strip().lower()
    if name not in PYVISTA_BACKENDS:
        raise ValueError(f"backend must be one of {', '.join(PYVISTA_BACKENDS)}; got {backend!r}")
    if not os.environ.get("DISPLAY"):
        # Without this VTK first tries X, prints "bad X server connection", then falls back.
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    if name in ("trame", "client", "server"):
        # pyvista's trame server loads trame-vtklocal, which otherwise tries to download VTK's
        # WebAssembly build at start (and prints a traceback offline). The client and server
        # views need none of it: point it at an empty folder unless the user chose one.
        if "VTK_WASM_DIR_OVERRIDE" not in os.environ:
            empty = os.path.join(tempfile.gettempdir(), "jaxwater-no-vtk-wasm")
            os.makedirs(empty, exist_ok=True)
            os.environ["VTK_WASM_DIR_OVERRIDE"] = empty
    import pyvista as pv

    if name == "static" or not os.environ.get("DISPLAY"):
        pv.OFF_SCREEN = name != "none"
    pv.set_jupyter_backend(name)
    pv.global_theme.notebook = name != "none"
    return name


# ----------------------------------------------------------------------------- the pool widget

# Log-scaled sliders: equal drags multiply the value. Spring 2-400 spans soft to stiff water
# (the solver is stable up to (2 / dt)^2 = 10,000 at dt = 0.02); damping 0.05-60 goes past
# 1 / dt = 50, where the solver refuses, so that the refusal can be seen.
# Each slider step is a factor 10^0.01 (2.3 %), counted from the minimum, so that the
# defaults (spring 20, damping 5) and 10, 100 ... sit on the slider's grid exactly.
SPRING_RANGE = (2.0, 400.0)
DAMPING_RANGE = (0.05, 60.0)
_LOG_STEP = 0.01
STATUS_EVERY = 0.25  # seconds between status-line updates while frames stream
JPEG_QUALITY = 70  # jupyter-rfb's JPEG quality while animating (its default is 80)
_ECHO_SECONDS = 3.0  # a slider value equal to one the kernel set this recently is its echo


def _check_pool_args(steps_per_frame, click_force) -> None:
    if isinstance(steps_per_frame, bool) or not isinstance(steps_per_frame, int):
        raise TypeError(f"steps_per_frame must be an int in [1, 16]; got {steps_per_frame!r}")
    if not 1 <= steps_per_frame <= 16:
        raise ValueError(f"steps_per_frame must be an int in [1, 16]; got {steps_per_frame}")
    cf = float(click_force)
    if not (np.isfinite(cf) and 0 <= cf <= MAX_CLICK_FORCE):
        raise ValueError(
            f"click_force must be in [0, {MAX_CLICK_FORCE:g}] newtons; got {click_force!r}"
        )


def _current_egl_context():
    """The EGL context current on this thread (an int), or None when EGL is not loadable."""
    global _EGL
    if _EGL is None:
        try:
            _EGL = ctypes.CDLL("libEGL.so.1")
            _EGL.eglGetCurrentContext.restype = ctypes.c_void_p
        except OSError:
            _EGL = False
    return _EGL.eglGetCurrentContext() if _EGL else None


_EGL = None


class PoolWidget(RemoteFrameBuffer):
    """The paper's pool, live in a notebook: WASD/arrows move the player, a click pushes
    the water, sliders set spring and damping while it runs (a jupyter-rfb frame buffer).

    Display ``widget.ui()`` (the frame, the sliders and a status line). Click the frame
    once to give it the keyboard. Keys move the player relative to the view (W/Up away
    from the camera, D/Right to the right of the screen), as in the paper's project.

    Widget callbacks may arrive on another kernel thread (JupyterLab 4.6), so every
    callback takes ``self.lock``, and all OpenGL work runs on one thread the widget owns,
    with the renderer's context made current inside each call. (A thread of its own also
    keeps VTK/pyvista, which renders on the kernel's main thread with its own EGL context,
    from leaving that thread's EGL state unusable for moderngl: rendering with moderngl on
    the main thread after some pyvista renders crashes Mesa here.) A rejected value (an unstable spring/damping) keeps the last good state and the
    status line says why; errors in a callback are shown there, never raised into the
    kernel.

    Args:
        scene: a `jaxwater.scene.Scene` (default: ``paper_pool(spring, damping)``).
        spring, damping: starting water parameters of the default scene.
        width, height: frame size in pixels.
        steps_per_frame: physics steps (dt each) per drawn frame, fixed so that the
            compiled step is built once.
        camera: a `jaxwater.render` camera preset or `Camera`.
        click_force: force of a click push (newtons).
        renderer_kw: keyword arguments for the widget's own `jaxwater.render.Renderer`
            (floor, style, ...). The widget builds it on its GL thread: an EGL context
            created (and so left current) on another thread cannot be used there.
    """

    def __new__(cls, *args, steps_per_frame: int = 2, click_force: float = 40.0, **kwargs):
        # Check before the widget exists: a half-built widget fails in its __del__.
        _check_pool_args(steps_per_frame, click_force)
        return super().__new__(cls)

    def __init__(
        self,
        scene=None,
        *,
        spring: float = 20.0,
        damping: float = 5.0,
        width: int = 640,
        height: int = 360,
        steps_per_frame: int = 2,
        camera="three_quarter",
        click_force: float = 40.0,
        renderer_kw: dict | None = None,
        **kwargs,
    ):
        from . import render as _render
        from . import scene as _scene

        cf = float(click_force)
        kwargs.setdefault("css_width", f"{int(width)}px")
        kwargs.setdefault("css_height", f"{int(height)}px")
        kwargs.setdefault("resizable", False)
        # jupyter-rfb sends JPEGs while frames stream (PNG once still); 70 is a third smaller
        # than its default 80 with no visible loss on this water.
        kwargs.setdefault("quality", JPEG_QUALITY)
        super().__init__(**kwargs)
        self.lock = threading.RLock()
        self._sc = _scene
        if scene is None:
            # The wave term switched on at trace time with c = 0 (the paper's rule bit for
            # bit, tests/test_waves_travel.py), so the waves toggle swaps a leaf: no recompile.
            scene = _scene.paper_pool(spring, damping)
            scene = scene.replace(params=scene.params.replace(wave_speed=0.0, waves=True))
        self.scene = scene
        self.state = self.scene.initial_state()
        self._gl = ThreadPoolExecutor(max_workers=1, thread_name_prefix="jaxwater-gl")
        self._size = (int(width), int(height))
        self._renderer_kw = dict(renderer_kw or {})
        self._egl_ctx = None
        self.rebuilds = 0  # renderers rebuilt after their EGL context was lost
        try:
            self.renderer = self._on_gl_thread(self._build_renderer)
        except BaseException:
            # No OpenGL (the renderer's OpenGLUnavailableError says what to install): close
            # the half-made widget so nothing is left displayed or running, then re-raise.
            super().close()
            self._gl.shutdown(wait=False)
            raise
        self.ripples = _render.Ripples()
        self._camera_arg = camera  # a preset name is saved as that name (`save_look`)
        self.camera = _render.Camera.resolve(
            camera, self.scene.mesh.bounds, self.renderer.width / self.renderer.height
        )
        self.steps_per_frame = steps_per_frame
        self.click_force = cf
        self.held: set[str] = set()
        self.pending_click = None  # (3,) world point of the next step's push
        self._last_frame = None  # the last rendered frame, (H, W, 3) uint8
        self.frames = 0
        self.steps = 0
        self.blowups = 0  # steps the finite-state guard refused (the state was kept)
        self.running = True
        self.message = ""
        self.last_error: str | None = None
        self._fps = 0.0  # frames the kernel renders per second
        self.page_fps = 0.0  # frames the page confirms per second (jupyter-rfb's feedback)
        self._last_draw = None
        self._status_at = 0.0
        self._page_mark = None  # (time, confirmed frames) of the last page-fps reading
        self._pushing = False  # True while the kernel sets the sliders itself
        self._pushed = {"spring": [], "damping": []}  # (time, value) the kernel set
        # Sliders act immediately: each change rebuilds the scene's WaterParams.
        p = self.scene.params
        self.spring_slider = _log_slider("spring", float(p.spring), SPRING_RANGE)
        self.damping_slider = _log_slider("damping", float(p.damping), DAMPING_RANGE)
        self.run_toggle = widgets.ToggleButton(value=True, description="running", icon="play")
        self.reset_button = widgets.Button(description="reset")
        self.save_button = widgets.Button(description="save this look", icon="save")
        self.waves_toggle = widgets.ToggleButton(
            value=False, description="waves travel (V)", icon="water"
        )
        self.waves_toggle.observe(lambda ch: self.set_waves(bool(ch["new"])), names="value")
        self.status = widgets.HTML()
        self.spring_slider.observe(self._on_slider, names="value")
        self.damping_slider.observe(self._on_slider, names="value")
        self.run_toggle.observe(self._on_run, names="value")
        self.reset_button.on_click(lambda _b: self.reset())
        self.save_button.on_click(lambda _b: self.save_look())
        self._push_sliders()  # remember the starting values: the browser echoes them
        self._update_status()

    # ---- what the notebook shows -----------------------------------------------------
    def ui(self):
        """The frame buffer with its sliders, buttons and status line (an ipywidgets VBox)."""
        row = widgets.HBox([self.spring_slider, self.damping_slider])
        return widgets.VBox(
            [
                self,
                row,
                widgets.HBox(
                    [self.run_toggle, self.reset_button, self.save_button, self.waves_toggle]
                ),
                self.status,
            ]
        )

    def show(self, name: str = "pool") -> None:
        """Display `ui()` and, under it, a plain note that survives a page reload: the
        widgets live in the kernel, so after a reload ``name.show()`` in a cell brings the
        running pool back."""
        from IPython.display import HTML, display

        display(self.ui())
        display(
            HTML(
                "<p class='jaxwater-pool-note' style='font-size:85%;color:#555'>The pool runs "
                "in the kernel. After a page reload, if it is not shown above, run "
                f"<code>{html.escape(name)}.show()</code> in a cell to get it back.</p>"
            )
        )

    @property
    def player_position(self) -> np.ndarray:
        """(3,) world position of the player body."""
        with self.lock:
            i = self.scene.player
            return np.asarray(self.state.bodies.position[i], dtype=float)

    @property
    def move(self) -> np.ndarray:
        """(2,) world (x, z) direction from the held keys, relative to the camera."""
        return self._sc.key_move(self.held, self.camera.forward[[0, 2]])

    # ---- parameters ------------------------------------------------------------------
    def set_params(self, spring=None, damping=None) -> bool:
        """Change spring and/or damping now; False (and the reason in the status) when the
        solver refuses them, in which case the last good values stay. The sliders follow."""
        return self._set_params(spring, damping, push=True)

    def _set_params(self, spring, damping, push: bool) -> bool:
        with self.lock:
            p = self.scene.params
            s = float(p.spring) if spring is None else spring
            c = float(p.damping) if damping is None else damping
            try:
                new = p.replace(spring=s, damping=c)
            except (ValueError, TypeError) as err:
                self.message = (
                    f"refused spring={_num(s)}, damping={_num(c)}: {err} Keeping spring "
                    f"{float(p.spring):.4g}, damping {float(p.damping):.4g}."
                )
                self._push_sliders()  # a refused value snaps the slider back
                self._update_status(error=True)
                return False
            self.scene = self.scene.replace(params=new)
            self.message = f"spring {float(new.spring):.4g}, damping {float(new.damping):.4g}"
            if push:  # from code: the sliders follow (from a slider: it is there already)
                self._push_sliders()
            self._update_status()
            return True

    @property
    def waves_on(self) -> bool:
        """Whether the wave term runs (c > 0): disturbances travel as rings."""
        return float(self.scene.params.wave_speed) > 0.0

    def set_waves(self, on: bool) -> None:
        """Switch the wave term on (c = sqrt(g * depth) of the pool, the speed of long
        waves, as `jaxwater play`'s V) or off (c = 0: the paper's rule). The toggle button
        and the V key call this; the toggle follows a call from code."""
        from .play._physics import POOL_DEPTH

        with self.lock:
            c = float(np.sqrt(9.81 * POOL_DEPTH)) if on else 0.0
            params = self.scene.params.replace(wave_speed=c, waves=True)
            self.scene = self.scene.replace(params=params)
            self.message = f"waves travel at c = {c:.3g} units/s" if on else "waves off (c = 0)"
            if self.waves_toggle.value != bool(on):
                self.waves_toggle.value = bool(on)  # its observer calls this again: a no-op
            self._update_status()
        self.request_draw()

    def _push_sliders(self) -> None:
        """Set the sliders to the parameters in force, remembering what was set so that the
        browser's echo of it (rounded by the slider) is not taken for a new value."""
        p = self.scene.params
        now = time.monotonic()
        self._pushing = True
        try:
            for name, slider in (("spring", self.spring_slider), ("damping", self.damping_slider)):
                v = float(getattr(p, name))
                self._pushed[name] = [
                    (t, x) for t, x in self._pushed[name] if now - t < _ECHO_SECONDS
                ]
                self._pushed[name].append((now, v))
                if not math.isclose(slider.value, v, rel_tol=1e-9):
                    slider.value = v
        finally:
            self._pushing = False

    def _on_slider(self, change) -> None:
        if self._pushing:
            return
        try:
            name = "spring" if change["owner"] is self.spring_slider else "damping"
            new = float(change["new"])
            now = time.monotonic()
            with self.lock:
                # The browser snaps a value it is sent to the slider's grid (a step is a factor
                # of 1.023) and may send that back, even much later (a page reload): a
                # value within half a step of the one in force, or of one the kernel set
                # lately, is that value coming back, not a new one.
                half = 0.5 * change["owner"].step + 1e-9
                current = float(getattr(self.scene.params, name))

                def near(v: float) -> bool:
                    return new > 0 and v > 0 and abs(math.log10(new) - math.log10(v)) <= half

                if near(current):
                    return
                if any(now - t < _ECHO_SECONDS and near(v) for t, v in self._pushed[name]):
                    # an older value (e.g. 20 coming back after pool.set_params(spring=10)):
                    # keep what is in force and show it
                    self._push_sliders()
                    return
                value = float(f"{new:.3g}")  # a slider is good to 3 digits
                if name == "spring":
                    self._set_params(value, None, push=False)
                else:
                    self._set_params(None, value, push=False)
        except Exception:  # a callback must never take the kernel down
            self._fail()
        self.request_draw()

    def _on_run(self, change) -> None:
        self.running = bool(change["new"])
        self.run_toggle.description = "running" if self.running else "paused"
        self.run_toggle.icon = "play" if self.running else "pause"
        self.request_draw()

    def reset(self) -> None:
        """Water at rest and bodies back where they started (parameters stay)."""
        with self.lock:
            self.state = self.scene.initial_state()
            self.ripples = type(self.ripples)()
            self.held.clear()
            self.message = "reset"
            self._update_status()
        self.request_draw()

    def save_look(
        self,
        folder="my_look",
        name: str = "my_look",
        seconds: float = 2.0,
        fps: float = 10.0,
        size: tuple[int, int] = (320, 180),
        mass: float = 2.0,
        camera=None,
    ):
        """Save the look of the current spring and damping as a target to fit back: a clip
        of a sphere of ``mass`` dropped into the pool (waves off), filmed by ``camera``
        (None: this widget's camera), and its look TOML (`jaxwater.fit.save_look`; the parameters are not in it).
        Rendered on the widget's OpenGL thread.

        Returns:
            The TOML's path (``jaxwater fit`` or `jaxwater.fit.fit_frames` fit it).
        """
        from .fit import save_look

        p = self.scene.params
        cam = self._camera_arg if isinstance(self._camera_arg, str) else self.camera
        cam = cam if camera is None else camera
        path = self._on_gl_thread(
            lambda: save_look(
                folder,
                float(p.spring),
                float(p.damping),
                name=name,
                mass=mass,
                seconds=seconds,
                fps=fps,
                camera=cam,
                size=size,
            )
        )
        self.message = (
            f"saved this look (spring {float(p.spring):.4g}, damping "
            f"{float(p.damping):.4g}) as {path}"
        )
        self._update_status()
        return path

    # ---- input -----------------------------------------------------------------------
    def press(self, key: str) -> None:
        """Hold a key (w a s d or ArrowUp/Down/Left/Right) as if pressed in the browser."""
        self.handle_event({"event_type": "key_down", "key": key})

    def release(self, key: str) -> None:
        """Let go of a key."""
        self.handle_event({"event_type": "key_up", "key": key})

    def click(self, x: float, y: float) -> None:
        """Click at pixel (x, y) of the frame: push the water where the ray meets it."""
        self.handle_event({"event_type": "pointer_down", "x": x, "y": y, "button": 1})

    def screen_to_water(self, x: float, y: float):
        """World point (3,) on the rest plane y = 0 under frame pixel (x, y), or None."""
        w, h = self.renderer.width, self.renderer.height
        m = self.camera.projection_matrix(w / h) @ self.camera.view_matrix()
        inv = np.linalg.inv(m)
        ndc = np.array([2 * (x + 0.5) / w - 1, 1 - 2 * (y + 0.5) / h])
        near = inv @ np.array([ndc[0], ndc[1], -1.0, 1.0])
        far = inv @ np.array([ndc[0], ndc[1], 1.0, 1.0])
        a, b = near[:3] / near[3], far[:3] / far[3]
        if abs(b[1] - a[1]) < 1e-12:
            return None
        s = -a[1] / (b[1] - a[1])
        if not 0 <= s <= 1:
            return None
        p = a + s * (b - a)
        x0, x1, z0, z1 = self.scene.mesh.bounds
        if not (x0 <= p[0] <= x1 and z0 <= p[2] <= z1):
            return None
        return p

    def handle_event(self, event) -> None:
        """jupyter-rfb events: key_down/key_up (held keys), pointer_down (a push)."""
        try:
            kind = event.get("event_type") or event.get("type")
            if kind in ("key_down", "key_up"):
                # the browser's "ArrowUp" is the "up" of `jaxwater.scene.MOVE_KEYS`
                key = str(event.get("key", "")).lower().removeprefix("arrow")
                if key == "v" and kind == "key_down":
                    self.set_waves(not self.waves_on)
                elif key in self._sc.MOVE_KEYS:
                    with self.lock:
                        (self.held.add if kind == "key_down" else self.held.discard)(key)
                    self.request_draw()
            elif kind in ("resize", "show"):
                # A new or re-shown view (e.g. after a page reload): the frames sent to the
                # old page were never confirmed, and jupyter-rfb waits for that before it
                # draws again. Push the last frame to the page (send_frame): its confirmation
                # starts the stream again.
                last = self._last_frame
                if last is not None and self.running:
                    self.send_frame(last)
                self.request_draw()
            elif kind == "pointer_down":
                p = self.screen_to_water(float(event["x"]), float(event["y"]))
                with self.lock:
                    if p is None:
                        self.message = "click the water to push it"
                    else:
                        self.pending_click = p
                        self.message = f"push at x={p[0]:.2f}, z={p[2]:.2f}"
                    self._update_status()
                self.request_draw()
        except Exception:
            self._fail()

    # ---- stepping and drawing --------------------------------------------------------
    def tick(self, n_frames: int = 1) -> np.ndarray:
        """Step and render ``n_frames`` frames now (what each browser frame does)."""
        frame = None
        for _ in range(int(n_frames)):
            frame = self._advance_and_render()
        self._update_status()
        return frame

    def _advance_and_render(self) -> np.ndarray:
        with self.lock:
            if self.running:
                click, self.pending_click = self.pending_click, None
                try:
                    self.state = self._sc.advance(
                        self.scene,
                        self.state,
                        self.move,
                        self.steps_per_frame,
                        click_point=click,
                        click_force=self.click_force if click is not None else 0.0,
                    )
                    self.steps += self.steps_per_frame
                except NonFiniteError as e:
                    # the guard: keep the last good state (advance is pure) and say why
                    self.blowups += 1
                    self.message = f"refused: {e}; kept the last good state"
                    self._update_status(error=True)
            verts = self._sc.water_vertices(self.scene, self.state)
            bodies = self._sc.body_arrays(self.scene, self.state)
            t = float(self.state.t)
            frame = self._on_gl_thread(self._draw, verts, bodies, t)
            self._last_frame = frame
            self.frames += 1
            now = time.perf_counter()
            if self._last_draw is not None:
                dt = max(now - self._last_draw, 1e-6)
                self._fps = 0.8 * self._fps + 0.2 / dt if self._fps else 1.0 / dt
            self._last_draw = now
            if now - self._status_at >= STATUS_EVERY:
                # Not every frame: each update is a message and a re-layout in the page.
                self._update_status()
            return frame

    def _on_gl_thread(self, fn, *args):
        """Run fn(*args) on the widget's OpenGL thread and return its result."""
        return self._gl.submit(fn, *args).result()

    def _build_renderer(self):
        # On the GL thread: build a renderer and remember its EGL context (current now).
        from . import render as _render

        r = _render.Renderer(self._size[0], self._size[1], **self._renderer_kw)
        self._egl_ctx = _current_egl_context()
        return r

    def _draw(self, verts, bodies, t) -> np.ndarray:
        from . import render as _render

        # Runs on the GL thread; the context may have been current elsewhere: make it ours.
        with self.renderer.ctx:
            if self._egl_ctx is not None and _current_egl_context() != self._egl_ctx:
                # VTK (pyvista) shares the process's EGL display and terminates it when its
                # render windows go away, which silently kills our context (frames of noise,
                # or a crash). Build a fresh renderer when that happened.
                self.renderer = self._build_renderer()
                self.rebuilds += 1
        with self.renderer.ctx:
            frame = _render.Frame(verts, self.scene.mesh, t, self.scene.waves, bodies, self.ripples)
            return self.renderer.render(frame, self.camera)

    def close(self, *args, **kwargs):
        """Close the widget's views and stop its OpenGL thread."""
        super().close(*args, **kwargs)
        self._gl.shutdown(wait=False)

    def get_frame(self):
        """jupyter-rfb asks for a frame: step, render, and keep animating while running."""
        try:
            frame = self._advance_and_render()
        except Exception:
            self._fail()
            return None
        if self.running:
            self.request_draw()
        return frame

    # ---- status ----------------------------------------------------------------------
    def _fail(self) -> None:
        self.last_error = traceback.format_exc(limit=4)
        self.message = "error: " + self.last_error.strip().splitlines()[-1]
        self._update_status(error=True)

    def _measure_page_fps(self, now: float) -> None:
        # jupyter-rfb counts the frames the page has confirmed (get_stats, since reset_stats).
        confirmed = self.get_stats()["confirmed_frames"]
        if self._page_mark is None:
            self._page_mark = (now, confirmed)
            return
        t0, n0 = self._page_mark
        if now - t0 >= 0.5:
            self.page_fps = (confirmed - n0) / (now - t0)
            self._page_mark = (now, confirmed)

    def _update_status(self, error: bool = False) -> None:
        now = time.perf_counter()
        self._status_at = now
        self._measure_page_fps(now)
        p = self.scene.params
        x, _, z = (float(v) for v in self.state.bodies.position[self.scene.player])
        error = error or self.message.startswith(("refused", "error"))
        colour = "#b00020" if error else "#333"
        self.status.value = (
            f"<span class='jaxwater-pool-status' data-x='{x:.4f}' data-z='{z:.4f}' "
            f"data-spring='{float(p.spring):.4f}' data-damping='{float(p.damping):.4f}' "
            f"data-frames='{self.frames}' data-page-fps='{self.page_fps:.1f}' "
            f"data-kernel-fps='{self._fps:.1f}'>"
            f"player x={x:+.2f} z={z:+.2f} · t={float(self.state.t):.2f} s · "
            f"<b>{self.page_fps:.0f} frames/s reach the page</b> (kernel renders "
            f"{self._fps:.0f}/s) · spring {float(p.spring):.4g}, damping "
            f"{float(p.damping):.4g}</span><br><span style='color:{colour}'>"
            f"{html.escape(self.message)}</span>"
        )


def _num(v) -> str:
    """A value for a message: 4 significant digits, no float noise (0.02, not 0.0199999...)."""
    try:
        return f"{float(v):.4g}"
    except (TypeError, ValueError):
        return repr(v)


def _log_slider(name: str, value: float, bounds) -> widgets.FloatLogSlider:
    lo, hi = (math.log10(b) for b in bounds)
    return widgets.FloatLogSlider(
        value=min(max(value, bounds[0]), bounds[1]),
        base=10.0,
        min=lo,
        max=hi,
        step=_LOG_STEP,
        description=name,
        continuous_update=True,
        readout_format=".3g",
        layout=widgets.Layout(width="320px"),
    )
