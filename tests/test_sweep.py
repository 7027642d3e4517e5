"""Look atlases (`jaxwater.fit.sweep`): the same numbers as the fit's own rollout and metrics,
resumed chunks not redone and broken chunk files not trusted, 4 CPU devices and two
processes (`jax.distributed`) giving the 1-device results, bad grids refused with the key
and the range, the atlas file's coordinates and units, the maps, and a fit started from the
atlas. Tiny grids on a 7 x 7 mesh so the file runs in seconds.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxwater import experiments
from jaxwater._water import WaterParams
from jaxwater.fit import (
    SettlingTest,
    _sweep,
    exact_metrics,
    grid_axes,
    load_atlas,
    probe_curve,
    sweep,
)

ROOT = Path(__file__).resolve().parents[1]
TEST = SettlingTest(kind="landing", mass=2.0, duration=3.0, pool=(3.0, 3.0))
# damping 60 at dt 0.02 breaks damping * dt < 1: an unstable point, flagged.
GRID = {"spring": [10.0, 40.0], "damping": [2.0, 60.0], "mass": [1.0, 3.0]}
CHUNK = 3  # 8 points: three chunks on one device (two on four), the last padded


@pytest.fixture(scope="module")
def atlas():
    return sweep(TEST, GRID, chunk=CHUNK, progress=False)


def test_points_equal_the_fit_modules_rollout(atlas):
    """Each point: exact metrics of `probe_curve` run on its own (no vmap), the study's
    surface measures (NumPy) of the same rollout's states, the fit's settling rule."""
    mesh = TEST.mesh()
    tri, rest = np.asarray(mesh.triangles), np.asarray(mesh.rest)

    @jax.jit
    def one(s, c, m):
        params = WaterParams(s, c, 1.0, 0.02)
        return probe_curve(TEST, params, None, 150, mass=m, record=lambda d: d, record_every=5)

    for idx in np.ndindex(atlas.shape):
        s, c, m = (float(a[i]) for a, i in zip(atlas.axes.values(), idx))
        if c * 0.02 >= 1:  # the update's limit: flagged, metrics nan
            assert atlas.data["stable"][idx] == 0 and atlas.data["max_flipped"][idx] == -1
            assert np.isnan(atlas.data["sag"][idx]) and atlas.data["never_settles"][idx] == 1
            continue
        t, y, disp = one(s, c, m)
        res = exact_metrics(t, y, t <= TEST.duration + 0.01)
        for k, v in res.items():
            np.testing.assert_allclose(atlas.data[k][idx], float(v), rtol=1e-5, atol=1e-6)
        f, sl, r = experiments.surface_measures(
            tri, rest, mesh.spacing, mesh.shape, np.asarray(disp, float), np
        )
        assert atlas.data["max_flipped"][idx] == np.max(f)
        np.testing.assert_allclose(atlas.data["roughness"][idx], np.max(r), rtol=1e-4)
        np.testing.assert_allclose(atlas.data["steepest_slope"][idx], np.max(sl), rtol=1e-3)
        st = float(res["settling_time"])
        late = not (np.isfinite(st) and st <= 0.8 * TEST.duration)
        assert atlas.data["never_settles"][idx] == late
        assert atlas.data["stable"][idx] == 1
    # A traced mass is a test of that mass (to float32 round-off of the force m g).
    heavy = SettlingTest("landing", 3.0, 3.0, pool=(3.0, 3.0))
    t, y = jax.jit(lambda: probe_curve(heavy, WaterParams(40.0, 2.0), None, 150))()
    want = float(exact_metrics(t, y)["sag"])
    np.testing.assert_allclose(atlas.data["sag"][1, 0, 1], want, rtol=1e-4)


def test_surface_measures_numpy_and_jax_agree():
    """The one implementation of the Figure 5 measures gives the same under both namespaces."""
    mesh = TEST.mesh()
    rng = np.random.default_rng(0)
    water = rng.normal(scale=0.4, size=(3, mesh.n_vertices, 3))
    args = (np.asarray(mesh.triangles), np.asarray(mesh.rest), mesh.spacing, mesh.shape)
    a = experiments.surface_measures(*args, water, np)
    b = jax.jit(lambda w: experiments.surface_measures(*args, w, jnp))(
        jnp.asarray(water, jnp.float32)
    )
    np.testing.assert_array_equal(a[0], np.asarray(b[0]))
    np.testing.assert_allclose(a[1], np.asarray(b[1]), rtol=1e-4)
    np.testing.assert_allclose(a[2], np.asarray(b[2]), rtol=1e-4)
    assert np.max(a[0]) > 0  # the random surface has flipped triangles: the count is tested


def test_file_has_coordinates_and_units(atlas, tmp_path):
    path = atlas.to_netcdf(tmp_path / "a.nc")
    from scipy.io import netcdf_file

    with netcdf_file(path, "r", mmap=False) as f:
        assert f.variables["sag"].dimensions == ("spring", "damping", "mass")
        assert f.variables["spring"].units == b"1/s^2"
        assert f.variables["sag"].units == b"world units"
        np.testing.assert_array_equal(f.variables["damping"][:], GRID["damping"])
    back = load_atlas(path)
    assert back.key == atlas.key and back.test == atlas.test
    for k in _sweep.MEASURES:
        np.testing.assert_array_equal(back.data[k], atlas.data[k])


def test_resume_skips_done_chunks_and_redoes_broken_ones(atlas, tmp_path):
    out = tmp_path / "atlas.nc"
    first = sweep(TEST, GRID, chunk=CHUNK, out=out, progress=False)
    assert sweep.last_evaluated == 8
    parts = sorted((tmp_path / "atlas.nc.parts").glob("chunk_*.npz"))
    assert len(parts) == 3
    again = sweep(TEST, GRID, chunk=CHUNK, out=out, progress=False)
    assert sweep.last_evaluated == 0  # both chunks read back, none run
    for k in _sweep.MEASURES:
        np.testing.assert_array_equal(again.data[k], first.data[k])
        np.testing.assert_array_equal(first.data[k], atlas.data[k])
    # A chunk cut short (a killed write that somehow landed) is not trusted: redone.
    data = parts[2].read_bytes()
    parts[2].write_bytes(data[: len(data) // 2])
    out.unlink()
    third = sweep(TEST, GRID, chunk=CHUNK, out=out, progress=False)
    assert sweep.last_evaluated == 2  # the last chunk's two real points
    assert out.is_file()
    for k in _sweep.MEASURES:
        np.testing.assert_array_equal(third.data[k], first.data[k])
    # A chunk of another sweep (other fixed values) is not trusted either.
    other = sweep(TEST, GRID, chunk=CHUNK, out=out, fixed={"force_offset": 0.5}, progress=False)
    assert sweep.last_evaluated == 8
    assert not np.array_equal(other.data["sag"], first.data["sag"])
    # No temporary files are left beside the results.
    assert not [p for p in tmp_path.rglob(".*") if p.is_file()]


_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax
    from jaxwater.fit import SettlingTest, sweep
    t = SettlingTest(kind="landing", mass=2.0, duration=3.0, pool=(3.0, 3.0))
    a = sweep(t, {grid!r}, chunk={chunk}, progress=False)
    out = {{"devices": jax.device_count(), "processes": jax.process_count()}}
    out.update({{k: v.ravel().tolist() for k, v in a.data.items()}})
    print("RESULT" + json.dumps(out))
    """
)


def _env(devices: int) -> dict:
    env = dict(os.environ)
    # Keep the caller's XLA flags (make test's run with --xla_cpu_max_isa=SSE4_2, say): the
    # child must compile for the same processor features as this process, or its atlas
    # differs from this one in the last bits (a chaotic point then in the first digits).
    flags = os.environ.get("XLA_FLAGS", "")
    env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={devices}".strip()
    env["JAX_PLATFORMS"] = "cpu"
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _result(stdout: str) -> dict:
    line = next(ln for ln in stdout.splitlines() if ln.startswith("RESULT"))
    return json.loads(line[len("RESULT") :])


def _same(a: dict, atlas) -> None:
    for k in _sweep.MEASURES:
        got = np.asarray(a[k], dtype=atlas.data[k].dtype)
        np.testing.assert_allclose(got, atlas.data[k].ravel(), rtol=2e-6, atol=1e-7)


def test_four_cpu_devices_give_the_one_device_results(atlas):
    code = _SCRIPT.format(grid=GRID, chunk=CHUNK)
    p = subprocess.run(
        [sys.executable, "-c", code], env=_env(4), capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr[-3000:]
    r = _result(p.stdout)
    assert r["devices"] == 4
    _same(r, atlas)


_DIST = textwrap.dedent(
    """
    import json, sys
    import jax
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(sys.argv[1], num_processes=2, process_id=int(sys.argv[2]))
    """
)


def test_two_processes_with_jax_distributed(atlas, tmp_path):
    """Two processes on localhost, 2 CPU devices each: one mesh of 4 devices over both."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    code = _DIST + _SCRIPT.format(grid=GRID, chunk=CHUNK)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, f"localhost:{port}", str(i)],
            env=_env(2),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    for p, (_, err) in zip(procs, outs):
        assert p.returncode == 0, err[-3000:]
    for out, _ in outs:
        r = _result(out)
        assert r["devices"] == 4 and r["processes"] == 2
        _same(r, atlas)


@pytest.mark.parametrize(
    "grid, fixed, match",
    [
        ({"spring": [10.0, -1.0]}, None, r"grid spring\[1\]: spring must be > 0"),
        ({"damping": {"log": [0.0, 5.0, 4]}}, None, "damping must be >= 0|log needs low > 0"),
        ({"mass": {"lin": [1.0, 2.0, 0]}}, None, r"grid mass lin\[2\]: .* integer >= 1"),
        ({"spring": {"lin": [30.0, 10.0, 3]}}, None, "lin needs low < high"),
        ({"spring": [20.0, 10.0]}, None, "strictly increase"),
        ({"gravity": [1.0]}, None, "grid gravity: not a sweepable parameter; allowed: spring"),
        ({"spring": {"step": [1, 2, 3]}}, None, "a range is"),
        ({"wave_speed": [-0.5]}, None, "wave_speed must be >= 0"),
        ({"spring": [float("nan")]}, None, "must be finite"),
        ({}, None, "grid must name at least one"),
        ({"spring": [10.0]}, {"spring": 5.0}, "fixed spring: spring is swept"),
        ({"spring": [10.0]}, {"dt": 0.0}, r"fixed dt: dt must be > 0"),
        ({"spring": [10.0]}, {"gravity": 1.0}, "fixed gravity: not a parameter"),
    ],
)
def test_bad_grids_are_refused(grid, fixed, match):
    with pytest.raises(ValueError, match=match):
        sweep(TEST, grid, fixed=fixed, progress=False)


def test_grid_forms():
    a = grid_axes(
        {
            "spring": {"log": [5.0, 80.0, 5]},
            "damping": {"range": [1.0, 2.0, 0.5]},
            "mass": [1, 2],
            "force_offset": {"lin": [0.5, 1.5, 3]},
        }
    )
    np.testing.assert_allclose(a["spring"], [5, 10, 20, 40, 80])
    np.testing.assert_allclose(a["damping"], [1.0, 1.5, 2.0])
    np.testing.assert_allclose(a["force_offset"], [0.5, 1.0, 1.5])


def test_sweep_cli_checks_before_work_and_writes_the_atlas(tmp_path):
    from jaxwater import cli

    toml = tmp_path / "s.toml"
    toml.write_text(
        'name = "tiny"\nchunk = 3\n[test]\nkind = "landing"\nmass = 2.0\nduration = 3.0\n'
        "pool = [3.0, 3.0]\n[grid]\nspring = [10.0, 40.0]\ndamping = [2.0, 60.0]\n"
        "mass = [1.0, 3.0]\n"
    )
    bad = tmp_path / "bad.toml"
    bad.write_text(toml.read_text().replace("[2.0, 60.0]", "[2.0, -6.0]"))
    assert cli.main(["sweep", str(bad), "--quiet"]) == 2
    assert not (tmp_path / "tiny.nc").exists()
    assert cli.main(["sweep", str(toml), "--quiet", "--plot", "x.jpg"]) == 2
    assert cli.main(["sweep", str(toml), "--quiet", "--plot", str(tmp_path / "m.png")]) == 0
    a = load_atlas(tmp_path / "tiny.nc")
    assert a.shape == (2, 2, 2) and a.key == sweep(TEST, GRID, progress=False).key
    assert (tmp_path / "m.png").stat().st_size > 10_000


def test_the_shipped_atlas_toml_loads():
    spec = _sweep.load_sweep(ROOT / "fitting" / "atlases" / "paper_pool.toml")
    axes = grid_axes(spec.grid)
    assert [len(a) for a in axes.values()] == [64, 64]
    assert spec.test.n_steps(0.02) == 500 and spec.test.pool == (15.0, 20.0)


def test_a_fit_starts_from_the_atlas_nearest_point():
    """A look from hidden parameters: one solve from a far start (a corner of the box) does
    not reach it; from the atlas's nearest point `fit` reaches it with its first start. The
    atlas runs at the module's compiled chunk; both solves share one compiled solver."""
    from tqdm.auto import tqdm

    from jaxwater.fit import _solve, fit, target_from_dict

    grid = {"spring": {"log": [5.0, 80.0, 6]}, "damping": {"log": [1.0, 20.0, 6]}}
    atlas = sweep(TEST, grid, fixed={"mass": 2.0}, chunk=CHUNK, progress=False)
    t, y = probe_curve(TEST, WaterParams(25.0, 7.0), None, 150)
    m = exact_metrics(t, y)
    want = {k: float(m[k]) for k in ("sag", "settling_time")}
    spec = {
        "test": {"kind": "landing", "mass": 2.0, "duration": 3.0, "pool": [3.0, 3.0]},
        "target": want,
        "free": {"spring": [5.0, 80.0], "damping": [1.0, 20.0]},
    }
    tg = target_from_dict(spec)
    far_start = {"spring": 79.0, "damping": 1.05}
    with tqdm(disable=True) as bar:
        (o,) = _solve._solve_rows([(tg, far_start)], 60, 100, bar)
    far = _solve._finish(tg, far_start, o)
    near = fit(tg, start=atlas, progress=False)
    assert not far.success, far.table()
    assert near.success and near.solver["starts_tried"] == 1, near.table()
    assert near.start == {k: v for k, v in atlas.nearest(want).items() if k in tg.free}
    with pytest.raises(FileNotFoundError, match="atlas file"):
        target_from_dict({**spec, "start": {"atlas": "missing.nc"}}, path=ROOT / "x.toml")


@pytest.mark.stored
def test_the_shipped_atlas_is_what_this_processor_computes():
    """An 8 x 8 sub-grid of the shipped atlas (every 9th spring and damping, both corners),
    swept again here, agrees with the stored one as the physics allows on any processor.

    The atlas was computed on one machine; XLA's code for another differs in the last bits,
    and the paper preset's face-normal push breaks the dent's symmetry in a way those bits
    choose. Measured over the whole atlas, AVX-512 against SSE4.2: the median point agrees
    to 1e-7, one in five differs by more than 1e-4, the sag by up to 1.7 % where F_w <
    spring (1.1 % on this sub-grid); "never settles" agrees at 99.5 % of the points, "flips"
    at 99 %. So: the median tightly, the rest by what is stable."""
    spec = _sweep.load_sweep(ROOT / "fitting" / "atlases" / "paper_pool.toml")
    shipped = load_atlas(ROOT / "fitting" / "atlases" / "paper_pool.nc")
    pick = slice(None, None, 9)
    grid = {k: [float(v) for v in shipped.axes[k][pick]] for k in ("spring", "damping")}
    fresh = sweep(spec.test, grid, fixed=spec.fixed, chunk=64, progress=False)
    old = {k: v[pick, pick] for k, v in shipped.data.items()}
    assert fresh.shape == old["sag"].shape == (8, 8)
    spring = np.asarray(grid["spring"])[:, None] * np.ones((8, 8))
    weight = 9.81 * spec.test.mass  # F_w of the test's body (Eq. 2)
    shallow = (spring > weight) & (old["max_flipped"] == 0)
    for k in ("sag", "peak"):
        rel = np.abs(fresh.data[k] - old[k]) / np.abs(old[k])
        assert np.median(rel) < 1e-5, k
        assert np.max(rel[shallow]) < 0.03, k
    assert np.array_equal(fresh.data["stable"], old["stable"])
    assert np.mean(fresh.data["never_settles"] == old["never_settles"]) >= 0.9
    flips = fresh.data["max_flipped"] > 0
    assert np.mean(flips == (old["max_flipped"] > 0)) >= 0.9
    assert flips.any() and np.all(spring[flips] < weight)
