"""A helper process that renders every other frame of `Renderer.render_frames`.

Part of `jaxwater.render`. Mesa's llvmpipe rasterises all the contexts of one process with
one set of worker threads, and waits for all of a context's work whenever one of its
textures is read; a frame's CPU work (Python, triangle set-up, copies) then leaves the cores
partly idle. A second process has its own rasteriser, so two renderers side by side fill the
cores (the benchmark measures ~1.3x the frames per second of one). The helper is started on
first use (``python -m jaxwater.render._parallel``: a fresh interpreter that does not import
the caller's script, with its own EGL context) and kept until the renderer is released.

The caller keeps all the state that runs across frames: it updates the `Ripples` for every
frame in order and sends the helper the particles of its frames (`FixedRipples`), so the
frames are the same, pixel for pixel, as `render` gives. Frames come back through a shared
memory map with room for two, so the caller can queue the helper's next frame before it
collects the last one: the helper then goes from one frame to the next without waiting for
the caller.
"""

from __future__ import annotations

import mmap
import os
import socket
import subprocess
import sys
import tempfile
import weakref
from collections import deque
from multiprocessing.connection import Connection

import numpy as np

__all__ = ["FixedRipples", "FrameHelper", "MeshSpec", "WavesSpec"]

DEPTH = 2  # frames the helper can hold at once (queued or done but not collected)


class FixedRipples:
    """Stands in for a `Ripples` whose particles for one frame were computed already."""

    def __init__(self, parts: dict):
        self._parts = parts

    def update(self, t, bodies, surface=None) -> None:
        pass

    def particles(self, t=None) -> dict:
        return self._parts


class MeshSpec:
    """What the renderer reads of a `Mesh` (no JAX arrays: cheap to send)."""

    def __init__(self, mesh):
        self.shape = tuple(int(n) for n in mesh.shape)
        self.spacing = float(mesh.spacing)
        self.origin = tuple(float(o) for o in mesh.origin)
        self.triangles = np.ascontiguousarray(np.asarray(mesh.triangles), np.int32)
        self.bounds = tuple(float(b) for b in mesh.bounds)


class WavesSpec:
    """What the renderer reads of a `Waves`: its component arrays."""

    def __init__(self, arrays: dict):
        self._arrays = {k: np.asarray(v) for k, v in arrays.items()}

    def as_arrays(self) -> dict:
        return self._arrays


def _serve(conn: Connection, path: str) -> None:
    """The helper's loop: render each frame it is sent into the shared map."""
    config = conn.recv()
    from ._renderer import Renderer

    r = None
    try:
        try:
            r = Renderer(**config)
        except Exception as e:  # e.g. no OpenGL in the child: say so, then stop
            conn.send(("error", f"{type(e).__name__}: {e}"))
            return
        with open(path, "r+b") as f:
            buf = mmap.mmap(f.fileno(), DEPTH * config["width"] * config["height"] * 4)
        out = np.ndarray((DEPTH, config["height"], config["width"], 4), np.uint8, buffer=buf)
        conn.send(("ready", None))
        mesh = waves = None
        while True:
            try:
                msg = conn.recv()
            except EOFError:  # the caller is gone
                break
            if msg is None:
                break
            if msg.get("mesh") is not None:
                mesh = msg["mesh"]
            if not isinstance(msg.get("waves"), str):
                waves = msg["waves"]
            kw = dict(msg, mesh=mesh, waves=waves)
            i = kw.pop("buffer")
            try:
                r._use_slot(0)
                r._frame(True, **kw)
                r._slots[0]["present"].read_into(out[i], components=4, alignment=1)
                conn.send(("ok", None))
            except Exception as e:
                conn.send(("error", f"{type(e).__name__}: {e}"))
        del out
        buf.close()
    finally:
        if r is not None:
            r.release()
        conn.close()


def _stop(proc, conn, buf) -> None:
    try:
        conn.send(None)
    except (OSError, ValueError):
        pass
    try:
        proc.wait(5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5.0)
    conn.close()
    try:
        buf.close()
    except BufferError:  # a frame array still looks at it: the map goes with it
        pass


class FrameHelper:
    """One helper process with a renderer like the caller's (``config``: its arguments)."""

    def __init__(self, config: dict):
        self.width, self.height = config["width"], config["height"]
        size = DEPTH * self.width * self.height * 4
        shm = "/dev/shm" if os.path.isdir("/dev/shm") else None
        fd, path = tempfile.mkstemp(prefix="jaxwater-frame-", dir=shm)
        try:
            os.ftruncate(fd, size)
            self._buf = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        ours, theirs = socket.socketpair()
        env = dict(os.environ)
        # the caller's import path, so the child finds the same jaxwater
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        try:
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "jaxwater.render._parallel", str(theirs.fileno()), path],
                pass_fds=(theirs.fileno(),),
                env=env,
                stdin=subprocess.DEVNULL,
            )
        finally:
            theirs.close()
        self._conn = Connection(ours.detach())
        self._conn.send(config)
        self._path = path
        self._ready = False
        self._pending = deque()  # the buffers of the frames submitted, oldest first
        self._mesh = None
        self._waves = None
        self._finalize = weakref.finalize(self, _stop, self._proc, self._conn, self._buf)

    def _receive(self) -> None:
        try:
            kind, text = self._conn.recv()
        except (EOFError, OSError):
            raise RuntimeError(
                f"render_frames: the helper process stopped (exit code {self._proc.poll()})"
            ) from None
        if kind == "error":
            raise RuntimeError(f"render_frames: the helper process failed: {text}")
        if kind == "ready":
            self._ready = True
            try:  # both sides have it mapped now: the name is no longer needed
                os.unlink(self._path)
            except FileNotFoundError:
                pass

    @property
    def pending(self) -> int:
        """Frames submitted and not collected yet."""
        return len(self._pending)

    def submit(self, kw: dict) -> None:
        """Send one frame (render arguments with a `FixedRipples` or None for ripples); up to
        `DEPTH` may be pending, and `result` gives them back in order."""
        if len(self._pending) >= DEPTH:
            raise RuntimeError(f"FrameHelper.submit: {DEPTH} frames are not collected yet")
        i = (self._pending[-1] + 1) % DEPTH if self._pending else 0
        msg = dict(kw, mesh=None, waves="same", buffer=i)
        # (the caller passes its renderer's mesh, which is a new object only for a new grid)
        if kw["mesh"] is not self._mesh:
            self._mesh = kw["mesh"]
            msg["mesh"] = MeshSpec(kw["mesh"])
        if kw["waves"] is not self._waves:
            self._waves = kw["waves"]
            msg["waves"] = None if kw["waves"] is None else WavesSpec(kw["waves"].as_arrays())
        msg["vertices"] = np.ascontiguousarray(np.asarray(kw["vertices"], np.float32))
        if kw["bodies"] is not None:
            msg["bodies"] = {k: np.asarray(v) for k, v in kw["bodies"].items()}
        self._conn.send(msg)
        self._pending.append(i)

    def result(self) -> np.ndarray:
        """The oldest frame submitted and not collected, as `Renderer.render` returns it (its
        own copy)."""
        if not self._pending:
            raise RuntimeError("FrameHelper.result: no frame submitted")
        i = self._pending.popleft()
        while not self._ready:
            self._receive()
        self._receive()
        frames = np.frombuffer(self._buf, np.uint8).reshape(DEPTH, self.height, self.width, 4)
        return frames[i].copy()[..., :3]

    def drain(self) -> None:
        """Collect and drop the frames still being rendered (a sequence stopped early)."""
        while self._pending:
            try:
                self.result()
            except RuntimeError:
                pass

    @property
    def alive(self) -> bool:
        return self._proc.poll() is None

    def close(self) -> None:
        self._finalize()
        try:
            os.unlink(self._path)
        except FileNotFoundError:
            pass


if __name__ == "__main__":  # the helper process (started by FrameHelper)
    _serve(Connection(int(sys.argv[1])), sys.argv[2])
