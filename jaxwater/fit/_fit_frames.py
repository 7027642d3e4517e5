"""Fitting a look given as frames: spring and damping whose rendered frames match a clip.

Part of `jaxwater.fit`; ``fit_frames(target)`` takes a `FrameTarget` (``_frames``).

The method (derivative-free, over real moderngl renders of the real scene):

1. **Coarse search.** A log-spaced grid over the free box (7 x 7 for spring and damping),
   each candidate rolled out by `jaxwater.scene.step` vmapped over a batch, its frames
   rendered at half the clip's size and compared to the clip by a distance that ignores
   brightness and contrast: every frame (RGB, box-filtered by 2) is normalised to zero mean
   and unit variance, and the distance is the mean squared difference, i.e. 2 (1 - the
   normalised cross-correlation), averaged over the frames. The clip may start up to
   ``max_late`` frames late: every candidate is rendered over the longer span and the
   distance is taken at the best shift, which is the offset the fit reports.
2. **Quadratic zoom at full size.** A 3 x 3 grid in log space around the best so far, a
   quadratic fitted to its distances and a jump to its minimum; the spacing shrinks to a
   third when the best stays near the centre, 4 rounds (10 candidates a round).
3. **Profiles.** Each free parameter alone, the others at the best, over the whole box
   and finely around the best: the values whose distance stays within
   ``best x (1 + 1e-3) + 1e-5`` of the best fit equally well (for a picture: within the
   distance between moments 0.1 s apart of the best fit's own resting scene, which still
   jiggles as its body creeps on its contacts; there the estimate of an identified
   parameter is the middle of that range, in log). A parameter whose
   range reaches a bound of the box, or spans more than 20 % (hi / lo > 1.2), is reported as
   **unidentified**, with that range; a picture of the water at rest says nothing about
   damping, and its profile is flat from the dampings that have settled by then up to the
   box's bound.

What was measured (``tests/test_fit_frames.py``, ``benchmarks/bench_fit_frames.py``, and the
figures in ``fitting/README.md``; 160 x 90 frames, 2 s at 5 fps): spring 10, damping 1.5 from
exact frames within 5 %; spring 50, damping 10 from an MP4 (quality 5) of frames 10 % darker
with noise, 3 frames late, within 10 % with the late start found; a picture of the resting
dent of spring 30 after 12 s gives spring within 5 % and damping unidentified (after 6 s the
box's overdamped corner is still creeping, and a softer spring there fitted the picture as
well: spring 27.7 with SSE4.2's rounding). While developing, the
same damage on spring 10, damping 1.5 and on spring 25, damping 4 (10 fps) came back within
4 %; a 1.3 s clip of spring 10, damping 1.5 (half a bounce) once came back as 7.7, 2.1
from a coarser first grid. The benchmark's 2 s clip at 320 x 180 came back within 0.3 %.
A gradient route through a differentiable look model
was not built: the search costs one batched rollout and a few thousand small renders, and
it needs no second model of the shader that would have to be kept equal to the real one.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._frames import DT, FrameTarget, LookRenderer

__all__ = ["FrameFitResult", "fit_frames", "look_distance"]

COARSE = {1: 16, 2: 7, 3: 4}  # grid points per free dimension in the coarse search
ROUNDS = 4
EQUAL_REL, EQUAL_ABS = 1e-3, 1e-5  # distances within this of the best fit equally well (clips)
SPAN = 1.2  # hi / lo above which a parameter is unidentified


def _features(frames: np.ndarray) -> np.ndarray:
    """(..., P) float32: each frame's luma box-filtered by 2, normalised to zero mean and
    unit variance (so a change of brightness or contrast is no distance)."""
    # luma: video codecs keep it at full resolution (yuv420p halves the chroma)
    a = np.asarray(frames, np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)
    h, w = a.shape[-2] // 2 * 2, a.shape[-1] // 2 * 2
    a = a[..., :h, :w]
    a = 0.25 * (a[..., 0::2, 0::2] + a[..., 1::2, 0::2] + a[..., 0::2, 1::2] + a[..., 1::2, 1::2])
    a = a.reshape(*a.shape[:-2], -1)
    a = a - a.mean(-1, keepdims=True)
    return a / np.maximum(a.std(-1, keepdims=True), 1e-6)


def look_distance(target: np.ndarray, frames: np.ndarray, max_late: int) -> tuple[float, int]:
    """Distance between a clip (F, h, w, 3) and a candidate's frames (F + max_late, h, w, 3):
    min over late of the mean over frames of 2 (1 - normalised cross-correlation); and that late."""
    t, c = _features(target), _features(frames)
    f = len(t)
    d = [float(np.mean((t - c[k : k + f]) ** 2)) for k in range(max_late + 1)]
    k = int(np.argmin(d))
    return d[k], k


def _jitter(frames: np.ndarray) -> float:
    """Median look distance between the moments (frames) of one candidate."""
    f = _features(frames)
    d = [float(np.mean((f[i] - f[j]) ** 2)) for i in range(len(f)) for j in range(i + 1, len(f))]
    return float(np.median(d)) if d else 0.0


def _resize(frames: np.ndarray, size) -> np.ndarray:
    from PIL import Image

    w, h = size
    if frames.shape[2] == w and frames.shape[1] == h:
        return frames
    return np.stack([np.asarray(Image.fromarray(f).resize((w, h), Image.BOX)) for f in frames])


@dataclass
class FrameFitResult:
    """What a frame fit found.

    Attributes:
        target: the `FrameTarget`.
        params: {spring, damping, force_offset} of the best fit (free and fixed).
        identified: {free parameter: whether the frames pin it}.
        ranges: {free parameter: (lo, hi)}: the values that fit equally well (profile).
        late: frames the clip starts after the target's ``start``.
        distance: the look distance at the best fit (0 = the same frames up to brightness).
        ssim: (F,) SSIM of each clip frame against the fitted render.
        success: mean SSIM >= the target's min_ssim.
        message: one line for people.
        frames: (F, H, W, 3) uint8 fitted frames (at the found late).
        evaluations: candidates rolled out; renders: frames drawn.
        seconds: wall time, compile included. stages: per-stage details.
    """

    target: FrameTarget
    params: dict[str, float]
    identified: dict[str, bool]
    ranges: dict[str, tuple[float, float]]
    late: int
    distance: float
    ssim: np.ndarray
    success: bool
    message: str
    frames: np.ndarray
    evaluations: int = 0
    renders: int = 0
    seconds: float = 0.0
    stages: dict[str, Any] = field(default_factory=dict)
    profiles: dict[str, Any] = field(default_factory=dict)

    @property
    def mean_ssim(self) -> float:
        return float(np.mean(self.ssim))

    def to_json(self) -> dict[str, Any]:
        from ._result import _version

        tg = self.target
        return {
            "jaxwater_version": _version(),
            "target": {
                "name": tg.name,
                "file": tg.path.name if tg.path is not None else None,
                "spec": tg.raw,
                "frames": len(tg.frames),
                "size": list(tg.size),
            },
            "kind": "frames",
            "success": bool(self.success),
            "message": self.message,
            "params": self.params,
            "free": {k: list(v) for k, v in tg.free.items()},
            "identified": dict(self.identified),
            "ranges": {k: [float(a), float(b)] for k, (a, b) in self.ranges.items()},
            "late_frames": int(self.late),
            "late_seconds": float(self.late / tg.fps) if tg.fps else 0.0,
            "distance": float(self.distance),
            "ssim": [float(x) for x in self.ssim],
            "mean_ssim": self.mean_ssim,
            "min_ssim": tg.min_ssim,
            "evaluations": int(self.evaluations),
            "renders": int(self.renders),
            "stages": self.stages,
            "seconds": round(self.seconds, 3),
        }

    def table(self) -> str:
        tg = self.target
        lines = [f"target {tg.name} (frames): {'matched' if self.success else 'NOT matched'}"]
        for k in tg.free_names:
            lo, hi = self.ranges[k]
            if self.identified[k]:
                lines.append(f"  {k:<13} {self.params[k]:.4g}  (fits equally: {lo:.4g}-{hi:.4g})")
            else:
                lines.append(
                    f"  {k:<13} UNIDENTIFIED: anything in {lo:.4g}-{hi:.4g} fits equally well"
                )
        if tg.fps:
            lines.append(f"  the clip starts {self.late} frame(s) late ({self.late / tg.fps:g} s)")
        lines.append(
            f"  SSIM per frame: mean {self.mean_ssim:.4f}, min {float(np.min(self.ssim)):.4f} "
            f"(needs mean >= {tg.min_ssim:g}); distance {self.distance:.4g}"
        )
        lines.append(f"  {self.evaluations} rollouts, {self.renders} renders, {self.seconds:.1f} s")
        lines.append(f"  {self.message}")
        return "\n".join(lines)

    def montage(self, n: int = 5) -> np.ndarray:
        """Target (top row) vs fitted frames (bottom row) at up to ``n`` moments, labelled."""
        from .. import compare

        tg = self.target
        idx = np.unique(np.linspace(0, len(tg.frames) - 1, min(n, len(tg.frames))).astype(int))
        times = tg.frame_steps(self.late)[idx] * DT
        tiles = [tg.frames[i] for i in idx] + [self.frames[i] for i in idx]
        labels = [f"target t={t:.2f}s" for t in times] + [
            f"fitted SSIM {self.ssim[i]:.3f}" for i in idx
        ]
        p = ", ".join(f"{k} {self.params[k]:.3g}" for k in tg.free_names)
        return compare.montage(
            tiles, labels, grid=(2, len(idx)), title=f"{tg.name}: target vs fitted ({p})"
        )

    def save_montage(self, path) -> Path:
        from ..render import save_png

        return save_png(path, self.montage())

    def save_ssim_plot(self, path) -> Path:
        """Per-frame SSIM of target vs fitted, as a PNG (written atomically)."""
        import matplotlib

        matplotlib.use("Agg", force=False)
        import matplotlib.pyplot as plt

        from .._io import atomic_path

        tg = self.target
        t = tg.frame_steps(self.late) * DT
        fig, ax = plt.subplots(figsize=(6, 3), dpi=100)
        ax.plot(t, self.ssim, "o-", ms=3)
        ax.axhline(tg.min_ssim, color="gray", ls="--", lw=1, label=f"min_ssim {tg.min_ssim:g}")
        ax.set_xlabel("time in the pool (s)")
        ax.set_ylabel("SSIM target vs fitted")
        ax.set_ylim(min(0.8, float(np.min(self.ssim)) - 0.02), 1.0)
        ax.set_title(f"{tg.name}: mean SSIM {self.mean_ssim:.4f}", fontsize=10)
        ax.legend(loc="lower right", fontsize=8)
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
        plt.close(fig)
        return Path(path)


def save_frame_result(result: FrameFitResult, path) -> Path:
    """The result JSON, atomically; a failed fit goes to ``<stem>.failed.json`` instead."""
    from .._io import write_json

    path = Path(path)
    if not result.success:
        path = path.with_name(path.stem + ".failed.json")
    return write_json(path, result.to_json())


class _Evaluator:
    """The look distance of candidates (in log space of the free parameters), memoised."""

    def __init__(self, target: FrameTarget, scale: int):
        self.target = target
        self.look = LookRenderer(target, scale=scale)
        self.clip = _resize(target.frames, self.look.size)
        self.names = target.free_names
        self.seen: dict[tuple, tuple[float, int]] = {}

    def values(self, z: np.ndarray) -> np.ndarray:
        tg = self.target
        full = []
        for row in np.atleast_2d(z):
            d = dict(zip(self.names, np.exp(row)))
            p = tg.params_dict(d)
            full.append([p["spring"], p["damping"], p["force_offset"]])
        return np.asarray(full)

    def __call__(self, z: np.ndarray) -> np.ndarray:
        z = np.atleast_2d(np.asarray(z, float))
        keys = [tuple(np.round(r, 9)) for r in z]
        new = [i for i, k in enumerate(keys) if k not in self.seen]
        if new:
            frames, _ = self.look.render(self.values(z[new]))
            for i, f in zip(new, frames):
                self.seen[keys[i]] = look_distance(self.clip, f, self.target.max_late)
        return np.array([self.seen[k][0] for k in keys])

    def late(self, z) -> int:
        return self.seen[tuple(np.round(np.asarray(z, float), 9))][1]


def _box(target: FrameTarget):
    lo = np.log([target.free[k][0] for k in target.free_names])
    hi = np.log([target.free[k][1] for k in target.free_names])
    return lo, hi


def _quadratic_min(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Minimum of the quadratic fitted (least squares) to distances y at offsets x (n, d),
    kept within the offsets' box; the best offset where the fit has no minimum."""
    n, d = x.shape
    cols = [np.ones(n)] + [x[:, i] for i in range(d)]
    pairs = [(i, j) for i in range(d) for j in range(i, d)]
    cols += [x[:, i] * x[:, j] for i, j in pairs]
    coef = np.linalg.lstsq(np.stack(cols, 1), y, rcond=None)[0]
    g = coef[1 : 1 + d]
    hess = np.zeros((d, d))
    for (i, j), c in zip(pairs, coef[1 + d :]):
        hess[i, j] += c if i != j else 2 * c
        if i != j:
            hess[j, i] += c
    try:
        ok = np.all(np.linalg.eigvalsh(hess) > 0)
        step = -np.linalg.solve(hess, g) if ok else None
    except np.linalg.LinAlgError:
        step = None
    if step is None or not np.all(np.isfinite(step)):
        return x[int(np.argmin(y))]
    return np.clip(step, x.min(0), x.max(0))


def fit_frames(target: FrameTarget, *, progress: bool = True) -> FrameFitResult:
    """Fit the free parameters of a `FrameTarget` (see the module docstring for the method).

    Returns:
        A `FrameFitResult`.
    """
    from tqdm.auto import tqdm

    from .. import compare

    t0 = time.perf_counter()
    names = target.free_names
    d = len(names)
    lo, hi = _box(target)
    bar = tqdm(total=3, desc=f"fit {target.name}", unit="stage", disable=not progress)
    # 1. coarse grid, half size
    small = min(target.size) >= 64
    coarse = _Evaluator(target, scale=2 if small else 1)
    n = COARSE[d]
    axes = [np.linspace(a, b, n) for a, b in zip(lo, hi)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, d)
    dist = coarse(grid)
    best = grid[int(np.argmin(dist))]
    coarse.look.close()
    bar.update()
    # 2. quadratic zoom, full size: a 3^d grid around the best, a quadratic fitted to its
    # distances, a jump to its minimum (within the grid), the spacing a third each round
    fine = _Evaluator(target, scale=1)
    h = (hi - lo) / (n - 1) / 2
    zb, db = best, float(fine(best[None])[0])
    pat = np.stack(np.meshgrid(*[[-1.0, 0.0, 1.0]] * d, indexing="ij"), -1).reshape(-1, d)
    for _ in range(ROUNDS):
        cand = np.clip(zb + pat * h, lo, hi)
        dc = fine(cand)
        jump = np.clip(zb + h * _quadratic_min(pat, dc), lo, hi)
        dj = float(fine(jump[None])[0])
        allz, alld = np.vstack([cand, jump[None]]), np.append(dc, dj)
        i = int(np.argmin(alld))
        if alld[i] < db and np.any(np.abs(allz[i] - zb) > 0.5 * h):
            zb, db = allz[i], float(alld[i])  # moved: look around the new best at this spacing
        else:
            if alld[i] < db:
                zb, db = allz[i], float(alld[i])
            h = h / 3
    # 3. profiles: each free parameter over the box and finely around the best
    equal = db * (1 + EQUAL_REL) + EQUAL_ABS
    jitter = 0.0
    if target.picture:
        # a resting scene still jiggles: looks closer than its own moments are to each other
        # cannot be told apart by one picture
        own, _ = fine.look.render(fine.values(zb[None]))
        jitter = _jitter(own[0])
        equal = db + max(jitter, EQUAL_ABS)
    ranges, identified, profiles = {}, {}, {}
    for j, k in enumerate(names):
        xs = np.unique(
            np.clip(
                np.concatenate([np.linspace(lo[j], hi[j], 7), zb[j] + np.linspace(-0.12, 0.12, 7)]),
                lo[j],
                hi[j],
            )
        )
        zs = np.repeat(zb[None], len(xs), 0)
        zs[:, j] = xs
        dz = fine(zs)
        # every profile value within the distance fits equally well (not only a connected
        # run around the best: the distance of a jiggling scene is not smooth)
        inside = np.flatnonzero(dz <= equal)
        a = min(int(inside.min()), int(np.argmin(np.abs(xs - zb[j])))) if len(inside) else 0
        b = max(int(inside.max()), int(np.argmin(np.abs(xs - zb[j])))) if len(inside) else 0
        # the edge of the range lies between the last point inside and the first outside
        rlo = xs[a] if a == 0 else 0.5 * (xs[a] + xs[a - 1])
        rhi = xs[b] if b == len(xs) - 1 else 0.5 * (xs[b] + xs[b + 1])
        ranges[k] = (float(np.exp(min(rlo, zb[j]))), float(np.exp(max(rhi, zb[j]))))
        at_bound = a == 0 or b == len(xs) - 1
        identified[k] = bool(not at_bound and math.exp(rhi - rlo) <= SPAN)
        profiles[k] = {"values": np.exp(xs).tolist(), "distance": dz.tolist()}
    if target.picture:
        # the distance of a jiggling scene is rugged within its floor: the middle of the range
        # that fits equally well is a steadier estimate than the lowest point in it
        for j, k in enumerate(names):
            if identified[k]:
                zb[j] = 0.5 * math.log(ranges[k][0] * ranges[k][1])
        db = float(fine(zb[None])[0])
    bar.update()
    bar.close()
    late = fine.late(zb)
    params = target.params_dict(dict(zip(names, np.exp(zb))))
    frames, _ = fine.look.render(fine.values(zb[None]))
    fitted = frames[0][late : late + len(target.frames)]
    ssim = np.array([compare.ssim(a, b) for a, b in zip(target.frames, fitted)])
    fine.look.close()
    success = bool(np.mean(ssim) >= target.min_ssim)
    un = [k for k in names if not identified[k]]
    if success:
        msg = "the fitted frames match the clip"
        if un:
            msg += "; " + ", ".join(un) + " not pinned by these frames (see the ranges)"
    else:
        msg = (
            f"no parameters in the box render this clip: mean SSIM {np.mean(ssim):.3f} < "
            f"{target.min_ssim:g} (check the scene script, the camera and the clip's timing)"
        )
    return FrameFitResult(
        target=target,
        params=params,
        identified=identified,
        ranges=ranges,
        late=late,
        distance=db,
        ssim=ssim,
        success=success,
        message=msg,
        frames=fitted,
        evaluations=coarse.look.rollouts + fine.look.rollouts,
        renders=coarse.look.renders + fine.look.renders,
        seconds=time.perf_counter() - t0,
        stages={
            "coarse": {"candidates": len(grid), "size": list(coarse.look.size)},
            "zoom": {"rounds": ROUNDS, "candidates": len(fine.seen)},
            "equal_distance": equal,
            "picture_jitter": jitter,
        },
        profiles=profiles,
    )
