"""Fitting, the cheap part: settling tests vs the NumPy reference, metrics (exact in JAX vs
`jaxwater.metrics`, surrogates), the closed-form discrete start, and bad input.

The solves (curve recovery, metric targets, unreachable targets, shipped looks) are in
test_fit_solve.py. Also JAX's compilation cache as jaxwater sets it up (`jaxwater.fit._cache`):
the JAXWATER_CACHE switch, the folder's mode, and what damaged entries do.
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxwater as jw
from jaxwater import metrics, reference
from jaxwater._water import _params_from
from jaxwater.fit import (
    SettlingTest,
    closed_form_metrics,
    discrete_from_poles,
    exact_metrics,
    load_curve,
    load_target,
    poles,
    probe_curve,
    probe_curve_np,
    smooth_metrics,
)
from jaxwater.fit._settling import _resting_state

SMALL = {"pool": (4.0, 4.0), "spacing": 0.5}  # 9 x 9 vertices: NumPy reference is quick


def _numpy_probe(test, p, n, u0=None, forces=None):
    """The NumPy reference rollout of a fixed-point push test, probing the centre vertex."""
    mesh = test.mesh()
    rest = np.asarray(mesh.rest, float)
    c = mesh.nearest_vertex(0.0, 0.0)
    u = np.zeros_like(rest) if u0 is None else np.asarray(u0, float)
    v = np.zeros_like(rest)
    ys = [-u[c, 1]]
    pts, nrm = np.zeros((1, 3)), np.array([[0.0, 1.0, 0.0]])
    for i in range(n):
        f = np.array([test.force]) if forces is None else np.array([forces[i]])
        u, v = reference.water_step(
            rest, u, v, pts, nrm, f, p.spring, p.damping, p.force_offset, p.dt
        )
        ys.append(-u[c, 1])
    return np.asarray(ys)


@pytest.mark.parametrize("kind", ["landing", "release", "impact"])
def test_settling_curves_match_numpy_reference(x64, kind):
    # The NumPy reference pushes from a fixed point: the option, not the default.
    test = SettlingTest(kind=kind, mass=2.0, duration=2.0, push="fixed", **SMALL)
    p = jw.WaterParams(spring=20.0, damping=5.0, force_offset=1.0, dt=0.02)
    n = test.n_steps(0.02)
    t, y = probe_curve(test, p, None, n)
    if kind == "landing":
        ref = _numpy_probe(test, p, n)
    elif kind == "release":
        u0 = _resting_state(p, test.mesh(), "fixed", test.force).displacement
        ref = _numpy_probe(test, p, n, u0=u0, forces=np.zeros(n))
    else:
        f = np.zeros(n)
        f[0] = test.mass * test.speed / p.dt
        ref = _numpy_probe(test, p, n, forces=f)
    np.testing.assert_allclose(np.asarray(t), 0.02 * np.arange(n + 1), atol=1e-12)
    np.testing.assert_allclose(np.asarray(y), ref, atol=1e-10)
    assert float(np.max(np.abs(ref))) > 0.1  # a real move, not zeros


def test_resting_state_closed_forms(x64):
    from jaxwater.demo import exact_resting_sag
    from jaxwater.fit._settling import _centre_push

    p = jw.WaterParams(spring=20.0, damping=5.0, force_offset=1.0, dt=0.02)
    test = SettlingTest(**SMALL)
    mesh, c, f = test.mesh(), test.mesh().nearest_vertex(0, 0), test.force
    # Fixed point: spring u = F / (1 + (offset + u)^2) (the vertex moved away from the point).
    rest_fixed = _resting_state(p, mesh, "fixed", f)
    u = -float(rest_fixed.displacement[c, 1])
    assert abs(20.0 * u - f / (1 + (1.0 + u) ** 2)) < 1e-9
    assert abs(u - exact_resting_sag(f, 20.0, 1.0)) < 1e-9
    # The resting state is a fixed point of the real step (every vertex, not only c).
    nxt = jw.step(p, mesh, rest_fixed, _centre_push(f))
    np.testing.assert_allclose(nxt.displacement, rest_fixed.displacement, atol=1e-12)
    np.testing.assert_allclose(nxt.velocity, 0.0, atol=1e-12)
    # The landing test settles at the same sag (full rollout, 10 s).
    _, y = probe_curve_np(SettlingTest(duration=10.0, push="fixed", **SMALL), p)
    assert abs(y[-1] - u) < 1e-5


def test_recast_landing_runs_and_sags_like_the_paper():
    p = jw.WaterParams(spring=20.0, damping=5.0)
    t, y = probe_curve_np(SettlingTest(push="recast", duration=8.0, **SMALL), p)
    m = metrics.curve_metrics(t, y)
    # Deeper than the fixed point (d stays = offset), at most F / (spring (1 + o^2)).
    assert 0.4 < m["sag"] <= 19.62 / 40 + 1e-6
    assert math.isfinite(m["settling_time"])


def _curves():
    out = []
    p = jw.WaterParams(spring=20.0, damping=5.0)
    for kind in ("landing", "release", "impact"):
        out.append(probe_curve_np(SettlingTest(kind=kind, duration=5.0, **SMALL), p))
    over = jw.WaterParams(spring=10.0, damping=12.0)  # zeta 1.9: no overshoot, no period
    out.append(probe_curve_np(SettlingTest(duration=5.0, **SMALL), over))
    slow = jw.WaterParams(spring=10.0, damping=0.3)  # still swinging at the end: nan
    out.append(probe_curve_np(SettlingTest(duration=5.0, **SMALL), slow))
    return out


def test_exact_metrics_in_jax_equal_jaxwater_metrics(x64):
    f = jax.jit(exact_metrics)
    for t, y in _curves():
        want = metrics.curve_metrics(t, y)
        want["settling_time"] = metrics.settling_time(t, y, interpolate=True)
        got = {k: float(v) for k, v in f(jnp.asarray(t), jnp.asarray(y)).items()}
        for k, v in got.items():
            if math.isnan(want[k]):
                assert math.isnan(v), k
            else:
                assert v == pytest.approx(want[k], rel=1e-9, abs=1e-12), k
    # With a mask, only the valid prefix counts.
    t, y = _curves()[0]
    n = 200
    mask = np.arange(len(t)) < n
    got = f(jnp.asarray(t), jnp.asarray(y), jnp.asarray(mask))
    assert float(got["sag"]) == pytest.approx(metrics.steady_sag(t[:n], y[:n]), rel=1e-12)


def test_smooth_surrogates_tend_to_exact_and_have_true_gradients(x64):
    t, y = _curves()[0]
    ex = metrics.curve_metrics(t, y)
    sm = smooth_metrics(jnp.asarray(t), jnp.asarray(y), softness=1e-4)
    for k in ("sag", "peak", "overshoot", "period"):
        assert float(sm[k]) == pytest.approx(ex[k], rel=2e-3), k
    assert abs(float(sm["settling_time"]) - ex["settling_time"]) <= 0.021

    test = SettlingTest(duration=3.0, push="fixed", **SMALL)

    @jax.jit
    def surrogate(x):
        p = jw.WaterParams(spring=x[0], damping=x[1])
        tt, yy = probe_curve(test, p, None, 150)
        m = smooth_metrics(tt, yy)
        return jnp.stack([m["peak"], m["overshoot"], m["settling_time"]])

    x = jnp.array([20.0, 5.0])
    jac = np.asarray(jax.jit(jax.jacfwd(surrogate))(x))
    h = 1e-5
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (np.asarray(surrogate(x + e)) - np.asarray(surrogate(x - e))) / (2 * h)
        np.testing.assert_allclose(jac[:, j], fd, rtol=1e-4, atol=1e-7)
    assert np.all(np.abs(jac) > 1e-6)  # every surrogate responds to both parameters


def test_impact_metrics_do_not_blow_up_on_round_off():
    t, y = probe_curve_np(
        SettlingTest(kind="impact", duration=6.0, **SMALL), jw.WaterParams(spring=20.0, damping=5.0)
    )
    assert abs(y[-1]) < 1e-5 and abs(y[-1]) > 0  # float32 residue, not exactly zero
    assert metrics.overshoot(t, y) == 0.0
    st = metrics.settling_time(t, y)
    assert 0.5 < st < 3.0  # 2 % of the peak excursion, not of the round-off


def test_settling_time_interpolated_on_a_ramp():
    t = np.linspace(0.0, 10.0, 11)
    y = np.minimum(t, 5.0) / 5.0  # reaches 1 at t = 5; band 0.02 -> crossing at 4.9
    assert metrics.settling_time(t, y) == 5.0
    assert metrics.settling_time(t, y, interpolate=True) == pytest.approx(4.9, abs=1e-12)


def test_discrete_pole_start_beats_continuous_formulas():
    # A 10 % overshoot spec on the release test (free decay, linear): the discrete pole
    # mapping lands within 0.2 points; the continuous wn^2, 2 zeta wn mapping misses.
    os_, dt = 0.10, 0.02
    zeta = -math.log(os_) / math.sqrt(math.pi**2 + math.log(os_) ** 2)
    wn = 12.0
    s_d, c_d = discrete_from_poles(zeta, wn, dt)
    sig, wd = poles(s_d, c_d, dt)
    assert sig == pytest.approx(zeta * wn, rel=1e-9)
    assert wd == pytest.approx(wn * math.sqrt(1 - zeta**2), rel=1e-9)
    test = SettlingTest(kind="release", duration=3.0, **SMALL)
    od = metrics.overshoot(*probe_curve_np(test, jw.WaterParams(s_d, c_d, 1.0, dt)))
    oc = metrics.overshoot(*probe_curve_np(test, jw.WaterParams(wn**2, 2 * zeta * wn, 1.0, dt)))
    assert abs(od - os_) < 0.002
    assert abs(oc - os_) > 0.01
    pred = closed_form_metrics(test, {"spring": s_d, "damping": c_d, "force_offset": 1.0, "dt": dt})
    assert pred["overshoot"] == pytest.approx(od, abs=0.002)


def test_closed_form_metrics_predict_the_landing_rollout():
    p = {"spring": 20.0, "damping": 5.0, "force_offset": 1.0, "dt": 0.02}
    fixed = SettlingTest(push="fixed", **SMALL)
    m = metrics.curve_metrics(*probe_curve_np(fixed, jw.WaterParams(**p)))
    pred = closed_form_metrics(fixed, p)
    assert pred["sag"] == pytest.approx(m["sag"], rel=1e-4)
    assert pred["period"] == pytest.approx(m["period"], rel=0.01)
    assert pred["overshoot"] == pytest.approx(m["overshoot"], abs=0.01)


@pytest.mark.parametrize(
    ("spring", "lo", "hi"),
    [(80.0, 0.99, 1.0), (40.0, 0.98, 1.0), (20.0, 0.93, 0.99), (10.0, 0.5, 0.7)],
)
def test_recast_sag_is_linear_until_the_hit_face_tilts(spring, lo, hi):
    # The default (re-cast) push: F / (spring (1 + o^2)) while the dent is shallow; deeper
    # the hit face tilts and the rollout sags less (the _closed_form docstring's figures:
    # 0.99 at F / spring 0.5, 0.96 at 1, 0.58 at 2). The start keeps the linear form.
    p = {"spring": spring, "damping": 8.0, "force_offset": 1.0, "dt": 0.02}
    test = SettlingTest(duration=12.0)
    sag = metrics.curve_metrics(*probe_curve_np(test, jw.WaterParams(**p)))["sag"]
    assert closed_form_metrics(test, p)["sag"] == pytest.approx(19.62 / (2 * spring))
    assert lo <= sag / (19.62 / (2 * spring)) <= hi


# ------------------------------------------------------------------------------ bad input

GOOD = """name = "t"
[test]
kind = "landing"
mass = 2.0
duration = 6.0
[target]
overshoot = 0.1
settling_time = 1.5
[free]
spring = [5.0, 100.0]
damping = [0.5, 30.0]
"""


def _write(tmp_path, text, name="t.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_good_target_loads(tmp_path):
    tg = load_target(_write(tmp_path, GOOD))
    assert tg.metrics == {"overshoot": 0.1, "settling_time": 1.5}
    assert tg.free == {"spring": (5.0, 100.0), "damping": (0.5, 30.0)}
    assert tg.fixed == {"force_offset": 1.0, "dt": 0.02}
    assert tg.tolerance("settling_time") == pytest.approx(0.03)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda s: s.replace("[free]", "[free"), r"t\.toml: not valid TOML.*line 9"),
        (
            lambda s: s.replace('kind = "landing"\n', ""),
            r"t\.toml: \[test\] \(line 2\): missing key kind",
        ),
        (lambda s: s.replace("mass = 2.0\n", ""), r"\[test\].*missing key mass"),
        (lambda s: s.replace("mass = 2.0", "mas = 2.0"), r"\[test\] mas \(line 4\): unknown key"),
        (lambda s: s + "colour = 1\n", r"\[free\] colour \(line 12\): unknown key"),
        (
            lambda s: s.replace("[5.0, 100.0]", "[100.0, 5.0]"),
            r"\[free\] spring \(line 10\): bound is empty",
        ),
        (lambda s: s.replace("[5.0, 100.0]", "[5.0, 5.0]"), r"spring.*bound is empty"),
        (
            lambda s: s.replace("[0.5, 30.0]", "[-1.0, 30.0]"),
            r"\[free\] damping \(line 11\): bounds must be > 0",
        ),
        (lambda s: s.replace("[0.5, 30.0]", "[0.5]"), r"damping.*must be a bound \[low, high\]"),
        (lambda s: s.replace("[0.5, 30.0]", "[0.5, 60.0]"), r"unstable update"),
        (lambda s: s.replace('"landing"', '"splash"'), r"\[test\] kind \(line 3\): must be one of"),
        (
            lambda s: s.replace("mass = 2.0", "mass = -2.0"),
            r"\[test\] mass \(line 4\): must be > 0",
        ),
        (lambda s: s.replace("mass = 2.0", 'mass = "heavy"'), r"\[test\] mass.*must be a number"),
        (lambda s: s.replace("settling_time = 1.5", "settling_time = 5.5"), r"horizon must exceed"),
        (
            lambda s: s.replace("overshoot = 0.1\nsettling_time = 1.5\n", ""),
            r"name at least one of",
        ),
        (
            lambda s: s.replace("[target]", "[target]\nsmoothness = 2"),
            r"\[target\] smoothness.*unknown key",
        ),
        (lambda s: s.replace('name = "t"', 'nme = "t"'), r"nme \(line 1\): unknown key"),
        (
            lambda s: s.replace('"landing"', '"release"').replace("overshoot", "sag"),
            r"ends at rest",
        ),
        (
            lambda s: s + "[start]\nspring = 500.0\n",
            r"\[start\] spring \(line 13\): start 500.0 is outside",
        ),
        (lambda s: s + "[fixed]\nspring = 3.0\n", r"\[fixed\] spring.*both free and fixed"),
    ],
)
def test_bad_target_files_name_file_key_and_line(tmp_path, edit, match):
    with pytest.raises(ValueError, match=match):
        load_target(_write(tmp_path, edit(GOOD)))


def test_missing_target_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.toml"):
        load_target(tmp_path / "nope.toml")


CURVE_TOML = GOOD.replace("overshoot = 0.1\nsettling_time = 1.5\n", 'curve = "c.csv"\n')


@pytest.mark.parametrize(
    "csv, match",
    [
        ("time,depth\n0,0\n1,1\n2,1\n", r"c\.csv, line 1: missing column\(s\) t"),
        ("t,height\n0,0\n1,1\n2,1\n", r"c\.csv, line 1: missing column\(s\) depth"),
        ("t,depth\n0,0\n1,1\n1,2\n", r"c\.csv, line 4: times must strictly increase"),
        ("t,depth\n0,0\n2,1\n1,2\n", r"c\.csv, line 4: times must strictly increase"),
        ("t,depth\n0,0\n1,nan\n2,1\n", r"c\.csv, line 3: column depth is nan"),
        ("t,depth\n0,0\n1,abc\n2,1\n", r"c\.csv, line 3: column depth is not a number"),
        ("t,depth\n0,0\n1\n2,1\n", r"c\.csv, line 3: expected 2 columns"),
        ("t,depth\n0,0\n", r"at least 3 samples"),
        ("t,depth\n0,0\n1,1\n9,1\n", r"longer than \[test\] duration"),
    ],
)
def test_bad_curve_files_name_file_and_line(tmp_path, csv, match):
    (tmp_path / "c.csv").write_text(csv)
    with pytest.raises(ValueError, match=match):
        load_target(_write(tmp_path, CURVE_TOML))


def test_curve_file_reads_and_missing_one_is_named(tmp_path):
    (tmp_path / "c.csv").write_text("# a comment\nt,depth,extra\n0,0,9\n0.5,0.2,9\n1,0.3,9\n")
    t, y = load_curve(tmp_path / "c.csv")
    np.testing.assert_array_equal(t, [0, 0.5, 1])
    np.testing.assert_array_equal(y, [0, 0.2, 0.3])
    tg = load_target(_write(tmp_path, CURVE_TOML))
    assert tg.curve is not None and tg.metrics == {}
    with pytest.raises(FileNotFoundError, match="missing.csv"):
        load_target(_write(tmp_path, CURVE_TOML.replace("c.csv", "missing.csv")))


def test_cli_bad_target_is_one_line_error(tmp_path, capsys):
    from jaxwater import cli

    bad = _write(tmp_path, GOOD.replace("[5.0, 100.0]", "[0.0, 100.0]"))
    assert cli.main(["fit", str(bad), "--quiet", "--no-cache"]) == 2
    err = capsys.readouterr().err
    assert "jaxwater fit: error:" in err and "[free] spring (line 10)" in err
    assert cli.main(["fit", str(tmp_path / "none.toml"), "--no-cache"]) == 2
    assert cli.main(["fit", str(_write(tmp_path, GOOD)), "--start", "spring", "--no-cache"]) == 2


def test_settling_test_checks():
    with pytest.raises(ValueError, match="test kind must be one of"):
        SettlingTest(kind="bounce")
    with pytest.raises(ValueError, match="test push must be one of"):
        SettlingTest(push="ray")
    with pytest.raises(ValueError, match="test duration must be > 0"):
        SettlingTest(duration=0.0)
    with pytest.raises(ValueError, match="release starts from the resting state under a fixed"):
        SettlingTest(kind="release", push="recast")


def test_enable_compilation_cache_keeps_compiled_programs_there(tmp_path, cache_restored):
    from jaxwater.fit import enable_compilation_cache

    folder = enable_compilation_cache(tmp_path / "a")
    assert folder.is_dir()
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "a")
    jax.jit(lambda x: jnp.sin(x) * 3.0 + 1.0)(jnp.arange(7.0)).block_until_ready()
    assert list((tmp_path / "a").iterdir())
    # Called again with another folder, the next compiled program goes there.
    enable_compilation_cache(tmp_path / "b")
    jax.jit(lambda x: jnp.cos(x) * 5.0 - 2.0)(jnp.arange(9.0)).block_until_ready()
    assert list((tmp_path / "b").iterdir())


def test_one_cache_folder_for_play_and_fit(tmp_path, monkeypatch, cache_restored):
    from jaxwater.fit import _cache
    from jaxwater.play import _app

    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    monkeypatch.delenv("JAXWATER_CACHE_DIR", raising=False)
    jax.config.update("jax_compilation_cache_dir", None)
    monkeypatch.setenv("JAXWATER_CACHE", str(tmp_path / "one"))
    assert _cache.default_cache_dir() == tmp_path / "one"
    assert _app.enable_compilation_cache is _cache.enable_compilation_cache  # one definition
    assert _cache.enable_compilation_cache() == tmp_path / "one"
    # a cache already set up (by the user for JAX, or an earlier call) is kept
    monkeypatch.setenv("JAXWATER_CACHE", str(tmp_path / "two"))
    assert _cache.enable_compilation_cache() == tmp_path / "one"
    # the older name still works where the new one is not set
    monkeypatch.delenv("JAXWATER_CACHE")
    monkeypatch.setenv("JAXWATER_CACHE_DIR", str(tmp_path / "old"))
    assert _cache.default_cache_dir() == tmp_path / "old"
    # off: neither turns a cache on
    jax.config.update("jax_compilation_cache_dir", None)
    monkeypatch.setenv("JAXWATER_CACHE", "off")
    assert _cache.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir is None
    # an explicit path is the caller's choice, off or not
    assert _cache.enable_compilation_cache(tmp_path / "x") == tmp_path / "x"


@pytest.fixture
def cache_env(monkeypatch, tmp_path, cache_restored):
    """No cache set up, no JAXWATER_CACHE(_DIR), the working directory an empty tmp_path, the
    default folder under tmp_path/xdg, and jaxwater's once-per-folder warnings forgotten."""
    from jaxwater.fit import _cache

    for name in ("JAX_COMPILATION_CACHE_DIR", "JAXWATER_CACHE", "JAXWATER_CACHE_DIR"):
        monkeypatch.delenv(name, raising=False)
    jax.config.update("jax_compilation_cache_dir", None)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setattr(_cache, "_warned", set())
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return work


@pytest.mark.parametrize("word", ["0", "false", "no", "off", "OFF", "False", " No "])
def test_cache_off_words_turn_it_off_and_make_no_folder(cache_env, monkeypatch, capsys, word):
    from jaxwater.fit import _cache

    monkeypatch.setenv("JAXWATER_CACHE", word)
    assert _cache.cache_disabled()
    assert _cache.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir is None
    assert list(cache_env.iterdir()) == []  # no folder named "0", "false", ... here
    assert not (cache_env.parent / "xdg").exists()  # nor the default one
    assert capsys.readouterr().err == ""
    # the older name takes the same words when JAXWATER_CACHE is unset
    monkeypatch.delenv("JAXWATER_CACHE")
    monkeypatch.setenv("JAXWATER_CACHE_DIR", word)
    assert _cache.enable_compilation_cache() is None
    assert list(cache_env.iterdir()) == []


@pytest.mark.parametrize("word", ["1", "true", "yes", "on", "ON", "True", " Yes "])
def test_cache_on_words_give_the_default_folder(cache_env, monkeypatch, word):
    from jaxwater.fit import _cache

    default = cache_env.parent / "xdg" / "jaxwater" / "jax"
    monkeypatch.setenv("JAXWATER_CACHE", word)
    assert not _cache.cache_disabled()
    assert _cache.default_cache_dir() == default
    assert _cache.enable_compilation_cache() == default
    assert jax.config.jax_compilation_cache_dir == str(default)
    assert list(cache_env.iterdir()) == []  # no folder named "1", "true", ... here


def test_cache_words_are_the_smoke_words(cache_env, monkeypatch):
    """One parser: JAXWATER_CACHE reads exactly the words that env_flag (JAXWATER_SMOKE) reads."""
    from jaxwater import _checks
    from jaxwater.fit import _cache

    for word in (*_checks._ON, *_checks._OFF):
        for spelt in (word, word.upper(), word.title()):
            monkeypatch.setenv("JAXWATER_CACHE", spelt)
            assert _cache.cache_disabled() is not _checks.env_flag("JAXWATER_CACHE", True)
            assert _cache.default_cache_dir() == cache_env.parent / "xdg" / "jaxwater" / "jax"
    monkeypatch.setenv("JAXWATER_CACHE", "maybe")
    with pytest.raises(ValueError, match="must be one of 1/0"):
        _checks.env_flag("JAXWATER_CACHE", True)  # a flag refuses it; the cache takes a folder
    assert not _cache.cache_disabled()


def test_cache_anything_else_is_a_folder_path(cache_env, monkeypatch):
    from jaxwater.fit import _cache

    monkeypatch.setenv("JAXWATER_CACHE", str(cache_env.parent / "mine"))
    assert _cache.enable_compilation_cache() == cache_env.parent / "mine"
    assert (cache_env.parent / "mine").is_dir()
    # A word that is not an on/off word is a folder too (documented): "maybe" is ./maybe.
    jax.config.update("jax_compilation_cache_dir", None)
    monkeypatch.setenv("JAXWATER_CACHE", "maybe")
    assert not _cache.cache_disabled()
    assert _cache.default_cache_dir() == Path("maybe")
    assert _cache.enable_compilation_cache() == Path("maybe")
    assert (cache_env / "maybe").is_dir()


@pytest.mark.parametrize(
    ("mode", "who"), [(0o777, "others"), (0o770, "the group")], ids=["0777", "0770"]
)
def test_cache_folder_that_others_can_write_is_refused(cache_env, monkeypatch, capsys, mode, who):
    from jaxwater.fit import _cache

    folder = cache_env / "shared"
    folder.mkdir()
    folder.chmod(mode)
    monkeypatch.setenv("JAXWATER_CACHE", str(folder))
    assert _cache.enable_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"the cache folder {folder} cannot be used: {who} can write it (mode {mode:04o})" in err
    assert f"chmod go-w {folder}" in err and "another folder" in err
    assert "running without the compilation cache" in err
    assert list(folder.iterdir()) == []  # nothing written there, not even the probe file
    # once per folder and process
    assert _cache.enable_compilation_cache() is None
    assert capsys.readouterr().err == ""
    # an explicit path is checked the same way
    assert _cache.enable_compilation_cache(folder) is None
    # after chmod go-w it is used
    folder.chmod(mode & ~0o022)
    assert _cache.enable_compilation_cache() == folder
    assert jax.config.jax_compilation_cache_dir == str(folder)


def test_cache_folder_only_you_can_write_is_used(cache_env, monkeypatch, capsys):
    from jaxwater.fit import _cache

    folder = cache_env / "private"
    folder.mkdir()
    folder.chmod(0o700)
    monkeypatch.setenv("JAXWATER_CACHE", str(folder))
    assert _cache.enable_compilation_cache() == folder
    assert capsys.readouterr().err == ""
    # a new folder is made 0700, whatever the umask
    new = _cache.usable_cache_dir(cache_env / "new" / "jax")
    assert new is not None and (new.stat().st_mode & 0o777) == 0o700


_CACHE_CHILD = """
import json, sys
import jax, jax.numpy as jnp, numpy as np
from jaxwater.fit import enable_compilation_cache

hits = []
jax.monitoring.register_event_listener(
    lambda event, **kw: hits.append(event) if event.endswith("cache_hits") else None
)
enable_compilation_cache(sys.argv[1])
x = np.linspace(0.0, 3.0, 16, dtype=np.float32)
results = {}
for k, name in enumerate(sys.argv[2:]):
    def f(v, k=k):
        return jnp.sin(v) * (k + 2.0) + jnp.cumsum(v)
    f.__name__ = name
    y = np.asarray(jax.jit(f)(x))
    results[name] = bool(np.allclose(y, np.sin(x) * (k + 2.0) + np.cumsum(x), rtol=1e-5))
print(json.dumps({"hits": len(hits), "correct": results}))
"""


def _run_cache_child(folder, names):
    import json
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAXWATER_", "JAX_COMP"))}
    root = str(Path(jw.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join([root, env.get("PYTHONPATH", "")])
    env["PYTHONWARNINGS"] = "default"
    out = subprocess.run(
        [sys.executable, "-c", _CACHE_CHILD, str(folder), *names],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1]), out.stderr


def test_damaged_cache_entries_warn_on_every_run_and_results_stay_right(tmp_path):
    """What the README and `jaxwater.fit._cache` say, measured: fill the cache in one process,
    damage each program's entry a different way, run again in new processes."""
    import random
    import shutil

    damages = {
        "f_truncated": lambda b: b[: len(b) // 2],
        "f_empty": lambda b: b"",
        "f_random": lambda b: random.Random(0).randbytes(len(b)),
        "f_flip_first": lambda b: bytes([b[0] ^ 1]) + b[1:],
        "f_flip_middle": lambda b: (
            b[: len(b) // 2] + bytes([b[len(b) // 2] ^ 1]) + b[len(b) // 2 + 1 :]
        ),
        "f_flip_last": lambda b: b[:-1] + bytes([b[-1] ^ 1]),
    }
    names = [*damages, "f_intact"]
    folder = tmp_path / "cache"
    got, err = _run_cache_child(folder, names)
    assert got == {"hits": 0, "correct": dict.fromkeys(names, True)}, err
    entry = {n: next(folder.glob(f"jit_{n}-*-cache")) for n in names}
    assert len(list(folder.glob("*-cache"))) == len(names)
    for name, damage in damages.items():
        entry[name].write_bytes(damage(entry[name].read_bytes()))
    damaged = {n: entry[n].read_bytes() for n in names}
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)

    for _ in range(2):  # every run warns again: JAX never replaces a damaged entry
        got, err = _run_cache_child(folder, names)
        assert got == {"hits": 1, "correct": dict.fromkeys(names, True)}, err  # f_intact hits
        for name in damages:
            assert (
                f"UserWarning: Error reading persistent compilation cache entry for 'jit_{name}'"
                in err
            )
        assert "jit_f_intact" not in err
        assert {n: entry[n].read_bytes() for n in names} == damaged
        assert len(list(folder.glob("*-cache"))) == len(names)

    # The key holds the cache folder's path: a copy elsewhere is not read at all (no hit, no
    # warning), and its programs are compiled and written there again under other keys.
    got, err = _run_cache_child(copy, names)
    assert got == {"hits": 0, "correct": dict.fromkeys(names, True)}, err
    assert "Error reading persistent compilation cache" not in err
    assert len(list(copy.glob("*-cache"))) == 2 * len(names)


@pytest.mark.parametrize(
    ("kind", "offset"), [("landing", 1.2), ("release", 1.2), ("impact", 1.2), ("landing", 0.0)]
)
def test_probe_curve_forward_sensitivities_are_exact(x64, kind, offset):
    """The fixed-push probe curve equals the package's `rollout` under the same pushes, and
    its forward and reverse derivatives equal jax's derivative of that rollout and central
    differences, for all four parameters. offset 0 puts the centre vertex on the push point
    (the |d| -> 0 branch of Eq. 1)."""
    test = SettlingTest(kind=kind, mass=2.0, duration=1.0, push="fixed", **SMALL)
    mesh = test.mesh()
    idx = mesh.nearest_vertex(0.0, 0.0)
    n = 50

    def fast(p):
        return probe_curve(test, _params_from(*p), mesh, n, checked=False)[1]

    def plain(p):
        prm = _params_from(*p)
        if kind == "release":
            st = _resting_state(prm, mesh, "fixed", test.force)
            pushes = jw.Pushes.none()
        else:
            st = jw.WaterState.rest(mesh)
            f = jnp.full((n, 1), test.force)
            if kind == "impact":
                f = jnp.zeros((n, 1)).at[0, 0].set(test.mass * test.speed / p[3])
            nrm = jnp.zeros((n, 1, 3)).at[:, :, 1].set(1.0)
            pushes = jw.Pushes(jnp.zeros((n, 1, 3)), nrm, f)
        _, h = jw.rollout(prm, mesh, st, pushes, n, record=jw.probe(idx))
        return -jnp.concatenate([st.displacement[idx, 1][None], h[:, 0]])

    p = jnp.array([23.0, 3.0, offset, 0.02])
    fj = jax.jit(fast)
    np.testing.assert_allclose(fj(p), jax.jit(plain)(p), rtol=0, atol=1e-13)
    jf, jp = jax.jit(jax.jacfwd(fast))(p), jax.jit(jax.jacfwd(plain))(p)
    scale = float(jnp.max(jnp.abs(jp)))
    assert scale > 1e-3
    np.testing.assert_allclose(jf, jp, rtol=0, atol=1e-12 * scale)
    jr = jax.jit(jax.jacrev(fast))(p)
    np.testing.assert_allclose(jr, jp, rtol=0, atol=1e-12 * scale)
    if offset == 0.0:
        # The centre vertex starts on the push point, where Eq. 1 switches to its |d| -> 0
        # branch (|d| < 1e-6): central differences across that switch mean nothing, so
        # jax's derivative of the plain rollout above is the reference there.
        return
    eps = 1e-6
    fd = jnp.stack(
        [(fj(p.at[i].add(eps)) - fj(p.at[i].add(-eps))) / (2 * eps) for i in range(4)], -1
    )
    np.testing.assert_allclose(fd, jf, rtol=0, atol=1e-6 * scale)


def test_free_dt_model_masks_the_curve_to_the_duration():
    # With dt free the solver runs the steps of the smallest dt and masks samples past the
    # duration; its exact metrics must equal jaxwater.metrics on the cut curve of each dt.
    from jaxwater.fit import _solve as F
    from jaxwater.fit import target_from_dict

    tg = target_from_dict(
        {
            "test": {"kind": "landing", "mass": 2.0, "duration": 4.0, **SMALL},
            "target": {"overshoot": 0.1, "settling_time": 1.5},
            "free": {"spring": [5.0, 100.0], "damping": [0.5, 30.0], "dt": [0.01, 0.03]},
        }
    )
    spec = F._spec_of(tg)
    assert spec.n_steps == 400  # 4 s at the smallest dt
    a = {k: jnp.asarray(v, jnp.float32) for k, v in F._args_of(tg).items()}
    model = jax.jit(lambda z, a: F._model(spec, z, a))
    for p in ([20.0, 5.0, 0.02], [20.0, 5.0, 0.025]):
        z = jnp.asarray(F._z_of(p, np.asarray(a["lo"]), np.asarray(a["hi"])), jnp.float32)
        t, y, mask = model(z, a)
        got = exact_metrics(t, y, mask)
        tn, yn = probe_curve_np(tg.test, jw.WaterParams(p[0], p[1], 1.0, p[2]))
        assert int(mask.sum()) == len(tn) == round(4.0 / p[2]) + 1
        want = metrics.curve_metrics(tn, yn)
        want["settling_time"] = metrics.settling_time(tn, yn, interpolate=True)
        for k, v in got.items():
            assert float(v) == pytest.approx(want[k], rel=2e-3), (p, k)


def test_result_names_are_optimistix_names():
    import re

    import optimistix as optx

    from jaxwater.fit._solve import RESULT_NAMES, result_name

    for name in RESULT_NAMES:
        assert result_name(getattr(optx.RESULTS, name)) == name
    # Every entry optimistix documents (its docstring lists them) has its name here.
    documented = re.findall(r"^- `(\w+)`", optx.RESULTS.__doc__, re.M)
    assert "successful" in documented
    assert set(documented) <= set(RESULT_NAMES)


def test_one_pass_jacobian_is_the_jacobian(x64):
    from jaxwater.fit._solve import one_pass_jacobian

    def fn(z, args):
        return jnp.stack([jnp.sin(z[0]) * z[1], z[0] ** 2 + args["c"] * z[1], jnp.exp(z[1])])

    args = {"c": jnp.array(3.0)}
    z = jnp.array([0.4, -1.3])
    wrapped = one_pass_jacobian(fn)
    np.testing.assert_allclose(wrapped(z, args), fn(z, args), rtol=1e-15)
    want = jax.jacfwd(fn)(z, args)
    np.testing.assert_allclose(jax.jacfwd(wrapped)(z, args), want, rtol=1e-14)
    _, lin = jax.linearize(lambda x: wrapped(x, args), z)  # how optimistix's LM calls it
    np.testing.assert_allclose(lin(jnp.array([1.0, 2.0])), want @ jnp.array([1.0, 2.0]))


def test_fit_cli_and_package_imports_stay_light():
    import subprocess
    import sys

    # `jaxwater fit --help` imports the package and the CLI module only.
    code = (
        "import sys, jaxwater.fit, jaxwater.fit._cli, jaxwater.fit._closed_form; "
        "print(sorted(m for m in ('optimistix', 'lineax', 'scipy', 'matplotlib') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
