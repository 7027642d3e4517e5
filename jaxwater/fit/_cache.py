"""JAX's persistent compilation cache, for the fits, the notebooks and `jaxwater play`.

Part of `jaxwater.fit`; the one place that turns the cache on (play imports it from here). A fit compiles a few programs (the solver, the coarse scan of the box,
the fresh-rollout check) that take seconds each; with the cache on, a later process finds
their compiled code on disk instead of compiling again. It still traces them (Python), which
JAX's cache cannot skip. Everything here goes through `jax.config`.

The switch is ``JAXWATER_CACHE`` (``JAXWATER_CACHE_DIR``, its older name, is read the same
way when it is unset), with the on/off words of ``JAXWATER_SMOKE`` (`jaxwater._checks.flag_word`):
an off word (0, false, no, off, any case) turns the cache off, an on word (1, true, yes, on)
means the default folder, and anything else is a folder path, even a word such as ``maybe``
(a folder ``maybe`` in the working directory).

The folder holds native code that this process will run: it must be writable only by the
user. A new folder is made with mode 0700; a folder that the group or others can write
(mode & 0o022; its parents are not checked) is refused. A folder that cannot be used (that
one, a file, not writable, under a file) is not an error: jaxwater says so once on stderr,
naming the folder and the fix, and runs without the cache (`usable_cache_dir`).

JAX names each entry by a hash of everything that goes into the compilation (the program,
the compile options, the jax/jaxlib versions and the device), so an entry cannot be found
for another program. The options include the cache folder's path (XLA's autotune folder
inside it), so a copy of the folder at another path is not read: its first run there
compiles everything again, without a warning. JAX does not check an entry's bytes itself,
but it stores them compressed (zlib, as jax 0.10.2 does when ``zstandard`` is not
installed), and decompression catches damage. Measured with jax 0.10.2 on CPU (a
subprocess fills the cache, its entries are damaged, a new process runs again): a truncated
entry, an empty one, one of random bytes and one with a single bit flipped (first, middle
or last byte) each give one ``UserWarning: Error reading persistent compilation cache entry
for 'jit_NAME'`` on stderr, the program is compiled again and its results are correct.
JAX never replaces the entry (it skips writing a key whose file exists), so the warning
comes back on every later run. JAX 0.10 offers no public setting to verify or replace
entries (`jax.config` has only the folder, size limits and
``jax_raise_persistent_cache_errors``), and jaxwater does not reach into JAX's private cache
format; the fix for a damaged cache is to delete the folder (it is rebuilt on the next run).
``tests/test_fit.py`` holds all of this.
"""

from __future__ import annotations

import os
import stat
import sys
import tempfile
from pathlib import Path

from .._checks import flag_word

__all__ = ["cache_disabled", "default_cache_dir", "enable_compilation_cache", "usable_cache_dir"]

_warned: set[str] = set()


def usable_cache_dir(folder: str | os.PathLike) -> Path | None:
    """``folder`` made if missing (mode 0700), checked to be writable by no one else (mode &
    0o022 is refused) and by writing a file in it; None, after one line on stderr (once per
    folder and process), when it cannot be used."""
    folder = Path(folder)
    why = None
    fix = "set JAXWATER_CACHE to a folder you can write, or to off"
    try:
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        mode = stat.S_IMODE(folder.stat().st_mode)
        if mode & 0o022:
            who = "others" if mode & 0o002 else "the group"
            why = f"{who} can write it (mode {mode:04o}) and it holds code that jaxwater runs"
            fix = f"run chmod go-w {folder}, or set JAXWATER_CACHE to another folder, or to off"
        else:
            fd, probe = tempfile.mkstemp(prefix=".probe-", dir=folder)
            os.close(fd)
            os.unlink(probe)
    except FileExistsError:
        why = "it is a file, not a folder"
    except NotADirectoryError:
        why = "a part of the path is a file, not a folder"
    except OSError as e:
        why = f"it cannot be written ({e.strerror or type(e).__name__})"
    if why is None:
        return folder
    if str(folder) not in _warned:
        _warned.add(str(folder))
        print(
            f"jaxwater: warning: the cache folder {folder} cannot be used: {why}; running "
            f"without the compilation cache ({fix})",
            file=sys.stderr,
        )
    return None


def _setting() -> str:
    """``$JAXWATER_CACHE``, else ``$JAXWATER_CACHE_DIR`` (its older name), stripped; '' if
    neither is set."""
    for name in ("JAXWATER_CACHE", "JAXWATER_CACHE_DIR"):
        env = os.environ.get(name, "").strip()
        if env:
            return env
    return ""


def cache_disabled() -> bool:
    """True when the user turned jaxwater's on-disk cache off: ``JAXWATER_CACHE`` is an off
    word (0, false, no, off, any case; `jaxwater._checks.flag_word`)."""
    return flag_word(_setting()) is False


def default_cache_dir() -> Path:
    """jaxwater's one cache folder, shared by `jaxwater play` and the fits:
    ``$JAXWATER_CACHE`` when it is not an on/off word (anything else is a folder path, even
    ``maybe``), else ``$XDG_CACHE_HOME/jaxwater/jax``, else ``~/.cache/jaxwater/jax``.
    ``$JAXWATER_CACHE_DIR`` (the older name) is read the same way when ``JAXWATER_CACHE`` is
    unset. Whether the cache is on at all is `cache_disabled`."""
    env = _setting()
    if env and flag_word(env) is None:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "jaxwater" / "jax"


def enable_compilation_cache(path: str | os.PathLike | None = None) -> Path | None:
    """Turn on JAX's persistent compilation cache, keeping every compiled program.

    Args:
        path: the cache folder; default `default_cache_dir()` (per user). Without a path,
            an off word in ``JAXWATER_CACHE`` (``off``, ``0``, ``false``, ``no``) leaves the cache off and returns None, and a cache already
            set up (``JAX_COMPILATION_CACHE_DIR``, or an earlier call) is kept as it is
            (jaxwater does not check that folder's mode).

    Returns:
        The folder used (None when turned off, or when the folder cannot be used: then one
        warning on stderr and no cache, see `usable_cache_dir`). Calling again with another
        path moves the cache there.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    if path is None:
        if os.environ.get("JAX_COMPILATION_CACHE_DIR") or jax.config.jax_compilation_cache_dir:
            return Path(jax.config.jax_compilation_cache_dir)
        if cache_disabled():
            return None
    folder = usable_cache_dir(Path(path) if path is not None else default_cache_dir())
    if folder is None:
        return None
    if jax.config.jax_compilation_cache_dir != str(folder):
        # JAX opens its cache once, at the first compile after a folder is set; forget the
        # open one so that the next compile opens this folder.
        compilation_cache.reset_cache()
        compilation_cache.set_cache_dir(str(folder))
    # Keep everything: the fit's programs compile in 0.1-5 s each, all worth keeping.
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder
