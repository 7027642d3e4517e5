"""`make demo` step of `jaxwater play`: a scripted headless tour of the paper's pool.

Part of `jaxwater.play`. Records 60 frames (2.4 s of play at 25 fps) at 640x360 with a key
script (drive right and forward, drop two bodies, press the water), writes the frames, the
state dump and a 2 x 2 contact sheet, and prints a table of what happened.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

__all__ = ["demo"]

KEYS = "_:5,d:15,space,w:15,space,w+a:10,click@320/230:14"


def demo(out_dir: Path) -> None:
    """Record the tour into ``out_dir/play/`` and ``out_dir/play_tour.png``; print a table."""
    from PIL import Image

    from .._io import atomic_path
    from ..fit._cache import enable_compilation_cache
    from ._app import run_headless
    from ._core import parse_keys
    from ._game import PlayConfig

    out_dir = Path(out_dir)
    rec = out_dir / "play"
    cache = enable_compilation_cache()
    config = PlayConfig(width=640, height=360, shots=rec, render_scale=1.0)
    t0 = time.perf_counter()
    d = run_headless(config, 60, rec, script=parse_keys(KEYS), fps=25.0)
    wall = time.perf_counter() - t0
    picks = [0, 20, 40, 59]
    tiles = [Image.open(rec / f"frame_{i:04d}.png") for i in picks]
    w, h = tiles[0].size
    sheet = Image.new("RGB", (2 * w, 2 * h))
    for k, tile in enumerate(tiles):
        sheet.paste(tile, ((k % 2) * w, (k // 2) * h))
    with atomic_path(out_dir / "play_tour.png") as tmp:
        sheet.save(tmp, format="PNG")
    track = np.asarray(d["player_track"])
    path = float(np.sum(np.linalg.norm(np.diff(track[:, [1, 3]], axis=0), axis=1)))
    rows = [
        ("frames recorded (640x360, 25 fps)", f"{d['recorded_frames']}"),
        ("physics steps (50 Hz, 2 per frame)", f"{d['steps']}"),
        ("simulated time (s)", f"{d['t']:.2f}"),
        ("player path length (world units)", f"{path:.2f}"),
        ("bodies in the pool at the end", f"{d['bodies']['active']}"),
        ("water moved by the click (units)", f"{d['click_push']:.3f}"),
        ("lowest water vertex (units)", f"{d['water']['min_height']:.3f}"),
        ("wall time incl. compile (s)", f"{wall:.1f}"),
    ]
    print(f"| {'jaxwater play, headless tour':<40} | value |")
    print(f"|{'-' * 42}|-------|")
    for name, value in rows:
        print(f"| {name:<40} | {value} |")
    print(
        f"frames: {rec}/frame_*.png, state: {rec}/state.json, contact sheet: {out_dir}/play_tour.png"
    )
    if cache:
        print(f"(compiled physics kept in {cache}: the next `jaxwater play` starts in seconds)")
