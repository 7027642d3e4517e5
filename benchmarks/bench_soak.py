"""Soak: the paper pool with 16 bodies for 100k steps of random controls, watched for NaN,
runaway speeds and memory growth.

Not a timed test: a long run in chunks (`scene.simulate` of ``CHUNK`` steps, the state
carried over), with random player moves and random clicks (up to 40 N, `jaxwater play`'s
default click force) at random points of the pool, from a fixed seed. After each chunk it
counts the non-finite values of the whole state (and of the bodies at every step), the
fastest body at any step, the fastest vertex at the chunk's end, and the
process's resident memory (RSS). Prints a table of a few checkpoints and writes a plot of the
three over the run (``JAXWATER_SOAK_OUT``, default ``out/bench/soak.png``).
Run: python benchmarks/bench_soak.py  (``JAXWATER_SOAK_STEPS`` for a shorter run).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import jax
import numpy as np
import psutil
from _timing import Steal
from bench_bodies import sixteen_bodies

from jaxwater import scene as S
from jaxwater._io import atomic_path

N_STEPS = int(os.environ.get("JAXWATER_SOAK_STEPS", "100000"))
CHUNK = 2000  # steps per simulate call (40 s of play time)
OUT = Path(os.environ.get("JAXWATER_SOAK_OUT", "out/bench/soak.png"))
SEED = 0
CLICK_FORCE = 40.0  # newtons, at most


def random_controls(rng: np.random.Generator, n: int) -> S.Controls:
    """n steps: the player's direction held for 0.2-2 s at a time (a unit vector or still),
    and a click of up to CLICK_FORCE on about one step in ten, anywhere in the pool."""
    move = np.zeros((n, 2))
    i = 0
    while i < n:
        k = int(rng.integers(10, 100))
        if rng.random() < 0.8:
            a = rng.uniform(0, 2 * np.pi)
            move[i : i + k] = (np.cos(a), np.sin(a))
        i += k
    clicks = rng.random(n) < 0.1
    points = np.column_stack([rng.uniform(-6.5, 5.2, n), np.zeros(n), rng.uniform(-9.5, 9.5, n)])
    forces = np.where(clicks, rng.uniform(0.0, CLICK_FORCE, n), 0.0)
    return S.Controls(move, points, forces)


def _stats(state: S.SceneState, bodies=None) -> tuple[int, float, float, int]:
    """Non-finite values (the final state and every step's bodies), the fastest body over
    every step of the chunk, the fastest vertex at its end."""
    leaves = [np.asarray(x) for x in jax.tree_util.tree_leaves((state, bodies))]
    nan = sum(int(np.count_nonzero(~np.isfinite(x))) for x in leaves if x.dtype.kind == "f")
    vb = np.asarray((bodies if bodies is not None else state.bodies).velocity)
    vw = np.asarray(state.water.velocity)
    body = float(np.nanmax(np.linalg.norm(vb, axis=-1)))
    water = float(np.nanmax(np.linalg.norm(vw, axis=-1)))
    return nan, body, water, int(np.count_nonzero(np.asarray(state.bodies.active)))


def soak(n_steps: int = N_STEPS, seed: int = SEED):
    """Rows (step, t, non-finite values, max body speed, max vertex speed, active bodies,
    RSS MiB, s)."""
    from tqdm.auto import tqdm

    scene = sixteen_bodies()
    rng = np.random.default_rng(seed)
    proc = psutil.Process()
    state = scene.initial_state()
    rows = [(0, 0.0, *_stats(state), proc.memory_info().rss / 2**20, 0.0)]
    t0 = time.perf_counter()
    for k in tqdm(range(n_steps // CHUNK), desc="soak", unit="chunk"):
        controls = random_controls(rng, CHUNK)
        state, (bodies, _) = S.simulate(scene, controls, state=state, record="bodies")
        stats = _stats(state, bodies)
        rss = proc.memory_info().rss / 2**20
        rows.append(((k + 1) * CHUNK, float(state.t), *stats, rss, time.perf_counter() - t0))
    return rows


def plot(rows, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = np.array(rows, dtype=float)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), dpi=100)
    axes[0].plot(a[:, 0], a[:, 2], ".-")
    axes[0].set(xlabel="step", ylabel="non-finite values", title="NaN / inf in the state")
    axes[1].plot(a[:, 0], a[:, 3], label="fastest body")
    axes[1].plot(a[:, 0], a[:, 4], label="fastest vertex")
    axes[1].plot(a[:, 0], a[:, 5], ":", color="0.4", label="active bodies (count)")
    axes[1].set(
        xlabel="step", ylabel="speed (units / s)", title="Max speed in each chunk of 2000 steps"
    )
    axes[1].legend(fontsize=8)
    axes[2].plot(a[:, 0], a[:, 6], ".-")
    axes[2].set(xlabel="step", ylabel="RSS (MiB)", title="Resident memory")
    fig.suptitle(
        f"Soak: paper pool, 16 bodies, {int(a[-1, 0]):,} steps of random controls (seed {SEED})"
    )
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp)
    plt.close(fig)
    return path


def main() -> list:
    print(
        f"\n## Soak (jax {jax.__version__}, {jax.devices()[0].platform}, {os.cpu_count()} cores, "
        f"16 bodies, {N_STEPS:,} steps of 0.02 s in chunks of {CHUNK}, seed {SEED})\n"
    )
    with Steal() as steal:
        rows = soak()
    print(
        "| step | play time (s) | non-finite | max body speed | max vertex speed | RSS MiB | wall s |"
    )
    print("|---:|---:|---:|---:|---:|---:|---:|")
    picks = sorted({0, 1, len(rows) // 4, len(rows) // 2, 3 * len(rows) // 4, len(rows) - 1})
    for i in picks:
        s, t, nan, vb, vw, act, rss, w = rows[i]
        print(f"| {s:,} | {t:.0f} | {nan} | {vb:.2f} | {vw:.2f} | {act} | {rss:.0f} | {w:.0f} |")
    a = np.array(rows, dtype=float)
    after = a[2:, 6] if len(a) > 2 else a[:, 6]  # from the second chunk on: compiled and warm
    print(
        f"\nnon-finite values in any chunk: {int(a[:, 2].max())}; fastest body over the run "
        f"{a[1:, 3].max():.2f} units/s, fastest vertex {a[1:, 4].max():.2f}; RSS after the "
        f"first chunks {after[0]:.0f} MiB, at the end {after[-1]:.0f} MiB "
        f"({after[-1] - after[0]:+.0f} MiB); {N_STEPS / a[-1, 7]:.0f} steps/s overall. {steal}"
    )
    print(f"plot: {plot(rows, OUT)}")
    return rows


if __name__ == "__main__":
    main()
