"""Fitting, the solves: curve recovery from far starts, metric targets reached, unreachable
targets, the shipped looks refit, result files, CLI and plots.

Compiling a solver is the cost here (10-50 s each; running one is about a second), so the
tests share solves and compiled programs: every metric target here has the test and free
set of the shipped looks (landing, m = 2, 6 s, paper pool; spring and damping), so one
compiled solver serves the metric batch, its restarts, the CLI runs and the shipped looks;
the curve starts share the compiled solver that the shipped curve look reuses. Test order
matters for speed only.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from _curves import write_curve

import jaxwater as jw
from jaxwater import metrics
from jaxwater.fit import (
    SettlingTest,
    fit_batch,
    load_target,
    plot_result,
    probe_curve_np,
    save_result,
    target_from_dict,
)

FITTING = Path(__file__).resolve().parents[1] / "fitting"
BOX = {"spring": [5.0, 100.0], "damping": [0.5, 30.0]}
LANDING = {"kind": "landing", "mass": 2.0, "duration": 6.0}
IMPACT = {"kind": "impact", "mass": 2.0, "duration": 6.0}


def _metric_target(name, **wanted):
    return target_from_dict({"name": name, "test": LANDING, "target": wanted, "free": BOX})


REACHABLE = [
    ("overshoot+settling", {"overshoot": 0.10, "settling_time": 1.5}),
    ("sag+settling", {"sag": 0.4, "settling_time": 1.5}),
    ("sag+overshoot", {"sag": 0.3, "overshoot": 0.05}),
    ("sag+period", {"sag": 0.25, "period": 1.1}),  # under the pool's rule: spring ~39
    ("peak+overshoot", {"peak": 0.5, "overshoot": 0.2}),
]
# 90 % overshoot and settling in 0.5 s: no (spring, damping) in the box does both.
UNREACHABLE = ("impossible", {"overshoot": 0.9, "settling_time": 0.5})


@pytest.fixture(scope="module")
def metric_fits():
    targets = [_metric_target(n, **w) for n, w in REACHABLE + [UNREACHABLE]]
    results = fit_batch(targets, progress=False)
    return dict(zip([n for n, _ in REACHABLE + [UNREACHABLE]], results))


@pytest.mark.parametrize("name", [n for n, _ in REACHABLE])
def test_metric_targets_are_reached_on_a_fresh_rollout(metric_fits, name):
    r = metric_fits[name]
    wanted = dict(REACHABLE)[name]
    assert r.success, r.table()
    # Independent check: our own rollout of the fitted parameters, jaxwater.metrics on it.
    t, y = probe_curve_np(SettlingTest(**LANDING), jw.WaterParams(**r.params))
    m = metrics.curve_metrics(t, y)
    for k, v in wanted.items():
        if k == "overshoot":
            assert abs(m[k] - v) <= 0.005, (k, m[k])
        elif k == "settling_time":
            st = metrics.settling_time(t, y, interpolate=True)
            assert abs(st - v) <= 0.02 * v, (k, st)
            # The sampled one is quantised to dt = 0.02 s: within 2 % plus one sample.
            assert abs(m[k] - v) <= 0.02 * v + 0.02, (k, m[k])
        else:
            assert abs(m[k] - v) <= 0.01 * v, (k, m[k])
    for k, (lo, hi) in BOX.items():
        assert lo < r.params[k] < hi


@pytest.mark.stored
def test_fit_from_a_start_on_a_bound_reaches_the_look():
    # Notebook 06's "fit from here" with the damping slider at its minimum (the box's lower
    # bound) and spring 15: that start swings past the duration. It used to end stuck at the
    # bound and call a still-swinging curve "reached"; now the start begins inside the box,
    # unsettled curves rank last, and the jelly look is found (the shared compiled solver).
    tg = load_target(FITTING / "jelly.toml")
    (r,) = fit_batch([tg], [{"spring": 15.0, "damping": 0.2}], progress=False)
    assert r.success and r.settled and r.stuck == {}, r.table()
    rec = json.loads((FITTING / "jelly.json").read_text())
    for k in tg.free:
        assert r.params[k] == pytest.approx(rec["params"][k], rel=0.01), k


def test_unreachable_target_says_so_and_returns_the_closest(metric_fits, tmp_path):
    from jaxwater.fit import landscape

    r = metric_fits["impossible"]
    assert not r.success
    assert "not reachable inside the bounds" in r.message
    assert "overshoot wanted 0.9" in r.message and "closest reachable" in r.message
    assert r.result in ("successful", "nonlinear_max_steps_reached")
    # Closest: no point of a grid over the box does better than the fit.
    land = landscape(r.target, n=16, progress=False)
    fit_loss = sum(((r.metrics[k] - v) / r.target.tolerance(k)) ** 2 for k, v in r.wanted.items())
    assert r.loss == pytest.approx(fit_loss)
    assert fit_loss <= np.nanmin(land["loss"]) * 1.001
    # A failed fit never overwrites a previous result: it goes to .failed.json.
    out = tmp_path / "r.json"
    out.write_text('{"previous": true}\n')
    written = save_result(r, out)
    assert written == tmp_path / "r.failed.json"
    assert json.loads(out.read_text()) == {"previous": True}
    rec = json.loads(written.read_text())
    assert rec["success"] is False and rec["message"] == r.message


def test_result_json_holds_what_the_issue_asks(metric_fits, tmp_path):
    r = metric_fits["overshoot+settling"]
    path = save_result(r, tmp_path / "ok.json")
    rec = json.loads(path.read_text())
    assert rec["jaxwater_version"] == jw.__version__
    assert rec["target"]["spec"]["target"] == {"overshoot": 0.10, "settling_time": 1.5}
    assert set(rec["params"]) == {"spring", "damping", "force_offset", "dt"}
    assert rec["success"] is True and rec["result"] == "successful"
    assert rec["residual"] <= 1.0
    assert rec["metrics"]["overshoot"] == pytest.approx(r.metrics["overshoot"])
    assert set(rec["reached"]) == {"overshoot", "settling_time"}
    assert rec["solver"]["lm_steps"] > 0
    assert not list(tmp_path.glob(".ok.json*"))  # no temporary left behind


@pytest.fixture(scope="module")
def noisy_curve():
    # An impact curve (all transient, several decaying swings): at 2 % noise its least-squares
    # optimum lies within 1 % of the truth. A landing curve's settled tail carries no damping
    # information: there the optimum itself scattered 2-3 % in damping over noise draws.
    truth = {"spring": 25.0, "damping": 1.5}
    t, y = probe_curve_np(SettlingTest(**IMPACT), jw.WaterParams(**truth))
    rng = np.random.default_rng(0)
    y = y + 0.02 * np.max(np.abs(y)) * rng.standard_normal(y.shape)
    return truth, t, y


def test_curve_is_recovered_within_1_percent_from_far_starts(noisy_curve, tmp_path):
    truth, t, y = noisy_curve
    csv = tmp_path / "c.csv"
    write_curve(csv, t, y)
    toml = tmp_path / "c.toml"
    toml.write_text(
        '[test]\nkind = "impact"\nmass = 2.0\nduration = 6.0\n'
        '[target]\ncurve = "c.csv"\n[free]\nspring = [5.0, 100.0]\ndamping = [0.5, 30.0]\n'
    )
    tg = load_target(toml)
    # The box's corners and edge midpoints: the far starts, one compiled solver for all.
    starts = [
        {"spring": s, "damping": d}
        for s, d in [
            (5.5, 0.55),
            (95, 0.55),
            (95, 28),
            (5.5, 28),
            (6, 4),
            (90, 4),
            (20, 0.6),
            (20, 27),
        ]
    ]
    results = fit_batch([tg] * len(starts), starts, progress=False)
    for st, r in zip(starts, results):
        assert r.success, (st, r.table())
        for k, v in truth.items():
            assert abs(r.params[k] - v) <= 0.01 * v, (st, k, r.params[k])
        assert r.residual < 0.03  # about the 2 % noise
    # Every start ends at the same least-squares optimum.
    sp = [r.params["spring"] for r in results]
    assert max(sp) - min(sp) < 1e-3 * truth["spring"]


@pytest.mark.stored
def test_shipped_looks_refit_to_their_stored_results(tmp_path, capsys):
    # Through the CLI, on copies: each look starts from its stored parameters ([start]) and
    # must stay there, reached; the CLI writes each result beside its copy.
    import shutil

    from jaxwater import cli

    # The pool look compiles its own (slower) solver: test_fit_pool.py refits it.
    tomls = [p for p in sorted(FITTING.glob("*.toml")) if load_target(p).test.kind != "pool"]
    assert {p.stem for p in tomls} >= {
        "calm_lake",
        "jelly",
        "paper_spring20",
        "stormy",
        "recorded_curve",
    }
    shutil.copytree(FITTING / "curves", tmp_path / "curves")
    stored, copies = [], []
    for p in tomls:
        rec = json.loads(p.with_suffix(".json").read_text())
        tg = load_target(p)
        assert rec["success"] is True and rec["jaxwater_version"], p.name
        assert rec["target"]["spec"] == tg.raw, f"{p.name}: stored result is for another target"
        start = "\n[start]\n" + "".join(f"{k} = {rec['params'][k]!r}\n" for k in tg.free)
        own = p.read_text().split("\n[start]\n")[0]  # a look's own [start] is its last table
        (tmp_path / p.name).write_text(own + start)
        stored.append((tg, rec))
        copies.append(str(tmp_path / p.name))
    assert cli.main(["fit", *copies, "--quiet", "--no-cache"]) == 0
    assert capsys.readouterr().out.count(": reached") == len(tomls)
    by = {}
    for p, (tg, rec) in zip(tomls, stored):
        got = json.loads((tmp_path / p.name).with_suffix(".json").read_text())
        assert got["success"] is True, got["message"]
        for k in tg.free:
            assert got["params"][k] == pytest.approx(rec["params"][k], rel=0.01), (p.name, k)
        for k, v in rec["metrics"].items():
            if k in tg.metrics:
                assert abs(got["metrics"][k] - v) <= tg.tolerance(k), (p.name, k)
        by[p.stem] = got["params"]
    # The paper's spring 20 look finds the paper's parameters back; the curve its truth.
    assert by["paper_spring20"]["spring"] == pytest.approx(20.0, rel=0.02)
    assert by["paper_spring20"]["damping"] == pytest.approx(5.0, rel=0.02)
    assert by["recorded_curve"]["spring"] == pytest.approx(30.0, rel=0.01)
    assert by["recorded_curve"]["damping"] == pytest.approx(2.0, rel=0.01)


def test_cli_unreachable_exits_1_keeps_previous_result_and_plots(noisy_curve, tmp_path, capsys):
    # A curve made with spring 25 fitted in a box that stops at spring 8: not reachable.
    # (A curve target: it reuses the compiled curve solver and needs no NelderMead.)
    from PIL import Image

    from jaxwater import cli

    _, t, y = noisy_curve
    write_curve(tmp_path / "c.csv", t, y)
    toml = tmp_path / "bad.toml"
    toml.write_text(
        '[test]\nkind = "impact"\nmass = 2.0\nduration = 6.0\n'
        '[target]\ncurve = "c.csv"\n[free]\nspring = [5.0, 8.0]\ndamping = [0.5, 30.0]\n'
    )
    out, png = tmp_path / "bad.json", tmp_path / "bad.png"
    out.write_text('{"previous": true}\n')
    assert cli.main(["fit", str(toml), "--plot", str(png), "--quiet", "--no-cache"]) == 1
    assert json.loads(out.read_text()) == {"previous": True}
    failed = json.loads((tmp_path / "bad.failed.json").read_text())
    assert failed["success"] is False and failed["params"]["spring"] > 7.9  # pressed on the bound
    text = capsys.readouterr().out
    assert "NOT reached" in text and "curve not matched inside the bounds" in text
    assert "spring stuck at its upper bound 8" in text
    im = np.asarray(Image.open(png).convert("RGB"), dtype=float)
    assert im.shape[0] > 300 and im.shape[1] > 800
    assert im.std() > 20  # a drawn figure, not a blank canvas


def test_plot_result_figure_for_notebooks(metric_fits, tmp_path):
    r = metric_fits["sag+settling"]
    fig = plot_result(r, path=tmp_path / "p.png", n=12, progress=False)
    assert len(fig.axes) >= 2  # curve, landscape (+ colour bar)
    assert (tmp_path / "p.png").stat().st_size > 20_000
    assert math.isfinite(r.residual)


@pytest.mark.stored
def test_stormy_needs_its_start():
    # fitting/README.md and stormy.toml say: the deep stormy look is not reached from the
    # default start, and is reached from the [start] it ships with.
    shipped = load_target(FITTING / "stormy.toml")
    assert shipped.start
    bare = target_from_dict({k: v for k, v in shipped.raw.items() if k != "start"})
    assert not bare.start
    assert not fit_batch([bare], progress=False)[0].success
    r = fit_batch([shipped], progress=False)[0]
    assert r.success, r.table()
    stored = json.loads((FITTING / "stormy.json").read_text())["params"]
    for k in shipped.free:
        assert r.params[k] == pytest.approx(stored[k], rel=0.01), k
