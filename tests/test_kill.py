"""kill -9 at random moments: `jaxwater fit`, `jaxwater experiments` and `jaxwater render
experiments` leave every output set whole, old or new, and no temporary behind.

For each command two argument lists make sets that differ in every file. A complete run
makes the first set; then ``KILLS`` runs, each writing the set other than the one in
place, are killed (SIGKILL to the process group, ffmpeg included) at seeded random moments
within the length of the complete run. After each kill the folder is recovered as the next
run would do first (`jaxwater._io.recover`): every file of the set must be the old one, or
every file the new one (then each reads as a whole JSON, PNG, MP4 or text), never a mix,
and no hidden temporary (``.NAME.jwtmp-*``, ``.jwset-*``) may be left. A last run
completes, with the same checks.

Costly by nature (each process imports JAX): the sizes are tiny, the kills of one command
share one JAX compilation cache folder, and ``JAXWATER_KILLS`` (default 10) sets the number
of kills per command.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from PIL import Image

from jaxwater._io import recover

KILLS = int(os.environ.get("JAXWATER_KILLS", "10"))
ROOT = Path(__file__).resolve().parents[1]

LOOK = """name = "kill"
[test]
kind = "landing"
mass = 2.0
duration = 2.0
[target]
overshoot = 0.1
[free]
spring = [5.0, 100.0]
damping = [0.5, 30.0]
"""

RENDER = ["render", "experiments", "--width", "64", "--height", "36", "--colors", "16"]
RENDER += ["--mp4-seconds", "0.2", "--no-close-up"]
EXPERIMENTS = ["experiments", "--only", "spring20_small"]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("jax_cache")


def _env(cache: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["JAXWATER_CACHE"] = str(cache)  # the fit's cache
    env["JAX_COMPILATION_CACHE_DIR"] = str(cache)  # JAX's own setting, for the other commands
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    env["MPLBACKEND"] = "Agg"
    return env


def _start(args, cwd: Path, cache: Path, stderr=subprocess.DEVNULL) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "jaxwater", *args],
        cwd=cwd,
        env=_env(cache),
        stdout=subprocess.DEVNULL,
        stderr=stderr,
        start_new_session=True,  # its own process group: the kill takes ffmpeg with it
    )


def _complete(args, cwd, cache) -> float:
    t0 = time.perf_counter()
    p = _start(args, cwd, cache, stderr=subprocess.PIPE)
    _, err = p.communicate(timeout=900)
    assert p.returncode == 0, err.decode()[-2000:]
    return time.perf_counter() - t0


def _kill_at(args, cwd, cache, when: float) -> None:
    p = _start(args, cwd, cache)
    try:
        p.wait(timeout=when)
    except subprocess.TimeoutExpired:
        pass
    try:  # the whole group: a child (ffmpeg) must not write on after its parent is gone
        os.killpg(p.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    p.wait()


def _hashes(folder: Path, names) -> dict[str, str | None]:
    return {
        n: hashlib.sha256((folder / n).read_bytes()).hexdigest() if (folder / n).is_file() else None
        for n in names
    }


def _whole(path: Path) -> None:
    """``path`` reads as a complete file of its kind (the new set's files are not all
    deterministic: the fit's JSON holds its timings)."""
    if path.suffix == ".json":
        json.loads(path.read_text(encoding="utf-8"))
    elif path.suffix == ".png":
        with Image.open(path) as im:
            im.load()
    elif path.suffix == ".mp4":
        import imageio_ffmpeg

        assert imageio_ffmpeg.count_frames_and_secs(str(path))[0] >= 2
    else:
        assert path.read_text(encoding="utf-8").endswith("\n")


def _hidden(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.rglob(".*"))


def _kill_and_check(a_args, b_args, out: Path, names, cwd, cache, seed):
    """The whole protocol of the module docstring for one command: ``a_args`` and ``b_args``
    make sets that differ in every file; each killed run writes the set other than the one
    in place, so each kill either leaves the set as it was or replaces every file of it."""
    duration = _complete(a_args, cwd, cache)
    current, label = _hashes(out, names), "a"
    assert None not in current.values() and _hidden(out) == []
    rng = random.Random(seed)
    seen = []
    for _ in range(KILLS):
        when = rng.uniform(0.0, 1.1 * duration)
        _kill_at(b_args if label == "a" else a_args, cwd, cache, when)
        recover(out)
        now = _hashes(out, names)
        assert None not in now.values(), (
            f"a file of the set is missing after a kill at {when:.2f} s"
        )
        same = [now[n] == current[n] for n in names]
        assert all(same) or not any(same), (
            f"a mixed set after a kill at {when:.2f} s: "
            f"as before {[n for n, o in zip(names, same) if o]}, "
            f"new {[n for n, o in zip(names, same) if not o]}"
        )
        assert _hidden(out) == [], f"left behind after a kill at {when:.2f} s: {_hidden(out)}"
        if not any(same):  # the killed run got to its commit: its set is whole
            for n in names:
                _whole(out / n)
            label = "b" if label == "a" else "a"
        seen.append(f"{when:.1f} s: {'old' if all(same) else 'new'}")
        current = now
    _complete(b_args if label == "a" else a_args, cwd, cache)
    final = _hashes(out, names)
    assert _hidden(out) == []
    assert all(final[n] != current[n] for n in names)  # the two sets differ file by file
    for n in names:
        _whole(out / n)
    print(f"{KILLS} kills within {1.1 * duration:.1f} s, the set after each: {seen}")
    assert "old" in " ".join(seen) or KILLS < 3  # some kills landed before a commit
    return seen


def test_kill_fit(tmp_path, cache):
    (tmp_path / "look.toml").write_text(LOOK)
    args = ["fit", "look.toml", "--quiet"]
    _kill_and_check(
        args + ["--start", "spring=10", "--start", "damping=2"],
        args,
        tmp_path,
        ["look.json"],
        tmp_path,
        cache,
        seed=1,
    )


def test_kill_experiments(tmp_path, cache):
    names = ["experiments.json", "experiments.csv", "experiments.png"]
    _kill_and_check(
        EXPERIMENTS + ["--out", "ex", "--mode", "contact"],
        EXPERIMENTS + ["--out", "ex"],
        tmp_path / "ex",
        names,
        tmp_path,
        cache,
        seed=2,
    )


@pytest.mark.gl
def test_kill_render_experiments(tmp_path, cache):
    names = [
        "fig3_spring20.png",
        "fig4_spring40.png",
        "fig5_spring10.png",
        "all_six.png",
        "pool_spring20.mp4",
        "README.md",
    ]
    _kill_and_check(
        RENDER + ["--out", "r", "--time", "2.0", "--fps", "10"],  # every file differs
        RENDER + ["--out", "r", "--fps", "15"],
        tmp_path / "r",
        names,
        tmp_path,
        cache,
        seed=3,
    )
