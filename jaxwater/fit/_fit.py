"""The fit: parameters of a target look from its settling test, with optimistix.

Part of `jaxwater.fit`. For each target, from one or more starts at once (vmap):

1. start: the closed-form discrete start (`_closed_form`), or the given start;
2. metric targets: Levenberg-Marquardt on the smooth surrogates, then a NelderMead polish on
   the exact metrics (the settling time is a sawtooth in the parameters: it jumps by half a
   period when a peak leaves the band, so no smooth surrogate matches it exactly);
   curve targets: Levenberg-Marquardt on the whole curve;
3. check: a fresh rollout of the fitted parameters, measured with `jaxwater.metrics`.

Free parameters live in their box through a bounded log-sigmoid transform
p = lo (hi / lo) ** sigmoid(z): outside the box the update can go unstable (NaN), which
stops LM at its first step, and several spurious matches lie outside it.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .. import metrics as exact
from .._io import write_json
from .._water import WaterParams, _params_from
from ._cache import cached_jit
from ._closed_form import closed_form_start
from ._curve_metrics import METRICS, exact_metrics, smooth_metrics
from ._settling import SettlingTest, probe_curve, probe_curve_np
from ._targets import PARAMS, Target, load_target

__all__ = ["FitResult", "fit", "fit_batch", "save_result"]


def _result_name(code) -> str:
    """optimistix's name of a result code. Code 0 is "successful" (a test checks it against
    optimistix): most fits end there, and a second process with its programs loaded from
    the start-up cache then never imports optimistix (most of a second of start-up)."""
    code = int(code)
    if code == 0:
        return "successful"
    import optimistix as optx

    names = {int(item._value): name for name, item in optx.RESULTS._name_to_item.items()}
    return names.get(code, str(code))


_BIG = 1e6  # loss for a non-finite metric (e.g. no period on an overdamped curve)


def _version() -> str:
    from .. import __version__

    return __version__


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


def _z_of(values, lo, hi):
    f = np.log(np.asarray(values, float) / lo) / np.log(hi / lo)
    f = np.clip(f, 1e-4, 1.0 - 1e-4)
    return np.log(f / (1.0 - f))


def _model(spec: _Spec, z, args):
    p4 = args["base"].astype(z.dtype).at[jnp.array(spec.free_idx)].set(_theta(z, args))
    params = _params_from(p4[0], p4[1], p4[2], p4[3])
    # The box was checked stable when the target was read and _theta stays strictly inside
    # it, so the rollout needs no traced checks (and its program stays cacheable on disk).
    t, y = probe_curve(spec.test, params, None, spec.n_steps, checked=False)
    mask = t <= spec.test.duration + 0.5 * params.dt  # samples are whole steps apart
    return t, y, mask


def _metric_residuals(spec, which, z, args):
    t, y, mask = _model(spec, z, args)
    m = which(t, y, mask)
    vals = jnp.stack([m[k] for k in METRICS])
    r = args["on"] * (vals - args["want"]) / args["tol"]
    return jnp.where(jnp.isfinite(r), r, args["on"] * 1e3)


def _curve_residuals(spec, z, args):
    t, y, _ = _model(spec, z, args)
    yi = jnp.interp(args["t_curve"].astype(y.dtype), t, y)
    return (yi - args["y_curve"]) / args["scale"]


def fused_jacobian(fn):
    """``fn(z, args)`` whose linearisation is one forward-mode pass (`jax.jacfwd`).

    optimistix's LM linearises the residuals with `jax.linearize`, which through a 300-1000
    step scan stores every step's state and replays the tangents: ~10 forward rollouts per
    linearisation on the paper pool. With this custom JVP the Jacobian (N, m) is computed in
    one pass, primal and m tangents together (~4 rollouts), and the linearisation keeps just
    that matrix. ``args`` are data (targets, bounds): their tangents are ignored.
    """

    @jax.custom_jvp
    def wrapped(z, args):
        return fn(z, args)

    @wrapped.defjvp
    def _jvp(primals, tangents):
        z, args = primals
        dz, _ = tangents
        # One pass for the primal and all m tangents (vmap over the basis; the primal is
        # not batched, so it comes out once): not jacfwd with the primal as aux, which
        # runs a second, separate primal rollout.
        basis = jnp.eye(z.shape[0], dtype=z.dtype)
        y, cols = jax.vmap(
            lambda t: jax.jvp(lambda x: fn(x, args), (z,), (t,)), out_axes=(None, 0)
        )(basis)
        return y, cols.T @ dz

    return wrapped


# The stop of `levenberg_marquardt`: the Gauss-Newton model promises less than this
# fraction of the loss (float32 resolves a loss to ~1e-7; float64 to far less).
_FTOL = {4: 1e-6, 8: 1e-10}


@functools.lru_cache(maxsize=1)
def levenberg_marquardt():
    """optimistix's `LevenbergMarquardt` that also stops when it can gain nothing more.

    optimistix stops LM when one accepted step changes every residual by less than
    atol + rtol |f|. On a fit whose optimum has a non-zero residual (a noisy curve, an
    unreachable look) the last steps then chase round-off: the loss is at its minimum to
    float32's resolution, trial steps go up or down by noise, are rejected and shrink (7 of
    12 steps of the benchmark fit). This solver also stops, like MINPACK's ``ftol`` test,
    when at the accepted point the full (undamped) Gauss-Newton step predicts a relative
    loss decrease below `_FTOL`: 0.5 f^T J (J^T J)^+ J^T f <= ftol * 0.5 |f|^2. The
    prediction does not depend on LM's damping, so a shrunken trust region cannot stop it
    early; far from the optimum the linear model promises much. Result codes are LM's.
    """
    import optimistix as optx  # here, not at import: see _result_name

    from ._small_qr import _apply_qt, householder, small_qr_solver

    class _LM(optx.LevenbergMarquardt):
        def terminate(self, fn, y, args, options, state, tags):
            done, result = super().terminate(fn, y, args, options, state, tags)
            f = jnp.concatenate([jnp.ravel(x) for x in jax.tree.leaves(state.f_info.residual)])
            jac = state.f_info.jac.as_matrix().reshape(f.shape[0], -1)
            ftol = _FTOL.get(f.dtype.itemsize, 1e-6)
            # Gain of the Gauss-Newton step, times 2: |Q^T f|^2 with J = Q R.
            vs, _ = householder(jac)
            gain = jnp.sum(_apply_qt(vs, f)[: jac.shape[1]] ** 2)
            flat = (state.num_accepted_steps > 0) & (gain <= ftol * jnp.sum(f * f))
            return done | flat, result

    # The damped systems are solved without LAPACK: see _small_qr.
    return _LM(rtol=1e-5, atol=1e-6, linear_solver=small_qr_solver())


@functools.lru_cache(maxsize=32)
def _solver(spec: _Spec, lm_steps: int, nm_steps: int):
    """The jitted, vmapped (over starts) fit of one spec: LM, then (metrics) NelderMead."""

    def one(z0, args):
        # optimistix is imported when the program is traced, not when it is loaded from the
        # start-up cache: see _result_name.
        import optimistix as optx

        lm = levenberg_marquardt()
        nm = optx.NelderMead(rtol=1e-6, atol=1e-6, rdelta=0.0, adelta=0.1)
        if spec.mode == "curve":
            res_fn = fused_jacobian(lambda z, a: _curve_residuals(spec, z, a))
        else:
            res_fn = fused_jacobian(lambda z, a: _metric_residuals(spec, smooth_metrics, z, a))
        sol = optx.least_squares(res_fn, lm, z0, args, max_steps=lm_steps, throw=False)
        z1 = jnp.where(jnp.all(jnp.isfinite(sol.value)), sol.value, z0)
        out = {
            "z_lm": z1,
            "lm_result": sol.result._value,
            "lm_steps": sol.stats["num_steps"],
        }
        if spec.mode == "metrics":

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
            out.update(
                z=cands[best], nm_result=nsol.result._value, nm_steps=nsol.stats["num_steps"]
            )
            out["loss"] = losses[best]
        else:
            out.update(z=z1, nm_result=jnp.array(0), nm_steps=jnp.array(0))
            # LM's residuals at its solution (no second rollout); a start whose LM ended
            # non-finite ranks last among the starts
            r = sol.state.f_info.residual
            rms = jnp.sqrt(jnp.mean(r * r))
            out["loss"] = jnp.where(jnp.all(jnp.isfinite(sol.value)), rms, jnp.inf)
        return out

    # Exported across processes when the start-up cache is on: tracing this program
    # (optimistix under vmap) takes seconds, loading it a few milliseconds.
    return cached_jit("fit.solver", (spec, lm_steps, nm_steps), jax.vmap(one))


@dataclass
class FitResult:
    """What a fit found.

    Attributes:
        target: the `Target`.
        params: all four water parameters {spring, damping, force_offset, dt} reached.
        metrics: exact metrics (`jaxwater.metrics`) of a fresh rollout of ``params``.
        wanted: the target's metrics (empty for a curve target).
        reached: {metric: within tolerance} for each wanted metric.
        residual: max |metric error| / tolerance (metric targets) or the RMS curve residual
            as a fraction of the curve's peak (curve targets).
        loss: what the fit minimised, on the fresh rollout: sum of (error / tolerance)^2
            (metric targets) or residual^2 (curve targets); "closest" means lowest loss.
        success: every wanted metric (or the curve) reached.
        result: the last optimistix stage's result code ("successful", ...).
        message: one line for people, saying what was or was not reached.
        start: the start of the free parameters that gave this result.
        curve: (t, depth) of the fresh rollout, float64.
        solver: stage details (steps and result codes of LM and NelderMead).
        seconds: wall time of the fit, compile included.
    """

    target: Target
    params: dict[str, float]
    metrics: dict[str, float]
    wanted: dict[str, float]
    reached: dict[str, bool]
    residual: float
    success: bool
    result: str
    message: str
    start: dict[str, float]
    curve: tuple[np.ndarray, np.ndarray]
    loss: float = math.inf
    solver: dict[str, Any] = field(default_factory=dict)
    seconds: float = 0.0

    @property
    def water_params(self) -> WaterParams:
        """The fitted parameters as `WaterParams`."""
        return WaterParams(**self.params)

    def to_json(self) -> dict[str, Any]:
        """The JSON-ready record (what `save_result` writes)."""
        tg = self.target
        return {
            "jaxwater_version": _version(),
            "target": {
                "name": tg.name,
                "file": tg.path.name if tg.path is not None else None,
                "spec": tg.raw,
            },
            "success": bool(self.success),
            "result": self.result,
            "message": self.message,
            "params": self.params,
            "free": {k: list(v) for k, v in tg.free.items()},
            "start": self.start,
            "wanted": self.wanted,
            "metrics": self.metrics,
            "errors": {k: self.metrics[k] - v for k, v in self.wanted.items()},
            "tolerances": {k: tg.tolerance(k) for k in self.wanted},
            "reached": self.reached,
            "residual": self.residual,
            "loss": self.loss,
            "residual_kind": "rms/peak" if tg.curve is not None else "max |error|/tolerance",
            "solver": self.solver,
            "seconds": round(self.seconds, 3),
        }

    def table(self) -> str:
        """A small text table: parameters, then each metric wanted vs reached."""
        lines = [f"target {self.target.name}: {'reached' if self.success else 'NOT reached'}"]
        lines.append(
            "  params: "
            + ", ".join(
                f"{k} {v:.5g}" + (" (free)" if k in self.target.free else "")
                for k, v in self.params.items()
            )
        )
        lines.append(f"  {'metric':<14} {'wanted':>10} {'reached':>10} {'tol':>8}  ok")
        for k in self.wanted or ("sag", "peak", "overshoot", "settling_time", "period"):
            got = self.metrics[k]
            if k in self.wanted:
                ok = "yes" if self.reached[k] else "NO"
                want, tol = f"{self.wanted[k]:>10.4g}", f"{self.target.tolerance(k):>8.3g}"
            else:
                ok, want, tol = "", f"{'-':>10}", f"{'-':>8}"
            lines.append(f"  {k:<14} {want} {got:>10.4g} {tol}  {ok}")
        kind = "rms/peak" if self.target.curve is not None else "max |err|/tol"
        lines.append(f"  residual ({kind}) {self.residual:.4g}; solver: {self.result}")
        lines.append(f"  {self.message}")
        return "\n".join(lines)

    def plot(self, path=None, landscape: bool = True):
        """Target vs achieved curve (and the landscape); a matplotlib Figure (shown inline in
        notebooks), also written to ``path`` as PNG when given."""
        from ._plot import plot_result

        return plot_result(self, path=path, landscape=landscape)


def _check_metrics(t, y) -> dict[str, float]:
    m = exact.curve_metrics(t, y)
    m["settling_time_sampled"] = m["settling_time"]
    m["settling_time"] = exact.settling_time(t, y, interpolate=True)
    return m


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

    return cached_jit("fit.scan", spec, jax.vmap(loss, in_axes=(0, None)))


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
    ft = jnp.zeros(()).dtype
    z = jnp.asarray(_z_of(pts, lo, hi), ft)
    a = {k: jnp.asarray(v, ft) for k, v in args.items()}
    losses = np.asarray(_scan_fn(_spec_of(target))(z, a))
    order = np.argsort(np.nan_to_num(losses, nan=np.inf), kind="stable")[:n]
    return [{k: float(v) for k, v in zip(names, pts[i])} for i in order]


def _starts(target: Target, start) -> list[list[dict[str, float]]]:
    """Rounds of starts: the given or closed-form start first; then spread restarts."""
    if start is not None:
        missing = [k for k in target.free if k not in start]
        if missing:
            raise ValueError(f"start must give every free parameter; missing {missing}")
        return [[{k: float(start[k]) for k in target.free}], _SPREAD]
    if target.start:
        return [[dict(target.start)], _SPREAD]
    if target.curve is None:
        wanted = target.metrics
    else:
        # From a lightly smoothed copy of the curve: noise would fake crossings and peaks.
        t, y = target.curve
        ys = np.convolve(y, np.ones(5) / 5, mode="same")
        ys[:2], ys[-2:] = y[:2], y[-2:]
        m = exact.curve_metrics(t, ys)
        keys = ["peak"] + (["sag", "overshoot"] if target.test.kind == "landing" else [])
        keys += ["period"] if math.isfinite(m["period"]) else []
        wanted = {k: m[k] for k in keys if math.isfinite(m[k]) and m[k] > 0}
    tolerances = {k: max(abs(v), 1e-3) * 0.05 for k, v in wanted.items()}
    for k in wanted:
        if k in target.metrics:
            tolerances[k] = target.tolerance(k)
    try:
        cf = closed_form_start(target.test, wanted, target.free, target.fixed, tolerances)
    except (ValueError, ArithmeticError):
        return [_SPREAD]
    return [[cf], _SPREAD]


def _message(target: Target, params, metrics, reached, residual, success) -> str:
    if target.curve is not None:
        if success:
            return f"curve matched: RMS residual {residual:.3g} of its peak"
        msg = (
            f"curve not matched inside the bounds: RMS residual {residual:.3g} of its peak "
            f"(tolerance {target.curve_tolerance:g})"
        )
    elif success:
        return "every wanted metric reached within tolerance"
    else:
        parts = []
        for k, ok in reached.items():
            if not ok:
                parts.append(
                    f"{k} wanted {target.metrics[k]:.4g}, closest reachable {metrics[k]:.4g} "
                    f"(tolerance {target.tolerance(k):.3g})"
                )
        msg = "target not reachable inside the bounds: " + "; ".join(parts)
    edges = []
    for k, (lo, hi) in target.free.items():
        if params[k] <= lo * (hi / lo) ** 0.01:
            edges.append(f"{k} at its lower bound {lo:g}")
        elif params[k] >= lo * (hi / lo) ** 0.99:
            edges.append(f"{k} at its upper bound {hi:g}")
    if edges:
        msg += " (" + ", ".join(edges) + ")"
    return msg + "; returning the closest reachable look"


# Batch sizes already compiled per solver: a smaller batch is padded up to one of them,
# because running a few padded rows costs far less than compiling the solver again.
_COMPILED: dict[tuple, set[int]] = {}


def _bucket(key, n: int) -> int:
    """The batch size to run n rows at: a compiled size >= n, else the next power of 2."""
    have = sorted(b for b in _COMPILED.get(key, ()) if b >= n)
    size = have[0] if have else 1 << max(0, (n - 1).bit_length())
    _COMPILED.setdefault(key, set()).add(size)
    return size


def _solve_rows(rows, lm_steps, nm_steps, bar) -> list[dict[str, Any]]:
    """Solve (target, start) rows; rows that share a spec share one vmapped, padded solve."""
    groups: dict[_Spec, list[int]] = {}
    for r, (tg, _) in enumerate(rows):
        groups.setdefault(_spec_of(tg), []).append(r)
    outs: list[dict[str, Any]] = [{} for _ in rows]
    ft = jnp.zeros(()).dtype
    for spec, members in groups.items():
        bar.set_postfix_str(f"LM + NelderMead, {len(members)} in one vmap")
        args = [_args_of(rows[r][0]) for r in members]
        z0 = [
            _z_of([rows[r][1][k] for k in rows[r][0].free_names], a["lo"], a["hi"])
            for r, a in zip(members, args)
        ]
        pad = _bucket((spec, lm_steps, nm_steps), len(members)) - len(members)
        args_p, z0_p = args + [args[-1]] * pad, z0 + [z0[-1]] * pad
        batched = jax.tree_util.tree_map(lambda *xs: jnp.asarray(np.stack(xs), ft), *args_p)
        sol = _solver(spec, lm_steps, nm_steps)(jnp.asarray(np.stack(z0_p), ft), batched)
        sol = jax.tree_util.tree_map(np.asarray, sol)
        for j, r in enumerate(members):
            outs[r] = {k: v[j] for k, v in sol.items()} | {"args": args[j]}
        bar.update(1)
    return outs


def _finish(tg: Target, start: dict[str, float], o: dict[str, Any]) -> FitResult:
    """Check one solve on a fresh rollout with the exact metrics and build its result."""
    a = o["args"]
    theta = a["lo"] * (a["hi"] / a["lo"]) ** (1.0 / (1.0 + np.exp(-o["z"].astype(float))))
    params = tg.params_dict(dict(zip(tg.free_names, map(float, theta))))
    t, y = probe_curve_np(tg.test, WaterParams(**params))
    m = _check_metrics(t, y)
    reached = {
        k: bool(math.isfinite(m[k]) and abs(m[k] - v) <= tg.tolerance(k))
        for k, v in tg.metrics.items()
    }
    if tg.curve is None:
        errs = [abs(m[k] - v) / tg.tolerance(k) for k, v in tg.metrics.items()]
        residual = float(max(errs)) if all(map(math.isfinite, errs)) else math.inf
        loss = float(sum(e * e for e in errs)) if math.isfinite(residual) else math.inf
        success = all(reached.values())
        code = int(o["nm_result"])
    else:
        tc, yc = tg.curve
        yi = np.interp(tc, t, y)
        residual = float(np.sqrt(np.mean((yi - yc) ** 2)) / max(np.max(np.abs(yc)), 1e-9))
        loss = residual * residual
        success = residual <= tg.curve_tolerance
        code = int(o["lm_result"])
    solver = {
        "lm_steps": int(o["lm_steps"]),
        "lm_result": _result_name(o["lm_result"]),
    }
    if tg.curve is None:
        solver["nm_steps"] = int(o["nm_steps"])
        solver["nm_result"] = _result_name(o["nm_result"])
    return FitResult(
        target=tg,
        params=params,
        metrics=m,
        wanted=dict(tg.metrics),
        reached=reached,
        residual=residual,
        success=bool(success),
        result=_result_name(code),
        message=_message(tg, params, m, reached, residual, success),
        start=dict(start),
        curve=(t, y),
        loss=loss,
        solver=solver,
    )


def fit_batch(
    targets, starts=None, *, progress: bool = True, lm_steps: int = 60, nm_steps: int = 100
) -> list[FitResult]:
    """Fit several targets at once: those that share a test, free set and horizon are solved
    together in one vmapped solve (metric sets and bounds may differ).

    Each target first runs from its first start (the given one, else the closed-form
    discrete start); targets not reached then run again from the 8 best points of a coarse
    scan of the box (128 Halton points, exact loss), again batched; the best result of each
    is kept.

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
        start: optional {param: value} for every free parameter; default: the target's
            [start], else the closed-form discrete start; if that is not reached, the 8
            best points of a coarse scan of the box (one vmapped solve).
        progress: show progress (tqdm).
        **kw: ``lm_steps``, ``nm_steps`` (step limits).

    Returns:
        `FitResult`; ``success`` False (with a message and the closest reachable look) when
        the target cannot be reached inside the bounds.
    """
    return fit_batch([target], None if start is None else [start], progress=progress, **kw)[0]


def save_result(result: FitResult, path) -> Path:
    """Write ``result`` as JSON atomically; a failed fit never overwrites a previous result.

    A successful fit is written to ``path``; a failed one to ``<path stem>.failed.json``
    beside it (``path`` itself is left as it was).

    Returns:
        The path written.
    """
    path = Path(path)
    if not result.success:
        path = path.with_name(path.stem + ".failed.json")
    return write_json(path, result.to_json())
