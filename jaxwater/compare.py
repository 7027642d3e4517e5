"""Comparison tools for frames: montages with labels, SSIM / PSNR, difference images.

Rendering-side module (numpy, Pillow, scikit-image); it takes (H, W, 3) uint8 frames from
`jaxwater.render` (or any RGB images) and never imports the solver.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["difference", "montage", "psnr", "ssim", "ssim_matrix", "ssim_table"]


def _image(a, name: str = "frame", gray: bool = True) -> np.ndarray:
    """An (H, W, 3) uint8 view of an image (uint8, or float in [0, 1]; 2-D gray if ``gray``)."""
    x = np.asarray(a)
    if gray and x.ndim == 2:
        x = np.repeat(x[..., None], 3, axis=-1)
    if x.ndim != 3 or x.shape[2] not in (3, 4) or min(x.shape[:2]) < 1:
        raise ValueError(f"{name} must be an (H, W, 3) image; got shape {x.shape}")
    if x.dtype != np.uint8:
        if not np.issubdtype(x.dtype, np.floating):
            raise TypeError(f"{name} must be uint8 or float in [0, 1]; got dtype {x.dtype}")
        bad = ~np.isfinite(x)
        if bad.any():  # a NaN frame would silently become a black image
            raise ValueError(
                f"{name} holds {int(bad.sum())} NaN or inf values (of {x.size}); an image must "
                "be finite (was it rendered from a non-finite state?)"
            )
        x = (np.clip(x, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)
    return x[..., :3]


def _pair(a, b):
    a, b = _image(a, "a"), _image(b, "b")
    if a.shape != b.shape:
        raise ValueError(f"images must have the same shape; got {a.shape} and {b.shape}")
    return a, b


def ssim(a, b) -> float:
    """Structural similarity of two RGB images (scikit-image, data range 255), in [-1, 1]."""
    from skimage.metrics import structural_similarity

    a, b = _pair(a, b)
    if min(a.shape[:2]) < 7:
        raise ValueError(f"ssim needs images of at least 7 x 7 pixels; got {a.shape[:2]}")
    return float(structural_similarity(a, b, channel_axis=-1, data_range=255))


def psnr(a, b) -> float:
    """Peak signal-to-noise ratio in dB (inf for identical images)."""
    a, b = _pair(a, b)
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return math.inf if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def difference(a, b, gain: float = 4.0) -> np.ndarray:
    """A difference image (H, W, 3) uint8: |a - b| per pixel (mean over RGB) times ``gain``,
    coloured with matplotlib's magma map (black = equal)."""
    import matplotlib

    a, b = _pair(a, b)
    if not (math.isfinite(gain) and gain > 0):
        raise ValueError(f"gain must be > 0; got {gain}")
    d = np.abs(a.astype(np.float32) - b.astype(np.float32)).mean(-1) / 255.0
    rgb = matplotlib.colormaps["magma"](np.clip(d * gain, 0, 1))[..., :3]
    return (rgb * 255 + 0.5).astype(np.uint8)


def ssim_matrix(frames: Sequence) -> np.ndarray:
    """(n, n) SSIM between every pair of frames (1 on the diagonal, symmetric)."""
    frames = [_image(f, f"frames[{i}]") for i, f in enumerate(frames)]
    n = len(frames)
    m = np.eye(n)
    for i in range(n):
        for j in range(i + 1, n):
            m[i, j] = m[j, i] = ssim(frames[i], frames[j])
    return m


def ssim_table(matrix, labels: Sequence[str]) -> str:
    """A markdown table of an SSIM matrix with row/column labels."""
    m = np.asarray(matrix)
    if m.shape != (len(labels), len(labels)):
        raise ValueError(f"matrix must be ({len(labels)}, {len(labels)}); got {m.shape}")
    head = "| | " + " | ".join(labels) + " |"
    rule = "|---|" + "---:|" * len(labels)
    rows = [
        f"| {lab} | " + " | ".join(f"{x:.3f}" for x in row) + " |" for lab, row in zip(labels, m)
    ]
    return "\n".join([head, rule, *rows])


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType: the fixed bitmap font
        return ImageFont.load_default()


def montage(
    frames: Sequence,
    labels: Sequence[str] | None = None,
    grid: tuple[int, int] | None = None,
    pad: int = 6,
    background=(255, 255, 255),
    label_size: int | None = None,
    title: str | None = None,
) -> np.ndarray:
    """Frames side by side on a grid, each with its label drawn above it (Pillow).

    Args:
        frames: n images (H, W, 3) of one size.
        labels: n strings (None: no labels).
        grid: (rows, cols) with rows * cols >= n (default: one row).
        pad: pixels between tiles and around the edge.
        background: RGB 0..255 of the gaps.
        label_size: font height in pixels (default: about H / 16, at least 12).
        title: an optional line across the top.

    Returns:
        (H', W', 3) uint8 montage.
    """
    from PIL import Image, ImageDraw

    frames = [_image(f, f"frames[{i}]") for i, f in enumerate(frames)]
    n = len(frames)
    if n == 0:
        raise ValueError("montage needs at least one frame")
    h, w = frames[0].shape[:2]
    if any(f.shape[:2] != (h, w) for f in frames):
        raise ValueError("all frames must have the same size")
    if labels is not None and len(labels) != n:
        raise ValueError(f"labels must have one string per frame ({n}); got {len(labels)}")
    rows, cols = (1, n) if grid is None else grid
    if not (isinstance(rows, int) and isinstance(cols, int) and rows >= 1 and cols >= 1):
        raise ValueError(f"grid must be (rows, cols) of ints >= 1; got {grid!r}")
    if rows * cols < n:
        raise ValueError(f"grid {rows} x {cols} holds {rows * cols} frames, fewer than {n}")
    if pad < 0:
        raise ValueError(f"pad must be >= 0; got {pad}")
    size = label_size or max(12, h // 16)
    font = _font(size)
    lab_h = size + 6 if labels is not None else 0
    title_h = size + 12 if title else 0
    W = cols * w + (cols + 1) * pad
    H = title_h + rows * (h + lab_h) + (rows + 1) * pad
    canvas = Image.new("RGB", (W, H), tuple(int(c) for c in background))
    draw = ImageDraw.Draw(canvas)
    if title:
        draw.text((pad, pad // 2 + 2), title, fill=(20, 20, 20), font=font)
    for k, f in enumerate(frames):
        r, c = divmod(k, cols)
        x = pad + c * (w + pad)
        y = title_h + pad + r * (h + lab_h + pad)
        if labels is not None:
            draw.text((x + 2, y + 1), str(labels[k]), fill=(20, 20, 20), font=font)
        canvas.paste(Image.fromarray(f), (x, y + lab_h))
    return np.asarray(canvas)
