"""Plots of a fit: target vs achieved curve, and the metric landscape over (spring, damping).

Part of `jaxwater.fit`. Each function returns a matplotlib Figure (shown inline by Jupyter)
and writes a PNG atomically when given a path. matplotlib is imported here only.
"""

from __future__ import annotations

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from .._io import atomic_path
from .._water import WaterParams
from ._curve_metrics import METRICS, exact_metrics
from ._settling import SettlingTest, probe_curve_np, unchecked_curve

__all__ = ["landscape", "plot_curve", "plot_landscape", "plot_result"]

_COLORS = {
    "sag": "tab:blue",
    "peak": "tab:purple",
    "overshoot": "tab:orange",
    "settling_time": "tab:green",
    "period": "tab:red",
}


def _plt():
    import matplotlib

    if not _in_notebook() and not os.environ.get("DISPLAY"):
        matplotlib.use("Agg")  # headless script or CLI: draw into files only
    import matplotlib.pyplot as plt

    return plt


def _in_notebook() -> bool:
    try:
        from IPython import get_ipython

        return get_ipython() is not None
    except ImportError:
        return False


def _save(fig, path):
    if path is not None:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=fig.dpi)


def plot_curve(result, ax=None, path=None):
    """The probe curve reached by ``result`` against its target (curve or wanted metrics)."""
    plt = _plt()
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(7, 4.2), dpi=100)
    tg = result.target
    t, y = result.curve
    start = tg.params_dict(result.start)
    ts, ys = probe_curve_np(tg.test, WaterParams(**start))
    ax.plot(ts, ys, color="0.65", lw=1, ls="--", label="start")
    if tg.curve is not None:
        tc, yc = tg.curve
        ax.plot(tc, yc, ".", ms=3, color="k", alpha=0.6, label="target curve")
    ax.plot(t, y, color="tab:blue", lw=2, label="fitted")
    w, final = tg.metrics, result.metrics["sag"]
    lines = {"sag": (w.get("sag"), "sag {:g}"), "peak": (w.get("peak"), "peak {:g}")}
    if "overshoot" in w and tg.test.kind in ("landing", "pool"):
        lines["overshoot"] = (final * (1 + w["overshoot"]), f"overshoot {100 * w['overshoot']:g} %")
    for k, (level, label) in lines.items():
        if level is not None:
            ax.axhline(level, color=_COLORS[k], lw=1, ls=":", label="wanted " + label.format(level))
    if "settling_time" in w:
        st, col = w["settling_time"], _COLORS["settling_time"]
        ax.axvline(st, color=col, lw=1, ls=":", label=f"wanted settling {st:g} s")
        move = abs(final - y[0])
        ref = move if move > 1e-5 * np.max(np.abs(y - y[0])) else np.max(np.abs(y - final))
        ax.axhspan(
            final - 0.02 * ref, final + 0.02 * ref, color=col, alpha=0.12, lw=0, label="2 % band"
        )
    ax.invert_yaxis()
    ax.set_xlabel("time (s)")
    ax.set_ylabel("depth under the push (world units)")
    p = result.params
    ax.set_title(
        f"{tg.name}: {tg.test.kind}, m = {tg.test.mass:g} -> spring {p['spring']:.3g}, "
        f"damping {p['damping']:.3g}" + ("" if result.success else "  (NOT reached)"),
        fontsize=10,
    )
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)
    if fig is not None:
        fig.tight_layout()
        _save(fig, path)
    return ax.figure


@functools.lru_cache(maxsize=8)
def _grid_fn(test: SettlingTest, n_steps: int):
    def one(p4):
        # The grid is built positive and stable in `landscape`: no traced checks needed.
        t, y, mask = unchecked_curve(test, p4, n_steps)
        m = exact_metrics(t, y, mask)
        return jnp.stack([m[k] for k in METRICS]), t, y

    return jax.jit(jax.vmap(one))


def landscape(target, n: int = 24, params=None, progress: bool = True, chunk: int = 96):
    """Exact metrics on an n x n log grid over (spring, damping).

    The grid spans the target's bounds for spring and damping (or x/÷ 3 around ``params``
    for one that is fixed, kept stable); the other parameters are those of ``params``.

    Returns:
        dict with ``spring`` (n,), ``damping`` (n,), ``metrics`` {name: (n_damping, n_spring)}
        and ``loss`` (n_damping, n_spring): sum of squared errors / tolerances (metric
        targets) or the squared RMS curve residual of the peak (curve targets).
    """
    from tqdm.auto import tqdm

    centre = {k: float(np.sqrt(lo * hi)) for k, (lo, hi) in target.free.items()}
    base = target.params_dict({**centre, **(params or {})})

    def axis(name):
        if name in target.free:
            lo, hi = target.free[name]
        else:
            lo, hi = base[name] / 3, base[name] * 3
        return np.geomspace(lo, hi, n)

    s_ax, c_ax = axis("spring"), axis("damping")
    h = base["dt"]
    c_ax = c_ax[c_ax * h < 0.98]
    s_ax = s_ax[h * np.sqrt(s_ax) < 1.96]
    S, C = np.meshgrid(s_ax, c_ax)
    p4 = np.stack(
        [S.ravel(), C.ravel(), np.full(S.size, base["force_offset"]), np.full(S.size, h)], -1
    )
    n_steps = target.test.n_steps(h)
    fn = _grid_fn(target.test, n_steps)
    vals, curves_t, curves_y = [], None, []
    pad = (-len(p4)) % chunk
    p4p = np.concatenate([p4, np.repeat(p4[-1:], pad, 0)]).astype(np.float32)
    for i in tqdm(range(0, len(p4p), chunk), desc="landscape", disable=not progress, leave=False):
        v, tt, yy = fn(jnp.asarray(p4p[i : i + chunk]))
        vals.append(np.asarray(v))
        curves_t = np.asarray(tt[0])
        curves_y.append(np.asarray(yy))
    vals = np.concatenate(vals)[: len(p4)]
    ys = np.concatenate(curves_y)[: len(p4)]
    mets = {k: vals[:, i].reshape(S.shape) for i, k in enumerate(METRICS)}
    if target.curve is None:
        loss = np.zeros(S.shape)
        for k, v in target.metrics.items():
            loss = loss + ((mets[k] - v) / target.tolerance(k)) ** 2
    else:
        tc, yc = target.curve
        yi = np.stack([np.interp(tc, curves_t, yr) for yr in ys])
        loss = (np.mean((yi - yc) ** 2, axis=1) / np.max(np.abs(yc)) ** 2).reshape(S.shape)
    return {"spring": s_ax, "damping": c_ax, "metrics": mets, "loss": loss}


def plot_landscape(target, result=None, n: int = 24, ax=None, path=None, progress=True):
    """The fit's landscape over (spring, damping): log10 loss, wanted-metric contours, the fit.

    Args:
        target: a `Target`.
        result: optional `FitResult` (its parameters fix the others and are marked).
        n: grid points per axis.
        ax: matplotlib Axes to draw into (default: a new figure).
        path: write the figure as PNG here.
    """
    plt = _plt()
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 5), dpi=100)
    land = landscape(
        target, n=n, params=None if result is None else result.params, progress=progress
    )
    S, C = np.meshgrid(land["spring"], land["damping"])
    loss = np.where(np.isfinite(land["loss"]), land["loss"], np.nan)
    im = ax.pcolormesh(S, C, np.log10(loss + 1e-6), shading="auto", cmap="viridis_r")
    ax.figure.colorbar(
        im, ax=ax, label="log10 loss" if target.curve is None else "log10 (RMS residual / peak)^2"
    )
    for k, v in target.metrics.items():
        m = land["metrics"][k]
        if np.any(np.isfinite(m)) and np.nanmin(m) < v < np.nanmax(m):
            cs = ax.contour(
                S,
                C,
                np.where(np.isfinite(m), m, np.nan),
                levels=[v],
                colors=_COLORS[k],
                linewidths=1.5,
            )
            ax.clabel(cs, fmt={v: f"{k} {v:g}"}, fontsize=7)
    if result is not None:
        ax.plot(
            result.params["spring"],
            result.params["damping"],
            "*",
            ms=14,
            mfc="w",
            mec="k",
            label="fit",
        )
        st = target.params_dict(result.start)
        ax.plot(st["spring"], st["damping"], "o", ms=7, mfc="none", mec="w", label="start")
        ax.legend(fontsize=7, loc="upper right")
    ax.set_facecolor("0.85")  # unfilled cells: a wanted metric is undefined there (nan)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("spring (1/s²)")
    ax.set_ylabel("damping (1/s)")
    ax.set_title(
        f"{target.name}: landscape over (spring, damping)\n"
        "grey: a wanted metric undefined (e.g. not settled within the duration)",
        fontsize=9,
    )
    if fig is not None:
        fig.tight_layout()
        _save(fig, path)
    return ax.figure


def plot_result(result, path=None, landscape: bool = True, n: int = 24, progress=True):
    """Curve panel (and the landscape panel) of a `FitResult`; PNG at ``path`` when given."""
    plt = _plt()
    if landscape:
        fig, (a, b) = plt.subplots(
            1, 2, figsize=(13, 4.8), dpi=100, gridspec_kw={"width_ratios": [1.25, 1]}
        )
        plot_curve(result, ax=a)
        plot_landscape(result.target, result, n=n, ax=b, progress=progress)
    else:
        fig, a = plt.subplots(figsize=(7, 4.2), dpi=100)
        plot_curve(result, ax=a)
    fig.tight_layout()
    _save(fig, path)
    return fig
