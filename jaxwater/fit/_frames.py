"""Frame targets: a look given as a clip or a picture of the pool, checked, and its renders.

Part of `jaxwater.fit`. A look TOML whose ``[target]`` names ``frames`` (an MP4, a GIF, a
folder of PNGs or one PNG, relative to the TOML's folder) is a `FrameTarget`: the clip, the
scene script that made it (``[test]``: a body of ``mass`` dropped at the pool centre of
`jaxwater.scene.paper_pool`, optionally the player moved along ``move`` segments) and the
camera (a preset name, or eye / target / fov). `LookRenderer` rolls out a batch of
candidate parameters with `jaxwater.scene.step` (vmapped) and draws their frames with the
real renderer (`jaxwater.render.Renderer`); the fit itself is in ``_fit_frames``.

Every bad input raises ValueError (or FileNotFoundError) naming the file, the key and, where
the file has one, the line. The format is documented in ``fitting/README.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["FrameTarget", "LookRenderer", "frame_target_from_dict", "read_clip"]

# keys of a frame target's tables
_TEST_KEYS = {"kind", "mass", "shape", "radius", "half_length", "height", "move"}
_TARGET_KEYS = {"frames", "fps", "start", "time", "camera", "size", "max_late", "min_ssim"}
FREE = ("spring", "damping", "force_offset")
DEFAULTS = {"spring": 20.0, "damping": 5.0, "force_offset": 1.0}
DT = 0.02  # the paper pool's step (s)
MIN_FRAMES = 3  # a clip (a picture is one frame)
MIN_SIDE, MAX_SIDE = 32, 1920  # pixels per side of a clip's frames
MAX_LATE = 30  # frames the clip may start late, at most
# A picture of water at rest may show any moment of the rest, which still jiggles (the body
# creeps on its contacts): it is matched against the candidate at time + 0.1 s x (0..4).
PICTURE_MOMENTS, PICTURE_STEP = 5, 5


@dataclass(frozen=True)
class FrameTarget:
    """A look given as frames.

    Attributes:
        name: short name (the file stem by default).
        frames: (F, H, W, 3) uint8, the clip (F = 1: a picture).
        source: the file or folder the frames came from.
        fps: frames per second of the clip (None for a picture).
        start: simulated time of the first frame (s), before any late start.
        max_late: the clip may start up to this many frames after ``start`` (found by the fit);
            a picture is compared with ``PICTURE_MOMENTS`` moments 0.1 s apart from ``start``.
        test: the `SettlingTest` (kind "pool") whose body is dropped.
        move: ((dx, dz), seconds) segments of the player, or ().
        camera: a preset name (str) or a `jaxwater.render.Camera`.
        free: {param: (lo, hi)} among spring, damping, force_offset.
        fixed: {param: value} for the others.
        min_ssim: the mean per-frame SSIM of the fitted frames that counts as a match.
        path: the TOML file (None when built from a dict). raw: the parsed TOML.
    """

    name: str
    frames: np.ndarray
    source: Path
    fps: float | None
    start: float
    max_late: int
    test: Any
    move: tuple
    camera: Any
    free: dict[str, tuple[float, float]]
    fixed: dict[str, float]
    min_ssim: float = 0.9
    path: Path | None = None
    raw: dict = field(default_factory=dict)
    description: str = ""

    @property
    def picture(self) -> bool:
        """One still frame (says nothing about how the water moves)."""
        return self.frames.shape[0] == 1

    @property
    def size(self) -> tuple[int, int]:
        """(width, height) in pixels."""
        return int(self.frames.shape[2]), int(self.frames.shape[1])

    @property
    def free_names(self) -> tuple[str, ...]:
        return tuple(p for p in FREE if p in self.free)

    @property
    def steps_per_frame(self) -> int:
        return PICTURE_STEP if self.fps is None else int(round(1.0 / (self.fps * DT)))

    def frame_steps(self, late: int = 0) -> np.ndarray:
        """Step index of each clip frame when the clip starts ``late`` frames late."""
        s0 = int(round(self.start / DT))
        return s0 + self.steps_per_frame * (np.arange(self.frames.shape[0]) + late)

    def params_dict(self, values: dict[str, float] | None = None) -> dict[str, float]:
        out = dict(self.fixed)
        out.update(values or {})
        return {k: float(out[k]) for k in FREE}


# ---- reading a clip -------------------------------------------------------------------------
def _rgb(a, where: str) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=-1)
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"{where}: a frame must be an RGB image; got an array of shape {a.shape}")
    if a.dtype != np.uint8:
        if a.dtype == np.uint16:
            a = (a // 257).astype(np.uint8)
        else:
            raise ValueError(f"{where}: frames must be 8-bit images; got dtype {a.dtype}")
    return np.ascontiguousarray(a[..., :3])


def read_clip(path: str | Path, where: str | None = None) -> np.ndarray:
    """The frames of a clip as (F, H, W, 3) uint8: an MP4 (or another video ffmpeg reads), a
    GIF, a folder of PNGs (in name order) or one PNG (F = 1).

    Raises:
        FileNotFoundError: nothing at ``path``.
        ValueError: the file cannot be read as images, the frames differ in size, or a
            folder holds no PNG; the message starts with ``where`` (default: the path).
    """
    import imageio.v3 as iio

    path = Path(path)
    where = where or str(path)
    if not path.exists():
        raise FileNotFoundError(f"{where}: {path} does not exist")
    try:
        if path.is_dir():
            files = sorted(path.glob("*.png"))
            if not files:
                raise ValueError(f"{where}: the folder {path} holds no PNG frames")
            frames = [_rgb(iio.imread(f), f"{where} ({f.name})") for f in files]
        elif path.suffix.lower() == ".png":
            frames = [_rgb(iio.imread(path), where)]
        elif path.suffix.lower() == ".gif":
            a = iio.imread(path, index=None)
            a = a[None] if a.ndim == 3 and a.shape[-1] in (3, 4) and len(a.shape) == 3 else a
            frames = [_rgb(f, where) for f in a]
        else:
            frames = _read_video(path, where)
    except ValueError as e:
        if str(e).startswith(where):
            raise
        raise ValueError(f"{where}: cannot read {path.name} as frames ({e})") from None
    except (OSError, RuntimeError) as e:
        raise ValueError(f"{where}: cannot read {path.name} as frames ({e})") from None
    if not frames:
        raise ValueError(f"{where}: {path.name} holds no frames")
    shapes = {f.shape for f in frames}
    if len(shapes) > 1:
        raise ValueError(
            f"{where}: the frames differ in size ({', '.join(sorted(map(str, shapes)))}); "
            "every frame of a clip must have one size"
        )
    return np.stack(frames)


def _read_video(path: Path, where: str) -> list[np.ndarray]:
    """Every frame of a video as RGB, decoded by imageio-ffmpeg's ffmpeg in one
    ``subprocess.run`` (nothing is left open); the size is read from ffmpeg's log."""
    import re
    import subprocess

    import imageio_ffmpeg

    cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-nostdin", "-i", str(path)]
    cmd += ["-f", "rawvideo", "-pix_fmt", "rgb24", "-"]
    run = subprocess.run(cmd, capture_output=True, check=False)
    log = run.stderr.decode("utf-8", "replace")
    out = log.split("Output #0", 1)
    m = re.search(r"rgb24[^\n]*?, (\d+)x(\d+)", out[1]) if len(out) == 2 else None
    if run.returncode != 0 or m is None:
        last = [ln for ln in log.strip().splitlines() if ln.strip()][-1:] or ["no output"]
        raise ValueError(f"{where}: cannot read {path.name} as frames (ffmpeg: {last[0]})")
    w, h = int(m.group(1)), int(m.group(2))
    data = np.frombuffer(run.stdout, np.uint8)
    n = data.size // (w * h * 3)
    return list(data[: n * w * h * 3].reshape(n, h, w, 3).copy())


# ---- the TOML ---------------------------------------------------------------------------------
def _camera(v, w: str):
    from ..render import CAMERAS, Camera

    if isinstance(v, str):
        if v not in CAMERAS:
            raise ValueError(
                f"{w}: must be one of {', '.join(CAMERAS)} or a table "
                f"{{ eye = [x, y, z], target = [x, y, z], fov = degrees }}; got {v!r}"
            )
        return v
    if not isinstance(v, dict):
        raise ValueError(f"{w}: must be a preset name or {{ eye, target, fov }}; got {v!r}")
    bad = set(v) - {"eye", "target", "fov"}
    if bad or "eye" not in v:
        raise ValueError(
            f"{w}: a camera table has eye (required), target and fov; got keys {sorted(v)}"
        )
    try:
        return Camera(
            eye=tuple(v["eye"]),
            target=tuple(v.get("target", (0.0, 0.0, 0.0))),
            fov_y=float(v.get("fov", 40.0)),
        )
    except (TypeError, ValueError) as e:
        raise ValueError(f"{w}: {e}") from None


def sees_water(camera, mesh, size) -> float:
    """Fraction of the rest grid's vertices inside the camera's view (0: it sees no water)."""
    from ..render import Camera

    w, h = size
    cam = Camera.resolve(camera, mesh.bounds, w / h)
    p = np.asarray(mesh.rest, float)
    m = cam.projection_matrix(w / h) @ cam.view_matrix()
    clip = np.c_[p, np.ones(len(p))] @ m.T
    wpos = clip[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        ndc = clip[:, :3] / wpos[:, None]
    inside = (wpos > 0) & np.all(np.abs(ndc) <= 1.0, axis=1)
    return float(np.mean(inside))


def frame_target_from_dict(raw: dict, path: Path | None = None, text: str = "") -> FrameTarget:
    """Check a frame target given as a dict with the TOML file's structure."""
    from ._settling import SHAPES, SettlingTest
    from ._targets import _number, _where, free_and_fixed

    base = path.parent if path is not None else Path.cwd()
    allowed = {"test": _TEST_KEYS, "target": _TARGET_KEYS, "free": set(FREE), "fixed": set(FREE)}
    for k, v in raw.items():
        if k in allowed:
            if not isinstance(v, dict):
                raise ValueError(f"{_where(path, None, k, text)}: must be a table [{k}]")
            for kk in v:
                if kk not in allowed[k]:
                    raise ValueError(
                        f"{_where(path, k, kk, text)}: unknown key for a frame target; allowed "
                        f"in [{k}]: {', '.join(sorted(allowed[k]))}"
                    )
        elif k not in ("name", "description"):
            raise ValueError(
                f"{_where(path, None, k, text)}: unknown key; allowed at the top of a frame "
                f"target: name, description, {', '.join(allowed)}"
            )
    for sec in ("test", "target", "free"):
        if sec not in raw:
            raise ValueError(f"{_where(path, None, None, text)}: missing table [{sec}]")
    tg, ts = raw["target"], raw["test"]

    # [test]: the scene script
    if ts.get("kind", "pool") != "pool":
        raise ValueError(
            f'{_where(path, "test", "kind", text)}: a frame target films the pool: kind = "pool"'
        )
    if "mass" not in ts:
        raise ValueError(f"{_where(path, 'test', None, text)}: missing key mass (kg)")
    kw: dict[str, Any] = {"kind": "pool"}
    for k in ("mass", "radius", "half_length", "height"):
        if k in ts:
            x = _number(ts[k], _where(path, "test", k, text))
            if x < 0 or (x == 0 and k != "height"):
                raise ValueError(f"{_where(path, 'test', k, text)}: must be > 0; got {ts[k]!r}")
            kw[k] = x
    if "shape" in ts:
        if ts["shape"] not in SHAPES:
            raise ValueError(
                f"{_where(path, 'test', 'shape', text)}: must be one of {', '.join(SHAPES)}"
            )
        kw["shape"] = ts["shape"]
    move: list = []
    if "move" in ts:
        w = _where(path, "test", "move", text)
        if not isinstance(ts["move"], list):
            raise ValueError(f"{w}: must be a list of [dx, dz, seconds] segments")
        for i, seg in enumerate(ts["move"]):
            if not isinstance(seg, list) or len(seg) != 3:
                raise ValueError(f"{w}: segment {i} must be [dx, dz, seconds]; got {seg!r}")
            dx, dz, secs = (_number(x, w) for x in seg)
            if math.hypot(dx, dz) > 1.0 + 1e-9 or secs < 0:
                raise ValueError(
                    f"{w}: segment {i}: the direction's length must be <= 1 and seconds >= 0; "
                    f"got {seg!r}"
                )
            move.append(((dx, dz), secs))

    # [target]: the frames and how they were taken
    if "frames" not in tg or not isinstance(tg["frames"], str):
        raise ValueError(
            f"{_where(path, 'target', 'frames', text)}: must name a clip (MP4, GIF, a folder "
            "of PNGs or one PNG) relative to the target file"
        )
    wf = _where(path, "target", "frames", text)
    clip = base / tg["frames"]
    if clip.exists() and not clip.resolve().is_relative_to(base.resolve()):
        # the curve rule (`_targets.resolve_curve`): a shared look reads only beside itself
        raise ValueError(f"{wf}: {tg['frames']} lies outside the target's folder {base}")
    frames = read_clip(clip, wf)
    h, w_ = frames.shape[1:3]
    if not (MIN_SIDE <= w_ <= MAX_SIDE and MIN_SIDE <= h <= MAX_SIDE):
        raise ValueError(
            f"{wf}: frames of {w_} x {h} pixels; each side must be in {MIN_SIDE}..{MAX_SIDE}"
        )
    if "size" in tg:
        ws = _where(path, "target", "size", text)
        sz = tg["size"]
        if not isinstance(sz, list) or len(sz) != 2:
            raise ValueError(f"{ws}: must be [width, height] in pixels; got {sz!r}")
        if (int(sz[0]), int(sz[1])) != (w_, h):
            raise ValueError(
                f"{wf}: the clip is {w_} x {h} pixels but [target] size is "
                f"{sz[0]} x {sz[1]}; give the clip at that size (or change size)"
            )
    picture = frames.shape[0] == 1
    fps = None
    if picture:
        if "fps" in tg or "max_late" in tg:
            key = "fps" if "fps" in tg else "max_late"
            raise ValueError(
                f"{_where(path, 'target', key, text)}: a picture (one frame) has no {key}; "
                "give time = seconds instead"
            )
        t = _number(tg.get("time", 6.0), _where(path, "target", "time", text))
        if not 0 < t <= 30:
            raise ValueError(f"{_where(path, 'target', 'time', text)}: must be in (0, 30] s")
        start, max_late = t, PICTURE_MOMENTS - 1
    else:
        if frames.shape[0] < MIN_FRAMES:
            raise ValueError(
                f"{wf}: a clip needs at least {MIN_FRAMES} frames; got {frames.shape[0]} "
                "(or give one PNG: a picture)"
            )
        if "time" in tg:
            raise ValueError(
                f"{_where(path, 'target', 'time', text)}: only a picture has a time; a clip "
                "has fps and start"
            )
        if "fps" not in tg:
            raise ValueError(f"{_where(path, 'target', None, text)}: a clip needs fps")
        wfps = _where(path, "target", "fps", text)
        fps = _number(tg["fps"], wfps)
        k = 1.0 / (fps * DT) if fps > 0 else 0.0
        if fps <= 0 or k < 1 - 1e-9 or abs(k - round(k)) > 1e-6:
            raise ValueError(
                f"{wfps}: the pool steps at {1 / DT:g} Hz, so fps must be {1 / DT:g} divided by "
                f"a whole number (50, 25, 10, 5, ...); got {tg['fps']!r}"
            )
        start = _number(tg.get("start", 0.0), _where(path, "target", "start", text))
        if start < 0 or abs(start / DT - round(start / DT)) > 1e-6:
            raise ValueError(
                f"{_where(path, 'target', 'start', text)}: must be >= 0 and a multiple of "
                f"{DT:g} s; got {start!r}"
            )
        max_late = tg.get("max_late", 5)
        if (
            isinstance(max_late, bool)
            or not isinstance(max_late, int)
            or not (0 <= max_late <= MAX_LATE)
        ):
            raise ValueError(
                f"{_where(path, 'target', 'max_late', text)}: must be a whole number of frames "
                f"in 0..{MAX_LATE}; got {max_late!r}"
            )
        if frames.shape[0] / fps + start > 30:
            raise ValueError(f"{wf}: the clip lasts over 30 s of the pool; cut it shorter")
    min_ssim = _number(tg.get("min_ssim", 0.9), _where(path, "target", "min_ssim", text))
    if not 0 < min_ssim <= 1:
        raise ValueError(f"{_where(path, 'target', 'min_ssim', text)}: must be in (0, 1]")
    duration = start + (frames.shape[0] - 1 + max_late) * (1.0 / fps if fps else DT) + DT
    test = SettlingTest(duration=max(duration, 2 * DT), **kw)
    wc = _where(path, "target", "camera", text)
    camera = _camera(tg.get("camera", "three_quarter"), wc)
    if sees_water(camera, test.mesh(), (w_, h)) == 0.0:
        raise ValueError(
            f"{wc}: this camera sees no water (no vertex of the pool's grid is in its view); "
            "point it at the pool (target near [0, 0, 0]) or use a preset"
        )

    # [free], [fixed]
    free, fixed = free_and_fixed(raw, path, text, DEFAULTS)
    s_hi = free.get("spring", (0, fixed.get("spring", 20.0)))[1]
    c_hi = free.get("damping", (0, fixed.get("damping", 5.0)))[1]
    if c_hi * DT >= 1.0 or DT * math.sqrt(s_hi) >= 2.0:
        key = "spring" if DT * math.sqrt(s_hi) >= 2.0 else "damping"
        sec = "free" if key in free else "fixed"
        raise ValueError(
            f"{_where(path, sec, key, text)}: the box reaches an unstable update at the pool's "
            f"dt {DT:g} s (need damping < {1 / DT:g} and spring < {(2 / DT) ** 2:g})"
        )
    name = raw.get("name", path.stem if path is not None else "look")
    return FrameTarget(
        name=str(name),
        frames=frames,
        source=base / tg["frames"],
        fps=fps,
        start=start,
        max_late=max_late,
        test=test,
        move=tuple(move),
        camera=camera,
        free=free,
        fixed=fixed,
        min_ssim=min_ssim,
        path=path,
        raw=raw,
        description=str(raw.get("description", "")),
    )


# ---- rendering candidates -----------------------------------------------------------------------
class LookRenderer:
    """Rolls out batches of candidate parameters in the target's scene and renders their frames.

    The physics is `jaxwater.scene.step` in a `lax.fori_loop` vmapped over a batch of
    ``batch`` candidates (one compilation serves every frame interval and every target of
    this body); the frames come from the real `jaxwater.render.Renderer`.

    Args:
        target: the `FrameTarget`.
        scale: render at 1 / scale of the clip's size (for a coarse search).
        batch: candidates per compiled call (a batch is padded to it).
    """

    def __init__(self, target: FrameTarget, scale: int = 1, batch: int = 16):
        import jax.numpy as jnp

        from .. import scene as S
        from ..render import Renderer
        from ._settling import _pool_scene

        self.target = target
        self.batch = batch
        self.scene = _pool_scene(target.test)
        w, h = target.size
        self.size = (w // scale, h // scale)
        self.renderer = Renderer(*self.size)
        n_steps = int(target.frame_steps(target.max_late)[-1]) + 1
        # padded to a power of two (at least 512 steps): one compiled rollout serves clips of
        # every length
        moves = np.zeros((max(512, 1 << int(n_steps).bit_length()), 2))
        if target.move:
            m = np.asarray(S.Controls.segments(target.move, DT).move)
            moves[: min(len(m), n_steps)] = m[:n_steps]
        self.moves = jnp.asarray(moves, self.scene.params.spring.dtype)
        self.n_steps = n_steps
        self.renders = 0  # frames drawn
        self.rollouts = 0  # candidates rolled out

    def close(self):
        self.renderer.release()

    def states(self, values: np.ndarray):
        """The scene's states at each frame step (late 0..max_late) for (B, 3) candidates
        (spring, damping, force_offset): a list over frames of (vertices (B, V, 3),
        position (B, N, 3), orientation (B, N, 4), active (B, N))."""
        import jax
        import jax.numpy as jnp

        vals = np.asarray(values, float)
        n = len(vals)
        pad = -n % self.batch
        if pad:
            vals = np.concatenate([vals, np.repeat(vals[-1:], pad, 0)])
        ft = self.scene.params.spring.dtype
        st0 = self.scene.initial_state()
        steps = self.target.frame_steps(0)
        steps = np.unique(np.concatenate([steps, self.target.frame_steps(self.target.max_late)]))
        steps = np.arange(steps[0], steps[-1] + 1, self.target.steps_per_frame)
        out = []
        for b0 in range(0, len(vals), self.batch):
            p = jnp.asarray(vals[b0 : b0 + self.batch], ft)
            st = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (self.batch, *a.shape)), st0)
            at = 0
            recs = []
            for s in steps:
                while at < s:
                    k = int(min(s - at, 64))
                    st = _run(self.scene, p, st, self.moves, jnp.asarray(at), jnp.asarray(k))
                    at += k
                recs.append(
                    (
                        np.asarray(self.scene.mesh.rest + st.water.displacement, np.float32),
                        np.asarray(st.bodies.position, np.float32),
                        np.asarray(st.bodies.orientation, np.float32),
                        np.asarray(st.bodies.active, bool),
                    )
                )
            out.append(recs)
        self.rollouts += n
        # (frames over all steps) per candidate
        res = []
        for b in range(n):
            chunk, i = divmod(b, self.batch)
            res.append([tuple(a[i] for a in r) for r in out[chunk]])
        return res, steps

    def render(self, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Frames (B, S, h, w, 3) uint8 of each candidate at each frame step (late 0 to
        max_late), and those steps (S,)."""
        from ..render import Frame

        sc = self.scene
        bd = sc.bodies
        const = {
            "kind": np.asarray(bd.kind, np.int32),
            "size": np.asarray(bd.size, np.float32),
            "color": np.asarray(bd.color, np.float32),
        }
        recs, steps = self.states(values)
        w, h = self.size
        out = np.empty((len(recs), len(steps), h, w, 3), np.uint8)
        for b, rec in enumerate(recs):
            for j, (v, pos, q, act) in enumerate(rec):
                bodies = dict(
                    const, position=pos, quaternion=q, active=act, velocity=np.zeros_like(pos)
                )
                f = Frame(v, sc.mesh, float(steps[j] * DT), sc.waves, bodies)
                out[b, j] = self.renderer.render(f, self.target.camera)
                self.renders += 1
        return out, steps


def _run(scene, p, states, moves, i0, n):
    return _run_jit(scene, p, states, moves, i0, n)


def _make_run():
    import equinox as eqx
    import jax
    from jax import lax

    from .. import scene as S

    @eqx.filter_jit
    def run(scene, p, states, moves, i0, n):
        def one(pi, st):
            params = eqx.tree_at(
                lambda q: (q.spring, q.damping, q.force_offset), scene.params, (pi[0], pi[1], pi[2])
            )
            s = scene.replace(params=params)
            return lax.fori_loop(0, n, lambda i, x: S.step(s, x, move=moves[i0 + i]), st)

        return jax.vmap(one)(p, states)

    return run


class _Lazy:
    fn = None

    def __call__(self, *a):
        if self.fn is None:
            self.fn = _make_run()
        return self.fn(*a)


_run_jit = _Lazy()


# ---- making a look: a clip of the pool with known parameters ---------------------------------------
def render_look(
    spring: float,
    damping: float,
    *,
    mass: float = 2.0,
    shape: str = "sphere",
    force_offset: float = 1.0,
    seconds: float = 2.0,
    fps: float = 10.0,
    start: float = 0.0,
    picture: bool = False,
    camera="three_quarter",
    size: tuple[int, int] = (320, 180),
    move=(),
) -> np.ndarray:
    """Frames (F, H, W, 3) uint8 of the pool look: a body of ``mass`` dropped at the pool's
    centre (`jaxwater.scene.advance` of a ``kind = "pool"`` test's scene), the player moved
    along ``move`` (((dx, dz), seconds) segments), drawn by `jaxwater.render.Renderer`.

    A clip has frames at start, start + 1 / fps, ... covering ``seconds``; a ``picture`` is
    the one frame at ``seconds``.
    """
    import jax.numpy as jnp

    from .. import figures
    from .. import scene as S
    from ..render import Renderer
    from ._settling import SettlingTest

    test = SettlingTest(kind="pool", mass=mass, shape=shape, duration=max(seconds, 0.1))
    sc = test.scene(spring, damping)
    sc = sc.replace(
        params=eqx_replace(sc.params, force_offset=jnp.asarray(force_offset, sc.params.dt.dtype))
    )
    if picture:
        steps = [int(round(seconds / DT))]
    else:
        k = int(round(1.0 / (fps * DT)))
        n = int(round(seconds * fps))
        steps = [int(round(start / DT)) + k * i for i in range(n)]
    total = steps[-1]
    moves = np.zeros((max(total, 1), 2))
    if move:
        m = np.asarray(S.Controls.segments(list(move), DT).move)
        moves[: min(len(m), total)] = m[:total]
    st = sc.initial_state()
    out = []
    with Renderer(*size) as r:
        at = 0
        for s in steps:
            while at < s:  # `scene.advance`: one compilation serves every run length
                n = 1
                while at + n < s and n < 64 and np.array_equal(moves[at + n], moves[at]):
                    n += 1
                st = S.advance(sc, st, moves[at], n_steps=n)
                at += n
            out.append(r.render(figures.frame(sc, st), camera).copy())
    return np.stack(out)


def eqx_replace(params, **leaves):
    import equinox as eqx

    names = tuple(leaves)
    return eqx.tree_at(
        lambda p: tuple(getattr(p, n) for n in names), params, tuple(leaves.values())
    )


def save_look(
    folder,
    spring: float,
    damping: float,
    *,
    name: str = "my_look",
    mass: float = 2.0,
    shape: str = "sphere",
    seconds: float = 2.0,
    fps: float = 10.0,
    picture: bool = False,
    camera="three_quarter",
    size: tuple[int, int] = (320, 180),
    free=(("spring", (5.0, 100.0)), ("damping", (0.5, 30.0))),
    clip: str = "mp4",
    move=(),
) -> Path:
    """Render the pool look with these parameters into ``folder``: the clip (``clip`` "mp4":
    ``name.mp4``, "gif": ``name.gif``, "png": a folder ``name/`` of PNGs; for a ``picture``
    ``name.png``) and the look TOML ``name.toml`` that
    names it, which ``jaxwater fit`` fits back (the parameters are not written in it).

    Returns:
        The TOML's path.
    """
    from .._io import write_text
    from ..render import Camera, save_gif, save_mp4, save_png

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    frames = render_look(
        spring,
        damping,
        mass=mass,
        shape=shape,
        seconds=seconds,
        fps=fps,
        picture=picture,
        camera=camera,
        size=size,
        move=move,
    )
    if picture:
        file = save_png(folder / f"{name}.png", frames[0])
    elif clip == "png":
        for i, f in enumerate(frames):
            save_png(folder / name / f"{i:04d}.png", f)
        file = folder / name
    elif clip == "gif":
        file = save_gif(folder / f"{name}.gif", list(frames), fps=fps)
    else:
        file = save_mp4(folder / f"{name}.mp4", list(frames), fps=fps)
    if isinstance(camera, Camera):
        cam = (
            f"{{ eye = [{', '.join(f'{x:g}' for x in camera.eye)}], "
            f"target = [{', '.join(f'{x:g}' for x in camera.target)}], fov = {camera.fov_y:g} }}"
        )
    else:
        cam = f'"{camera}"'
    timing = f"time = {seconds:g}" if picture else f"fps = {fps:g}"
    path_line = ""
    if move:
        segs = ", ".join(f"[{d[0]:g}, {d[1]:g}, {t:g}]" for d, t in move)
        path_line = f"move = [{segs}]  # the player's path: [dx, dz, seconds] segments\n"
    free_lines = "\n".join(f"{k} = [{a:g}, {b:g}]" for k, (a, b) in dict(free).items())
    toml = f"""# A look saved from the pool: fit it back with `jaxwater fit {name}.toml`.
name = "{name}"

[test]
kind = "pool"
shape = "{shape}"
mass = {mass:g}
{path_line}
[target]
frames = "{file.name}"
{timing}
camera = {cam}
size = [{size[0]}, {size[1]}]

[free]
{free_lines}
"""
    return write_text(folder / f"{name}.toml", toml)
