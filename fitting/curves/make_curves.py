"""Make the shipped curve targets: a known look plus recorded-style noise, as CSV (t, depth).

Part of `fitting/` (the fitting issue). Run from the repository root:
    python fitting/curves/make_curves.py
recorded_impact.csv: the impact test (mass 2 at speed 3, the paper pool; the one impulse acts
on the water at rest, so the re-cast and the fixed push point give the same curve) with
spring 30, damping 2, force_offset 1, dt 0.02, sampled every step for 6 s, plus
Gaussian noise of 2 % of the peak depth (seed 4), as a stand-in for a curve measured in a
scene. An impact is all transient, so noise of this size still pins down the damping (a
landing curve's long settled tail carries no damping information).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import jaxwater as jw
from jaxwater._io import write_text
from jaxwater.fit import SettlingTest, probe_curve_np

HERE = Path(__file__).resolve().parent


def main() -> None:
    t, y = probe_curve_np(
        SettlingTest(kind="impact", mass=2.0, duration=6.0),
        jw.WaterParams(spring=30.0, damping=2.0),
    )
    rng = np.random.default_rng(4)
    noisy = y + 0.02 * np.max(np.abs(y)) * rng.standard_normal(y.shape)
    lines = [
        "# impact, mass 2, speed 3, spring 30, damping 2, + 2 % noise (make_curves.py)",
        "t,depth",
    ]
    lines += [f"{a:.4f},{b:.6f}" for a, b in zip(t, noisy)]
    write_text(HERE / "recorded_impact.csv", "\n".join(lines) + "\n")
    print(f"wrote {HERE / 'recorded_impact.csv'} ({len(t)} samples)")


if __name__ == "__main__":
    main()
