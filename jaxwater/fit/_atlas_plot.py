"""Pictures of a look atlas: maps of each measure over two swept parameters, and a notebook
explorer that shows one point's curve and a rendered frame.

Part of `jaxwater.fit`. On every map: the contours of the shipped looks' wanted metrics
(``fitting/*.json``) and their fitted points, the paper's six experiments (springs 10, 20,
40 at damping 5, bodies of 1 and 2 kg), the edge of the stable, settling region, where
triangles flip, and the Figure 5 breakdown line F_w = F_s (m g = spring, per push ray).
matplotlib and ipywidgets are imported here only.
"""

from __future__ import annotations

import json
import math

import numpy as np

from .._io import atomic_path
from ._sweep import MEASURES, UNITS, Atlas

__all__ = ["AtlasExplorer", "atlas_slice", "plot_atlas", "plot_atlas_map"]

MAPS = (
    "sag",
    "peak",
    "overshoot",
    "settling_time",
    "period",
    "max_flipped",
    "steepest_slope",
    "roughness",
)
GRAVITY = 9.81
# The paper's six experiments: (spring, mass), all at damping 5 and force offset 1.
PAPER_EXPERIMENTS = tuple((s, m) for s in (20.0, 40.0, 10.0) for m in (1.0, 2.0))
PAPER_DAMPING = 5.0


def _plt():
    from ._plot import _plt as plt_

    return plt_()


def atlas_slice(atlas: Atlas, x: str, y: str, at: dict | None = None):
    """The 2-D slice of every measure over parameters ``x`` and ``y`` (the others at the
    grid values nearest ``at``, default their first value).

    Returns:
        (xs, ys, {measure: (len(ys), len(xs)) array}, {other parameter: its value}).
    """
    names = list(atlas.axes)
    for flag, v in (("x", x), ("y", y)):
        if v not in names:
            raise ValueError(f"{flag} must be a swept parameter ({', '.join(names)}); got {v!r}")
    if x == y:
        raise ValueError("x and y must be two different parameters")
    at = dict(at or {})
    idx, fixed = [], {}
    for k in names:
        if k in (x, y):
            idx.append(slice(None))
            continue
        a = atlas.axes[k]
        i = int(np.argmin(np.abs(a - at[k]))) if k in at else 0
        idx.append(i)
        fixed[k] = float(a[i])
    out = {}
    for k in MEASURES:
        v = atlas.data[k][tuple(idx)]
        # the remaining dims are in the grid's order; put y down, x across
        out[k] = v.T if names.index(x) < names.index(y) else v
    return atlas.axes[x], atlas.axes[y], out, fixed


def _is_log(a: np.ndarray) -> bool:
    if len(a) < 3 or np.any(a <= 0):
        return False
    r = a[1:] / a[:-1]
    return bool(np.allclose(r, r[0], rtol=1e-6)) and not np.allclose(np.diff(a), a[1] - a[0])


def _value(name: str, atlas: Atlas, fixed: dict, point: dict) -> float | None:
    """A parameter's value at a point of the slice: the slice's own, else the atlas's."""
    if name in point:
        return point[name]
    if name in fixed:
        return fixed[name]
    return atlas.fixed.get(name)


def shipped_looks() -> list[dict]:
    """The shipped looks' stored results (``fitting/*.json``): name, test, wanted metrics,
    fitted parameters."""
    from ._looks import looks_folder

    out = []
    for p in sorted(looks_folder().glob("*.json")):
        r = json.loads(p.read_text())
        out.append(
            {
                "name": r["target"]["name"],
                "test": r["target"]["spec"]["test"],
                "wanted": r["target"]["spec"]["target"],
                "params": r["params"],
            }
        )
    return out


def plot_atlas_map(atlas: Atlas, measure: str, x: str, y: str, *, at=None, ax=None, looks=None):
    """One measure's map over ``x`` and ``y``, with the looks, the paper's experiments, the
    stable region and the breakdown line drawn on it. Returns the axes."""
    plt = _plt()
    if measure not in MEASURES:
        raise ValueError(f"measure must be one of {', '.join(MEASURES)}; got {measure!r}")
    xs, ys, sl, fixed = atlas_slice(atlas, x, y, at)
    if ax is None:
        _, ax = plt.subplots(figsize=(5, 4))
    z = sl[measure].astype(float)
    ok = (sl["stable"] == 1) & (sl["never_settles"] == 0)
    zm = np.ma.masked_invalid(np.where(sl["stable"] == 1, z, np.nan))
    mesh = ax.pcolormesh(xs, ys, zm, shading="nearest", cmap="viridis")
    ax.figure.colorbar(mesh, ax=ax, label=UNITS[measure], shrink=0.85)
    # Where the water does not settle within the run (or is unstable): hatched.
    bad = (~ok).astype(float)
    if bad.any() and (~ok).sum() < ok.size:
        ax.contourf(xs, ys, bad, levels=[0.5, 1.5], colors="none", hatches=["//"])
        ax.contour(xs, ys, ok.astype(float), levels=[0.5], colors="w", linewidths=1.6)
    elif bad.all():
        ax.contourf(xs, ys, bad, levels=[0.5, 1.5], colors="none", hatches=["//"])
    flipped = (sl["max_flipped"] > 0).astype(float)
    if 0 < flipped.sum() < flipped.size:
        ax.contour(xs, ys, flipped, levels=[0.5], colors="r", linewidths=1.2, linestyles="--")
    # The Figure 5 breakdown: F_w = m g against F_s = spring.
    if "spring" in (x, y):
        other = y if x == "spring" else x
        if other == "mass":
            ms = np.linspace(float(np.min(atlas.axes["mass"])), float(np.max(atlas.axes["mass"])))
            s = GRAVITY * ms
            (ax.plot(s, ms, "m-", lw=1.5) if x == "spring" else ax.plot(ms, s, "m-", lw=1.5))
        else:
            m = _value("mass", atlas, fixed, {})
            if m is not None:
                line = ax.axvline if x == "spring" else ax.axhline
                line(GRAVITY * m, color="m", lw=1.5)
    # The shipped looks: the contour of each wanted value of this measure, their fitted point.
    for look in looks if looks is not None else []:
        if measure in look["wanted"] and isinstance(look["wanted"][measure], int | float):
            lv = float(look["wanted"][measure])
            if np.nanmin(zm) < lv < np.nanmax(zm):
                cs = ax.contour(xs, ys, zm.filled(np.nan), levels=[lv], colors="w", linewidths=0.8)
                ax.clabel(cs, fmt={lv: look["name"]}, fontsize=6)
        px, py = look["params"].get(x), look["params"].get(y)
        if px is not None and py is not None:
            ax.plot(px, py, "w*", ms=7, mec="k", mew=0.5)
    # The paper's six experiments (filled: the atlas's mass; hollow: the other body).
    for s, m in PAPER_EXPERIMENTS:
        pt = {"spring": s, "mass": m, "damping": PAPER_DAMPING}
        px, py = pt.get(x), pt.get(y)
        if px is None or py is None:
            continue
        same = "mass" in (x, y) or math.isclose(m, _value("mass", atlas, fixed, {}) or -1)
        if same:
            ax.plot(px, py, "o", ms=6, mfc="orange", mec="k", mew=1)
        else:
            ax.plot(px, py, "o", ms=11, mfc="none", mec="orange", mew=1.2)
    ax.set_xlim(xs[0], xs[-1])
    ax.set_ylim(ys[0], ys[-1])
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    for vals, axis, scale in ((xs, ax.xaxis, ax.set_xscale), (ys, ax.yaxis, ax.set_yscale)):
        if _is_log(vals):
            scale("log")
            lo, hi = float(vals[0]), float(vals[-1])
            ticks = [t for t in (0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200) if lo <= t <= hi]
            axis.set_ticks(ticks)
            axis.set_major_formatter(ScalarFormatter())
            axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(f"{x} ({UNITS[x]})")
    ax.set_ylabel(f"{y} ({UNITS[y]})")
    ax.set_title(measure.replace("_", " "), fontsize=10)
    return ax


def plot_atlas(atlas: Atlas, path=None, *, x: str | None = None, y: str | None = None, at=None):
    """Maps of every measure over two swept parameters (default: the first two), saved as
    PNG atomically when ``path`` is given. Returns the matplotlib Figure.

    Drawn on each map: white edge + hatching where the water is unstable or never settles;
    red dashes around the points where triangles flip; magenta the breakdown F_w = F_s
    (m g = spring); orange dots the paper's six experiments (hollow: the other body's
    mass); white stars and labelled contours the shipped looks (``fitting/*.json``).
    """
    plt = _plt()
    names = list(atlas.axes)
    if len(names) < 2:
        raise ValueError("a map needs two swept parameters; this atlas sweeps " + names[0])
    x = x or names[0]
    y = y or next(n for n in names if n != x)
    try:
        looks = shipped_looks()
    except FileNotFoundError:
        looks = []
    fig, axes = plt.subplots(2, 4, figsize=(18, 8), dpi=90)
    for ax, k in zip(axes.ravel(), MAPS):
        plot_atlas_map(atlas, k, x, y, at=at, ax=ax, looks=looks)
    _, _, _, fixed = atlas_slice(atlas, x, y, at)
    fx = {**{k: v for k, v in atlas.fixed.items()}, **fixed}
    fig.suptitle(
        f"look atlas: {atlas.test['kind']} test, "
        + ", ".join(f"{k} {v:g}" for k, v in fx.items())
        + "  |  hatched: unstable or never settles; red: triangles flip; magenta: F_w = F_s;"
        " dots: the paper's experiments; stars: shipped looks",
        fontsize=9,
    )
    fig.tight_layout()
    if path is not None:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=fig.dpi)
    return fig


class AtlasExplorer:
    """A notebook explorer of an atlas: click a map (or move the sliders) and see that
    point's probe curve (a fresh rollout by the fit's `probe_curve`) and a rendered frame of
    its mesh at the deepest moment (`jaxwater.render.render`, the close-up camera).

    ``AtlasExplorer(atlas, "sag").widget`` is the ipywidgets box to display.
    """

    def __init__(self, atlas: Atlas, measure: str = "sag", x=None, y=None, *, render=True):
        import ipywidgets as widgets

        self.atlas = atlas
        names = list(atlas.axes)
        self.x = x or names[0]
        self.y = y or next(n for n in names if n != self.x)
        self.measure = measure
        self.render = render
        xs, ys = atlas.axes[self.x], atlas.axes[self.y]
        self.sx = widgets.SelectionSlider(options=[(f"{v:.3g}", i) for i, v in enumerate(xs)])
        self.sy = widgets.SelectionSlider(options=[(f"{v:.3g}", i) for i, v in enumerate(ys)])
        self.sx.description, self.sy.description = self.x, self.y
        self.out_map = widgets.Output()
        self.out_point = widgets.Output()
        self.sx.observe(lambda _: self.show(), names="value")
        self.sy.observe(lambda _: self.show(), names="value")
        self.widget = widgets.VBox(
            [widgets.HBox([self.sx, self.sy]), widgets.HBox([self.out_map, self.out_point])]
        )
        self._draw_map()
        self.show()

    def _draw_map(self):
        plt = _plt()
        with self.out_map:
            self.fig, self.ax = plt.subplots(figsize=(5, 4))
            plot_atlas_map(self.atlas, self.measure, self.x, self.y, ax=self.ax)
            (self.marker,) = self.ax.plot([], [], "r+", ms=14, mew=2)
            self.fig.canvas.mpl_connect("button_press_event", self._click)
            plt.show()

    def _click(self, event):
        if event.inaxes is not self.ax or event.xdata is None:
            return
        xs, ys = self.atlas.axes[self.x], self.atlas.axes[self.y]
        self.select(
            int(np.argmin(np.abs(xs - event.xdata))), int(np.argmin(np.abs(ys - event.ydata)))
        )

    def select(self, ix: int, iy: int):
        """Select the grid point (ix along x, iy along y), as a click does."""
        self.sx.value, self.sy.value = ix, iy
        self.show()

    def point(self) -> dict[str, float]:
        """All parameters of the selected point."""
        idx = []
        for k in self.atlas.axes:
            idx.append(self.sx.value if k == self.x else self.sy.value if k == self.y else 0)
        return self.atlas.point(tuple(idx))

    def curve(self):
        """(t, depth, displacements at the deepest moment) of the selected point's rollout."""

        from .._water import WaterParams
        from ._settling import SettlingTest, probe_curve

        p = self.point()
        test = SettlingTest(**{**self.atlas.test, "mass": p.get("mass", self.atlas.test["mass"])})
        params = WaterParams(p["spring"], p["damping"], p["force_offset"], p["dt"], p["wave_speed"])
        n = test.n_steps(p["dt"])
        if test.kind == "pool":
            t, y = probe_curve(test, params, None, n)
            return np.asarray(t), np.asarray(y), None
        t, y, disp = probe_curve(test, params, None, n, record=lambda d: d)
        y = np.asarray(y)
        k = int(np.argmax(y[1:]))
        return np.asarray(t), y, np.asarray(disp[k], dtype=np.float32)

    def frame(self, disp):
        """The rendered frame (H, W, 3) of a displacement on the test's mesh."""
        from .. import render
        from ._settling import SettlingTest

        test = SettlingTest(**self.atlas.test)
        mesh = test.mesh()
        verts = np.asarray(mesh.rest, np.float32) + disp
        fr = render.Frame(vertices=verts, mesh=mesh)
        return render.render(fr, "three_quarter", 480, 300)

    def show(self):
        plt = _plt()
        xs, ys = self.atlas.axes[self.x], self.atlas.axes[self.y]
        self.marker.set_data([xs[self.sx.value]], [ys[self.sy.value]])
        self.fig.canvas.draw_idle()
        t, y, disp = self.curve()
        self.out_point.clear_output(wait=True)
        with self.out_point:
            n = 2 if (self.render and disp is not None) else 1
            _, axes = plt.subplots(1, n, figsize=(5 * n, 3.6), squeeze=False)
            axes[0, 0].plot(t, y)
            axes[0, 0].set(xlabel="time (s)", ylabel="depth (world units)")
            m = self.atlas.measures(
                tuple(
                    self.sx.value if k == self.x else self.sy.value if k == self.y else 0
                    for k in self.atlas.axes
                )
            )
            axes[0, 0].set_title(
                f"{self.x} {xs[self.sx.value]:.3g}, {self.y} {ys[self.sy.value]:.3g}: "
                f"sag {m['sag']:.3g}, settles {m['settling_time']:.3g} s",
                fontsize=9,
            )
            if n == 2:
                axes[0, 1].imshow(self.frame(disp))
                axes[0, 1].set_axis_off()
                axes[0, 1].set_title("the deepest moment", fontsize=9)
            plt.show()
