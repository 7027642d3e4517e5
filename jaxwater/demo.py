"""`jaxwater demo` (what `make demo` runs) and `jaxwater solver-demo`.

The main job runs every step in `DEMO_STEPS` in order, each writing into ``--out``. Each
step is ``(name, "module:function")`` with ``function(out_dir: Path) -> None``; add yours.
"""

from __future__ import annotations

import importlib
import math
import time
from pathlib import Path

import numpy as np

DEMO_STEPS: list[tuple[str, str]] = [
    ("solver", "jaxwater.demo:solver_demo"),
    ("experiments", "jaxwater.experiments:demo"),
    ("fit", "jaxwater.fit._demo:demo"),
    ("render", "jaxwater.figures:demo"),
    ("play", "jaxwater.play._demo:demo"),
]


def register(parser) -> None:
    parser.add_argument("--out", default="out", help="output folder (default: out)")


register_solver_demo = register


def main(args) -> int:
    from ._io import check_out_dir

    out = check_out_dir(args.out, "--out")
    out.mkdir(parents=True, exist_ok=True)
    for name, target in DEMO_STEPS:
        mod, fn = target.split(":")
        t0 = time.perf_counter()
        print(f"\n=== demo step: {name} ===", flush=True)
        getattr(importlib.import_module(mod), fn)(out)
        print(f"=== {name} done in {time.perf_counter() - t0:.1f} s ===", flush=True)
    print(f"\nAll demo outputs are in {out}/")
    return 0


def main_solver_demo(args) -> int:
    from ._io import check_out_dir

    solver_demo(check_out_dir(args.out, "--out"))
    return 0


def exact_resting_sag(force: float, spring: float, offset: float) -> float:
    """Resting depth u of one vertex under a fixed push point ``offset`` above its rest spot.

    Solves spring * u = force / (1 + (offset + u)^2) (Eq. 1 with the vertex moved down by u);
    for small u it is about force / (spring (1 + offset^2)).
    """
    from scipy.optimize import brentq

    return brentq(lambda u: spring * u - force / (1 + (offset + u) ** 2), 0.0, force / spring)


def solver_demo(out: Path) -> None:
    """A body's weight (m = 2, F = m g) pushing the centre of the paper pool, per spring."""
    import jax.numpy as jnp
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import jaxwater as jw

    from . import metrics
    from ._io import atomic_path

    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    centre = mesh.nearest_vertex(0.0, 0.0)
    mass, g, seconds, dt = 2.0, 9.81, 6.0, 0.02
    n = int(round(seconds / dt))
    pushes = jw.Pushes.at([[0.0, 0.0, 0.0]], [mass * g])
    rows = []
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    for spring in (10.0, 20.0, 40.0):
        params = jw.WaterParams(spring=spring, damping=5.0, force_offset=1.0, dt=dt)
        _, h = jw.rollout(
            params, mesh, jw.WaterState.rest(mesh), pushes, n, record=jw.probe(centre)
        )
        depth = -np.asarray(h[:, 0], dtype=float)
        t = dt * np.arange(1, n + 1)
        m = metrics.curve_metrics(t, depth)
        lin = mass * g / (spring * (1 + 1.0**2))
        rows.append(
            (
                spring,
                m["sag"],
                exact_resting_sag(mass * g, spring, 1.0),
                lin,
                m["peak"],
                m["overshoot"],
                m["settling_time"],
            )
        )
        ax.plot(t, depth, label=f"spring {spring:g}")
        ax.axhline(m["sag"], color=ax.lines[-1].get_color(), lw=0.6, ls=":")
    ax.set(
        xlabel="time (s)",
        ylabel="depth under the push (world units)",
        title="Weight push m g = 19.62 at the pool centre (damping 5)",
    )
    ax.invert_yaxis()
    ax.legend()
    fig.tight_layout()
    with atomic_path(out / "solver_demo.png") as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    hdr = f"{'spring':>6} {'sag':>7} {'exact':>7} {'linear':>7} {'peak':>7} {'oversh.':>7} {'settle s':>8}"
    print(hdr)
    for r in rows:
        st = "  n/a" if math.isnan(r[6]) else f"{r[6]:8.2f}"
        print(f"{r[0]:6g} {r[1]:7.4f} {r[2]:7.4f} {r[3]:7.4f} {r[4]:7.4f} {r[5]:7.3f} {st}")
    print(
        "sag: measured; exact: root of spring u = F / (1 + (offset + u)^2);"
        " linear: F / (spring (1 + offset^2))"
    )
    print(f"plot: {out / 'solver_demo.png'}")
    del jnp
