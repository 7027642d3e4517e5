"""The fit's solve: parameters of a target look from its settling test, with optimistix.

Part of `jaxwater.fit`. For each target, from one or more starts:

1. start: the closed-form discrete start (`_closed_form`), or the given start;
2. metric targets: Levenberg-Marquardt on the smooth surrogates, then a NelderMead polish on
   the exact metrics (the settling time is a sawtooth in the parameters: it jumps by half a
   period when a peak leaves the band, so no smooth surrogate matches it exactly);
   curve targets: Levenberg-Marquardt on the whole curve;
3. check: a fresh rollout of the fitted parameters, measured with `jaxwater.metrics`
   (`_result.checked_result`).

Free parameters live in their box through a bounded log-sigmoid transform
p = lo (hi / lo) ** sigmoid(z): outside the box the update can go unstable (NaN), which
stops LM at its first step, and several spurious matches lie outside it.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx

from .. import metrics as exact
from .._mesh import floats_on_device
from ._closed_form import closed_form_start
from ._curve_metrics import METRICS, exact_metrics, smooth_metrics
from ._result import NEEDS_SETTLED, FitResult, checked_result
from ._settling import SettlingTest, unchecked_curve
from ._targets import _SETTLE_MARGIN, PARAMS, Target, check_start, load_target

__all__ = ["fit", "fit_batch", "levenberg_marquardt", "result_name"]

# optimistix's result names (`optx.RESULTS`), in the order they are tried by `result_name`.
RESULT_NAMES = (
    "successful",
    "nonlinear_max_steps_reached",
    "nonlinear_divergence",
    "nonfinite",
    "max_steps_reached",
    "singular",
    "breakdown",
    "stagnation",
    "conlim",
    "nonfinite_input",
)


def result_name(result) -> str:
    """The name of an optimistix result (one `optx.RESULTS` item, not batched), or its
    message when it has none of `RESULT_NAMES`."""
    for name in RESULT_NAMES:
        item = getattr(optx.RESULTS, name, None)
        if item is not None and bool(result == item):
            return name
    return optx.RESULTS[result]


_BIG = 1e6  # loss for a non-finite metric (e.g. no period on an overdamped curve)


@dataclass(frozen=True)
class _Spec:
    """What fixes the compiled solver: the test, which parameters are free, the horizon."""

    test: SettlingTest
    free_idx: tuple[int, ...]
    n_steps: int
    mode: str  # "metrics" or "curve"
    n_curve: int


def _spec_of(target: Target) -> _Spec:
    free_idx = tuple(PARAMS.index(k) for k in target.free_names)
    dt_min = target.free["dt"][0] if "dt" in target.free else target.fixed["dt"]
    n_curve = 0 if target.curve is None else len(target.curve[0])
    mode = "metrics" if target.curve is None else "curve"
    return _Spec(target.test, free_idx, target.test.n_steps(dt_min), mode, n_curve)


def _args_of(target: Target) -> dict[str, np.ndarray]:
    names = target.free_names
    base = np.array([target.fixed.get(k, 1.0) for k in PARAMS], float)
    args = {
        "lo": np.array([target.free[k][0] for k in names], float),
        "hi": np.array([target.free[k][1] for k in names], float),
        "base": base,
        "want": np.array([target.metrics.get(k, 0.0) for k in METRICS], float),
        "tol": np.array([target.tolerance(k) if k in target.metrics else 1.0 for k in METRICS]),
        "on": np.array([k in target.metrics for k in METRICS], float),
        # One-sided metrics: a residual on the allowed side of the bound counts as zero.
        "below_ok": np.array([target.sides.get(k) == "max" for k in METRICS], float),
        "above_ok": np.array([target.sides.get(k) == "min" for k in METRICS], float),
    }
    if target.curve is not None:
        t, y = target.curve
        args["t_curve"] = np.asarray(t, float)
        args["y_curve"] = np.asarray(y, float)
        args["scale"] = np.array(max(float(np.max(np.abs(y))), 1e-9))
    return args


def _theta(z, args):
    """Bounded transform: p = lo (hi / lo) ** sigmoid(z), always strictly inside the box."""
    return args["lo"] * (args["hi"] / args["lo"]) ** jax.nn.sigmoid(z)


# A start is kept this fraction of its log box inside the bounds: at a bound the transform's
# slope is ~0, and a solve started there (a slider at its minimum) cannot leave it.
_START_MARGIN = 0.02


def _z_of(values, lo, hi, margin: float = 1e-4):
    f = np.log(np.asarray(values, float) / lo) / np.log(hi / lo)
    f = np.clip(f, margin, 1.0 - margin)
    return np.log(f / (1.0 - f))


def _model(spec: _Spec, z, args):
    p4 = args["base"].astype(z.dtype).at[jnp.array(spec.free_idx)].set(_theta(z, args))
    # The box was checked stable when the target was read and _theta stays strictly inside it.
    return unchecked_curve(spec.test, p4, spec.n_steps)


def unsettled(settling_time, duration: float):
    """Whether a curve has not settled within the run, by the fit's rule: no settling time,
    or one later than `_targets._SETTLE_MARGIN` of the test's ``duration`` (the settled
    tail and some margin must follow it). JAX arrays in, a bool array out."""
    st = settling_time
    return ~(jnp.isfinite(st) & (st <= _SETTLE_MARGIN * duration))


# Which metrics are measured against the resting depth (see `_result.NEEDS_SETTLED`).
_NEEDS_SETTLED = np.array([k in NEEDS_SETTLED for k in METRICS], float)


def _metric_residuals(spec, which, z, args):
    t, y, mask = _model(spec, z, args)
    m = which(t, y, mask)
    vals = jnp.stack([m[k] for k in METRICS])
    r = args["on"] * (vals - args["want"]) / args["tol"]
    r = r - args["below_ok"] * jnp.minimum(r, 0.0) - args["above_ok"] * jnp.maximum(r, 0.0)
    r = jnp.where(jnp.isfinite(r), r, args["on"] * 1e3)
    if which is exact_metrics:
        # As the check does: a curve that has not settled within the duration reaches no
        # resting-depth metric. Without this the exact loss of a still-swinging curve (its
        # last 5 % averaged as "the sag") can look like a match, and the polish, the choice
        # among candidates and the restarts' scan would all prefer it.
        late = unsettled(m["settling_time"], spec.test.duration)
        r = jnp.where(late & (args["on"] * _NEEDS_SETTLED > 0), 1e3, r)
    return r


def _curve_residuals(spec, z, args):
    t, y, _ = _model(spec, z, args)
    yi = jnp.interp(args["t_curve"].astype(y.dtype), t, y)
    return (yi - args["y_curve"]) / args["scale"]


def one_pass_jacobian(fn):
    """``fn(z, args)`` whose linearisation is one forward-mode pass (`jax.jacfwd`).

    optimistix's LM linearises the residuals with `jax.linearize`, which through a 300-1000
    step scan stores every step's state and replays the tangents. With this custom JVP the
    Jacobian (N, m) is computed in one pass, primal and m tangents together, and the
    linearisation keeps just that matrix. ``args`` are data (targets, bounds): their
    tangents are ignored.
    """

    # Jitted so that the solver's several linearisations trace the rollout's tangents once
    # (a later call with the same shapes reuses the traced program).
    @jax.jit
    def jac_and_value(z, args):
        # The residuals come back as jacfwd's aux: from the same pass as the Jacobian.
        return jax.jacfwd(lambda x: (fn(x, args),) * 2, has_aux=True)(z)

    @jax.custom_jvp
    def wrapped(z, args):
        return fn(z, args)

    @wrapped.defjvp
    def _jvp(primals, tangents):
        z, args = primals
        dz, _ = tangents
        jac, y = jac_and_value(z, args)
        return y, jac @ dz

    return wrapped


# Levenberg-Marquardt stops when one accepted step changes every z by less than
# atol + rtol |z| and every residual by less than atol + rtol |r| (optimistix's max norm).
# Residuals are fractions of the curve's peak or of a metric's tolerance. Tight tolerances
# (1e-5, 1e-6) chase float32 round-off on a fit whose optimum keeps a residual (noise):
# 11 steps instead of 6 on the benchmark fit, to the same optimum (benchmarks/bench_fit.py,
# tests/test_fit_lm.py; measured with the push at a fixed point: under the re-cast default
# the two take the same steps on the test's small pool).
LM_RTOL, LM_ATOL = 1e-3, 1e-4
# NelderMead stops when its simplex spans less than atol + rtol |z| and its losses differ by
# less than atol + rtol |loss|. The loss is the sum of squared residuals in tolerances (a
# metric is reached at 1), so 1e-3 resolves each metric to a few hundredths of its tolerance,
# and 1e-3 in a logit z moves a parameter by under 0.1 %. Tighter rules polish what the check
# cannot tell apart: from 1e-5 to 1e-3 the polish of bench_fit.py's metric target took 47
# steps instead of 81, and every shipped look was still reached, its parameters within
# 0.06 % of before (one measurement; tests/test_fit_lm.py holds the rule against a tight
# one). At 1e-6 the polish ran 100 steps without a stop on the stormy look.
NM_RTOL, NM_ATOL = 1e-3, 1e-3


def levenberg_marquardt(rtol: float = LM_RTOL, atol: float = LM_ATOL) -> optx.LevenbergMarquardt:
    """The fit's least-squares solver: optimistix's Levenberg-Marquardt with lineax's QR."""
    return optx.LevenbergMarquardt(rtol=rtol, atol=atol, linear_solver=lx.QR())


@functools.lru_cache(maxsize=32)
def _solver(spec: _Spec, lm_steps: int, nm_steps: int):
    """The jitted fit of one spec from one start: LM, then (metrics) NelderMead."""

    def one(z0, args):
        lm = levenberg_marquardt()
        nm = optx.NelderMead(rtol=NM_RTOL, atol=NM_ATOL, rdelta=0.0, adelta=0.1)
        if spec.mode == "curve":
            res = one_pass_jacobian(lambda z, a: _curve_residuals(spec, z, a))
        else:
            res = one_pass_jacobian(lambda z, a: _metric_residuals(spec, smooth_metrics, z, a))
        # The residuals at the solution come back as aux: no second rollout for the loss.
        sol = optx.least_squares(
            lambda z, a: (res(z, a),) * 2,
            lm,
            z0,
            args,
            has_aux=True,
            max_steps=lm_steps,
            throw=False,
        )
        z1 = jnp.where(jnp.all(jnp.isfinite(sol.value)), sol.value, z0)
        out = {"lm_result": sol.result, "lm_steps": sol.stats["num_steps"]}
        if spec.mode == "metrics":
            # Jitted: NelderMead evaluates it in several places (its start, each step, the
            # shrink) and so does the choice below; each reuses one traced, lowered program.
            @jax.jit
            def loss(z, a):
                r = _metric_residuals(spec, exact_metrics, z, a)
                v = jnp.sum(r * r)
                return jnp.where(jnp.isfinite(v), v, _BIG)

            nsol = optx.minimise(loss, nm, z1, args, max_steps=nm_steps, throw=False)
            # Keep the best of start, LM and NelderMead: LM follows the surrogates, which can
            # lead away from the exact optimum; the result is never worse than its start.
            cands = jnp.stack([z0, z1, nsol.value])
            losses = jax.vmap(lambda z: loss(z, args))(cands)
            best = jnp.argmin(losses)
            out.update(z=cands[best], nm_result=nsol.result, nm_steps=nsol.stats["num_steps"])
            out["loss"] = losses[best]
        else:
            out.update(z=z1)
            # A start whose LM ended non-finite ranks last among the starts.
            rms = jnp.sqrt(jnp.mean(sol.aux * sol.aux))
            out["loss"] = jnp.where(jnp.all(jnp.isfinite(sol.value)), rms, jnp.inf)
        return out

    return jax.jit(one)


def _on_device(z, args):
    """``z`` and the ``args`` dict as JAX arrays of the default float dtype (`floats_on_device`)."""
    return floats_on_device(z), {k: floats_on_device(v) for k, v in args.items()}


def _halton(n: int, dim: int) -> np.ndarray:
    """n deterministic, evenly spread points in [0, 1)^dim (Halton sequence, bases 2, 3, 5, 7)."""
    out = np.zeros((n, dim))
    for d, base in enumerate((2, 3, 5, 7)[:dim]):
        for i in range(n):
            f, k, x = 1.0, i + 1, 0.0
            while k:
                f /= base
                x += f * (k % base)
                k //= base
            out[i, d] = x
    return out


_SCAN = 128  # points of the coarse scan behind the restarts
_SPREAD = "spread"  # a round of starts made (only when needed) by `_spread`


@functools.lru_cache(maxsize=32)
def _scan_fn(spec: _Spec):
    """Jitted exact loss of many z at once (forward rollouts only, no solver)."""

    def loss(z, args):
        if spec.mode == "curve":
            r = _curve_residuals(spec, z, args)
        else:
            r = _metric_residuals(spec, exact_metrics, z, args)
        v = jnp.sum(r * r)
        return jnp.where(jnp.isfinite(v), v, jnp.inf)

    return jax.jit(jax.vmap(loss, in_axes=(0, None)))


def _spread(target: Target, n: int = 8) -> list[dict[str, float]]:
    """Restarts: the n best of a coarse scan of the box (Halton points) by the exact loss.

    A global look before the local solves: when the target is not reachable, or has several
    solutions, the first local solve can end in a poor basin of the sawtooth landscape.
    """
    names = list(target.free_names)
    args = _args_of(target)
    lo, hi = args["lo"], args["hi"]
    m = len(names)
    # Halton points inside, plus the corners and face centres (optima often lie on a face).
    lattice = np.stack(np.meshgrid(*[[0.001, 0.5, 0.999]] * m, indexing="ij"), -1)
    f = np.concatenate([0.02 + 0.96 * _halton(_SCAN, m), lattice.reshape(-1, m)])
    pts = lo * (hi / lo) ** f
    losses = np.asarray(_scan_fn(_spec_of(target))(*_on_device(_z_of(pts, lo, hi), args)))
    order = np.argsort(np.nan_to_num(losses, nan=np.inf), kind="stable")[:n]
    return [{k: float(v) for k, v in zip(names, pts[i])} for i in order]


def _atlas_start(target: Target, atlas) -> dict[str, float]:
    """The free parameters of the atlas point nearest the target's look (its wanted
    metrics, or a curve target's measured ones), kept inside the target's box."""
    from ._sweep import Atlas, load_atlas

    atlas = atlas if isinstance(atlas, Atlas) else load_atlas(atlas)
    if atlas.test.get("kind") != target.test.kind:
        raise ValueError(
            f"start: the atlas sweeps a {atlas.test.get('kind')} test; the target is a "
            f"{target.test.kind} test"
        )
    wanted, tol = _wanted(target)
    p = atlas.nearest(wanted, tol, at={"mass": target.test.mass})
    return {k: float(np.clip(p[k], *target.free[k])) for k in target.free}


def _wanted(target: Target) -> tuple[dict[str, float], dict[str, float]]:
    """The metrics a start should match, with tolerances: the target's, or a curve target's
    measured from a lightly smoothed copy of the curve."""
    if target.curve is None:
        wanted = dict(target.metrics)
    else:
        # From a lightly smoothed copy of the curve: noise would fake crossings and peaks.
        t, y = target.curve
        ys = np.convolve(y, np.ones(5) / 5, mode="same")
        ys[:2], ys[-2:] = y[:2], y[-2:]
        m = exact.curve_metrics(t, ys)
        keys = ["peak"] + (["sag", "overshoot"] if target.test.kind in ("landing", "pool") else [])
        keys += ["period"] if math.isfinite(m["period"]) else []
        wanted = {k: m[k] for k in keys if math.isfinite(m[k]) and m[k] > 0}
    tolerances = {k: max(abs(v), 1e-3) * 0.05 for k, v in wanted.items()}
    for k in wanted:
        if k in target.metrics:
            tolerances[k] = target.tolerance(k)
    return wanted, tolerances


def _starts(target: Target, start) -> list[list[dict[str, float]]]:
    """Rounds of starts: the given, atlas or closed-form start first; then spread restarts."""
    from ._sweep import Atlas

    if isinstance(start, Atlas | str | Path):
        return [[_atlas_start(target, start)], _SPREAD]
    if start is not None:
        missing = [k for k in target.free if k not in start]
        if missing:
            raise ValueError(f"start must give every free parameter; missing {missing}")
        for k in start:  # the TOML [start]'s rule
            check_start(target.free, k, start[k], f"start {k}")
        return [[{k: float(start[k]) for k in target.free}], _SPREAD]
    if target.start:
        return [[dict(target.start)], _SPREAD]
    if target.start_atlas is not None:
        return [[_atlas_start(target, target.start_atlas)], _SPREAD]
    wanted, tolerances = _wanted(target)
    try:
        cf = closed_form_start(target.test, wanted, target.free, target.fixed, tolerances)
    except (ValueError, ArithmeticError):
        return [_SPREAD]
    return [[cf], _SPREAD]


def _solve_rows(rows, lm_steps, nm_steps, bar) -> list[dict[str, Any]]:
    """Solve (target, start) rows, one after another; rows that share a spec share one
    compiled solver."""
    outs = []
    for n, (tg, start) in enumerate(rows):
        bar.set_postfix_str(f"LM + NelderMead, start {n + 1} of {len(rows)}")
        args = _args_of(tg)
        z0 = _z_of([start[k] for k in tg.free_names], args["lo"], args["hi"], _START_MARGIN)
        outs.append(_solver(_spec_of(tg), lm_steps, nm_steps)(*_on_device(z0, args)))
    # Converted only now: JAX dispatches the solves without waiting for each.
    outs = [
        jax.tree_util.tree_map(np.asarray, o) | {"args": _args_of(tg)}
        for o, (tg, _) in zip(outs, rows)
    ]
    bar.update(len(rows))
    return outs


def _finish(tg: Target, start: dict[str, float], o: dict[str, Any]) -> FitResult:
    """The checked result of one solve (the free parameters decoded in float64)."""
    a = o["args"]
    theta = a["lo"] * (a["hi"] / a["lo"]) ** (1.0 / (1.0 + np.exp(-o["z"].astype(float))))
    solver = {"lm_steps": int(o["lm_steps"]), "lm_result": result_name(o["lm_result"])}
    if tg.curve is None:
        solver["nm_steps"] = int(o["nm_steps"])
        solver["nm_result"] = result_name(o["nm_result"])
    last = solver["lm_result"] if tg.curve is not None else solver["nm_result"]
    free = dict(zip(tg.free_names, map(float, theta)))
    return checked_result(tg, free, start, last, solver)


def fit_batch(
    targets, starts=None, *, progress: bool = True, lm_steps: int = 60, nm_steps: int = 100
) -> list[FitResult]:
    """Fit several targets: those that share a test, free set and horizon share one compiled
    solver (metric sets and bounds may differ).

    Each target first runs from its first start (the given one, else the closed-form
    discrete start); targets not reached then run again from the 8 best points of a coarse
    scan of the box (128 Halton points, exact loss); the best result of each is kept.

    Args:
        targets: `Target` objects or TOML paths.
        starts: None, or one start {param: value} (or None) per target.
        progress: show a tqdm bar over the solves.
        lm_steps, nm_steps: step limits of the LM and NelderMead stages.

    Returns:
        One `FitResult` per target, in order.
    """
    from tqdm.auto import tqdm

    targets = [t if isinstance(t, Target) else load_target(t) for t in targets]
    starts = [None] * len(targets) if starts is None else list(starts)
    if len(starts) != len(targets):
        raise ValueError(f"starts must have one entry per target ({len(targets)})")
    t0 = time.perf_counter()
    queue = [_starts(tg, st) for tg, st in zip(targets, starts)]
    best: list[FitResult | None] = [None] * len(targets)
    tries = [0] * len(targets)
    name = targets[0].name if len(targets) == 1 else f"{len(targets)} targets"
    with tqdm(desc=f"fit {name}", disable=not progress, leave=False, total=None) as bar:
        while True:
            todo = [
                i
                for i in range(len(targets))
                if queue[i] and (best[i] is None or not best[i].success)
            ]
            if not todo:
                break
            rows, owner = [], []
            for i in todo:
                round_ = queue[i].pop(0)
                if round_ == _SPREAD:
                    bar.set_postfix_str(f"scanning the box of {targets[i].name} for restarts")
                    round_ = _spread(targets[i])
                for st in round_:
                    rows.append((targets[i], st))
                    owner.append(i)
            outs = _solve_rows(rows, lm_steps, nm_steps, bar)
            # Of each target's rows, check the lowest solver loss on a fresh rollout.
            for i in todo:
                mine = [j for j, o in enumerate(owner) if o == i]
                tries[i] += len(mine)
                j = min(mine, key=lambda j: np.nan_to_num(outs[j]["loss"], nan=np.inf))
                bar.set_postfix_str(f"checking {targets[i].name} on a fresh rollout")
                r = _finish(targets[i], rows[j][1], outs[j])
                if best[i] is None or (r.success, -r.loss) > (best[i].success, -best[i].loss):
                    best[i] = r
    seconds = time.perf_counter() - t0
    for r, n in zip(best, tries):
        r.seconds = seconds
        r.solver["starts_tried"] = n
    return best


def fit(target, start=None, *, progress: bool = True, **kw) -> FitResult:
    """Fit one target look.

    Args:
        target: a `Target` or the path of a target TOML file (see ``fitting/README.md``).
        start: optional {param: value} for every free parameter, or a look atlas (an
            `Atlas` or the path of its ``.nc``: the fit starts at its stable, settling point
            nearest the wanted metrics, no closed form needed); default: the target's
            [start] (values, or ``atlas = "file.nc"``), else the closed-form discrete start; if that is not reached, the 8
            best points of a coarse scan of the box. A start on (or within 2 % of the log
            box from) a bound begins 2 % inside it: at the bound itself the solver cannot
            move that parameter.
        progress: show progress (tqdm).
        **kw: ``lm_steps``, ``nm_steps`` (step limits).

    Returns:
        `FitResult`; ``success`` False (with a message and the closest reachable look) when
        the target cannot be reached inside the bounds.
    """
    return fit_batch([target], None if start is None else [start], progress=progress, **kw)[0]
