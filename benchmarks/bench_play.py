"""Benchmark: frames per second of `jaxwater play` in a real window under Xvfb.

Owned by the play helper. Runs the real command (``jaxwater play --no-vsync``) on a private
Xvfb display with a scripted key sequence (the player drives around, bodies drop) for a fixed
time, then reads the per-frame timings from its state dump. The paper pool at 1280x720 is
the target case (>= 60 fps); 640x360 in the same run shows how much is pixel fill.
Figures, not pass/fail. Run: ``.venv/bin/python benchmarks/bench_play.py [seconds]``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from jaxwater.play._xvfb import xvfb

# (window, --render-scale): the target case first (dynamic resolution), then full resolution
# every frame, then a quarter of the pixels at full resolution.
CASES = (("1280x720", "auto"), ("1280x720", "1"), ("640x360", "1"))
SECONDS = 12.0
WARM = 2.0  # seconds of frames left out at the start (first shader uses, caches)


def keys_for(width: int, height: int) -> str:
    """Drive around, drop bodies, press the water (one entry per frame, longer than a run)."""
    click = f"click@{width // 2}/{int(height * 0.6)}:30"
    return ",".join(["d:40", "w:40", "space", "a:40", "s:40", "w+d:30", click] * 40)


def run_play(display: str, size: str, scale: str, seconds: float) -> dict:
    """One `jaxwater play` session of ``seconds`` at ``size``; returns its state dump."""
    with tempfile.TemporaryDirectory() as tmp:
        state = Path(tmp) / "state.json"
        env = dict(os.environ, DISPLAY=display)
        cmd = [sys.executable, "-m", "jaxwater.cli", "play", "--size", size, "--no-vsync"]
        cmd += ["--render-scale", scale]
        w, h = (int(v) for v in size.split("x"))
        cmd += ["--quit-after", str(seconds), "--keys", keys_for(w, h), "--state-file", str(state)]
        out = subprocess.run(cmd, env=env, cwd=tmp, capture_output=True, text=True, timeout=900)
        if out.returncode != 0:
            raise RuntimeError(
                f"jaxwater play failed ({out.returncode}):\n{out.stdout}\n{out.stderr}"
            )
        return json.loads(state.read_text())


def summarise(d: dict) -> dict:
    """fps per 1 s window (median, min, max) and per-frame medians, past the warm-up."""
    frame = np.asarray(d["recent_ms"]["frame"]) / 1e3
    t = np.cumsum(frame)
    keep = t > WARM
    windows = np.floor(t[keep] - WARM).astype(int)
    counts = np.bincount(windows)[:-1]  # the last window is partial
    med = {k: float(np.median(np.asarray(v)[keep])) for k, v in d["recent_ms"].items()}
    steps = np.asarray(d["recent_steps"])[keep]
    return dict(
        fps=float(np.median(counts)) if counts.size else float("nan"),
        fps_min=int(counts.min()) if counts.size else 0,
        fps_max=int(counts.max()) if counts.size else 0,
        windows=int(counts.size),
        frames=int(keep.sum()),
        frame_ms=med["frame"],
        physics_ms=med["physics"],
        draw_ms=med["draw"],
        swap_ms=med.get("swap", float("nan")),
        steps=float(steps.mean()),
        bodies=d["bodies"]["active"],
        scale=d["render_scale"],
        cpu_ms=float(d.get("cpu_ms_per_frame", float("nan"))),
    )


def main(seconds: float = SECONDS) -> None:
    from _timing import Steal

    rows = []
    load0 = os.getloadavg()[0]
    with xvfb(1280, 720) as display, Steal() as steal:
        for size, scale in CASES:
            rows.append((size, scale, summarise(run_play(display, size, scale, seconds))))
    print("\n### jaxwater play: frames per second under Xvfb (paper pool, physics + rendering)\n")
    print(
        "| window | --render-scale (at the end) | fps (median of 1 s windows) | min-max"
        " | frame ms | physics ms | draw ms | swap ms | steps/frame | bodies | vs 60 fps"
        " | CPU ms / frame, all threads |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---:|")
    for size, scale, s in rows:
        print(
            f"| {size} | {scale} ({s['scale']:.2f}) | {s['fps']:.0f} | {s['fps_min']}-{s['fps_max']}"
            f" | {s['frame_ms']:.1f} | {s['physics_ms']:.2f} | {s['draw_ms']:.1f}"
            f" | {s['swap_ms']:.1f}"
            f" | {s['steps']:.2f} | {s['bodies']} | {s['fps'] / 60:.2f}x | {s['cpu_ms']:.1f} |"
        )
    base = rows[1][2]["fps"]
    for size, scale, s in (rows[0], rows[2]):
        print(
            f"\n{size} at render scale {scale}: {s['fps'] / base:.2f}x the frames per second of"
            " 1280x720 at full resolution (same run)."
        )
    print(
        "\nframe ms: one loop turn (physics + draw + swap and events); physics ms: the"
        " compiled multi-step advance plus copying the state out; draw ms: issuing the"
        " frame's passes (stretched to the window below scale 1) and the HUD into the"
        " window (without glFinish); swap ms: the buffer swap, which waits for the frame's"
        " rasterising and copies it to the X server. Medians over the frames after"
        f" {WARM:g} s of warm-up; fps counts whole 1 s windows. CPU ms / frame: the play"
        " process's CPU time over its loop (every thread; not Xvfb's) per frame, which moves"
        " less with the machine's load than the wall-clock figures."
    )
    print(
        f"Machine load (1-minute load average) {load0:.1f} before, {os.getloadavg()[0]:.1f}"
        f" after, on {os.cpu_count()} cores: on a shared machine the absolute numbers move with"
        " it; the ratios within one run are the comparable figures."
    )
    print(steal)


if __name__ == "__main__":
    main(float(sys.argv[1]) if len(sys.argv) > 1 else SECONDS)
