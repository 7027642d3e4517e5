"""A user's mistake at the command line is one line naming the option (no traceback, no
work done first); output files and sets are whole; curves come only from the target's folder
(or --data); a cache folder that cannot be used falls back with one warning."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

from jaxwater import _io, cli

GOOD = """name = "t"
[test]
kind = "landing"
mass = 2.0
duration = 2.0
[target]
{target}
[free]
spring = [5.0, 100.0]
damping = [0.5, 30.0]
"""
METRIC = "overshoot = 0.1"
CURVE_CSV = "t,depth\n0.5,0.1\n1.0,0.2\n1.5,0.2\n"


def _err(capsys, argv) -> str:
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def _look(folder, target=METRIC, name="t.toml"):
    p = folder / name
    p.write_text(GOOD.format(target=target))
    return p


@pytest.fixture
def paths(tmp_path):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    return tmp_path


@pytest.mark.parametrize("command", [["demo"], ["experiments"], ["render", "experiments"]])
@pytest.mark.parametrize("where", ["afile", "afile/sub", "/dev/null/x"])
def test_out_folder_that_cannot_be_written(capsys, paths, command, where):
    out = where if where.startswith("/") else str(paths / where)
    err = _err(capsys, [*command, "--out", out])
    assert "--out" in err and ("not a folder" in err or "is a file" in err)


def test_play_paths_checked_before_a_context_opens(capsys, paths):
    base = ["play", "--frames", "2"]
    assert "--out" in _err(capsys, [*base, "--out", str(paths / "afile")])
    err = _err(capsys, [*base, "--out", str(paths / "o"), "--state-file", str(paths / "adir")])
    assert "--state-file" in err and "is a folder" in err
    assert "--shots" in _err(capsys, [*base, "--out", str(paths / "o"), "--shots", "/dev/null"])
    assert not (paths / "o").exists()


@pytest.mark.parametrize("fps", ["0", "inf", "nan", "-5"])
def test_render_fps_refused_before_any_png(capsys, tmp_path, fps):
    out = tmp_path / "r"
    err = _err(capsys, ["render", "experiments", "--out", str(out), "--fps", fps])
    assert "--fps must be in (0, 240] frames per second" in err
    assert not out.exists()


def test_render_times_against_the_experiments_length(capsys, tmp_path):
    err = _err(capsys, ["render", "experiments", "--out", str(tmp_path), "--mp4-seconds", "30"])
    assert "--mp4-seconds must be in (0, 9.1]" in err
    assert "--time" in _err(capsys, ["render", "experiments", "--time", "0"])


def test_fit_outputs_checked_before_the_fit(capsys, paths):
    look = _look(paths)
    err = _err(capsys, ["fit", str(look), "--out", str(paths / "adir"), "--no-cache"])
    assert "--out" in err and "is a folder" in err
    err = _err(capsys, ["fit", str(look), "--plot", str(paths / "adir"), "--no-cache"])
    assert "--plot" in err and "jwtmp" not in err
    assert "--out" in _err(capsys, ["fit", str(look), "--out", "/dev/null/r.json", "--no-cache"])
    assert not (paths / "t.json").exists()


def test_fit_start_outside_the_bound_refused_like_the_toml(capsys, tmp_path):
    look = _look(tmp_path)
    err = _err(capsys, ["fit", str(look), "--start", "spring=1e9", "--start", "damping=2"])
    assert "--start spring=1e+09 is outside the bound [5, 100] of [free] spring" in err
    assert "must be finite" in _err(capsys, ["fit", str(look), "--start", "spring=nan"])


SECRET = "root-secret-line-do-not-print"


def test_curve_outside_the_target_folder_refused_without_echo(capsys, tmp_path):
    (tmp_path / "outside.csv").write_text(f"{SECRET}\n1,2\n")
    looks = tmp_path / "looks"
    looks.mkdir()
    for i, ref in enumerate(["../outside.csv", str(tmp_path / "outside.csv")]):
        look = _look(looks, f'curve = "{ref}"', name=f"l{i}.toml")
        err = _err(capsys, ["fit", str(look), "--no-cache"])
        assert "outside the target's folder" in err and "--data" in err
        assert SECRET not in err
    # a link inside the folder that points out is refused as well
    (looks / "link.csv").symlink_to(tmp_path / "outside.csv")
    err = _err(capsys, ["fit", str(_look(looks, 'curve = "link.csv"')), "--no-cache"])
    assert "outside the target's folder" in err and SECRET not in err
    # a curve inside, with a bad header: the error names the file and line, not the header
    (looks / "c.csv").write_text(f"{SECRET},x\n0,0\n")
    err = _err(capsys, ["fit", str(_look(looks, 'curve = "c.csv"')), "--no-cache"])
    assert "c.csv, line 1: missing column(s) t, depth" in err and SECRET not in err


def test_curve_from_a_data_folder_named_on_the_command_line(tmp_path):
    from jaxwater.fit._targets import load_target

    data = tmp_path / "data"
    data.mkdir()
    (data / "c.csv").write_text(CURVE_CSV)
    look = _look(tmp_path, 'curve = "c.csv"')
    with pytest.raises(FileNotFoundError, match="does not exist in"):
        load_target(look)
    t, _ = load_target(look, curve_dirs=[data]).curve
    np.testing.assert_allclose(t, [0.5, 1.0, 1.5])


def test_curve_symlink_loop_and_folder_say_so(capsys, tmp_path):
    (tmp_path / "a.csv").symlink_to(tmp_path / "b.csv")
    (tmp_path / "b.csv").symlink_to(tmp_path / "a.csv")
    (tmp_path / "d.csv").mkdir()
    err = _err(capsys, ["fit", str(_look(tmp_path, 'curve = "a.csv"')), "--no-cache"])
    assert "is a symlink loop" in err
    err = _err(capsys, ["fit", str(_look(tmp_path, 'curve = "d.csv"')), "--no-cache"])
    assert "is a folder, not a CSV file" in err


def test_not_utf8_names_the_file(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'name = "\x82"\n')
    err = _err(capsys, ["fit", str(bad), "--no-cache"])
    assert f"target file {bad} is not UTF-8 text (byte 8)" in err
    (tmp_path / "c.csv").write_bytes(b"t,depth\n\x82\n")
    err = _err(capsys, ["fit", str(_look(tmp_path, 'curve = "c.csv"')), "--no-cache"])
    assert "c.csv is not UTF-8 text" in err


def test_os_errors_become_one_line_with_the_path():
    e = PermissionError(13, "Permission denied", "/some/where")
    assert (
        cli.one_line(e)
        == "/some/where: Permission denied (no permission; choose a path you can write (or read))"
    )
    assert "is a folder" in cli.one_line(IsADirectoryError(21, "Is a directory", "/x"))


# ---- files ---------------------------------------------------------------------------------
def test_save_png_of_a_folder_is_a_clear_error(tmp_path):
    from jaxwater.render import save_png

    with pytest.raises(IsADirectoryError, match="is a folder; give a file name"):
        save_png(tmp_path, np.zeros((4, 4, 3), np.uint8))
    assert list(tmp_path.iterdir()) == []


def test_json_is_strict(tmp_path):
    p = _io.write_json(
        tmp_path / "r.json", {"a": math.nan, "b": [1.0, math.inf], "c": np.float32(2)}
    )

    def refuse(c):
        raise ValueError(f"non-standard JSON constant {c}")

    assert json.loads(p.read_text(), parse_constant=refuse) == {
        "a": None,
        "b": [1.0, None],
        "c": 2.0,
    }


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_stale_temporaries_of_a_killed_run_are_cleaned(tmp_path):
    dead = _dead_pid()
    stale = tmp_path / f".r.json.jwtmp-{dead}-abc.json"
    live = tmp_path / f".r.json.jwtmp-{os.getpid()}-abc.json"
    other = tmp_path / ".someone-elses.tmp"
    for p in (stale, live, other):
        p.write_text("half")
    _io.write_text(tmp_path / "r.json", "{}")
    assert not stale.exists() and live.exists() and other.exists()


def test_output_set_all_or_nothing(tmp_path):
    out = tmp_path / "out"
    with _io.output_set(out) as s:
        _io.write_text(s.path("a.txt"), "old a")
        _io.write_text(s.path("b.txt"), "old b")
    assert sorted(p.name for p in out.iterdir()) == ["a.txt", "b.txt"]
    # a run that fails before its commit changes nothing
    with pytest.raises(RuntimeError), _io.output_set(out) as s:
        _io.write_text(s.path("a.txt"), "new a")
        raise RuntimeError("killed")
    assert (out / "a.txt").read_text() == "old a" and sorted(os.listdir(out)) == ["a.txt", "b.txt"]
    # a killed run's staging folders: committed ones are finished, the others dropped
    dead = _dead_pid()
    done, half = out / f"{_io.SET_PREFIX}{dead}-x", out / f"{_io.SET_PREFIX}{dead}-y"
    for d in (done, half):
        d.mkdir()
        (d / "a.txt").write_text("new a")
    (done / "b.txt").write_text("new b")
    (done / _io.COMMIT).write_text(json.dumps(["a.txt", "b.txt"]))
    (half / "b.txt").write_text("half b")
    _io.recover(out)
    assert sorted(os.listdir(out)) == ["a.txt", "b.txt"]
    assert {p.name: p.read_text() for p in out.iterdir()} == {"a.txt": "new a", "b.txt": "new b"}


# ---- the cache -----------------------------------------------------------------------------
def test_unusable_cache_folder_falls_back_with_one_warning(tmp_path, capsys, cache_restored):
    from jaxwater.fit import _cache

    (tmp_path / "afile").write_text("x")
    for bad in (tmp_path / "afile", tmp_path / "afile" / "sub"):
        assert _cache.enable_compilation_cache(bad) is None
        assert _cache.enable_compilation_cache(bad) is None  # again: no second warning
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"cache folder {bad} cannot be used" in err[0]
        assert "running without the compilation cache" in err[0]
    os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
    jax.config.update("jax_compilation_cache_dir", None)
    os.environ["JAXWATER_CACHE"] = str(tmp_path / "afile")
    try:
        assert _cache.enable_compilation_cache() is None  # what play and the fits call
    finally:
        del os.environ["JAXWATER_CACHE"]
    # a folder with a stray file named like the removed exported-program cache still works
    good = tmp_path / "good"
    good.mkdir()
    (good / "exported").write_text("x")
    assert _cache.enable_compilation_cache(good) == good
    # a new cache folder is the user's alone: it holds native code
    fresh = _cache.enable_compilation_cache(tmp_path / "fresh")
    assert (fresh.stat().st_mode & 0o077) == 0
