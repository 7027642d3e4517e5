"""Look-fit speed: one fit of a 2 s clip at 320 x 180 (spring and damping from frames).

The clip: the paper pool with a sphere of mass 2 dropped at the centre, spring 25, damping 4,
10 fps for 2 s (20 frames), saved as an MP4 with its look TOML by
`jaxwater.fit._frames.save_look` (camera "three_quarter"). The fit: ``jaxwater fit
look.toml`` in a fresh process, as a user runs it, with JAX's persistent compilation cache
on; the first run fills the cache (its time is the cold one), the next ``REPEATS`` runs
start from it (median: "cached compile included"). Reported: wall time of the whole
command, the fit's own seconds, rollouts (candidates simulated) and renders, and the
recovered parameters.
Run: python benchmarks/bench_fit_frames.py  (or python benchmarks/run.py bench_fit_frames).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import Steal, core_line

REPEATS = max(1, int(os.environ.get("JAXWATER_BENCH_REPEATS", "3")))
TRUTH = (25.0, 4.0)


def _fit(toml: Path, env) -> tuple[float, dict]:
    t0 = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "jaxwater", "fit", str(toml), "--quiet"],
        check=True,
        env=env,
        stdout=subprocess.DEVNULL,
    )
    wall = time.perf_counter() - t0
    return wall, json.loads(toml.with_suffix(".json").read_text())


def main() -> None:
    from jaxwater.fit._frames import save_look

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        toml = save_look(tmp, *TRUTH, name="bench", seconds=2.0, fps=10.0, size=(320, 180))
        env = dict(os.environ, JAXWATER_CACHE_DIR=str(tmp / "cache"))
        with Steal() as steal:
            cold, res = _fit(toml, env)
            runs = [_fit(toml, env) for _ in range(REPEATS)]
        wall = statistics.median(w for w, _ in runs)
        fit_s = statistics.median(r["seconds"] for _, r in runs)
        res = runs[-1][1]
    p = res["params"]
    print("## Look fit: a 2 s clip at 320 x 180 (20 frames, MP4), spring 25, damping 4\n")
    print("| run | wall (s) | fit (s) | rollouts | renders | spring | damping | mean SSIM |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    print(
        f"| `jaxwater fit` cached compile (median of {REPEATS}) | {wall:.1f} | {fit_s:.1f} | "
        f"{res['evaluations']} | {res['renders']} | {p['spring']:.3f} | {p['damping']:.3f} | "
        f"{res['mean_ssim']:.4f} |"
    )
    print(f"| `jaxwater fit` cold (fills the cache) | {cold:.1f} | | | | | | |")
    print(f"\n{core_line()}; {steal}")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
