"""Scene speed: steps/s of the paper pool with 3 and 16 bodies, beside the water-only rollout,
and the XLA kernels each scene step launches.

The scene step is pure JAX (`jaxwater._pipeline`): `simulate` runs it as a `lax.scan`.
Everything in one run (ratios hold on a shared, noisy machine); medians of repeats. Target:
the paper pool with 3 bodies at >= 10,000 steps/s on 2 cores in float32 (200x
real time at 50 Hz). Run: python benchmarks/bench_bodies.py  (or python benchmarks/run.py).
"""

from __future__ import annotations

import os
import re
import time

import jax
import numpy as np
from _timing import REPEATS, Steal, median_time

import jaxwater as jw
from jaxwater import bodies as B
from jaxwater import scene as S

N_STEPS = int(os.environ.get("JAXWATER_BENCH_STEPS", "2000"))


def _timed(run):
    t0 = time.perf_counter()
    run()
    first = time.perf_counter() - t0
    t = median_time(run)
    return N_STEPS / t, max(first - t, 0.0)


def water_only(k: int):
    """jaxwater.rollout on the paper pool with k fixed pushes (the water alone)."""
    mesh = jw.grid_mesh((15.0, 20.0), 0.5)
    pts = np.column_stack([np.linspace(-3, 3, k), np.zeros(k), np.linspace(-4, 4, k)])
    pushes = jw.Pushes.at(pts, np.full(k, 10.0))
    params, state = jw.WaterParams(), jw.WaterState.rest(mesh)
    return _timed(
        lambda: jax.block_until_ready(
            jw.rollout(params, mesh, state, pushes, N_STEPS)[0].displacement
        )
    )


def sixteen_bodies(**kw) -> S.Scene:
    """The paper pool (player, small sphere, large capsule) plus 13 more spheres."""
    extra = []
    for i in range(13):
        x = -5.5 + (i % 5) * 2.5  # inside the walls (inner faces at x = -6.73 and 5.44)
        z = 3.0 + (i // 5) * 2.5
        extra.append(B.sphere(1.0, 0.5, (x, 0.9, z)))
    return S.paper_pool(body="both", extra=extra, **kw)


def scene_case(scene: S.Scene, record=None):
    controls = S.Controls.segments([((0.0, 1.0), 0.5), ((0.0, 0.0), N_STEPS * 0.02 - 0.5)])
    return _timed(lambda: jax.block_until_ready(S.simulate(scene, controls, record=record)[0].t))


_TRIVIAL = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast"}


def kernels_per_step(scene: S.Scene, record=None, n: int = 100) -> float:
    """Kernel launches (thunks) per scene step in the program `simulate` compiles: the
    non-trivial ops of the whole program, loops counted by their trip counts, over n steps.
    On XLA CPU each costs about a third of a microsecond however small it is, which is what
    bounds the JAX path's speed (the arithmetic is tiny); unlike steps/s it does not depend
    on the load."""
    controls = S.Controls.idle(n)
    every = n if record is None else 1  # as simulate chooses
    low = S._simulate.lower(scene, controls, scene.initial_state(), n, every, record)
    text = low.compile().compiled.as_text()
    ops, trips, calls, cur, entry = {}, {}, {}, None, None
    for line in text.splitlines():
        if line and not line.startswith(" ") and line.rstrip().endswith("{"):
            cur = re.match(r"^(?:ENTRY )?%?([\w.\-]+)", line).group(1)
            if line.startswith("ENTRY"):
                entry = cur
            ops[cur], calls[cur] = 0, []
            continue
        m = re.match(r"^\s*(?:ROOT )?%[\w.\-]+ = .*? ([a-z][\w\-]*)\(", line)
        if cur is None or not m:
            continue
        if m.group(1) == "while":
            body = re.search(r"body=%?([\w.\-]+)", line).group(1)
            trip = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
            trips[body] = int(trip.group(1)) if trip else 1
            calls[cur].append(body)
        if m.group(1) not in _TRIVIAL:
            ops[cur] += 1

    def total(comp):  # one execution of comp, loops below it included
        return ops[comp] + sum(trips[b] * total(b) for b in calls[comp])

    return total(entry) / n


def main() -> list[dict]:
    print(
        f"\n## Bodies and scene (jax {jax.__version__}, {jax.devices()[0].platform}, "
        f"{os.cpu_count()} cores, {N_STEPS} steps of 0.02 s, median of {REPEATS})\n"
    )
    print(
        "| case | bodies | pushes/step | steps/s | x real time (50 Hz) | vs water only "
        "| compile s | kernels/step |"
    )
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    rows = []
    with Steal() as steal:
        base, comp = water_only(6)
        cases = [
            ("water only (jaxwater.rollout)", 0, 6, base, comp, None),
        ]
        pool = S.paper_pool(body="both")
        for name, scene, record in [
            ("paper pool, 3 bodies, paper mode", pool, None),
            ("paper pool, 3 bodies, paper mode, bodies recorded every step", pool, "bodies"),
            (
                "paper pool, 3 bodies, paper mode, 1 substep",
                S.paper_pool(body="both", substeps=1),
                None,
            ),
            (
                "paper pool, 3 bodies, contact mode",
                S.paper_pool(body="both", push_mode="contact"),
                None,
            ),
            ("paper pool, 16 bodies, paper mode", sixteen_bodies(), None),
        ]:
            k = (
                len(scene.bodies.push_slots)
                if scene.push_mode == "paper"
                else len(scene.bodies.sphere_slots)
            ) + 1
            sps, c = scene_case(scene, record)
            kern = kernels_per_step(scene, record)
            jax.clear_caches()
            cases.append((name, scene.n_bodies, k, sps, c, kern))
    for name, n, k, sps, c, kern in cases:
        ks = "" if kern is None else (f"{kern:.2f}" if kern < 10 else f"{kern:.0f}")
        print(
            f"| {name} | {n} | {k} | {sps:,.0f} | {sps * 0.02:,.0f}x | {sps / base:.2f} | {c:.1f} "
            f"| {ks} |",
            flush=True,
        )
        rows.append(
            {
                "case": name,
                "bodies": n,
                "pushes": k,
                "steps_s": sps,
                "compile_s": c,
                "kernels": kern,
            }
        )
    print(f"\n{steal}")
    return rows


if __name__ == "__main__":
    main()
