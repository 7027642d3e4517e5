"""The paper's six experiments: they run, the table is deterministic, and the
numbers show what the rule predicts (spring 40 sags half as deep as spring 20)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from jaxwater import experiments as E
from jaxwater import scene as S


@pytest.fixture(scope="module")
def results():
    return E.run_all(progress=False)


def test_six_experiments_run_in_order(results):
    assert [r.name for r in results] == list(E.EXPERIMENTS)
    for r in results:
        assert np.all(np.isfinite(r.depth)) and np.all(np.isfinite(r.path))
        assert r.metrics["in_pool"]
        # The player pushed the body across the pool (+z) and it stayed ahead of the player:
        # the player at speed 10 never tunnels through it.
        assert r.path[-1, 2] - r.path[0, 2] > 5.0
        gap = np.linalg.norm(r.path - r.player, axis=-1)
        radius = 0.5 if r.body == "small" else 1.5
        # One physics step per frame (Unity's 50 Hz): the player at speed 10 overlaps the body
        # it hits by up to one step's travel, 0.2 (measured 0.18 with the capsule), no more.
        assert np.min(gap) > 0.5 + radius - 0.2
        ahead = r.path[:, 2] >= r.player[:, 2]
        if r.name != "spring10_small":
            assert np.all(ahead)
        else:
            # At spring 10 the player (no climb cap in Unity's preset) hits the small body
            # sitting deep in its dent and is thrown up over it: it passes above, not through.
            over = ~ahead
            assert np.any(over)
            assert np.all(r.player[over, 1] > r.path[over, 1] + 0.5)


def test_table_is_deterministic(results):
    again = E.run_all(["spring20_small", "spring10_large"], progress=False)
    by = {r.name: r for r in results}
    for r in again:
        assert r.row() == by[r.name].row()
        assert np.array_equal(r.depth, by[r.name].depth)


def test_rule_predictions(results):
    by = {r.name: r for r in results}
    for body in ("small", "large"):
        s = [by[f"spring{k}_{body}"].metrics["steady_sag"] for k in (40, 20, 10)]
        # The stiffer the spring, the subtler the dent: it sags less at every spring.
        assert s[0] < s[1] < s[2]
    # Spring 40 sags about half as deep as spring 20 (the linear closed form: exactly half).
    s20, s40 = (by[f"spring{k}_small"].metrics["steady_sag"] for k in (20, 40))
    assert s40 / s20 == pytest.approx(0.5, abs=0.05)
    # The small body, still rolling when measured, sags less than the resting closed form,
    # within 10 % at springs 20 and 40 (the dents stay shallow, theta small).
    for k in (20, 40):
        m = by[f"spring{k}_small"].metrics
        assert 0.9 < m["steady_sag"] / (9.81 / (2 * k)) < 1.0
    # The large body at spring 10 deforms the water most (deepest, steepest).
    big = by["spring10_large"].metrics
    assert big["peak_depth"] == max(r.metrics["peak_depth"] for r in results)
    assert big["steepest_slope"] == max(r.metrics["steepest_slope"] for r in results)


def test_spring_10_is_a_stormy_sea_without_inversion(results):
    """The experiments docstring's claims: at spring 10 the large body's water is several
    times rougher than at spring 20 (measured 5.9x), slopes past 60 degrees, the body bobs
    (0.43 over the last 2 s against 0.04 at spring 20) and is not at rest when the run ends;
    no triangle flips in any of the six.

    The stormy run is chaotic: its late measures follow the last bits of rounding, which differ
    between processors. Whether the depth under the body happens to end inside the 2 % band
    is one of them (never, here with AVX-512 or AVX2; from 6.34 s of the 9.1 s with
    ``--xla_cpu_max_isa=SSE4_2``), so the test holds what is stable: the bob, ten times the
    spring 20 one on every processor tried (0.428-0.445 against 0.043)."""
    by = {r.name: r for r in results}
    big, mid = by["spring10_large"].metrics, by["spring20_large"].metrics
    assert big["roughness"] > 4.0 * mid["roughness"]
    assert big["steepest_slope"] > 60.0
    assert big["bob"] > 0.2 > 0.1 > mid["bob"]
    assert big["bob"] > 5.0 * mid["bob"]
    # not settled early, whatever the processor: still outside the band after 6 s
    assert not big["settling_time"] < 6.0
    assert all(r.metrics["max_flipped"] == 0 for r in results)


def test_triangles_flip_only_softer_than_the_paper():
    """At spring 5 the large body flips triangles (the study: 1 on the paper preset)."""
    r = E.run_experiment("spring10_large", spring=5.0, collider_window=E.STUDY_WINDOW)
    assert r.metrics["max_flipped"] >= 1
    assert r.spring == 5.0


@pytest.mark.stored
def test_the_shipped_study_is_what_the_code_gives(results):
    """The paper-preset rows of the shipped study (stored on one machine) agree with this
    run's six experiments, on any processor.

    What is compared, and why: the flipped triangles exactly; the surface measures over the
    whole run (roughness and steepest slope, maxima reached in the first seconds) to 1e-3,
    except in the stormy run, which is chaotic (rounding decides its late seconds: 1.5 % on
    roughness between AVX-512 and SSE4_2) and is compared to 5 %; the bob (the range of the
    body's height over the last 2 s) by what it says, resting (< 0.1) or bobbing (> 0.2):
    its value follows how the body rolled, which rounding decides (0.0185 against 0.0157 for
    the small body at spring 20)."""
    rows = {
        (r["spring"], r["body"]): r
        for r in E.stored_study()
        if r["mechanism"] == E.MECHANISMS[0][0]
    }
    assert len(E.stored_study()) == len(E.MECHANISMS) * len(E.STUDY_SPRINGS) * 2
    for r in results:
        row = rows[(r.spring, r.body)]
        stormy = row["bob"] > 0.2
        rel = 0.05 if stormy else 1e-3
        assert row["max_flipped"] == r.metrics["max_flipped"]
        assert row["roughness"] == pytest.approx(r.metrics["roughness"], rel=rel)
        assert row["steepest_slope"] == pytest.approx(r.metrics["steepest_slope"], rel=rel)
        assert (r.metrics["bob"] > 0.2) if stormy else (row["bob"] < 0.1 > r.metrics["bob"])
    # no mechanism flips a triangle at spring 10 (the study's finding)
    assert all(r["max_flipped"] == 0 for r in E.stored_study() if r["spring"] == 10.0)


def test_the_study_reports_every_mechanism():
    rows = E.inversion_study(E.MECHANISMS[:2], springs=(20.0,), bodies=("small",), progress=False)
    assert [r["mechanism"] for r in rows] == [m for m, _ in E.MECHANISMS[:2]]
    assert set(rows[0]) >= {"max_flipped", "roughness", "steepest_slope", "bob", "settles"}
    table = E.format_study(rows)
    assert table.count("\n") == 3 and "interpolated normals" in table


def test_outputs_are_written(results, tmp_path):
    paths = E.write_results(results, tmp_path)
    rows = json.loads(paths["json"].read_text())
    assert [r["name"] for r in rows] == list(E.EXPERIMENTS)
    assert len(rows[0]["path"]) == len(rows[0]["path_t"]) > 10
    csv = paths["csv"].read_text().splitlines()
    assert csv[0].startswith("name,spring,body") and len(csv) == 7
    assert paths["png"].stat().st_size > 10_000
    table = E.format_table(results)
    assert table.count("\n") == 7 and "spring10_large" in table
    assert not list(tmp_path.glob(".*"))  # no temporary files left behind


def test_cli_writes_table(tmp_path, capsys):
    from jaxwater.cli import main

    assert main(["experiments", "--out", str(tmp_path), "--only", "spring40_small"]) == 0
    out = capsys.readouterr().out
    assert "spring40_small" in out and "| experiment |" in out
    assert (tmp_path / "experiments.csv").exists()
    assert main(["experiments", "--only", "spring99_tiny", "--out", str(tmp_path)]) == 2
    assert "unknown experiment" in capsys.readouterr().err


def test_frames_for_the_renderer():
    frames = E.experiment_frames("spring20_small", [0.5, 2.0, 9.0])
    assert [round(t, 2) for *_, t in frames] == [0.5, 2.0, 9.0]
    verts, bodies, _ = frames[1]
    assert verts.shape == (31 * 41, 3) and verts.dtype == np.float32
    assert bodies["kind"].tolist() == [0, 0]
    assert bodies["position"].shape == (2, 3) and bodies["quaternion"].shape == (2, 4)
    assert np.allclose(bodies["color"][0], (0.45, 0.20, 0.75))  # the purple player
    with pytest.raises(ValueError, match="times"):
        E.experiment_frames("spring20_small", [100.0])
    with pytest.raises(ValueError, match="unknown experiment"):
        E.run_experiment("spring20_medium")


def test_advance_matches_simulate_and_is_cached():
    scene = E.experiment_scene("spring20_small")
    st = scene.initial_state()
    a = S.advance(scene, st, (0.0, 0.0), 2)
    traces = S._ADVANCE_TRACES
    b = S.advance(scene, a, (0.0, 0.0), 4)  # another n_steps: the same compiled call
    assert S._ADVANCE_TRACES == traces
    # The scripted path starts idle: the experiment's own simulate gives the same state.
    ((verts, bodies, t),) = E.experiment_frames("spring20_small", [0.12])
    assert float(b.t) == pytest.approx(t)
    assert np.allclose(S.body_arrays(scene, b)["position"], bodies["position"], atol=1e-5)
    assert np.allclose(S.water_vertices(scene, b), verts, atol=1e-5)
    # A click on the open water pushes it down there.
    c = S.advance(scene, st, (0.0, 0.0), 3, click_point=(3.0, 0.0, 3.0), click_force=50.0)
    w = S.water_vertices(scene, c)
    k = scene.mesh.nearest_vertex(3.0, 3.0)
    assert w[k, 1] < -0.01 and math.isclose(float(w[0, 1]), 0.0, abs_tol=1e-3)
    # Dropping a pre-allocated slot activates it without recompiling.
    st2 = S.drop(scene, st, 1, (2.0, 1.0, 2.0))
    assert S.body_arrays(scene, st2)["position"][1].tolist() == [2.0, 1.0, 2.0]
