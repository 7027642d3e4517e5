"""Fit speed: one whole-curve fit (500 steps, 2 parameters) with optimistix vs scipy.

Same problem, same run: the landing test on the paper pool (31 x 41 vertices, full mesh),
with the push at a fixed point (the rule the NumPy reference steps; the fits' default
re-casts it, see fitting/README.md), a target curve from spring 30, damping 4 plus 2 % noise,
the same start and box.
- jaxwater: optimistix Levenberg-Marquardt (lineax QR) through the jitted rollout,
  bounded log-sigmoid parameters: with optimistix's own linearisation (`jax.linearize`);
  with the one-pass Jacobian (`jaxwater.fit._solve.one_pass_jacobian`) and tight
  tolerances (rtol 1e-5, atol 1e-6); and as in jaxwater.fit (one-pass Jacobian, the fit's
  tolerances, `jaxwater.fit._solve.levenberg_marquardt`); also the whole `jaxwater.fit.fit`
  (LM + fresh-rollout check).
- scipy: `scipy.optimize.least_squares` (trf, bounds) with 2-point finite differences on the
  NumPy rollout of `jaxwater.reference`.
Times per fit after compile (medians), compile time, and a second process's start-to-first-
fit time with JAX's persistent compilation cache on (`jaxwater.fit.enable_compilation_cache`).
Run: python benchmarks/bench_fit.py  (or python benchmarks/run.py).

``python benchmarks/bench_fit.py --baseline DIR`` instead times the same metric fit with the
jaxwater of another source tree (say ``git worktree add DIR <commit>``) and with this one, in
fresh processes alternating between the two trees, each tree with a persistent cache folder of
its own filled by one process first: a fit after compile (median of 3 in each process), and a
fresh process's start (import + cache on) and first fit with that cache warm.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
import time

import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from scipy.optimize import least_squares

import jaxwater as jw
from jaxwater import reference
from jaxwater.fit import SettlingTest, probe_curve, probe_curve_np, target_from_dict

REPEATS = int(os.environ.get("JAXWATER_BENCH_REPEATS", "5"))
N_STEPS = 500
DT = 0.02
TRUTH = (30.0, 4.0)
START = (12.0, 10.0)
LO, HI = np.array([5.0, 0.5]), np.array([100.0, 30.0])
TEST = SettlingTest(kind="landing", mass=2.0, duration=N_STEPS * DT, push="fixed")


def _target_curve():
    t, y = probe_curve_np(TEST, jw.WaterParams(*TRUTH, 1.0, DT))
    rng = np.random.default_rng(4)
    return t, y + 0.02 * np.max(np.abs(y)) * rng.standard_normal(y.shape)


def numpy_curve(spring, damping, mesh, c):
    """Depth under the push over N_STEPS steps, NumPy reference rule (jaxwater.reference)."""
    rest = np.asarray(mesh.rest, float)
    u = np.zeros_like(rest)
    v = np.zeros_like(rest)
    pts, nrm, f = np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]]), np.array([TEST.force])
    out = np.empty(N_STEPS + 1)
    out[0] = 0.0
    for i in range(N_STEPS):
        u, v = reference.water_step(rest, u, v, pts, nrm, f, spring, damping, 1.0, DT)
        out[i + 1] = -u[c, 1]
    return out


def bench_scipy(y_target):
    mesh = TEST.mesh()
    c = mesh.nearest_vertex(0.0, 0.0)
    scale = np.max(np.abs(y_target))
    res = lambda x: (numpy_curve(x[0], x[1], mesh, c) - y_target) / scale
    times, sol = [], None
    for _ in range(max(2, REPEATS // 2)):
        t0 = time.perf_counter()
        sol = least_squares(res, START, jac="2-point", bounds=(LO, HI), method="trf")
        times.append(time.perf_counter() - t0)
    return statistics.median(times), sol.x, sol.nfev + sol.njev * 2


def bench_optimistix(y_target, fused: bool, tolerances: tuple[float, float] | None = None):
    """LM on the curve: ``fused`` uses the one-pass Jacobian; ``tolerances`` (rtol, atol)
    default to the fit's."""
    import equinox as eqx

    from jaxwater.fit._solve import levenberg_marquardt, one_pass_jacobian

    mesh = TEST.mesh()
    lo, hi = jnp.asarray(LO, jnp.float32), jnp.asarray(HI, jnp.float32)
    y_t = jnp.asarray(y_target, jnp.float32)
    scale = float(np.max(np.abs(y_target)))

    def theta(z):
        return lo * (hi / lo) ** jax.nn.sigmoid(z)

    def res(z, _):
        s, d = theta(z)
        _, y = probe_curve(TEST, jw.WaterParams(s, d, 1.0, DT), mesh, N_STEPS)
        return (y - y_t) / scale

    solver = levenberg_marquardt(*(tolerances or ()))
    if fused:
        res = one_pass_jacobian(res)

    @eqx.filter_jit
    def solve(z0):
        sol = optx.least_squares(res, solver, z0, max_steps=200, throw=False)
        return theta(sol.value), sol.stats["num_steps"]

    f = np.log(np.asarray(START) / LO) / np.log(HI / LO)
    z0 = jnp.asarray(np.log(f / (1 - f)), jnp.float32)
    t0 = time.perf_counter()
    jax.block_until_ready(solve(z0))
    first = time.perf_counter() - t0
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        p, n = jax.block_until_ready(solve(z0))
        times.append(time.perf_counter() - t0)
    per_fit = statistics.median(times)
    return per_fit, first - per_fit, np.asarray(p), int(n)


def bench_jaxwater_fit(t, y):
    import csv

    from jaxwater.fit import fit

    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "c.csv")
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t", "depth"])
            w.writerows(zip(t, y))
        spec = {
            "test": {"kind": "landing", "mass": 2.0, "duration": N_STEPS * DT, "push": "fixed"},
            "target": {"curve": path},
            "free": {
                "spring": [float(LO[0]), float(HI[0])],
                "damping": [float(LO[1]), float(HI[1])],
            },
        }
        tg = target_from_dict(spec, curve_dirs=(d,))  # the curve lies in the temporary folder
    start = {"spring": START[0], "damping": START[1]}
    t0 = time.perf_counter()
    r = fit(tg, start, progress=False)
    first = time.perf_counter() - t0
    times = []
    for _ in range(max(2, REPEATS // 2)):
        t0 = time.perf_counter()
        r = fit(tg, start, progress=False)
        times.append(time.perf_counter() - t0)
    per_fit = statistics.median(times)
    return per_fit, first - per_fit, (r.params["spring"], r.params["damping"])


_CHILD = textwrap.dedent(
    """
    import sys, time
    t_start = float(sys.argv[2])
    import jaxwater.fit as jf
    jf.enable_compilation_cache(sys.argv[1])
    t_import = time.time()
    tg = jf.target_from_dict({
        "test": {"kind": "landing", "mass": 2.0, "duration": 6.0},
        "target": {"overshoot": 0.1, "settling_time": 1.5},
        "free": {"spring": [5.0, 100.0], "damping": [0.5, 30.0]},
    })
    r = jf.fit(tg, progress=False)
    t_fit = time.time()
    jf.fit(tg, progress=False)
    t_warm = time.time() - t_fit
    print(t_import - t_start, t_fit - t_import, t_fit - t_start, r.success, t_warm)
    """
)


SECOND_PROCESSES = int(os.environ.get("JAXWATER_BENCH_PROCESSES", "5"))


def bench_second_process():
    """Start-to-first-fit of fresh processes sharing one new persistent cache folder: the
    first fills it, the next `SECOND_PROCESSES` find it filled (their medians are reported)."""
    out = []
    with tempfile.TemporaryDirectory() as cache:
        for _ in range(1 + SECOND_PROCESSES):
            t0 = time.time()
            p = subprocess.run(
                [sys.executable, "-c", _CHILD, cache, repr(t0)],
                capture_output=True,
                text=True,
                check=True,
            )
            imp, fit_s, total, ok, warm = p.stdout.split()
            n = sum(len(files) for _, _, files in os.walk(cache))
            out.append((float(imp), float(fit_s), float(total), ok == "True", n, float(warm)))
    return out


# One process of the before / after: the jaxwater it imports is that of PYTHONPATH.
_TREE_CHILD = textwrap.dedent(
    """
    import json, statistics, sys, time
    t_start = float(sys.argv[2])
    import jaxwater.fit as jf
    jf.enable_compilation_cache(sys.argv[1])
    t_import = time.time()
    # the push at a fixed point: the default of older trees (the fits' default re-casts it)
    tg = jf.target_from_dict({
        "test": {"kind": "landing", "mass": 2.0, "duration": 6.0, "push": "fixed"},
        "target": {"overshoot": 0.1, "settling_time": 1.5},
        "free": {"spring": [5.0, 100.0], "damping": [0.5, 30.0]},
    })
    r = jf.fit(tg, progress=False)
    t_fit = time.time()
    again = []
    for _ in range(3):
        t0 = time.perf_counter()
        jf.fit(tg, progress=False)
        again.append(time.perf_counter() - t0)
    print(json.dumps([jf.__file__, t_import - t_start, t_fit - t_import,
                      statistics.median(again), bool(r.success), r.params]))
    """
)


def before_after(baseline, rounds: int = 2):
    """{tree: [(import s, first fit s, fit after compile s, success, params), ...]} for the
    baseline tree and this one, fresh processes alternating, each tree's cache filled first."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    trees = {"before": Path(baseline).resolve(), "after": root}
    out = {k: [] for k in trees}
    with tempfile.TemporaryDirectory() as tmp:

        def run(name):
            cache = os.path.join(tmp, name)
            env = {**os.environ, "PYTHONPATH": str(trees[name])}
            p = subprocess.run(
                [sys.executable, "-c", _TREE_CHILD, cache, repr(time.time())],
                env=env,
                capture_output=True,
                text=True,
                check=True,
                cwd=tmp,
            )
            path, *row = json.loads(p.stdout.strip().splitlines()[-1])
            assert Path(path).resolve().is_relative_to(trees[name]), (path, trees[name])
            return row

        for name in trees:
            run(name)  # fills this tree's cache
        for i in range(rounds):
            for name in list(trees) if i % 2 == 0 else list(trees)[::-1]:
                out[name].append(run(name))
    return out


def print_before_after(res) -> None:
    print("\n### A fresh process's fit, persistent cache warm: baseline tree against this one\n")
    print(
        "| tree | import + cache on (s) | first fit (s) | start to first fit (s) | "
        "fit after compile (s) | reached | spring | damping |"
    )
    print("|---|---:|---:|---:|---:|---|---:|---:|")
    med = {}
    for name, rows in res.items():
        imp, first, warm = (statistics.median(r[i] for r in rows) for i in range(3))
        med[name] = (imp + first, warm)
        p = rows[-1][4]
        print(
            f"| {name} | {imp:.2f} | {first:.2f} | {imp + first:.2f} | {warm:.3f} | "
            f"{all(r[3] for r in rows)} | {p['spring']:.4f} | {p['damping']:.4f} |"
        )
    (s0, w0), (s1, w1) = med["before"], med["after"]
    print(
        f"\nthis tree: start to first fit {s1 / s0:.2f}x, fit after compile {w1 / w0:.2f}x the"
        " baseline's (medians of the same run)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", help="a source tree of jaxwater to compare (only that)")
    args, _ = parser.parse_known_args()  # run.py passes benchmark names
    if args.baseline:
        print_before_after(before_after(args.baseline))
        return
    t, y = _target_curve()
    jx_fit, jx_compile, jx_p, jx_steps = bench_optimistix(y, fused=False)
    fu_fit, fu_compile, fu_p, fu_steps = bench_optimistix(y, fused=True, tolerances=(1e-5, 1e-6))
    gs_fit, gs_compile, gs_p, gs_steps = bench_optimistix(y, fused=True)
    sp_fit, sp_p, sp_evals = bench_scipy(y)
    jf_fit, jf_compile, jf_p = bench_jaxwater_fit(t, y)
    procs = bench_second_process()
    print("\n### Whole-curve fit: landing on the paper pool (31 x 41), 500 steps, 2 parameters\n")
    print(
        f"truth spring {TRUTH[0]}, damping {TRUTH[1]} (+2 % noise); start {START}; "
        f"device {jax.devices()[0].platform}\n"
    )
    print("| method | time per fit (s) | compile (s) | spring | damping | vs scipy |")
    print("|---|---:|---:|---:|---:|---:|")
    print(
        f"| optimistix LM (jit, optimistix's jax.linearize), fit's tolerances, {jx_steps} steps | "
        f"{jx_fit:.3f} | "
        f"{jx_compile:.1f} | {jx_p[0]:.3f} | {jx_p[1]:.3f} | {sp_fit / jx_fit:.1f}x |"
    )
    print(
        f"| optimistix LM, one-pass jacfwd Jacobian, rtol 1e-5 atol 1e-6, {fu_steps} steps | "
        f"{fu_fit:.3f} | {fu_compile:.1f} | {fu_p[0]:.3f} | {fu_p[1]:.3f} | "
        f"{sp_fit / fu_fit:.1f}x |"
    )
    print(
        f"| optimistix LM, one-pass Jacobian, fit's tolerances (as in jaxwater.fit), "
        f"{gs_steps} steps | {gs_fit:.3f} | {gs_compile:.1f} | {gs_p[0]:.3f} | {gs_p[1]:.3f} | "
        f"{sp_fit / gs_fit:.1f}x |"
    )
    print(
        f"| jaxwater.fit.fit (LM + check) | {jf_fit:.3f} | {jf_compile:.1f} | "
        f"{jf_p[0]:.3f} | {jf_p[1]:.3f} | {sp_fit / jf_fit:.1f}x |"
    )
    print(
        f"| scipy least_squares, 2-point FD on NumPy ({sp_evals} rollouts) | {sp_fit:.3f} | "
        f"- | {sp_p[0]:.3f} | {sp_p[1]:.3f} | 1.0x |"
    )
    dev = max(abs(a - b) / abs(b) for a, b in zip(gs_p, sp_p))
    print(f"\nLargest relative difference of jaxwater.fit's LM parameters from scipy's: {dev:.1e}")
    print("\n### Start-to-first-fit of a fresh process (metric target, persistent cache)\n")
    print(
        "| process | import + cache on (s) | first fit (s) | same fit again (s) | "
        "start-up cost of the first fit (s) | start to first fit (s) | reached | cache files |"
    )
    print("|---|---:|---:|---:|---:|---:|---|---:|")
    later = procs[1:]

    def med(i):
        return statistics.median(p[i] for p in later)

    rows = [("first (empty cache)", procs[0])]
    rows.append(
        (
            f"later (cache filled), median of {len(later)}",
            (med(0), med(1), med(2), all(p[3] for p in later), procs[-1][4], med(5)),
        )
    )
    for name, (imp, fs, tot, ok, n, warm) in rows:
        print(
            f"| {name} | {imp:.2f} | {fs:.2f} | {warm:.2f} | {fs - warm:.2f} | {tot:.2f} | {ok} "
            f"| {n} |"
        )
    print(f"\nFirst fit of each later process (s): {', '.join(f'{p[1]:.2f}' for p in later)}")


if __name__ == "__main__":
    main()
