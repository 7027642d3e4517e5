"""Fitting what users see: the pool's rule by default, the `pool` test kind (the real
`jaxwater.scene`), a hidden truth fitted back with the default settings, and a fit that does
not flatter itself (unsettled curves, stuck parameters, competing metrics, one-sided
targets). The shipped looks' folder is found through the package.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
from _curves import write_curve

import jaxwater as jw
from jaxwater import metrics
from jaxwater import scene as sc
from jaxwater.fit import (
    SettlingTest,
    fit,
    load_target,
    looks_folder,
    probe_curve_np,
    target_from_dict,
)
from jaxwater.fit._result import checked_result

LANDING = {"kind": "landing", "mass": 2.0, "duration": 6.0}
BOX = {"spring": [5.0, 100.0], "damping": [0.5, 30.0]}


def test_default_push_is_the_pools_rule():
    assert SettlingTest().push == "recast"
    assert SettlingTest(kind="impact").push == "recast"
    assert SettlingTest(kind="pool").push == "recast"
    assert SettlingTest(kind="release").push == "fixed"  # its resting start needs a fixed point
    assert SettlingTest(push="fixed").push == "fixed"  # the fixed point stays an option
    tg = target_from_dict({"test": LANDING, "target": {"sag": 0.4}, "free": BOX})
    assert tg.test.push == "recast"
    with pytest.raises(ValueError, match="pool test re-casts"):
        SettlingTest(kind="pool", push="fixed")
    with pytest.raises(ValueError, match="test shape must be one of sphere, capsule"):
        SettlingTest(kind="pool", shape="cube")
    with pytest.raises(ValueError, match=r"\[test\] radius.*only a pool test"):
        target_from_dict({"test": {**LANDING, "radius": 1.0}, "target": {"sag": 0.4}, "free": BOX})


def test_pool_kind_is_the_paper_pool_scene():
    # The pool test's curve is `scene.simulate` of `paper_pool` with the body, measured here
    # by hand: the depth of the surface straight under the body's centre.
    test = SettlingTest(kind="pool", mass=2.0, duration=1.0)
    t, y = probe_curve_np(test, jw.WaterParams(spring=20.0, damping=5.0))
    pool = sc.paper_pool(
        20.0, 5.0, body=None, waves=False, extra=[jw.bodies.sphere(2.0, 0.5, (0, 1.0, 0))]
    )
    _, states = sc.simulate(pool, sc.Controls.idle(50))
    pos = np.asarray(states.bodies.position[:, 1])
    depth = [
        -float(
            jw.surface_at(pool.mesh, pool.mesh.rest + states.water.displacement[i], p[0], p[2])[0]
        )
        for i, p in enumerate(pos)
    ]
    np.testing.assert_allclose(y, np.r_[0.0, depth], atol=1e-5)
    assert t[-1] == pytest.approx(1.0)
    assert max(y) > 0.3  # the ball fell in and dented the water


@pytest.mark.stored
@pytest.mark.parametrize("look", ["pool_ball"])
def test_pool_look_reproduces_its_metrics_in_paper_pool(look):
    # The shipped pool look's fitted parameters, run in `scene.paper_pool` (the scene users
    # play), give the metrics the result reports, and those reach the target.
    folder = looks_folder()
    tg = load_target(folder / f"{look}.toml")
    rec = json.loads((folder / f"{look}.json").read_text())
    assert rec["success"] and tg.test.kind == "pool"
    p = rec["params"]
    pool = sc.paper_pool(p["spring"], p["damping"], body=None, waves=False, extra=[tg.test.body()])
    n = tg.test.n_steps(p["dt"])

    def under(scene, state):
        q = state.bodies.position[1]
        return -jw.surface_at(scene.mesh, scene.mesh.rest + state.water.displacement, q[0], q[2])[0]

    _, d = sc.simulate(pool, sc.Controls.idle(n), record=under)
    t = p["dt"] * np.arange(n + 1)
    y = np.r_[0.0, np.asarray(d, float)]
    got = metrics.curve_metrics(t, y)
    got["settling_time"] = metrics.settling_time(t, y, interpolate=True)
    for k in tg.metrics:
        assert tg.reached(k, got[k]), (k, got[k], tg.metrics[k])
        assert got[k] == pytest.approx(rec["metrics"][k], abs=0.2 * tg.tolerance(k)), k


@pytest.mark.stored
@pytest.mark.slow
def test_pool_look_refits_through_the_cli_to_its_stored_result(tmp_path, capsys):
    # `jaxwater fit` on a copy of the pool look, started from its stored parameters: one
    # compiled pool solver (Levenberg-Marquardt through `scene.simulate`, then NelderMead),
    # reached again, at the stored parameters.
    from jaxwater import cli

    src = looks_folder() / "pool_ball.toml"
    rec = json.loads(src.with_suffix(".json").read_text())
    start = "\n[start]\n" + "".join(f"{k} = {rec['params'][k]!r}\n" for k in ("spring", "damping"))
    (tmp_path / src.name).write_text(src.read_text() + start)
    assert cli.main(["fit", str(tmp_path / src.name), "--quiet", "--no-cache"]) == 0
    got = json.loads((tmp_path / "pool_ball.json").read_text())
    assert got["success"] and got["stuck"] == {} and got["warnings"] == []
    for k in ("spring", "damping"):
        assert got["params"][k] == pytest.approx(rec["params"][k], rel=0.01), k
    assert got["metrics"]["overshoot"] <= 0.05 + 0.005


def test_hidden_truth_made_with_the_pools_rule_is_fitted_back_within_2_percent(tmp_path):
    # A landing curve from hidden parameters under the pool's rule (the push re-cast every
    # step), fitted with nothing but the defaults: the case (spring 33) gave 24.7
    # (25 % off) when the default was the fixed point.
    truth = {"spring": 33.0, "damping": 3.0}
    t, y = probe_curve_np(SettlingTest(**LANDING), jw.WaterParams(**truth))
    write_curve(tmp_path / "c.csv", t, y, digits=7)
    toml = tmp_path / "hidden.toml"
    toml.write_text(
        '[test]\nkind = "landing"\nmass = 2.0\nduration = 6.0\n'
        '[target]\ncurve = "c.csv"\n[free]\nspring = [2.0, 100.0]\ndamping = [0.2, 30.0]\n'
    )
    r = fit(toml, progress=False)
    assert r.success, r.table()
    for k, v in truth.items():
        assert abs(r.params[k] - v) <= 0.02 * v, (k, r.params[k])


@pytest.mark.slow
def test_hidden_truth_recorded_in_the_pool_is_fitted_back_by_a_pool_test(tmp_path):
    # A curve recorded in the pool scene itself (a ball dropped in, depth under it) from
    # hidden parameters: a pool-kind curve target finds them (one compiled pool solver, 4 s
    # of scene), where the landing test alone cannot (it has no falling, bobbing body).
    truth = {"spring": 33.0, "damping": 5.0}
    test = SettlingTest(kind="pool", mass=2.0, duration=4.0)
    t, y = probe_curve_np(test, jw.WaterParams(**truth))
    write_curve(tmp_path / "c.csv", t, y, digits=7)
    toml = tmp_path / "pool.toml"
    toml.write_text(
        '[test]\nkind = "pool"\nmass = 2.0\nduration = 4.0\n'
        '[target]\ncurve = "c.csv"\n[free]\nspring = [2.0, 100.0]\ndamping = [0.2, 30.0]\n'
    )
    r = fit(toml, progress=False)
    assert r.success, r.table()
    for k, v in truth.items():
        assert abs(r.params[k] - v) <= 0.01 * v, (k, r.params[k])


# ------------------------------------------------------------ a fit that does not flatter


def _result(params, **target):
    tg = target_from_dict({"test": LANDING, "free": BOX, **target})
    free = {k: params[k] for k in tg.free}
    return tg, checked_result(tg, free, free, "successful", {})


def test_unsettled_curve_cannot_reach_a_settling_target():
    # spring 15, damping 0.5: still swinging at 6 s (settling time NaN).
    _, r = _result({"spring": 15.0, "damping": 0.5}, target={"settling_time": 2.0, "peak": 1.0})
    assert math.isnan(r.metrics["settling_time"]) and not r.settled
    assert not r.reached["settling_time"] and not r.success
    assert "does not settle within the duration" in r.message
    assert "does not settle" in r.table()
    # Even a sag that happens to match the last 5 % of a swinging curve is not reached.
    sag = r.metrics["sag"]
    _, r2 = _result({"spring": 15.0, "damping": 0.5}, target={"sag": sag})
    assert not r2.reached["sag"] and not r2.success and r2.to_json()["settled"] is False


def test_parameter_at_its_bound_is_reported_stuck_next_to_the_metrics():
    _, r = _result({"spring": 15.0, "damping": 0.5}, target={"peak": 1.0})
    assert r.stuck == {"damping": "lower"}
    assert "damping 0.5 (free, STUCK at its lower bound 0.5)" in r.table()
    assert "damping stuck at its lower bound 0.5" in r.message
    assert r.to_json()["stuck"] == {"damping": "lower"}


def test_more_metrics_than_free_parameters_warns_naming_them():
    want = {"sag": 0.4, "overshoot": 0.1, "settling_time": 1.5}
    tg, r = _result({"spring": 20.0, "damping": 5.0}, target=want)
    (w,) = tg.warnings
    assert "3 wanted metrics (sag, overshoot, settling_time) for 2 free" in w
    assert "compete" in w and f"warning: {w}" in r.table()
    assert r.to_json()["warnings"] == [w]
    # A one-sided metric does not compete; two metrics for two parameters neither.
    tg2 = target_from_dict(
        {"test": LANDING, "free": BOX, "target": {**want, "overshoot": {"max": 0.1}}}
    )
    assert tg2.warnings == ()


def test_one_sided_targets(tmp_path):
    tg = target_from_dict(
        {"test": LANDING, "free": BOX, "target": {"sag": 0.3, "overshoot": {"max": 0.01}}}
    )
    assert tg.sides == {"overshoot": "max"} and tg.metrics["overshoot"] == 0.01
    assert tg.reached("overshoot", 0.0) and tg.reached("overshoot", 0.012)
    assert not tg.reached("overshoot", 0.02)
    assert tg.error("overshoot", 0.0) == 0.0 and tg.error("overshoot", 0.03) == pytest.approx(0.02)
    lo = target_from_dict({"test": LANDING, "free": BOX, "target": {"period": {"min": 1.0}}})
    assert lo.reached("period", 3.0) and not lo.reached("period", 0.9)
    for bad in ({"max": 0.1, "min": 0.0}, {"below": 0.1}, {"max": "a"}):
        with pytest.raises(ValueError, match=r"\[target\] overshoot"):
            target_from_dict({"test": LANDING, "free": BOX, "target": {"overshoot": bad}})
    # In the TOML format, as the README writes it; the table shows the side.
    p = tmp_path / "honey.toml"
    p.write_text(
        '[test]\nkind = "landing"\nmass = 2.0\nduration = 6.0\n'
        "[target]\nsag = 0.3\novershoot = { max = 0.01 }\n"
        "[free]\nspring = [5.0, 100.0]\ndamping = [0.5, 30.0]\n"
    )
    tg = load_target(p)
    r = checked_result(tg, {"spring": 60.0, "damping": 20.0}, {}, "successful", {})
    assert r.reached["overshoot"] and r.metrics["overshoot"] < 0.01
    assert "<= 0.01" in r.table()


def test_looks_folder_is_found_from_any_folder(tmp_path, monkeypatch):
    here = looks_folder()
    assert (here / "paper_spring20.toml").is_file() and (here / "README.md").is_file()
    monkeypatch.chdir(tmp_path)  # a notebook copied elsewhere
    assert looks_folder() == here
    monkeypatch.setenv("JAXWATER_FITTING", str(tmp_path))  # no looks there: skipped
    assert looks_folder() == here
    assert Path(os.environ["JAXWATER_FITTING"]) == tmp_path


def test_demo_built_in_look_is_the_shipped_one():
    # `make demo` carries a copy of the paper's spring-20 look for installs without
    # fitting/: it must be the shipped look.
    from jaxwater.fit._demo import _LOOK_DICT, _NAME

    tg = load_target(looks_folder() / _NAME)
    assert tg.metrics == _LOOK_DICT["target"]
    assert {k: list(v) for k, v in tg.free.items()} == _LOOK_DICT["free"]
    assert tg.raw["test"] == _LOOK_DICT["test"]
